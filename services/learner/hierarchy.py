"""hg-DAgger/Q: a meta-controller learned by imitation from high-level labels, one Q-learner per subgoal.

Episodes in (from a subgoal environment, acted in this process or by simulator workers); a hierarchical
policy, its learning curve and the expert labels it used out.

Le et al., "Hierarchical Imitation and Reinforcement Learning" (ICML 2018), Algorithm 2, as restated by
Fujimura & Kaneko (2018) for the two-room Minecraft task:

    for each episode:
        repeat                                            # sigma = ((s_HI, g, tau), ...)
            g <- mu(s_HI)
            repeat a <- eps_g-greedy(Q_g, s); s' <- env; r <- Pseudo(s'; g); update Q_g on D_g
            until Terminal(s'; g)
        until the episode ends
        if Inspect_FULL(tau_FULL) = Fail:                 # the episode did not reach the goal
            D* <- Label_HI(tau_HI)                        # the expert names the right subgoal at every s_HI
            for (s_h, g_h, tau_h) in sigma: if g_h != g*_h: break; D_{g_h} <- D_{g_h} u tau_h
            D_HI <- D_HI u D*
        else: D_{g_h} <- D_{g_h} u tau_h for every segment
        mu <- Train(mu, D_HI)

Pseudo(s; g) is the seed's eq. 2: +1 when subgoal g succeeds, -1 when it ends without success, -kappa a step
otherwise. Terminal(s; g): g succeeded, the episode ended, or ``segment_steps`` passed. Label_HI is the first
subgoal not yet done (the task's subgoals are a sequence). ``labels`` counts the (s_HI, g*) pairs actually
aggregated into D_HI (every segment of every failed episode), not label requests.

Actors (Ape-X style): a round runs ``episodes_per_round`` episodes under frozen networks (sent as weights) and
exploration rates, each seeded from (seed, episode index); the learner processes them in episode order. Acting
and learning overlap: round k + 1 is sent out, with the networks as they were before round k was learned from,
while the learner learns from round k (a fixed staleness of one round). So the curve depends on the seed
alone, not on how many actors ran a round or whether they ran in this process. The Q update of
Algorithm 2's line 13 happens once per accepted low-level transition, as it enters D_g (one ``Agent.update``
each), rather than while the actor acts: the actors hold the round's weights. ``flat_dagger`` is the imitation
baseline: the low-level expert labels every visited state.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pickle
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from services.learner import rl

Flags = tuple[bool, ...]


class SubgoalEnv(Protocol):
    """A Gymnasium-style environment whose info names the subgoals done so far (``info["subgoals"]``)."""

    subgoals: tuple[str, ...]

    def reset(self, *, seed: int) -> tuple[np.ndarray, dict]: ...

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]: ...


def label_hi(flags: Sequence[bool]) -> int:
    """The high-level expert (Label_HI): the first subgoal not yet done (the last one when all are)."""
    for g, done in enumerate(flags):
        if not done:
            return g
    return len(flags) - 1


def pseudo_reward(success: bool, terminal: bool, kappa: float) -> float:
    """Fujimura & Kaneko 2018, eq. 2: +1 on success, -1 on a terminal without success, -kappa otherwise."""
    if success:
        return 1.0
    return -1.0 if terminal else -kappa


# ------------------------------------------------------------------ episodes
@dataclasses.dataclass
class Segment:
    """One (s_HI, g, tau) of an episode: the subgoal chosen at s_HI and the low-level steps it ran."""

    goal: int
    flags: Flags
    """subgoals done at s_HI (what Label_HI reads)"""
    obs: np.ndarray
    """(T + 1, D) observations s_0 .. s_T; s_0 is s_HI"""
    actions: np.ndarray
    """(T,) action indices"""
    pseudo: np.ndarray
    """(T,) pseudo-rewards (eq. 2)"""
    rewards: np.ndarray
    """(T,) the environment's (external) rewards"""
    success: bool
    truncated: bool
    """ended by the segment or episode time limit, not by success or a terminal state"""

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])


