"""Simulator service (a rollout worker): rollout/reset/step/info queries in; results and the worlds' streams out.

Queryables (``<ns>/simulator/<instance>/...``): ``rollout`` (``valet.RolloutRequest`` ->
``valet.RolloutResult``), ``reset`` (``valet.ResetRequest`` -> ``valet.StepResult``), ``step``
(``valet.StepRequest`` -> ``valet.StepResult``) and ``info`` (``valet.WorldInfo``: every served
world's spec). The service knows no particular world: it reads each world's spec
(``services.simulator.world.WorldSpec``) for the action space, the control period, the streams a
rendered rollout publishes (declared up front, the union over the served worlds), the per-step
series and final metrics of a result, and the observations of a step (images as
``foxglove.RawImage``). One physics thread: queries wait their turn. A malformed request or a
trajectory that makes the physics diverge is answered with an error naming the cause; the worker
resets and keeps serving. A rollout checks its query once a control step: when the service is
stopping (SIGINT/SIGTERM) or the caller's deadline has passed it ends with ``shutdown`` /
``timeout``, so a 30 s rollout never outlives the launcher's grace.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
import typing
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from common import keys
from common.bus import Bus
from common.messages import convert, sim_pb2
from common.service import Output, QueryContext, Service, ServiceError
from services.simulator import world as worlds
from services.simulator.rollout import run_rollout
from services.simulator.world import PhysicsDiverged, State, World, WorldSpec


@dataclass(frozen=True)
class SimulatorConfig:
    """Simulator: a MuJoCo rollout worker."""

    worlds: tuple[str, ...] = ("dressing",)
    """Worlds this worker serves (names of services.simulator.world.WORLDS)."""
    plugins: tuple[str, ...] = ()
    """Python modules imported at start that register more worlds (services.simulator.world.register_world)."""
    camera_hz: float = 15.0
    """Rate of the sensor streams during a rendered rollout, frames per simulated second."""
    max_steps: int = 5000
    """Longest trajectory a rollout accepts, control steps."""
    max_queued: int = 16
    """Rollout requests waiting for the physics thread beyond this are refused ("busy")."""
    demo_on_start: bool = False
    """Run one rendered, streamed demonstration episode of the first world when the worker starts."""
    demo_params: tuple[str, ...] = ()
    """World parameters of that episode, NAME=VALUE (e.g. shoulder_inclination_deg=70); the world's defaults otherwise."""

    def validate(self) -> None:
        worlds.load_plugins(self.plugins)
        unknown = [w for w in self.worlds if w not in worlds.WORLDS]
        if unknown:
            raise ValueError(f"worlds: unknown world {unknown[0]!r} (known: {', '.join(sorted(worlds.WORLDS))})")
        if not self.worlds:
            raise ValueError("worlds: name at least one world")
        if not 0 < self.camera_hz <= 120:
            raise ValueError(f"camera_hz: must be in (0, 120], got {self.camera_hz}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {self.max_steps}")
        try:
            parse_assignments(self.demo_params)
        except ValueError as exc:
            raise ValueError(f"demo_params: {exc}") from None
        if self.demo_on_start and not worlds.world_spec(self.worlds[0]).demonstration:
            raise ValueError(f"demo_on_start: world {self.worlds[0]!r} has no scripted demonstration")


