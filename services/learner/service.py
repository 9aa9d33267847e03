"""Learner service: ``train`` requests in -> policy-search runs over the simulator workers -> ``progress`` and ``policy`` out.

Queryables:

- ``train`` (``valet.PolicyTrainRequest``): checks the request (an unknown algorithm, space or reward, a budget
  below 1, ... get a ``validation`` error naming the field), then prepares the run (demonstrations from the
  workers, the latent space; no live worker within ``wait_workers_s``: ``unavailable``) and answers
  ``valet.PolicyTrainReply`` while the run goes on in a thread of its own. With ``wait`` it answers when the
  run ends, with its error if it failed (a worker's non-finite reward: ``reward``). One run at a time: another
  ``train`` meanwhile gets ``state``. ``resume`` continues the run's checkpoint
  (``<checkpoint_dir>/<run>.ckpt``, written after every iteration), so a learner killed in the middle of a run
  resumes it where it stopped and ends with the same result.
- ``status`` (``valet.LearnerStatusRequest``): the current or last run's state.

Streams: ``progress`` (``valet.LearningProgress``, one per iteration), ``policy`` (``valet.LearnedPolicy``, when a
run ends) and, with ``play``, ``played`` (``valet.EpisodeSummary``) after the learned policy's rendered rollout
with cloth has run on a worker (whose camera perception and the estimator read). The learner never steps
physics: every rollout goes to a worker through the base's ``WorkerPool``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from common import keys
from common.bus import Bus
from common.errors import ServiceError
from common.messages import learner_pb2, sim_pb2
from common.queries import QueryContext
from common.service import Service
from services.learner.run import CLOTH_PARAMS, WORLD, Iteration, Run, RunFailed, RunSpec, trajectory_message

_DEFAULTS = RunSpec()


@dataclass(frozen=True)
class LearnerConfig:
    """Learner: DMP policies searched by CEM, finite differences or CMA-ES over the simulator workers."""

    checkpoint_dir: str = "out/learner"
    """where each run's checkpoint (<run>.ckpt) and learned policy (<run>.policy.pb) go"""
    workers_service: str = "simulator"
    """service whose instances run the rollouts"""
    wait_workers_s: float = 30.0
    """a run waits this long for live workers before it fails with `unavailable`"""
    rollout_timeout_s: float = 600.0
    """one rollout's deadline, seconds (a worker that dies meanwhile has its rollouts re-sent at once)"""
    run_on_start: bool = False
    """start a run with the defaults below when the service is live (the main job); a restarted learner resumes
    it from its checkpoint"""
    play: bool = False
    """after a run, roll its policy out once with cloth and rendering on a worker (streams for perception)"""
    algorithm: str = _DEFAULTS.algorithm
    space: str = _DEFAULTS.space
    reward: str = _DEFAULTS.reward
    budget: int = _DEFAULTS.budget
    seed: int = _DEFAULTS.seed
    workers: int = _DEFAULTS.workers
    target_posture_deg: float = _DEFAULTS.target_posture_deg
    demo_postures_deg: tuple[float, ...] = _DEFAULTS.demo_postures_deg
    latent_dim: int = _DEFAULTS.latent_dim
    population: int = _DEFAULTS.population
    elites: int = _DEFAULTS.elites
    init_std: float = _DEFAULTS.init_std

    def defaults(self) -> RunSpec:
        fields = {f.name for f in dataclasses.fields(RunSpec)}
        return RunSpec(**{k: v for k, v in dataclasses.asdict(self).items() if k in fields})

    def validate(self) -> None:
        if not self.wait_workers_s > 0:
            raise ValueError(f"wait_workers_s: must be > 0, got {self.wait_workers_s}")
        if not self.rollout_timeout_s > 0:
            raise ValueError(f"rollout_timeout_s: must be > 0, got {self.rollout_timeout_s}")
        self.defaults().validate()


def spec_from_request(req: learner_pb2.PolicyTrainRequest, defaults: RunSpec) -> RunSpec:
    """The run a request asks for: its set fields over ``defaults``; ValueError names a bad field."""
    values = {}
    for name in ("algorithm", "space", "reward", "run"):
        if getattr(req, name):
            values[name] = getattr(req, name)
    for name in ("budget", "seed", "workers", "latent_dim", "population", "elites"):
        if getattr(req, name):
            values[name] = int(getattr(req, name))
    for name in ("target_posture_deg", "init_std"):
        if getattr(req, name):
            values[name] = float(getattr(req, name))
    if req.demo_postures_deg:
        values["demo_postures_deg"] = tuple(float(p) for p in req.demo_postures_deg)
    if req.target_reward and math.isfinite(req.target_reward):
        values["target_reward"] = float(req.target_reward)
    spec = dataclasses.replace(defaults, **values)
    spec.validate()
    return spec