@dataclasses.dataclass
class Episode:
    index: int
    segments: list[Segment]
    external_return: float
    steps: int
    success: bool
    """Inspect_FULL: the episode reached the goal"""
    subgoals: Flags
    """subgoals done at the end (``FlatTask``: the wrapped environment's)"""


def episode_seed(seed: int, index: int) -> int:
    """The environment seed of episode ``index`` of a run (independent of which actor runs it)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


class Explorer:
    """epsilon_g-greedy with temporally extended random actions: ez-greedy (Dabney, Ostrovski & Barreto 2021).

    With probability epsilon a uniform random action is chosen and held for n ~ Zipf(mu) steps (at most
    ``max_repeat``); otherwise the greedy action. Plain epsilon-greedy is mu = 0. Why: a random action a step
    barely moves the agent (9 degrees a turn, 0.22 m a step forward, one action in seven), so one-step random
    actions seldom reach a subgoal a few metres away (``python benchmarks/rooms.py --explore`` measures both).
    DRQN's policy still reads every observation (its hidden state)."""

    def __init__(self, rng: np.random.Generator, *, mu: float, max_repeat: int):
        self.rng, self.mu, self.max_repeat = rng, mu, max_repeat
        self.action, self.left = 0, 0

    def reset(self) -> None:
        self.left = 0

    def __call__(self, policy: rl.Policy, obs: np.ndarray, epsilon: float) -> int:
        if self.left > 0:
            self.left -= 1
            if policy.recurrent:
                policy.q_values(obs)
            return self.action
        if self.mu <= 0:
            return policy.act(obs, epsilon, self.rng)
        if self.rng.random() < epsilon:
            self.action = int(self.rng.integers(policy.n_actions))
            self.left = min(int(self.rng.zipf(self.mu)), self.max_repeat) - 1
            if policy.recurrent:
                policy.q_values(obs)
            return self.action
        return policy(obs)


def run_episode(env: SubgoalEnv, meta: Callable[[np.ndarray], int], lows: Sequence[rl.Policy], epsilons: Sequence[float], *,
                seed: int, index: int, kappa: float, segment_steps: int, max_steps: int = 1_000_000,
                repeat_mu: float = 0.0, max_repeat: int = 1, check: Callable[[], None] | None = None) -> Episode:
    """One hierarchical episode (Algorithm 2, lines 5-18) under fixed networks; exploration from (seed, index)
    (``Explorer``: ``repeat_mu`` 0 is plain epsilon-greedy).

    ``check`` is called every 100 steps (a worker's query cancellation check: it raises to stop)."""
    explore = Explorer(np.random.default_rng([seed, index, 1]), mu=repeat_mu, max_repeat=max_repeat)
    obs, info = env.reset(seed=episode_seed(seed, index))
    flags = tuple(bool(f) for f in info["subgoals"])
    segments: list[Segment] = []
    total, steps, over = 0.0, 0, False
    while not over:
        g = int(meta(obs))
        if not 0 <= g < len(lows):
            raise ValueError(f"the meta-controller chose subgoal {g}; there are {len(lows)}")
        policy = lows[g]
        policy.reset()
        explore.reset()
        seg_obs, acts, pseudo, ext = [obs], [], [], []
        start_flags, success, truncated = flags, False, False
        while True:
            a = explore(policy, obs, epsilons[g])
            obs, r, terminated, trunc, info = env.step(a)
            total += float(r)
            steps += 1
            if check is not None and steps % 100 == 0:
                check()
            flags = tuple(bool(f) for f in info["subgoals"])
            success = flags[g] and not start_flags[g]
            over = terminated or trunc or steps >= max_steps
            timed_out = len(acts) + 1 >= segment_steps
            terminal = success or over or timed_out  # Terminal(s'; g)
            seg_obs.append(obs)
            acts.append(a)
            ext.append(float(r))
            # a time limit is not a failure of the state: it is bootstrapped (truncated), not scored -1
            truncated = not success and (trunc or timed_out) and not terminated
            pseudo.append(pseudo_reward(success, terminal and not truncated, kappa))
            if terminal:
                break
        segments.append(Segment(g, start_flags, np.asarray(seg_obs, dtype=np.float32), np.asarray(acts, dtype=np.int64),
                                np.asarray(pseudo, dtype=np.float32), np.asarray(ext, dtype=np.float32), success, truncated))
    return Episode(index, segments, total, steps, bool(info.get("task_success", False)),
                   tuple(bool(f) for f in info.get("all_subgoals", flags)))


