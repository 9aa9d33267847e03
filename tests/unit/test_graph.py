"""deploy/graph.toml against the code: every service declares exactly the keys, calls and parameters the graph lists,
and the CLI reaches every service and command through the same table."""

import dataclasses

import pytest

from common import keys
from common.testing import FakeBus
from deploy import cli, graph

SERVICES = graph.services()
COMMANDS = graph.commands()


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_declarations_match_graph(service, tmp_path):
    entry = SERVICES[service]
    cls = graph.service_class(service)
    cfg_cls = cls.config_class
    assert cls.name == service and cfg_cls is not None
    cfg = cfg_cls()
    if "output_dir" in {f.name for f in dataclasses.fields(cfg_cls)}:
        cfg = dataclasses.replace(cfg, output_dir=tmp_path)
    bus = FakeBus()
    svc = cls(bus, cfg, instance=f"{service}-0")
    assert svc.config is cfg
    prefix = keys.stream(service, f"{service}-0", "x")[:-1]
    outputs = sorted(k.removeprefix(prefix) for k in bus.publishers)
    queryables = sorted(k.removeprefix(prefix) for k, _ in bus.queryables)
    inputs = sorted(k.removeprefix(f"{keys.DEFAULT_NAMESPACE}/") for k, _ in bus.subscriptions)
    assert outputs == sorted(entry["outputs"])
    assert queryables == sorted(entry["queryables"])
    assert inputs == sorted(entry["inputs"])
    assert sorted(svc.calls) == sorted(entry["calls"])
    assert [f.name for f in dataclasses.fields(cfg_cls)] == list(entry["parameters"])
    svc.start()
    svc.stop()


def test_the_cli_runs_what_the_graph_registers(capsys):
    for name, entry in COMMANDS.items():
        assert callable(graph.load(entry["entry"])), name
        for call in entry["calls"]:
            service, _, queryable = call.partition("/")
            assert queryable in SERVICES[service]["queryables"], call
    with pytest.raises(SystemExit) as e:
        cli.main(["synth", "--help"])
    assert e.value.code == 0 and "rate-hz" in capsys.readouterr().out
    assert cli.main(["no-such-service"]) == 2
    assert "services: estimator, gait, learner, logger, perception, simulator, synth" in capsys.readouterr().err


def test_common_knows_no_service():
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[2] / "common"
    offenders = [str(p) for p in root.rglob("*.py")
                 if any(f"{w} {pkg}" in p.read_text() for w in ("import", "from") for pkg in ("services", "deploy"))]
    assert offenders == []