def parse_assignments(items: typing.Iterable[str]) -> dict[str, float]:
    """``["a=1", "b.c=2.5"]`` -> {"a": 1.0, "b.c": 2.5} (world parameters as the wire carries them)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"expected NAME=VALUE, got {item!r}")
        text = value.strip().lower()
        try:
            out[name.strip()] = {"true": 1.0, "false": 0.0}[text] if text in ("true", "false") else float(text)
        except ValueError:
            raise ValueError(f"{name.strip()}: {value!r} is not a number") from None
        if not np.isfinite(out[name.strip()]):
            raise ValueError(f"{name.strip()}: must be finite, got {value!r}")
    return out


def params_from_map(params_cls: type, values: typing.Mapping[str, float], *, base: Any = None, prefix: str = "") -> Any:
    """A world's params dataclass from a wire map of numbers (``reward_weights.via_points`` for nested fields).

    bool fields take 0/1, int fields integral numbers; anything else is a :class:`ServiceError`
    naming the field.
    """
    base = params_cls() if base is None else base
    hints = typing.get_type_hints(params_cls)
    fields = {f.name for f in dataclasses.fields(params_cls)}
    changes: dict[str, Any] = {}
    nested: dict[str, dict[str, float]] = {}
    for name, value in values.items():
        head, dot, rest = name.partition(".")
        if head not in fields:
            raise ServiceError("validation", f"unknown parameter {prefix + name!r} (known: {', '.join(sorted(fields))})")
        if dot:
            nested.setdefault(head, {})[rest] = value
            continue
        tp = hints[head]
        if tp is bool:
            if value not in (0.0, 1.0):
                raise ServiceError("validation", f"parameter {name}: expected 0 or 1, got {value}")
            changes[head] = bool(value)
        elif tp is int:
            if not float(value).is_integer():
                raise ServiceError("validation", f"parameter {name}: expected an integer, got {value}")
            changes[head] = int(value)
        elif tp is float:
            changes[head] = float(value)
        else:
            raise ServiceError("validation", f"parameter {name}: not settable over the wire")
    for head, sub in nested.items():
        inner = getattr(base, head)
        if not dataclasses.is_dataclass(inner):
            raise ServiceError("validation", f"parameter {head} has no fields")
        changes[head] = params_from_map(type(inner), sub, base=inner, prefix=f"{prefix}{head}.")
    try:
        return dataclasses.replace(base, **changes)
    except (ValueError, TypeError) as exc:
        raise ServiceError("validation", str(exc)) from None


def spec_message(spec: WorldSpec) -> sim_pb2.WorldSpec:
    """A world's spec as the wire carries it (``info`` replies)."""
    a = spec.actions
    return sim_pb2.WorldSpec(
        name=spec.name,
        control_dt_ns=spec.control_dt_ns,
        actions=sim_pb2.ActionSpace(size=a.size, names=list(a.names), low=list(a.low), high=list(a.high),
                                    discrete=a.discrete, labels=list(a.labels)),
        observations=[sim_pb2.ObservationSpec(name=o.name, shape=list(o.shape), image=o.image) for o in spec.observations],
        streams=[s.topic for s in spec.streams],
        series=list(spec.series),
        metrics=list(spec.metrics),
        demonstration=spec.demonstration,
    )