# ------------------------------------------------------------- meta-controller
class MetaController:
    """mu: s_HI -> subgoal, an MLP classifier trained by cross-entropy on D_HI (imitation of Label_HI)."""

    def __init__(self, obs_dim: int, n_goals: int, *, hidden: int = 64, lr: float = 1e-3, seed: int = 0):
        torch.manual_seed(seed)
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, n_goals))
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.obs_dim, self.n_goals, self.seed = obs_dim, n_goals, seed
        self.trained = 0

    def __call__(self, obs: np.ndarray) -> int:
        with torch.inference_mode():
            return int(self.net(torch.as_tensor(obs, dtype=torch.float32)[None]).argmax(1)[0])

    def train(self, x: np.ndarray, y: np.ndarray, *, epochs: int, batch: int = 64) -> float:
        """Minibatch epochs over all of D_HI; the shuffles come from (seed, times trained). Returns the last loss."""
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + self.trained)
        self.trained += 1
        xt, yt = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.int64)
        loss = torch.zeros(())
        for _ in range(epochs):
            perm = torch.randperm(len(xt), generator=gen)
            for i in range(0, len(xt), batch):
                idx = perm[i:i + batch]
                loss = nn.functional.cross_entropy(self.net(xt[idx]), yt[idx])
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
        return float(loss.detach())

    def weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().numpy().copy() for k, v in self.net.state_dict().items()}

    def load_weights(self, w: dict[str, np.ndarray]) -> None:
        self.net.load_state_dict({k: torch.as_tensor(np.array(v)) for k, v in w.items()})

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "trained": self.trained}

    def load_state_dict(self, d: dict) -> None:
        self.net.load_state_dict(d["net"])
        self.opt.load_state_dict(d["opt"])
        self.trained = d["trained"]


def meta_from_weights(obs_dim: int, n_goals: int, hidden: int, weights: dict[str, np.ndarray]) -> MetaController:
    """An actor's copy of mu."""
    m = MetaController(obs_dim, n_goals, hidden=hidden)
    m.load_weights(weights)
    return m


# ------------------------------------------------------------------ the learner
SUBGOAL_DQN = rl.DQNConfig(learning_rate=1e-3, learning_rate_decay_steps=0, batch_size=64, buffer_size=100_000,
                           learning_starts=1000, train_every=4, gradient_steps=1, target_update_every=1000,
                           exploration_steps=15_000, end_epsilon=0.05, hidden=(128, 128), n_step=10)
"""Each subgoal's DQN: CleanRL-like update rate (a gradient step every 4 samples, a hard target sync every 1,000)
with 10-step returns, which carry a subgoal's +1 back along its 30-60 step paths sooner, and a short
exploration schedule (each subgoal learner sees only its own segments)."""
SUBGOAL_DRQN = rl.DRQNConfig(learning_starts=1000, exploration_steps=15_000, end_epsilon=0.05)
"""Each subgoal's DRQN: the module's defaults with the subgoal DQN's exploration schedule."""


