"""One policy-search run: RunSpec in -> demonstrations, an action space, optimiser iterations over the worker pool -> the best policy out.

Every rollout goes to the simulator workers through a ``WorkerPool`` (the learner never steps physics):

1. **Demonstrations**: one ``RolloutRequest(demonstration=True)`` per posture (shoulder inclination), without
   cloth; the workers' scripted demonstrator gives the 14-D joint trajectory of each (``trajectory``).
2. **Space**: joint space, or PCA / GP-LVM / Bayesian GP-LVM fitted to the demonstrations of
   ``demo_postures_deg`` (``services.learner.policy.fit_space``).
3. **Policy**: the DMP from the target posture's start pose towards its demonstration's end
   (``DmpPolicy.initial``); the optimiser searches its whitened parameters.
4. **Iterations**: ask ``population`` candidates, turn each into a joint trajectory, send all at once, tell
   the rewards; publish the iteration's progress; write the checkpoint (atomically). A run resumed from its
   checkpoint continues with the optimiser's state (random generator included) and ends with the result the
   uninterrupted run has: rollouts are deterministic (MuJoCo single-threaded, seeds fixed per candidate), and
   so is everything the learner computes.

Rewards (``reward``):

- ``via_points``: the world's via-point term alone, R = -sum_j ||V_j - q(t_j)||^2 over the target posture's
  demonstration keyframes (Koganti 2016, slide 11), computed by the worker without cloth.
- ``topology``: with cloth, the final state's topology coordinates against a target fitted to the dressed
  demonstrations (``TopologyReward``, Tamei et al. 2011).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pickle
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.client import WorkerPool
from common.errors import ServiceError
from common.messages import convert, sim_pb2
from services.learner.optimizers import CEM, CMAES, FiniteDifference, Optimizer
from services.learner.policy import SPACES, DmpPolicy, Space, fit_space

ALGORITHMS = ("cem", "fd", "cmaes")
REWARDS = ("via_points", "topology")
WORLD = "dressing"
DEMO_POSTURES_DEG = (65.0, 70.0, 80.0)
"""postures whose demonstrations train the latent spaces by default (the target's, 75, held out)"""
TARGET_POSTURE_DEG = 75.0
CHECKPOINT_VERSION = 1
TOPOLOGY_PARTS = {
    "collar": ("collar_head/writhe", "collar_head/center_body", "collar_body/writhe", "collar_body/center_body"),
    "left_sleeve": ("left_sleeve_arm/writhe", "left_sleeve_arm/center_body"),
    "right_sleeve": ("right_sleeve_arm/writhe", "right_sleeve_arm/center_body"),
}
"""the three parts of the topology reward (Tamei 2011: i = 1, 2, 3) and the coordinates each compares"""
VIA_POINT_PARAMS = {"cloth": 0.0, "reward_weights.via_points": 1.0, "reward_weights.topology": 0.0,
                    "reward_weights.success": 0.0, "reward_weights.action_rate": 0.0}
"""world parameters of a via-point rollout: no cloth, the via-point term alone"""
CLOTH_PARAMS = {"cloth": 1.0, "reward_weights.via_points": 0.0, "reward_weights.topology": 0.0,
                "reward_weights.success": 0.0, "reward_weights.action_rate": 0.0}
"""world parameters of a cloth rollout (the topology reward is the learner's)"""


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What a run is; ``validate`` names the first bad field."""

    algorithm: str = "cem"
    space: str = "bgplvm"
    reward: str = "via_points"
    budget: int = 1000
    """rollouts in all (the last iteration is the last that fits)"""
    seed: int = 0
    workers: int = 1
    """live workers to wait for before starting"""
    target_posture_deg: float = TARGET_POSTURE_DEG
    demo_postures_deg: tuple[float, ...] = DEMO_POSTURES_DEG
    latent_dim: int = 3
    population: int = 50
    elites: int = 5
    init_std: float = 1.5
    """exploration std of the whitened parameters: a fraction of each dimension's range (policy.py)"""
    min_std: float = 0.05
    """CEM's std floor (whitened units), against its premature convergence with 5 elites of 50 (Szita & Lorincz 2006)"""
    smoothing: float = 0.7
    """CEM's refit blend (1: the seed's plain refit)"""
    target_reward: float | None = None
    run: str = ""

    @property
    def name(self) -> str:
        return self.run or f"{self.algorithm}-{self.space}-{self.reward}-p{self.target_posture_deg:g}-s{self.seed}"

    def validate(self) -> None:
        def bad(field: str, why: str) -> None:
            raise ValueError(f"{field}: {why}")

        if self.algorithm not in ALGORITHMS:
            bad("algorithm", f"unknown {self.algorithm!r} (expected one of {', '.join(ALGORITHMS)})")
        if self.space not in SPACES:
            bad("space", f"unknown {self.space!r} (expected one of {', '.join(SPACES)})")
        if self.reward not in REWARDS:
            bad("reward", f"unknown {self.reward!r} (expected one of {', '.join(REWARDS)})")
        if self.budget < 1:
            bad("budget", f"must be > 0 rollouts, got {self.budget}")
        if self.seed < 0:
            bad("seed", f"must be >= 0, got {self.seed}")
        if not 1 <= self.workers <= 1024:
            bad("workers", f"must lie in [1, 1024], got {self.workers}")
        for name, value in (("target_posture_deg", self.target_posture_deg),
                            *((f"demo_postures_deg[{i}]", v) for i, v in enumerate(self.demo_postures_deg))):
            if not (math.isfinite(value) and 55.0 <= value <= 90.0):
                bad(name, f"must lie in [55, 90] degrees, got {value}")
        if self.space != "joint" and not self.demo_postures_deg:
            bad("demo_postures_deg", "a latent space needs at least one demonstration")
        if not 1 <= self.latent_dim <= 13:
            bad("latent_dim", f"must lie in [1, 13], got {self.latent_dim}")
        if self.population < 2:
            bad("population", f"must be >= 2, got {self.population}")
        if self.algorithm == "cem" and not 1 <= self.elites <= self.population:
            bad("elites", f"must lie in [1, population = {self.population}], got {self.elites}")
        if self.population > self.budget:
            bad("budget", f"{self.budget} rollouts do not fill one iteration of {self.population}")
        if not (math.isfinite(self.init_std) and self.init_std > 0):
            bad("init_std", f"must be > 0, got {self.init_std}")
        if self.target_reward is not None and not math.isfinite(self.target_reward):
            bad("target_reward", "must be finite")

    @property
    def iterations(self) -> int:
        return self.budget // self.population


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One iteration's record (the learning curve's point)."""

    iteration: int
    rollouts: int
    reward_mean: float
    reward_best: float
    reward_elite: float
    best_so_far: float
    seconds: float
    resent: int
    """rollouts the pool re-sent during the iteration (a worker died, was busy or stopping)"""
    episodes: int
    """distinct episodes answered (= the population: none lost, none counted twice)"""


class RunFailed(Exception):
    """A run could not go on; ``code`` and the message name the cause (the service's error reply)."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


class TopologyReward:
    """r(s) = sum_i (r_i - mu_i) / sigma_i, r_i = -||s_target_i - s_i|| over TOPOLOGY_PARTS (Tamei et al. 2011).

    Fitted to demonstrations with cloth: s_target is the mean final state of the dressed ones; mu_i and sigma_i
    are the mean and std of r_i over every state of every demonstration, so that each part counts on the scale
    the dressing motion moves it (a dressed final state scores above 0 on every part)."""

    def __init__(self, names: Sequence[str], target: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> None:
        self.names = list(names)
        self.index = [[self.names.index(n) for n in part] for part in TOPOLOGY_PARTS.values()]
        self.target, self.mu, self.sigma = np.asarray(target), np.asarray(mu), np.asarray(sigma)

    @classmethod
    def fit(cls, names: Sequence[str], series: Sequence[np.ndarray], dressed: Sequence[bool]) -> "TopologyReward":
        """From demonstrations' topology series (each (T, 12); NaN where undefined) and whether each ended dressed."""
        finals = [s[np.isfinite(s).all(axis=1)][-1] for s, ok in zip(series, dressed) if ok and np.isfinite(s).all(axis=1).any()]
        if not finals:
            raise ValueError("demonstrations: none ended dressed; the topology target needs one")
        target = np.mean(finals, axis=0)
        reward = cls(names, target, np.zeros(len(TOPOLOGY_PARTS)), np.ones(len(TOPOLOGY_PARTS)))
        parts = np.concatenate([reward.parts(s[np.isfinite(s).all(axis=1)]) for s in series])
        return cls(names, target, parts.mean(axis=0), np.maximum(parts.std(axis=0), 1e-6))

    def parts(self, states: np.ndarray) -> np.ndarray:
        """(M, 3) r_i of topology states (M, 12)."""
        states = np.atleast_2d(states)
        return np.stack([-np.linalg.norm(states[:, i] - self.target[i], axis=1) for i in self.index], axis=1)

    def __call__(self, state: np.ndarray) -> float:
        """The reward of one final state (12,); -inf-free: an undefined state (NaN) scores the demonstrations' worst."""
        if not np.isfinite(state).all():
            return float(-3.0 * len(self.index))
        return float(((self.parts(state) - self.mu) / self.sigma).sum())


def trajectory_message(joints: np.ndarray) -> sim_pb2.Trajectory:
    joints = np.asarray(joints, dtype=np.float64)
    return sim_pb2.Trajectory(dof=joints.shape[1], positions=joints.ravel().tolist())


def demonstration_requests(postures: Sequence[float], *, cloth: bool = False, name: str = "demo") -> list[sim_pb2.RolloutRequest]:
    """One scripted demonstration rollout per posture (shoulder inclination, degrees)."""
    extra = CLOTH_PARAMS if cloth else VIA_POINT_PARAMS
    return [sim_pb2.RolloutRequest(world=WORLD, seed=0, demonstration=True,
                                   params={"shoulder_inclination_deg": float(p), **extra},
                                   episode_id=f"{name}/demo-{p:g}{'-cloth' if cloth else ''}") for p in postures]


def fetch_demonstrations(pool: WorkerPool, postures: Sequence[float], *, name: str = "demo",
                         timeout_s: float = 600.0) -> dict[float, np.ndarray]:
    """The workers' demonstrations without cloth: posture -> (T, 14) joint trajectory, radians."""
    out = {}
    for p, res in zip(postures, pool.map(demonstration_requests(postures, name=name), timeout=timeout_s)):
        t = res.trajectory
        out[float(p)] = np.asarray(t.positions, dtype=np.float64).reshape(-1, t.dof)
    return out


class Run:
    """A run of ``spec`` over ``pool`` (the simulator workers' ``rollout``); ``on_progress`` sees each iteration.

    ``checkpoint``: the file written after every iteration; ``resume`` continues it when it exists and holds the
    same spec. ``stop`` (an Event) ends the run between rollouts' replies, leaving the checkpoint of the last
    whole iteration. Raises RunFailed (code, message) when it cannot go on.
    """

    def __init__(self, spec: RunSpec, pool: WorkerPool, *, checkpoint: Path | None = None, resume: bool = False,
                 on_progress: Callable[["Run", Iteration], None] | None = None, stop: threading.Event | None = None,
                 space_cache: dict | None = None, rollout_timeout_s: float = 600.0) -> None:
        spec.validate()
        self.spec = spec
        self.pool = pool
        self.checkpoint = checkpoint
        self.resume = resume
        self.on_progress = on_progress
        self.stop = stop or threading.Event()
        self.space_cache = space_cache if space_cache is not None else {}
        self.rollout_timeout_s = rollout_timeout_s
        self.state = "preparing"
        self.history: list[Iteration] = []
        self.rollouts = 0
        self.resumed = False
        self.start_iteration = 0
        """iterations done when this process took the run up (a resumed run's checkpoint)"""
        self.policy: DmpPolicy | None = None
        self.optimizer: Optimizer | None = None
        self.topology_reward: TopologyReward | None = None
        self.demos: dict[float, np.ndarray] = {}

    # ------------------------------------------------------------------ rollouts
    def _results(self, requests: list[sim_pb2.RolloutRequest]) -> list[sim_pb2.RolloutResult]:
        futures = [self.pool.submit(r) for r in requests]
        out = []
        for r, f in zip(requests, futures):
            while True:
                if self.stop.is_set():
                    raise RunFailed("shutdown", "the run was stopped")
                try:
                    out.append(f.result(timeout=0.2))
                    break
                except TimeoutError:
                    continue
                except ServiceError as exc:
                    raise RunFailed(exc.code, f"rollout {r.episode_id}: {exc}") from None
        return out

    def _params(self, posture: float, extra: dict[str, float]) -> dict[str, float]:
        return {"shoulder_inclination_deg": float(posture), **extra}

    def demonstrations(self, postures: Sequence[float], *, cloth: bool = False) -> list[sim_pb2.RolloutResult]:
        """The workers' scripted demonstrations, one per posture."""
        return self._results(demonstration_requests(postures, cloth=cloth, name=self.spec.name))

    # ------------------------------------------------------------------ set-up
    def prepare(self) -> None:
        """Demonstrations, space, policy and optimiser (or the checkpoint's); raises RunFailed."""
        spec = self.spec
        if self.resume and self.checkpoint is not None and self.checkpoint.is_file():
            self._load()
            return
        if not self.pool.wait_for_workers(spec.workers, timeout_s=self.pool.wait_workers_s):
            raise RunFailed("unavailable", f"fewer than {spec.workers} live simulator workers after {self.pool.wait_workers_s:g} s")
        postures = sorted({spec.target_posture_deg, *spec.demo_postures_deg})
        for p, res in zip(postures, self.demonstrations(postures)):
            t = res.trajectory
            self.demos[p] = np.asarray(t.positions, dtype=np.float64).reshape(-1, t.dof)
        key = (spec.space, tuple(sorted(spec.demo_postures_deg)), spec.latent_dim)
        space = self.space_cache.get(key)
        if space is None:
            try:
                space = fit_space(spec.space, [self.demos[p] for p in spec.demo_postures_deg] or [self.demos[spec.target_posture_deg]],
                                  latent_dim=spec.latent_dim)
            except ValueError as exc:
                raise RunFailed("validation", str(exc)) from None
            self.space_cache[key] = space
        dt = 1e-9 * (res.trajectory.dt_ns or 20_000_000)  # the world's control period (the service fills it in)
        self.policy = DmpPolicy.initial(space, self.demos[spec.target_posture_deg], init_std=spec.init_std, dt=dt)
        if spec.reward == "topology":
            results = self.demonstrations(sorted(set(spec.demo_postures_deg) | {spec.target_posture_deg}), cloth=True)
            names = list(results[0].series["topology"].names)
            self.topology_reward = TopologyReward.fit(names, [convert.series_array(r, "topology") for r in results],
                                                      [r.success for r in results])
        self.optimizer = self._optimizer(self.policy.size)
        self.state = "running"

    def _optimizer(self, dim: int) -> Optimizer:
        s = self.spec
        zero, one = np.zeros(dim), np.ones(dim)
        if s.algorithm == "cem":
            return CEM(dim, zero, one, population=s.population, elites=s.elites, seed=s.seed, min_std=s.min_std,
                       smoothing=s.smoothing, max_iterations=s.iterations, target=s.target_reward)
        if s.algorithm == "cmaes":
            return CMAES(zero, 1.0, population=s.population, seed=s.seed, max_iterations=s.iterations,
                         target=s.target_reward, options={"CMA_diagonal": True})
        # The seed's central differences need 2 * dim rollouts an iteration (1,400 in joint space); the random
        # antithetic estimator spends the population whatever dim is.
        pairs = s.population - s.population % 2
        return FiniteDifference(zero, delta=0.2, learning_rate=0.5, seed=s.seed, method="random", rollouts=pairs,
                                normalize=True, max_iterations=s.budget // pairs, target=s.target_reward)

    # ------------------------------------------------------------------ the loop
    def rewards(self, results: list[sim_pb2.RolloutResult]) -> np.ndarray:
        out = np.empty(len(results))
        for i, r in enumerate(results):
            if self.spec.reward == "topology":
                states = convert.series_array(r, "topology")
                value = self.topology_reward(states[-1]) if len(states) else float("nan")
            else:
                value = r.total_reward
            if not math.isfinite(value):
                raise RunFailed("reward", f"rollout {r.episode_id} from worker {r.worker or '?'} returned a non-finite reward ({value})")
            out[i] = value
        return out

    def requests(self, u: np.ndarray) -> list[sim_pb2.RolloutRequest]:
        joints = self.policy.trajectories(u)
        extra = CLOTH_PARAMS if self.spec.reward == "topology" else VIA_POINT_PARAMS
        it = self.optimizer.iteration
        return [sim_pb2.RolloutRequest(world=WORLD, seed=self.spec.seed * 1_000_003 + it * 1000 + k,
                                       params=self._params(self.spec.target_posture_deg, extra),
                                       trajectory=trajectory_message(j), episode_id=f"{self.spec.name}/{it + 1}/{k}")
                for k, j in enumerate(joints)]

    def evaluate(self, u: np.ndarray) -> np.ndarray:
        """(B,) rewards of whitened parameters (B, P), rolled out over the pool; the optimiser is not told."""
        return self.rewards(self._results(self.requests(np.atleast_2d(u))))

    def step(self) -> Iteration:
        """One iteration: ask, roll out over the pool, tell, checkpoint."""
        opt = self.optimizer
        t0 = time.monotonic()
        resent0 = self.pool.stats().resent
        u = opt.ask()
        requests = self.requests(u)
        results = self._results(requests)
        if [x.episode_id for x in results] != [q.episode_id for q in requests]:
            raise RunFailed("internal", "the pool's replies do not answer the requests in order")
        r = self.rewards(results)
        opt.tell(u, r)
        self.rollouts += len(results)
        k = self.spec.elites if self.spec.algorithm == "cem" else 1
        it = Iteration(iteration=opt.iteration, rollouts=self.rollouts, reward_mean=float(r.mean()),
                       reward_best=float(r.max()), reward_elite=float(np.sort(r)[::-1][:k].mean()),
                       best_so_far=float(opt.best.reward), seconds=time.monotonic() - t0,
                       resent=self.pool.stats().resent - resent0, episodes=len({x.episode_id for x in results}))
        self.history.append(it)
        self._save()
        return it

    def run(self) -> None:
        """prepare() if needed, then iterate until the budget, the target or stop."""
        if self.optimizer is None:
            self.prepare()
        self.state = "running"
        while not self.optimizer.done:
            if self.stop.is_set():
                self.state = "stopped"
                return
            if self.rollouts + self.optimizer.population > self.spec.budget:
                break
            it = self.step()
            if self.on_progress is not None:
                self.on_progress(self, it)
        self.state = "done"

    # ------------------------------------------------------------------ results
    @property
    def best_u(self) -> np.ndarray:
        return np.asarray(self.optimizer.best.params)

    @property
    def best_reward(self) -> float:
        b = self.optimizer.best if self.optimizer is not None else None
        return float("nan") if b is None else float(b.reward)

    def best_trajectory(self, *, start_pose: np.ndarray | None = None) -> np.ndarray:
        return self.policy.trajectories(self.best_u[None], start_pose=start_pose)[0]

    # ------------------------------------------------------------------ checkpoints
    def _state(self) -> dict[str, Any]:
        return {"version": CHECKPOINT_VERSION, "spec": dataclasses.asdict(self.spec), "policy": self.policy,
                "optimizer": self.optimizer.state_dict(), "history": [dataclasses.asdict(h) for h in self.history],
                "rollouts": self.rollouts, "topology_reward": self.topology_reward, "demos": self.demos}

    def _save(self) -> None:
        if self.checkpoint is None:
            return
        self.checkpoint.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.checkpoint.with_name(self.checkpoint.name + ".tmp")
        with open(tmp, "wb") as f:
            pickle.dump(self._state(), f, protocol=pickle.HIGHEST_PROTOCOL)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.checkpoint)

    def _load(self) -> None:
        try:
            with open(self.checkpoint, "rb") as f:
                state = pickle.load(f)  # our own file, written by _save (not an input from the network)
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            raise RunFailed("checkpoint", f"{self.checkpoint}: unreadable ({exc})") from None
        if state.get("version") != CHECKPOINT_VERSION:
            raise RunFailed("checkpoint", f"{self.checkpoint}: version {state.get('version')}, expected {CHECKPOINT_VERSION}")
        saved = dict(state["spec"])
        saved["demo_postures_deg"] = tuple(saved["demo_postures_deg"])
        if RunSpec(**saved) != self.spec:
            raise RunFailed("checkpoint", f"{self.checkpoint}: holds another run's spec; start anew without resume")
        self.policy = state["policy"]
        self.optimizer = self._optimizer(self.policy.size)
        self.optimizer.load_state_dict(state["optimizer"])
        self.history = [Iteration(**h) for h in state["history"]]
        self.rollouts = int(state["rollouts"])
        self.topology_reward = state["topology_reward"]
        self.demos = state["demos"]
        self.resumed = True
        self.start_iteration = len(self.history)
        self.state = "running"
