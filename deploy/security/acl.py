"""The system graph in, Zenoh's ``access_control`` section out: what each role may do at the router.

A role is a service of ``deploy/graph.toml`` (its Zenoh user has the service's name) or ``operator``, the
user of the commands (``valet train``, ``valet rollout``, ``valet launch --connect``, tests). The router
denies by default; each role is allowed, on ingress (what it sends to the router):

- to write its own keys only: put on ``<ns>/<role>/*/**`` (its streams depend on its config, e.g. the
  worlds a simulator serves; the service base refuses keys it did not declare, the router refuses keys
  of another service);
- to answer its own queryables: declare_queryable and reply on ``<ns>/<role>/*/<queryable>`` for the
  graph's queryables;
- to call what the graph says it calls: query on ``<ns>/<service>/*/<queryable>`` for each of its
  ``calls`` (a command's calls for ``operator``), and on every service's ``ping`` (the barrier of a
  stopping publisher, common/transport.py);
- to announce itself: liveliness_token on ``<ns>/alive/<role>/*`` (services only);
- to read: declare_subscriber, declare_liveliness_subscriber and liveliness_query on ``<ns>/**``.

On egress (what the router delivers to it) every role gets everything under ``<ns>/**``: whatever entered
was checked on the way in. Nothing outside the namespace passes either way. So only the learner and the
gait planner (and an operator) can ask a simulator for a rollout, only simulators put on simulator keys,
and nobody but the logger answers ``<ns>/logger/*/control``.
"""

from __future__ import annotations

import json
from typing import Any

from common import keys
from deploy import graph

OPERATOR = "operator"
"""The role of the commands and of other hosts' launchers: they call services and read, they serve nothing."""

_READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_DELIVER = ["put", "delete", "query", "reply", "declare_subscriber", "declare_queryable", "liveliness_token",
            "declare_liveliness_subscriber", "liveliness_query"]


def roles() -> list[str]:
    """Every role: the graph's services, then ``operator``."""
    return sorted(graph.services()) + [OPERATOR]


def _calls(role: str) -> list[str]:
    if role == OPERATOR:
        return sorted({c for entry in graph.commands().values() for c in entry["calls"]})
    return sorted(graph.services()[role]["calls"])


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}


def role_rules(role: str, *, ns: str = keys.DEFAULT_NAMESPACE) -> list[dict[str, Any]]:
    """The rules of one role beyond reading: its puts, queryables, calls and liveliness token (ids ``<role>-*``)."""
    calls = [keys.any_instance(service, queryable, ns=ns) for service, _, queryable in (c.partition("/") for c in _calls(role))]
    rules = [_rule(f"{role}-call", ["query"], "ingress", sorted({*calls, keys.any_ping(ns=ns)}))]
    if role != OPERATOR:
        served = [keys.any_instance(role, q, ns=ns) for q in sorted(graph.services()[role]["queryables"])]
        rules += [
            _rule(f"{role}-put", ["put"], "ingress", [keys.any_key_of(role, ns=ns)]),
            _rule(f"{role}-serve", ["declare_queryable", "reply"], "ingress", served),
            _rule(f"{role}-alive", ["liveliness_token"], "ingress", [keys.any_alive(role, ns=ns)]),
        ]
    return rules


def access_control(*, ns: str = keys.DEFAULT_NAMESPACE) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for namespace ``ns``: subjects by user name, one per role."""
    everyone = roles()
    rules = [_rule("read", _READ, "ingress", [keys.everything(ns=ns)]),
             _rule("deliver", _DELIVER, "egress", [keys.everything(ns=ns)])]
    subjects = [{"id": "valet", "usernames": everyone}]
    policies = [{"id": "valet", "rules": ["read", "deliver"], "subjects": ["valet"]}]
    for role in everyone:
        mine = role_rules(role, ns=ns)
        rules += mine
        subjects.append({"id": role, "usernames": [role]})
        policies.append({"id": role, "rules": [r["id"] for r in mine], "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def render(doc: dict[str, Any], *, ns: str = keys.DEFAULT_NAMESPACE) -> str:
    """``doc`` (an :func:`access_control` section) as JSON5 text, one rule, subject or policy a line."""
    lines = [f"// Zenoh access_control for namespace {ns!r}, built from deploy/graph.toml by `valet security acl"
             f"{'' if ns == keys.DEFAULT_NAMESPACE else ' --namespace ' + ns}` (deploy/security/README.md).", "{"]
    for name, value in doc.items():
        if isinstance(value, list):
            lines += [f"  {json.dumps(name)}: ["] + [f"    {json.dumps(v)}," for v in value] + ["  ],"]
        else:
            lines.append(f"  {json.dumps(name)}: {json.dumps(value)},")
    return "\n".join(lines + ["}"]) + "\n"