@dataclasses.dataclass(frozen=True)
class HgConfig:
    """hg-DAgger/Q's settings (the low-level learners' own are ``low_config``)."""

    low: str = "dqn"
    """the subgoal learners: "dqn" (hg-DAgger/DQN) or "drqn" (hg-DAgger/DRQN)"""
    kappa: float = 0.01
    """eq. 2's cost per low-level step"""
    segment_steps: int = 200
    """Terminal(s; g) after this many low-level steps (10 s at 0.05 s a step; the expert needs 30-50 a subgoal)"""
    repeat_mu: float = 2.0
    """exploration: a random action is held for Zipf(repeat_mu) steps (``Explorer``; 0: plain epsilon-greedy)"""
    max_repeat: int = 30
    """exploration: the longest hold of a random action, steps"""
    episodes_per_round: int = 1
    """episodes acted under one set of weights (Ape-X actors); the learner processes them in order. With the
    round in flight beside the one learned from, 1 keeps two actors busy and the acting networks fresh"""
    meta_hidden: int = 64
    meta_lr: float = 1e-3
    meta_epochs: int = 20
    """epochs over D_HI each time it grows"""
    low_config: Any = None
    """rl.DQNConfig / rl.DRQNConfig for every subgoal (None: SUBGOAL_DQN / SUBGOAL_DRQN)"""
    flat: bool = False
    """the flat baseline: one Q-learner on the environment's own reward over whole episodes (wrap the
    environment in ``FlatTask``), no meta-controller and no labels; the same learner, exploration and actors"""

    def validate(self) -> None:
        if self.low not in ("dqn", "drqn"):
            raise ValueError(f"low: expected 'dqn' or 'drqn', got {self.low!r}")
        if not (math.isfinite(self.kappa) and self.kappa > 0):
            raise ValueError(f"kappa: must be > 0, got {self.kappa}")
        if not (math.isfinite(self.repeat_mu) and (self.repeat_mu == 0 or self.repeat_mu > 1)):
            raise ValueError(f"repeat_mu: must be 0 (off) or > 1 (a Zipf exponent), got {self.repeat_mu}")
        for name in ("segment_steps", "episodes_per_round", "meta_hidden", "meta_epochs", "max_repeat"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.meta_lr) and self.meta_lr > 0):
            raise ValueError(f"meta_lr: must be > 0, got {self.meta_lr}")


@dataclasses.dataclass
class HgCurve:
    """One row per episode, in episode order."""

    steps: list[int] = dataclasses.field(default_factory=list)
    """low-level samples so far (every executed step of every subgoal) at the episode's end"""
    returns: list[float] = dataclasses.field(default_factory=list)
    """external (task) reward"""
    success: list[bool] = dataclasses.field(default_factory=list)
    labels: list[int] = dataclasses.field(default_factory=list)
    """high-level labels aggregated so far"""
    subgoals: list[Flags] = dataclasses.field(default_factory=list)

    def trailing_success(self, window: int = 100) -> np.ndarray:
        s = np.asarray(self.success, dtype=np.float64)
        c = np.concatenate([[0.0], np.cumsum(s)])
        n = np.arange(1, len(s) + 1)
        lo = np.maximum(0, n - window)
        return (c[n] - c[lo]) / np.minimum(n, window)


class FlatTask:
    """An environment as one subgoal, the task itself (``HgConfig(flat=True)``'s baseline): done when it succeeds."""

    subgoals = ("task",)

    def __init__(self, env: SubgoalEnv):
        self.env = env
        self.observation_space, self.action_space = env.observation_space, env.action_space

    @property
    def unwrapped(self):
        return self.env

    def reset(self, *, seed: int) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed)
        return obs, self._info(info)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, self._info(info)

    @staticmethod
    def _info(info: dict) -> dict:
        return dict(info, subgoals=(bool(info.get("task_success", False)),), all_subgoals=info["subgoals"])


Actors = Callable[[list[dict]], Callable[[], list[Episode]]]
"""Starts the episode jobs (see ``HgDaggerQ.jobs``) somewhere and returns a function that waits for their
episodes, in job order (simulator workers: ``services.learner.actors.WorkerActors``)."""


