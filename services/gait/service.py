"""Gait service: walk requests in -> gait plans (3D LIPM or ZMP preview control) out; ``walk`` runs one in physics.

Queryables:

- ``plan`` (``valet.WalkRequest`` -> ``valet.GaitPlan``): footsteps, CoM, ZMP reference and the planned CoM's
  ZMP, swing-ankle trajectories and the 21 joint trajectories, sampled every ``dt``. Unset fields take the
  config's defaults; a bad value (a negative period, a step longer than the leg reaches, NaN) gets a
  ``validation`` error that names the parameter and why. With ``replan`` the CoM is re-solved from a measured
  state at ``replan_t`` (online replanning).
- ``walk`` (``valet.WalkRequest`` -> ``valet.WalkReport``): plans, runs the plan's joints open-loop on a
  simulator worker through the base's ``WorkerPool`` (the walking world, its stance-ankle stabiliser on),
  and answers the walk's figures (``services.gait.evaluate``). No live worker within ``wait_workers_s``:
  ``unavailable``.

Streams: ``planned`` (``valet.GaitPlan``, every plan answered or walked, without joints) and ``walked``
(``valet.WalkReport``). With ``walk_on_start`` the service walks the default plan, rendered, once it is live
(the walking system's main job: deploy/systems/walking.toml).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from common import biped, keys
from common.bus import Bus
from common.errors import ServiceError
from common.messages import convert, gait_pb2, sim_pb2
from common.queries import QueryContext
from common.service import Service
from services.gait import evaluate
from services.gait.planner import GaitPlan, check_limits, plan_walk, replan

WORLD = "walking"
_SCALARS = ("step_length", "step_width", "period", "com_height", "double_support", "swing_height", "dt", "turn",
            "preview_s")


@dataclass(frozen=True)
class GaitConfig:
    """Gait planner: footsteps, CoM, ZMP and joint trajectories of a walk; its physics check on a worker."""

    steps: int = 20
    """single-support steps of the default walk"""
    step_length: float = 0.05
    """metres"""
    step_width: float = 0.074
    """metres between the feet's centre lines"""
    period: float = 0.5
    """seconds a step"""
    com_height: float = 0.21
    """metres"""
    double_support: float = 0.2
    """share of a period with both feet down"""
    swing_height: float = 0.03
    """metres"""
    dt: float = 0.005
    """seconds between samples (the walking world's control period)"""
    turn: float = 0.0
    """radians of yaw a step"""
    method: str = "preview"
    """"preview" (Kajita 2003 ZMP preview control) or "lipm" (the seed's analytic 3D LIPM)"""
    preview_s: float = 1.2
    """preview horizon, seconds"""
    workers_service: str = "simulator"
    """service whose instances run `walk`'s physics"""
    wait_workers_s: float = 30.0
    """`walk` waits this long for a live worker before it answers `unavailable`"""
    rollout_timeout_s: float = 300.0
    """one walk's deadline on its worker, seconds"""
    walk_on_start: bool = False
    """walk the default plan once, rendered, when the service is live"""

    def plan_kwargs(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in ("steps", *_SCALARS, "method")}

    def validate(self) -> None:
        for name in ("wait_workers_s", "rollout_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        plan_walk(**{**self.plan_kwargs(), "steps": 1}, with_joints=False)  # ValueError names a bad default


def plan_request(req: gait_pb2.WalkRequest, defaults: GaitConfig) -> dict[str, Any]:
    """``plan_walk`` keyword arguments of a request: its set fields over the defaults (ValueError names a bad one)."""
    kw = defaults.plan_kwargs()
    if req.HasField("steps"):
        kw["steps"] = int(req.steps)
    for name in _SCALARS:
        if req.HasField(name):
            kw[name] = float(getattr(req, name))
    if req.method:
        kw["method"] = req.method
    if req.step_lengths:
        kw["step_length"] = tuple(float(v) for v in req.step_lengths)
        if not req.HasField("steps"):
            kw["steps"] = len(req.step_lengths)
    if req.footsteps:
        if len(req.footsteps) % 3:
            raise ValueError(f"footsteps: {len(req.footsteps)} values are not rows of (x, y, yaw)")
        kw["footsteps"] = np.asarray(req.footsteps, dtype=np.float64).reshape(-1, 3)
    kw["with_joints"] = req.joints if req.HasField("joints") else True
    return kw


def _flat(a: Any) -> list[float]:
    return np.asarray(a, dtype=np.float64).ravel().tolist()


def plan_message(plan: GaitPlan, *, joints: bool = True, plan_s: float = 0.0, warnings: list[str] = ()) -> gait_pb2.GaitPlan:
    p = plan.params
    msg = gait_pb2.GaitPlan(
        stamp_ns=time.time_ns(), frame_id="world", method=p.method, dt=p.dt, samples=len(plan.t), t=_flat(plan.t), com=_flat(plan.com),
        com_vel=_flat(plan.com_vel), zmp=_flat(plan.zmp), zmp_ref=_flat(plan.zmp_ref), footsteps=_flat(plan.footsteps),
        left_ankle=_flat(plan.left_ankle), right_ankle=_flat(plan.right_ankle), left_yaw=_flat(plan.left_yaw),
        right_yaw=_flat(plan.right_yaw), pelvis=_flat(plan.pelvis), pelvis_yaw=_flat(plan.pelvis_yaw),
        support=np.asarray(plan.support).astype(int).tolist(), warnings=list(warnings), plan_s=plan_s,
        period=p.period, double_support=p.double_support, com_height=p.com_height)
    if joints and plan.joints is not None:
        msg.joints.extend(_flat(plan.joints))
        msg.posture.extend(_flat(plan.posture))
        msg.torque.extend(_flat(plan.torque))
        msg.joint_names.extend(biped.JOINT_NAMES)
    return msg


def report_message(fig: evaluate.WalkFigures, res: sim_pb2.RolloutResult, plan_msg: gait_pb2.GaitPlan,
                   world_params: dict[str, float]) -> gait_pb2.WalkReport:
    def finite(v: float) -> float:  # a message carries finite values (the logger refuses NaN): -1 = undefined
        return float(v) if math.isfinite(v) else -1.0

    return gait_pb2.WalkReport(
        stamp_ns=time.time_ns(), episode_id=res.episode_id, worker=res.worker, fell=fig.fell,
        steps_planned=fig.steps_planned, steps_walked=fig.steps_walked, speed=finite(fig.speed),
        speed_planned=finite(fig.speed_planned), landing_error=finite(fig.landing_error),
        yaw_drift_deg=finite(fig.yaw_drift_deg), cop_in_support=finite(fig.cop_in_support), zmp_rms=finite(fig.zmp_rms),
        sim_time_s=res.sim_time_ns / 1e9, wall_time_s=res.wall_time_s, world_params=world_params, plan=plan_msg)


def walk_request(plan: GaitPlan, *, world_params: dict[str, float], seed: int = 0, render: bool = False,
                 episode_id: str = "walk", feedforward: bool = True) -> sim_pb2.RolloutRequest:
    """The rollout of a plan's servo targets in the walking world, standing in the plan's start stance
    (``feedforward=False``: its bare posture, without the inverse dynamics' torque / kp)."""
    params = {"com_height": float(plan.params.com_height), "step_width": float(plan.params.step_width),
              "control_dt_s": float(plan.params.dt), **world_params}
    joints = np.asarray(plan.joints if feedforward else plan.posture, dtype=np.float64)
    return sim_pb2.RolloutRequest(world=WORLD, seed=seed, params=params, render=render, episode_id=episode_id,
                                  trajectory=sim_pb2.Trajectory(dof=joints.shape[1], joint_names=list(biped.JOINT_NAMES),
                                                                positions=joints.ravel().tolist()))


def result_figures(plan: GaitPlan, res: sim_pb2.RolloutResult) -> evaluate.WalkFigures:
    series = {name: convert.series_array(res, name) for name in ("com", "cop", "left_sole", "right_sole", "base_yaw")}
    return evaluate.walk_figures(plan, series, fell=bool(res.metrics.get("fell", 0.0)))


class GaitService(Service):
    name = "gait"
    config_class = GaitConfig

    def __init__(self, bus: Bus, config: GaitConfig | None = None, **kw):
        config = config or GaitConfig()
        try:
            config.validate()
        except ValueError as exc:
            raise ValueError(f"gait config: {exc}") from None
        super().__init__(bus, config, **kw)
        self.planned = self.output(keys.Topic.PLANNED, gait_pb2.GaitPlan)
        self.walked = self.output(keys.Topic.WALKED, gait_pb2.WalkReport)
        self.pool = self.worker_pool(config.workers_service, keys.Topic.ROLLOUT, sim_pb2.RolloutResult,
                                     timeout_s=config.rollout_timeout_s, wait_workers_s=config.wait_workers_s)
        self.queryable(keys.Topic.PLAN, self._on_plan, gait_pb2.WalkRequest, workers=1, max_pending=16)
        self.queryable(keys.Topic.WALK, self._on_walk, gait_pb2.WalkRequest, workers=1, max_pending=4)
        self._cache_lock = threading.Lock()
        self._cache: tuple[tuple, GaitPlan] | None = None
        self.plans = self.replans = self.walks = self.falls = 0
        self.last_plan_s = 0.0

    # ------------------------------------------------------------------ planning
    def _plan(self, req: gait_pb2.WalkRequest) -> tuple[GaitPlan, float]:
        try:
            kw = plan_request(req, self.config)
            t0 = time.perf_counter()
            key = tuple(sorted((k, v.tobytes() if isinstance(v, np.ndarray) else v) for k, v in kw.items()))
            with self._cache_lock:
                cached = self._cache[1] if self._cache is not None and self._cache[0] == key else None
            plan = cached if cached is not None else plan_walk(**kw)
            with self._cache_lock:
                self._cache = (key, plan)
            if req.replan:
                if len(req.com) != 3 or len(req.com_vel) != 3:
                    raise ValueError(f"com and com_vel: a replan needs 3 values each, got {len(req.com)} and "
                                     f"{len(req.com_vel)}")
                plan = replan(plan, t=float(req.replan_t), com=np.asarray(req.com), com_vel=np.asarray(req.com_vel))
                self.replans += 1
            seconds = time.perf_counter() - t0
        except ValueError as exc:
            raise ServiceError("validation", str(exc)) from None
        self.plans += 1
        self.last_plan_s = seconds
        return plan, seconds

    def _on_plan(self, req: gait_pb2.WalkRequest, ctx: QueryContext) -> gait_pb2.GaitPlan:
        plan, seconds = self._plan(req)
        msg = plan_message(plan, joints=plan.joints is not None, plan_s=seconds, warnings=check_limits(plan))
        self.planned.publish(plan_message(plan, joints=False, plan_s=seconds, warnings=list(msg.warnings)))
        return msg

    def _on_walk(self, req: gait_pb2.WalkRequest, ctx: QueryContext) -> gait_pb2.WalkReport:
        if req.HasField("joints") and not req.joints:
            raise ServiceError("validation", "joints: a walk runs the plan's joints; it cannot be false")
        if req.replan:
            raise ServiceError("validation", "replan: a walk runs a whole plan from standing")
        for k, v in req.world_params.items():
            if not math.isfinite(v):
                raise ServiceError("validation", f"world_params[{k}]: {v} is not finite")
        plan, seconds = self._plan(req)
        return self.walk(plan, world_params=dict(req.world_params), seed=req.seed, render=req.render,
                         episode_id=req.episode_id or f"walk-{self.walks + 1}", plan_s=seconds, ctx=ctx)

    def walk(self, plan: GaitPlan, *, world_params: dict[str, float], seed: int = 0, render: bool = False,
             episode_id: str = "walk", plan_s: float = 0.0, ctx: QueryContext | None = None) -> gait_pb2.WalkReport:
        """Run `plan` on a worker and publish (and return) its report; ServiceError when no worker runs it."""
        plan_msg = plan_message(plan, joints=False, plan_s=plan_s, warnings=check_limits(plan))
        self.planned.publish(plan_msg)
        fut = self.pool.submit(walk_request(plan, world_params=world_params, seed=seed, render=render,
                                            episode_id=episode_id))
        deadline = time.monotonic() + self.config.rollout_timeout_s + self.config.wait_workers_s
        while True:
            try:
                res = fut.result(timeout=0.2)
                break
            except TimeoutError:
                if ctx is not None:
                    ctx.check()
                if time.monotonic() > deadline:
                    raise ServiceError("timeout", f"walk {episode_id}: no result in {self.config.rollout_timeout_s} s")
        fig = result_figures(plan, res)
        report = report_message(fig, res, plan_msg, world_params)
        self.walks += 1
        self.falls += int(fig.fell)
        passed = fig.passes()
        self.log.info("walk %s on %s: %s, %d of %d steps, speed %.3f of %.3f m/s, landing %.1f mm, yaw %.2f deg, "
                      "CoP in support %.1f%%, ZMP RMS %.1f mm; goals met: %s", episode_id, res.worker,
                      "fell" if fig.fell else "walked", fig.steps_walked, fig.steps_planned, fig.speed,
                      fig.speed_planned, fig.landing_error * 1e3, fig.yaw_drift_deg, fig.cop_in_support * 100,
                      fig.zmp_rms * 1e3, ", ".join(k for k, ok in passed.items() if ok) or "none")
        self.walked.publish(report)
        return report

    # ------------------------------------------------------------------ lifecycle
    def on_start(self) -> None:
        if self.config.walk_on_start:
            threading.Thread(target=self._walk_default, name="walk-on-start", daemon=True).start()

    def _walk_default(self) -> None:
        try:
            plan = plan_walk(**self.config.plan_kwargs())
            self.walk(plan, world_params={}, render=True, episode_id="walk-on-start")
        except ServiceError as exc:
            if not self.stopping:
                self.record_error(exc.code, self.key(keys.Topic.WALKED), f"the walk on start: {exc}")

    def metrics(self) -> dict[str, float]:
        return {"plans": float(self.plans), "replans": float(self.replans), "walks": float(self.walks),
                "falls": float(self.falls), "last_plan_ms": self.last_plan_s * 1e3}


def decode_plan(msg: gait_pb2.GaitPlan) -> dict[str, np.ndarray]:
    """A plan message's arrays by field name, shaped (samples, ...) (footsteps (K, 3))."""
    n = int(msg.samples)
    out = {"t": np.asarray(msg.t), "support": np.asarray(msg.support, dtype=np.int8),
           "footsteps": np.asarray(msg.footsteps).reshape(-1, 3)}
    for name, width in (("com", 3), ("com_vel", 3), ("zmp", 2), ("zmp_ref", 2), ("left_ankle", 3), ("right_ankle", 3),
                        ("pelvis", 3)):
        out[name] = np.asarray(getattr(msg, name)).reshape(n, width)
    for name in ("left_yaw", "right_yaw", "pelvis_yaw"):
        out[name] = np.asarray(getattr(msg, name))
    for name in ("joints", "posture", "torque"):
        if getattr(msg, name):
            out[name] = np.asarray(getattr(msg, name)).reshape(n, -1)
    return out