def policy_message(run: Run, model: str = "") -> learner_pb2.LearnedPolicy:
    s = run.spec
    msg = learner_pb2.LearnedPolicy(
        stamp_ns=time.time_ns(), run=s.name, algorithm=s.algorithm, space=s.space, reward=s.reward,
        best_reward=run.best_reward, rollouts=run.rollouts, iterations=run.optimizer.iteration,
        parameters=run.policy.theta(run.best_u[None])[0].tolist(), dims=run.policy.space.dims,
        basis=run.policy.base.n_basis, target_posture_deg=s.target_posture_deg, model=model)
    msg.trajectory.CopyFrom(trajectory_message(run.best_trajectory()))
    return msg


class LearnerService(Service):
    name = "learner"
    config_class = LearnerConfig

    def __init__(self, bus: Bus, config: LearnerConfig | None = None, **kw):
        config = config or LearnerConfig()
        config.validate()
        super().__init__(bus, config, **kw)
        torch.set_num_threads(1)  # one thread a process: torch's two threads contend with the workers here
        self.progress = self.output(keys.Topic.PROGRESS, learner_pb2.LearningProgress)
        self.policy = self.output(keys.Topic.POLICY, learner_pb2.LearnedPolicy)
        self.played = self.output(keys.Topic.PLAYED, sim_pb2.EpisodeSummary)
        self.pool = self.worker_pool(config.workers_service, keys.Topic.ROLLOUT, sim_pb2.RolloutResult,
                                     timeout_s=config.rollout_timeout_s, wait_workers_s=config.wait_workers_s)
        self.queryable(keys.Topic.TRAIN, self._on_train, learner_pb2.PolicyTrainRequest, max_pending=4)
        self.queryable(keys.Topic.STATUS, self._on_status, learner_pb2.LearnerStatusRequest, workers=0)
        self._run_lock = threading.Lock()
        self._run: Run | None = None
        self._thread: threading.Thread | None = None
        self._done = threading.Event()
        self._error: tuple[str, str] | None = None
        self._stop_run = threading.Event()
        self._space_cache: dict = {}
        self.runs = self.failed = 0

    # ------------------------------------------------------------------ queries
    def _on_train(self, req: learner_pb2.PolicyTrainRequest, ctx: QueryContext) -> learner_pb2.PolicyTrainReply:
        try:
            spec = spec_from_request(req, self.config.defaults())
        except ValueError as exc:
            raise ServiceError("validation", str(exc)) from None
        run = self._start(spec, resume=req.resume)
        if req.wait:
            while not self._done.wait(0.2):
                ctx.check()
            if self._run is run and self._error is not None:
                raise ServiceError(*self._error)
        return self._reply(run)

    def _reply(self, run: Run) -> learner_pb2.PolicyTrainReply:
        return learner_pb2.PolicyTrainReply(run=run.spec.name, resumed=run.resumed, iteration=run.start_iteration,
                                            iterations=run.spec.iterations, checkpoint=str(self._checkpoint(run.spec)),
                                            parameters=run.policy.size if run.policy else 0)

    def _on_status(self, req: learner_pb2.LearnerStatusRequest, ctx: QueryContext) -> learner_pb2.LearnerStatus:
        run = self._run
        if run is None:
            return learner_pb2.LearnerStatus(state="idle")
        s = run.spec
        state = "failed" if self._error is not None and self._done.is_set() else run.state
        return learner_pb2.LearnerStatus(
            run=s.name, state=state, error=self._error[1] if self._error else "", iteration=len(run.history),
            iterations=s.iterations, rollouts=run.rollouts, best_reward=run.best_reward, algorithm=s.algorithm,
            space=s.space, reward=s.reward)

    # ------------------------------------------------------------------ runs
    def _checkpoint(self, spec: RunSpec) -> Path:
        return Path(self.config.checkpoint_dir) / f"{spec.name}.ckpt"

    def _start(self, spec: RunSpec, *, resume: bool) -> Run:
        """Prepare a run (demonstrations, space; raises ServiceError) and iterate it on a thread."""
        with self._run_lock:
            if self._thread is not None and self._thread.is_alive():
                raise ServiceError("state", f"run {self._run.spec.name} is running; one run at a time")
            self._stop_run.clear()
            run = Run(spec, self.pool, checkpoint=self._checkpoint(spec), resume=resume, on_progress=self._on_progress,
                      stop=self._stop_run, space_cache=self._space_cache)
            self._run, self._error = run, None
            self._done.clear()
            self.runs += 1
        try:
            run.prepare()
        except RunFailed as exc:
            self._fail(run, exc)
            raise ServiceError(exc.code, str(exc)) from None
        self.log.info("run %s: %s %s, %d parameters, %s%d iterations of %d rollouts", spec.name, spec.algorithm, spec.space,
                      run.policy.size, f"resumed at {len(run.history)} of " if run.resumed else "", spec.iterations,
                      spec.population)
        self._thread = threading.Thread(target=self._iterate, args=(run,), name=f"run-{spec.name}", daemon=True)
        self._thread.start()
        return run

    def _fail(self, run: Run, exc: RunFailed) -> None:
        run.state = "failed"
        self._error = (exc.code, str(exc))
        self.failed += 1
        self.record_error(exc.code, self.key(keys.Topic.TRAIN), f"run {run.spec.name}: {exc}")
        self._done.set()

    def _iterate(self, run: Run) -> None:
        try:
            run.run()
        except RunFailed as exc:
            if not self.stopping:
                self._fail(run, exc)
            else:
                run.state = "stopped"
                self._done.set()
            return
        except Exception as exc:  # a bug, not a user's mistake: fail the run, keep serving
            self.log.exception("run %s failed", run.spec.name)
            self._fail(run, RunFailed("internal", f"{type(exc).__name__}: {exc}"))
            return
        if run.state == "done":
            # the latent model lives in the run's checkpoint (with the policy and the optimiser's state)
            msg = policy_message(run, model=str(run.checkpoint) if run.spec.space != "joint" else "")
            path = Path(self.config.checkpoint_dir) / f"{run.spec.name}.policy.pb"
            path.write_bytes(msg.SerializeToString())
            self.policy.publish(msg)
            self.log.info("run %s done: best reward %.4f after %d rollouts (%s)", run.spec.name, run.best_reward,
                          run.rollouts, path)
            if self.config.play:
                self._play(run, msg)
        self._done.set()

    def _play(self, run: Run, msg: learner_pb2.LearnedPolicy) -> None:
        """The learned policy once more, with cloth and rendering, on one worker: its camera feeds perception."""
        req = sim_pb2.RolloutRequest(world=WORLD, seed=0, render=True, trajectory=msg.trajectory,
                                     episode_id=f"{run.spec.name}/learned",
                                     params={"shoulder_inclination_deg": run.spec.target_posture_deg, **CLOTH_PARAMS})
        try:
            res = self.pool.submit(req).result(timeout=self.config.rollout_timeout_s)
        except Exception as exc:
            self.record_error("play", self.key(keys.Topic.PLAYED), f"run {run.spec.name}: {exc}")
            return
        self.log.info("run %s: learned policy with cloth on %s: %s", run.spec.name, res.worker,
                      "dressed" if res.success else "not dressed")
        self.played.publish(sim_pb2.EpisodeSummary(stamp_ns=res.sim_time_ns, episode_id=res.episode_id, world=res.world,
                                                   steps=res.steps, total_reward=res.total_reward, success=res.success,
                                                   wall_time_s=res.wall_time_s))

    def _on_progress(self, run: Run, it: Iteration) -> None:
        s = run.spec
        self.progress.publish(learner_pb2.LearningProgress(
            stamp_ns=time.time_ns(), run=s.name, iteration=it.iteration, iterations=s.iterations, rollouts=it.rollouts,
            reward_mean=it.reward_mean, reward_best=it.reward_best, reward_elite=it.reward_elite,
            best_so_far=it.best_so_far, rollouts_per_s=s.population / it.seconds if it.seconds > 0 else 0.0,
            resent=it.resent, algorithm=s.algorithm, space=s.space, reward=s.reward))

    # ------------------------------------------------------------------ lifecycle
    def on_start(self) -> None:
        if self.config.run_on_start:
            threading.Thread(target=self._start_default, name="run-on-start", daemon=True).start()

    def _start_default(self) -> None:
        try:
            # A restarted learner (kill -9, then the launcher) takes its run up from the last checkpoint.
            self._start(self.config.defaults(), resume=self.restarts > 0)
        except ServiceError as exc:
            self.log.error("the run on start failed: %s", exc)

    def on_stop(self) -> None:
        self._stop_run.set()
        t = self._thread
        if t is not None:
            t.join(10.0)

    def metrics(self) -> dict[str, float]:
        run = self._run
        m = {"runs": float(self.runs), "failed": float(self.failed)}
        if run is not None:
            m.update(iteration=float(len(run.history)), rollouts=float(run.rollouts))
            if math.isfinite(run.best_reward):  # NaN before the first iteration: a status carries finite values only
                m["best_reward"] = run.best_reward
        return m


def decode_policy(path: Path) -> learner_pb2.LearnedPolicy:
    msg = learner_pb2.LearnedPolicy()
    msg.ParseFromString(Path(path).read_bytes())
    return msg


def joint_trajectory(msg: learner_pb2.LearnedPolicy) -> np.ndarray:
    t = msg.trajectory
    return np.asarray(t.positions, dtype=np.float64).reshape(-1, t.dof)