class HgDaggerQ:
    """hg-DAgger/Q over a subgoal environment; ``run`` to a low-level sample budget."""

    def __init__(self, make_env: Callable[[], SubgoalEnv], *, seed: int, config: HgConfig = HgConfig(),
                 actors: Actors | None = None):
        config.validate()
        self.config, self.seed, self.make_env = config, int(seed), make_env
        self.env = make_env()
        space = self.env.observation_space
        self.obs_dim = int(np.prod(space.shape))
        self.subgoals = tuple(self.env.subgoals)
        n = len(self.subgoals)
        low = config.low_config or (SUBGOAL_DQN if config.low == "dqn" else SUBGOAL_DRQN)
        self.agents = [rl.make_agent(config.low, space, int(self.env.action_space.n), seed=seed * 101 + g,
                                     config=low) for g in range(n)]
        self.meta = MetaController(self.obs_dim, n, hidden=config.meta_hidden, lr=config.meta_lr, seed=seed)
        self.d_hi_x: list[np.ndarray] = []
        self.d_hi_y: list[int] = []
        self.curve = HgCurve()
        self.samples = 0
        self.episodes = 0
        self.labels = 0
        self.goal_stats = np.zeros((n, 2), dtype=np.int64)
        """per subgoal: segments run, segments that succeeded"""
        self.actors = actors or self._act_here

    # ----------------------------------------------------------------- acting
    def epsilons(self) -> list[float]:
        return [float(a.epsilon(a.steps)) for a in self.agents]

    def jobs(self, first: int) -> list[dict]:
        """A round's episodes from index ``first``: everything an actor needs, as plain data (sent to workers)."""
        base = {"seed": self.seed, "kappa": self.config.kappa, "segment_steps": self.config.segment_steps,
                "repeat_mu": self.config.repeat_mu, "max_repeat": self.config.max_repeat,
                "epsilons": self.epsilons(), "low_spec": self.agents[0].policy_spec(),
                "low_weights": [a.weights() for a in self.agents],
                "meta": {"obs_dim": self.obs_dim, "n_goals": len(self.subgoals), "hidden": self.config.meta_hidden,
                         "weights": self.meta.weights()}}
        return [dict(base, index=first + i) for i in range(self.config.episodes_per_round)]

    def _act_here(self, jobs: list[dict]) -> Callable[[], list[Episode]]:
        nets = networks(jobs[0])  # a round's jobs share their networks
        episodes = [act(self.env, job, nets=nets) for job in jobs]
        return lambda: episodes

    # ---------------------------------------------------------------- learning
    def process(self, ep: Episode) -> None:
        """Algorithm 2, lines 19-29, for one episode."""
        accepted = ep.segments
        if not ep.success and not self.config.flat:  # Inspect_FULL = Fail: the expert labels every high-level state of the episode
            stars = [label_hi(s.flags) for s in ep.segments]
            accepted = []
            for seg, star in zip(ep.segments, stars):
                if seg.goal != star:
                    break
                accepted.append(seg)
            self.d_hi_x.extend(s.obs[0] for s in ep.segments)
            self.d_hi_y.extend(stars)
            self.labels += len(stars)
        for seg in accepted:
            agent = self.agents[seg.goal]
            agent.begin_episode()
            for t in range(seg.steps):
                last = t == seg.steps - 1
                terminated = last and not seg.truncated
                reward = seg.rewards[t] if self.config.flat else seg.pseudo[t]
                agent.observe(seg.obs[t], int(seg.actions[t]), float(reward), seg.obs[t + 1], terminated,
                              last and seg.truncated)
                agent.update()
        for seg in ep.segments:
            self.goal_stats[seg.goal] += (1, int(seg.success))
        self.samples += ep.steps
        self.episodes += 1
        c = self.curve
        c.steps.append(self.samples)
        c.returns.append(ep.external_return)
        c.success.append(ep.success)
        c.labels.append(self.labels)
        c.subgoals.append(ep.subgoals)

    def learn(self, episodes: list[Episode]) -> None:
        """Process a round's episodes in order, then retrain mu when D_HI grew."""
        labels0 = self.labels
        for ep in episodes:
            self.process(ep)
        if self.labels > labels0:  # mu <- Train(mu, D_HI)
            self.meta.train(np.asarray(self.d_hi_x), np.asarray(self.d_hi_y), epochs=self.config.meta_epochs)

    def run(self, total_samples: int, *, on_episode: Callable[[Episode, "HgDaggerQ"], None] | None = None,
            checkpoint: Path | str | None = None, checkpoint_every: int = 25_000,
            progress: Callable[[int], None] | None = None) -> HgCurve:
        """Rounds until ``total_samples`` low-level samples; resumes from ``checkpoint`` when it exists and writes it
        (atomically: the state and the round in flight's jobs) after the first round past every
        ``checkpoint_every`` samples (it holds the replays: hundreds of MB at 100k transitions a subgoal)."""
        if total_samples < 1 or checkpoint_every < 1:
            raise ValueError(f"total_samples and checkpoint_every: must be >= 1, got {total_samples}, {checkpoint_every}")
        path = Path(checkpoint) if checkpoint else None
        in_flight = None
        if path and path.exists():
            in_flight = self.load(path)
        if in_flight is None:
            in_flight = self.jobs(self.episodes)
        waiting = self.actors(in_flight)
        saved = self.samples
        while self.samples < total_samples:
            following = self.jobs(in_flight[-1]["index"] + 1)  # the networks before this round is learned from
            waiting_next = self.actors(following)
            episodes = waiting()
            self.learn(episodes)
            for ep in episodes:
                if on_episode:
                    on_episode(ep, self)
            if progress:
                progress(self.samples)
            in_flight, waiting = following, waiting_next
            if path and self.samples - saved >= checkpoint_every:
                self.save(path, in_flight)
                saved = self.samples
        waiting()  # the last round sent out is not learned from; wait so that no actor outlives the run
        return self.curve

    # ------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {"agents": [a.state_dict() for a in self.agents], "meta": self.meta.state_dict(),
                "d_hi": (self.d_hi_x, self.d_hi_y), "curve": self.curve, "samples": self.samples,
                "episodes": self.episodes, "labels": self.labels, "goal_stats": self.goal_stats,
                "config": self.config, "seed": self.seed}

    def load_state_dict(self, d: dict) -> None:
        if d["config"] != self.config or d["seed"] != self.seed:
            raise ValueError("the checkpoint is of another run (config or seed differ)")
        for a, s in zip(self.agents, d["agents"]):
            a.load_state_dict(s)
        self.meta.load_state_dict(d["meta"])
        self.d_hi_x, self.d_hi_y = d["d_hi"]
        self.curve, self.samples, self.episodes, self.labels = d["curve"], d["samples"], d["episodes"], d["labels"]
        self.goal_stats = d["goal_stats"]

    def save(self, path: Path, in_flight: list[dict]) -> None:
        """The learner's state and the jobs of the round in flight (a resumed run sends them out again)."""
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            pickle.dump({"state": self.state_dict(), "in_flight": in_flight}, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)

    def load(self, path: Path) -> list[dict]:
        """Restore a checkpoint (a file this process's runs wrote: it is a pickle); the jobs in flight."""
        with open(path, "rb") as f:
            d = pickle.load(f)
        self.load_state_dict(d["state"])
        return d["in_flight"]

    def greedy(self) -> Callable[[SubgoalEnv, int], Episode]:
        """The learned hierarchical policy, greedy: ``greedy()(env, seed) -> Episode``."""
        job = dict(self.jobs(0)[0], epsilons=[0.0] * len(self.agents))
        return lambda env, seed: act(env, dict(job, seed=seed, index=0))