class SimulatorService(Service):
    name = "simulator"
    config_class = SimulatorConfig

    def __init__(self, bus: Bus, config: SimulatorConfig, *, instance: str = "sim-0", namespace: str = keys.DEFAULT_NAMESPACE, **kw):
        super().__init__(bus, config, instance=instance, namespace=namespace, **kw)
        worlds.load_plugins(config.plugins)
        # Every stream any served world publishes, declared now (the graph and the logger see them).
        self._streams: dict[str, Output] = {}
        for name in config.worlds:
            for st in worlds.world_spec(name).streams:
                out = self._streams.get(st.topic)
                if out is None:
                    self._streams[st.topic] = self.output(st.topic, st.schema)
                elif out.msg_type is not st.schema:
                    raise ValueError(f"worlds: {name!r} publishes {st.topic} as {st.schema.DESCRIPTOR.full_name}, "
                                     f"another served world as {out.msg_type.DESCRIPTOR.full_name}")
        self.out_episode = self.output(keys.Topic.EPISODE, sim_pb2.EpisodeSummary)
        self._physics = threading.Lock()  # one physics thread: worlds are not thread-safe
        self._worlds: dict[str, World] = {}
        self._interactive_worlds: dict[str, World] = {}
        """the worlds of the interactive episode (reset/step): a rollout between two steps resets its own instance,
        never the model the episode's state belongs to"""
        self._interactive: tuple[str, State] | None = None
        self._envs: dict[tuple, Any] = {}
        """the Gymnasium environment of the last policy rollout, by (world, observation mode, params)"""
        self.rollouts = 0
        self.steps = 0
        self.diverged = 0
        self.busy = 0
        """1 while a rollout runs (a status gauge: tests and tools see that a worker holds a request)"""
        T = keys.Topic
        self.queryable(T.ROLLOUT, self._on_rollout, sim_pb2.RolloutRequest, max_pending=config.max_queued)
        self.queryable(T.RESET, self._on_reset, sim_pb2.ResetRequest)
        self.queryable(T.STEP, self._on_step, sim_pb2.StepRequest)
        self.queryable(T.INFO, self._on_info, sim_pb2.InfoRequest, workers=0)

    # ---------------------------------------------------------------- worlds
    def world(self, name: str, *, interactive: bool = False) -> World:
        """The served world ``name``: the rollouts' instance, or the interactive episode's (``interactive``)."""
        if name not in self.config.worlds:
            raise ServiceError("validation", f"world {name!r} is not served here (serving: {', '.join(self.config.worlds)})")
        cache = self._interactive_worlds if interactive else self._worlds
        w = cache.get(name)
        if w is None:
            w = cache[name] = worlds.make_world(name)
        return w

    def _params(self, w: World, values, *, render: bool | None = None) -> Any:
        p = params_from_map(type(w.params), values, base=type(w.params)())
        field = w.spec(p).render_param
        if render is not None and field:
            p = dataclasses.replace(p, **{field: render})
        return p

    @contextlib.contextmanager
    def _physics_turn(self, ctx: QueryContext) -> Iterator[None]:
        """Hold the physics thread; while waiting for it, give up when the query is cancelled."""
        while not self._physics.acquire(timeout=0.05):
            ctx.check()
        try:
            yield
        finally:
            self._physics.release()

    # --------------------------------------------------------------- queries
    def _on_rollout(self, req: sim_pb2.RolloutRequest, ctx: QueryContext) -> sim_pb2.RolloutResult:
        w = self.world(req.world)
        if req.HasField("policy"):
            return self._policy_rollout(w, req, ctx)
        params = self._params(w, req.params, render=req.render)
        spec = w.spec(params)
        traj = req.trajectory
        if req.demonstration:
            if traj.positions:
                raise ServiceError("validation", "a demonstration rollout takes no trajectory")
            if not spec.demonstration:
                raise ServiceError("validation", f"world {req.world!r} has no scripted demonstrator")
            demo = np.asarray(w.demonstration(params), dtype=np.float64)  # type: ignore[attr-defined]
            traj = sim_pb2.Trajectory(dof=spec.actions.size, positions=demo.ravel().tolist())
        if traj.dof != spec.actions.size:
            raise ServiceError("validation", f"trajectory dof {traj.dof} != {req.world} action size {spec.actions.size}")
        if len(traj.positions) == 0 or len(traj.positions) % traj.dof:
            raise ServiceError("validation", f"trajectory holds {len(traj.positions)} values, not a multiple of dof {traj.dof}")
        steps = len(traj.positions) // traj.dof
        if steps > self.config.max_steps:
            raise ServiceError("validation", f"trajectory of {steps} steps exceeds max_steps {self.config.max_steps}")
        if traj.dt_ns and traj.dt_ns != spec.control_dt_ns:  # 0: the world's own period
            raise ServiceError("validation", f"trajectory dt {traj.dt_ns} ns != world control period {spec.control_dt_ns} ns")
        positions = np.asarray(traj.positions, dtype=np.float64).reshape(steps, traj.dof)
        frame_every_ns = int(1e9 / self.config.camera_hz)
        on_frame = (lambda f: self._publish_frame(w, f)) if req.render else None
        with self._physics_turn(ctx):
            self.busy = 1
            try:
                out = run_rollout(w, params, int(req.seed), positions, on_frame=on_frame, frame_every_ns=frame_every_ns,
                                  on_step=lambda _s: ctx.check())
            except PhysicsDiverged as exc:
                self.diverged += 1
                self._worlds.pop(req.world, None)  # rebuilt on the next request: nothing of the blow-up survives
                raise ServiceError("diverged", str(exc)) from None
            except ValueError as exc:
                raise ServiceError("validation", str(exc)) from None
            finally:
                self.busy = 0
            self.rollouts += 1
            self.steps += out.steps
        res = sim_pb2.RolloutResult(
            episode_id=req.episode_id, world=req.world, worker=self.instance, seed=req.seed, steps=out.steps,
            sim_time_ns=out.sim_time_ns, wall_time_s=out.wall_time_s, total_reward=out.total_reward, success=out.success,
        )
        res.trajectory.CopyFrom(traj)
        res.trajectory.dt_ns = spec.control_dt_ns
        res.rewards.extend(np.asarray(out.rewards, dtype=np.float64).tolist())
        for name, arr in out.series.items():
            s = res.series[name]
            s.shape.extend(arr.shape[1:])
            s.values.extend(np.asarray(arr, dtype=np.float64).ravel().tolist())
            s.names.extend(spec.observation(name).names)
        res.metrics.update(out.metrics)
        res.metrics.update({f"reward/{k}": float(np.sum(v)) for k, v in out.reward_terms.items() if np.isfinite(np.sum(v))})
        self.out_episode.publish(sim_pb2.EpisodeSummary(
            stamp_ns=out.sim_time_ns, episode_id=req.episode_id, world=req.world, steps=out.steps,
            total_reward=out.total_reward, success=out.success, wall_time_s=out.wall_time_s))
        return res

    def _policy_rollout(self, w: World, req: sim_pb2.RolloutRequest, ctx: QueryContext) -> sim_pb2.RolloutResult:
        """An Ape-X actor's episode: the request's networks act on the world's Gymnasium environment."""
        env_cls = worlds.env_class(req.world)
        if env_cls is None:
            raise ServiceError("validation", f"world {req.world!r} has no environment for policy rollouts")
        if req.trajectory.positions or req.demonstration or req.render:
            raise ServiceError("validation", "a policy rollout takes no trajectory, demonstration or render")
        # The learner's networks and actor loop act here. Imported on the first policy rollout that passed the checks
        # above: torch adds about 190 MB and seconds of start-up to a worker that never acts
        # (/usr/bin/time python -c "import torch").
        from services.learner import actors, hierarchy
        params = self._params(w, req.params)
        key = (req.world, req.policy.observation, params)
        env = self._envs.get(key)
        try:
            if env is None:
                env = env_cls(params=params, obs_mode=req.policy.observation or "symbolic")
                self._envs = {key: env}  # one kept: the last one asked for
            job = actors.job_from_request(req, len(env.subgoals))
        except ValueError as exc:
            raise ServiceError("validation", str(exc)) from None
        with self._physics_turn(ctx):
            self.busy = 1
            t0 = time.perf_counter()
            try:
                ep = hierarchy.act(env, job, check=ctx.check)
            except ValueError as exc:
                raise ServiceError("validation", str(exc)) from None
            finally:
                self.busy = 0
            self.rollouts += 1
            self.steps += ep.steps
        res = sim_pb2.RolloutResult(episode_id=req.episode_id, world=req.world, worker=self.instance, seed=req.seed,
                                    wall_time_s=time.perf_counter() - t0)
        actors.fill_result(res, ep)
        self.out_episode.publish(sim_pb2.EpisodeSummary(
            stamp_ns=int(ep.steps * w.spec(params).control_dt_ns), episode_id=req.episode_id, world=req.world,
            steps=ep.steps, total_reward=ep.external_return, success=ep.success, wall_time_s=res.wall_time_s))
        return res

    def _step_result(self, w: World, s: State) -> sim_pb2.StepResult:
        r = sim_pb2.StepResult(stamp_ns=s.sim_time_ns, step=s.step, reward=float(s.reward), done=bool(s.done),
                               success=bool(s.info.get("task_success", False)))
        r.reward_terms.update({k: float(v) for k, v in s.rewards.items()})
        for o in w.spec(w.params).observations:
            value = s.obs[o.name]
            if o.image:
                r.images[o.name].CopyFrom(convert.image_message(value, encoding=o.image, stamp_ns=s.sim_time_ns))
            else:
                r.observations[o.name].CopyFrom(convert.tensor(value))
        return r

    def _on_reset(self, req: sim_pb2.ResetRequest, ctx: QueryContext) -> sim_pb2.StepResult:
        w = self.world(req.world, interactive=True)
        params = self._params(w, req.params)
        with self._physics_turn(ctx):
            try:
                s = w.reset(int(req.seed), params)
            except PhysicsDiverged as exc:
                self._interactive_worlds.pop(req.world, None)
                raise ServiceError("diverged", str(exc)) from None
            except ValueError as exc:
                raise ServiceError("validation", str(exc)) from None
            self._interactive = (req.world, s)
            return self._step_result(w, s)

    def _on_step(self, req: sim_pb2.StepRequest, ctx: QueryContext) -> sim_pb2.StepResult:
        with self._physics_turn(ctx):
            if self._interactive is None:
                raise ServiceError("state", "no interactive episode: send reset first")
            name, s = self._interactive
            w = self.world(name, interactive=True)
            try:
                action = w.spec(w.params).actions.check(list(req.action))
                s = w.step(s, action)
            except PhysicsDiverged as exc:
                self.diverged += 1
                self._interactive = None
                self._interactive_worlds.pop(name, None)
                raise ServiceError("diverged", f"{exc}; episode ended, send reset") from None
            except ValueError as exc:
                raise ServiceError("validation", str(exc)) from None
            self._interactive = (name, s)
            self.steps += 1
            return self._step_result(w, s)

    def _on_info(self, req: sim_pb2.InfoRequest, ctx: QueryContext) -> sim_pb2.WorldInfo:
        info = sim_pb2.WorldInfo(instance=self.instance, host=self.host)
        info.worlds.extend(self.config.worlds)
        info.specs.extend(spec_message(worlds.world_spec(n)) for n in self.config.worlds)
        return info

    # --------------------------------------------------------------- streams
    def _publish_frame(self, w: World, frame: Any) -> None:
        for topic, msg in w.stream_messages(frame):  # type: ignore[attr-defined]
            out = self._streams.get(topic)
            if out is None:
                raise ServiceError("handler", f"world {w.name!r} published {topic}, which its spec does not list")
            out.publish(msg)

    def on_start(self) -> None:
        if self.config.demo_on_start:
            threading.Thread(target=self._demo, name="demo", daemon=True).start()

    def _demo(self) -> None:
        """The worker's own show: the scripted demonstration, rendered and streamed, like a request would."""
        req = sim_pb2.RolloutRequest(world=self.config.worlds[0], seed=0, render=True, demonstration=True, episode_id="demo-0",
                                     params=parse_assignments(self.config.demo_params))
        first = next(iter(self._streams.values()), None)
        if first is not None and not first.wait_matched(60.0):  # give a recorder the chance to subscribe first
            self.log.info("demonstration: nobody subscribes to %s; running anyway", first.key)
        try:
            res = self._on_rollout(req, QueryContext(self.key(keys.Topic.ROLLOUT), self))
            self.log.info("demonstration: %d steps, success %s, total reward %.2f, %.1f s wall",
                          res.steps, res.success, res.total_reward, res.wall_time_s)
        except ServiceError as exc:
            self.record_error(exc.code, self.key(keys.Topic.ROLLOUT), str(exc))

    def metrics(self) -> dict[str, float]:
        return {"rollouts": float(self.rollouts), "steps": float(self.steps), "diverged": float(self.diverged),
                "busy": float(self.busy)}