def networks(job: dict) -> tuple[MetaController, list[rl.Policy]]:
    """The acting networks of a job: mu and one greedy Q-policy per subgoal, rebuilt from their weights."""
    m = job["meta"]
    meta = meta_from_weights(m["obs_dim"], m["n_goals"], m["hidden"], m["weights"])
    return meta, [rl.policy_from_weights(job["low_spec"], w) for w in job["low_weights"]]


def act(env: SubgoalEnv, job: dict, *, nets: tuple[MetaController, list[rl.Policy]] | None = None,
        check: Callable[[], None] | None = None) -> Episode:
    """Run one episode job (``HgDaggerQ.jobs``) on ``env``: what an actor does, here or in a simulator worker.
    ``nets``: the job's ``networks`` when already built."""
    meta, lows = nets or networks(job)
    return run_episode(env, meta, lows, job["epsilons"], seed=job["seed"], index=job["index"], kappa=job["kappa"],
                       segment_steps=job["segment_steps"], repeat_mu=job["repeat_mu"], max_repeat=job["max_repeat"],
                       check=check)


# ------------------------------------------------------------------ flat DAgger
def flat_dagger(make_env: Callable[[], SubgoalEnv], expert: Callable[[SubgoalEnv, int], int], *, seed: int,
                iterations: int, target: float = 0.9, eval_episodes: int = 20, hidden: int = 128, epochs: int = 4,
                max_steps: int = 1_000_000) -> dict:
    """DAgger (Ross et al. 2011) on the low level, the labels baseline: the expert labels every visited state.

    ``expert(env, g)`` gives the expert's action in the env's current state for subgoal ``g`` (Label_HI of the
    state's flags). Iteration 0 follows the expert (beta = 1), the later ones the learned policy (beta = 0); after
    each, an MLP classifier is trained on everything aggregated and evaluated greedily on ``eval_episodes`` fresh
    episodes (no labels). Stops once that success rate reaches ``target``. Returns, per iteration, the labels
    aggregated so far and the evaluated success rate."""
    env = make_env()
    dim = int(np.prod(env.observation_space.shape))
    n = int(env.action_space.n)
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    xs: list[np.ndarray] = []
    ys: list[int] = []
    labels, rates = [], []

    def greedy(obs: np.ndarray) -> int:
        with torch.inference_mode():
            return int(net(torch.as_tensor(obs, dtype=torch.float32)[None]).argmax(1)[0])

    for i in range(iterations):
        obs, info = env.reset(seed=episode_seed(seed, i))
        done, steps = False, 0
        while not done and steps < max_steps:
            a_star = int(expert(env, label_hi(info["subgoals"])))
            xs.append(np.asarray(obs, dtype=np.float32))
            ys.append(a_star)
            obs, _, terminated, truncated, info = env.step(a_star if i == 0 else greedy(obs))
            done = terminated or truncated
            steps += 1
        labels.append(len(ys))
        x, y = torch.as_tensor(np.asarray(xs)), torch.as_tensor(np.asarray(ys))
        for _ in range(epochs):
            perm = torch.randperm(len(x), generator=gen)
            for j in range(0, len(x), 256):
                idx = perm[j:j + 256]
                loss = nn.functional.cross_entropy(net(x[idx]), y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
        wins = 0
        for k in range(eval_episodes):
            obs, info = env.reset(seed=episode_seed(seed + 1_000_003, i * eval_episodes + k))
            done, steps = False, 0
            while not done and steps < max_steps:
                obs, _, terminated, truncated, info = env.step(greedy(obs))
                done = terminated or truncated
                steps += 1
            wins += bool(info.get("task_success", False))
        rates.append(wins / eval_episodes)
        if rates[-1] >= target:
            break
    return {"labels": labels, "success_rate": rates}
