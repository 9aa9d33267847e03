"""Value-based deep RL for discrete actions: DQN (Mnih et al. 2015) and DRQN (Hausknecht & Stone 2015).

What flows in and out:

- in: a Gymnasium environment factory ``make_env()`` whose action space is ``Discrete(n)`` and whose
  observation space is a ``Box``: a flat float vector, or a ``uint8`` image ``H x W x 3`` (a small conv
  torso reads it, scaled to [0, 1]);
- out of :func:`train`: a greedy :class:`Policy` and a :class:`Curve` (global env step at each episode's
  end, the episode's return and length); optionally a checkpoint file with the whole learner state;
- out of an :class:`Agent` for remote actors: ``policy_spec()`` (JSON-able) and ``weights()`` (numpy arrays
  of the online network), which :func:`policy_from_weights` turns back into an acting :class:`Policy`.

DQN here is Mnih 2015 (experience replay, a target network, epsilon-greedy, Huber loss) with well-known
additions, each switchable in :class:`DQNConfig`: Double DQN targets (van Hasselt et al. 2016), n-step
returns (n = 3; Sutton 1988, as in Rainbow, Hessel et al. 2018), gradient-norm clipping and a linearly
decaying step size. The defaults are a CartPole-v1 preset: rl-baselines3-zoo's tuned DQN (lr 2.3e-3, batch
64, buffer 100k, learning starts 1k, 128 gradient steps every 256 env steps, target sync every 10 steps,
epsilon 1 -> 0.04, 256x256) plus those additions: n-step returns carry the reward back sooner, and the
step-size decay (to 1e-5 at 100k) damps the greedy return's swings late in a 100k run (so the preset all but
stops learning after 100k steps: set ``learning_rate_decay_steps=0`` for longer runs). ``python
benchmarks/rl.py --cartpole`` measures the preset.

DRQN replaces the first fully connected layer after the torso with an LSTM. The replay is episodic:
transitions are stored in episode order and training samples sequences of ``burn_in + seq_len``
consecutive transitions of one episode, the LSTM starting from a zero state ("bootstrapped random
updates", Hausknecht & Stone 2015, sec. 4); the loss covers the last ``seq_len`` steps of each window (all
of it where the window touches the episode's start). While acting the hidden state is carried from step
to step and zeroed by ``begin_episode``.

Determinism: network initialisation uses a forked torch RNG seeded from ``seed``; exploration and replay
sampling use the agent's own ``numpy`` generator; environment resets are seeded from (seed, episode
index). :func:`train` runs with one torch thread (restoring the caller's setting after), so the curve is
the same bit for bit whatever ``torch.get_num_threads()`` was, and a resumed run replays exactly.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import pathlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

__all__ = [
    "DQNConfig",
    "DRQNConfig",
    "Agent",
    "DQNAgent",
    "DRQNAgent",
    "Policy",
    "Curve",
    "make_agent",
    "policy_from_weights",
    "train",
    "evaluate",
]

# --------------------------------------------------------------------------------------------------
# configuration


def _check_config(cfg: Any) -> None:
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        vals = v if isinstance(v, tuple) else (v,)
        for x in vals:
            if isinstance(x, bool):
                continue
            if isinstance(x, (int, float)) and not math.isfinite(x):
                raise ValueError(f"{type(cfg).__name__}.{f.name} must be finite, got {v!r}")
    positive = ("learning_rate", "batch_size", "buffer_size", "train_every", "gradient_steps",
                "target_update_every", "seq_len", "max_grad_norm")
    for name in positive:
        if hasattr(cfg, name) and not getattr(cfg, name) > 0:
            raise ValueError(f"{type(cfg).__name__}.{name} must be > 0, got {getattr(cfg, name)!r}")
    for name in ("gamma", "tau", "start_epsilon", "end_epsilon"):
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ValueError(f"{type(cfg).__name__}.{name} must be in [0, 1], got {getattr(cfg, name)!r}")
    for name in ("learning_starts", "exploration_steps", "burn_in", "learning_rate_decay_steps",
                 "learning_rate_end"):
        if hasattr(cfg, name) and getattr(cfg, name) < 0:
            raise ValueError(f"{type(cfg).__name__}.{name} must be >= 0, got {getattr(cfg, name)!r}")
    if cfg.tau <= 0:
        raise ValueError(f"{type(cfg).__name__}.tau must be in (0, 1], got {cfg.tau!r}")
    if any(h < 1 for h in cfg.hidden) or any(c < 1 for c in cfg.conv_channels):
        raise ValueError(f"{type(cfg).__name__}: layer sizes must be >= 1")


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """DQN hyper-parameters; defaults: rl-baselines3-zoo's tuned CartPole-v1 DQN (plus Double DQN)."""

    learning_rate: float = 2.3e-3
    """Adam step size at step 0 (1 / gradient step)."""
    learning_rate_end: float = 1e-5
    """Adam step size after ``learning_rate_decay_steps`` (1 / gradient step); the step size falls linearly."""
    learning_rate_decay_steps: int = 100_000
    """env steps over which the step size falls to ``learning_rate_end`` (steps; 0: constant). Damps the
    late oscillations of DQN on CartPole so that the policy at the end of the budget is a good one."""
    batch_size: int = 64
    """transitions per gradient step (count)."""
    buffer_size: int = 100_000
    """replay capacity (transitions); the oldest are overwritten."""
    learning_starts: int = 1_000
    """env steps observed before the first gradient step (steps)."""
    gamma: float = 0.99
    """discount per env step (dimensionless, in [0, 1])."""
    target_update_every: int = 10
    """env steps between target-network syncs (steps)."""
    tau: float = 1.0
    """target sync mix: 1 copies the online network (Mnih 2015), < 1 is a Polyak soft update (fraction)."""
    train_every: int = 256
    """env steps between training phases (steps)."""
    gradient_steps: int = 128
    """gradient steps per training phase (count)."""
    start_epsilon: float = 1.0
    """exploration probability at step 0 (probability)."""
    end_epsilon: float = 0.04
    """exploration probability after ``exploration_steps`` (probability)."""
    exploration_steps: int = 16_000
    """env steps over which epsilon falls linearly from start to end (steps; zoo: 16% of 100k)."""
    hidden: tuple[int, ...] = (256, 256)
    """widths of the fully connected ReLU layers after the torso (units)."""
    conv_channels: tuple[int, ...] = (16, 32, 32)
    """image torso only: output channels of the 3x3 stride-2 conv layers (channels)."""
    double_q: bool = True
    """Double DQN targets (van Hasselt et al. 2016): the online network picks the next action (flag)."""
    max_grad_norm: float = 10.0
    """clip of the global gradient L2 norm (loss units per parameter unit)."""
    n_step: int = 3
    """steps of reward summed before bootstrapping (steps; 1 is Mnih 2015's one-step target)."""

    def __post_init__(self) -> None:
        _check_config(self)
        if self.n_step < 1:
            raise ValueError(f"DQNConfig.n_step must be >= 1, got {self.n_step!r}")


@dataclasses.dataclass(frozen=True)
class DRQNConfig:
    """DRQN hyper-parameters (Hausknecht & Stone 2015 with Double DQN targets and gradient clipping)."""

    learning_rate: float = 1e-3
    """Adam step size (1 / gradient step)."""
    batch_size: int = 32
    """sequences per gradient step (count)."""
    seq_len: int = 8
    """trained steps per sampled sequence (steps)."""
    burn_in: int = 4
    """steps before the trained ones that the LSTM reads from a zero state, clipped at the episode's start
    (steps); gradients flow through them so a cue seen there can be learned."""
    buffer_size: int = 100_000
    """episodic replay capacity (transitions)."""
    learning_starts: int = 1_000
    """env steps observed before the first gradient step (steps)."""
    gamma: float = 0.99
    """discount per env step (dimensionless, in [0, 1])."""
    target_update_every: int = 200
    """env steps between target-network syncs (steps)."""
    tau: float = 1.0
    """target sync mix: 1 copies the online network, < 1 is a Polyak soft update (fraction)."""
    train_every: int = 16
    """env steps between training phases (steps); with 32 x 8 trained steps per batch that replays 16
    transitions per env step (Mnih 2015: 32 every 4 steps = 8)."""
    gradient_steps: int = 1
    """gradient steps per training phase (count)."""
    start_epsilon: float = 1.0
    """exploration probability at step 0 (probability)."""
    end_epsilon: float = 0.05
    """exploration probability after ``exploration_steps`` (probability)."""
    exploration_steps: int = 20_000
    """env steps over which epsilon falls linearly from start to end (steps)."""
    hidden: tuple[int, ...] = (128,)
    """widths of the fully connected ReLU layers between the torso and the LSTM (units)."""
    lstm_size: int = 128
    """LSTM hidden and cell width (units)."""
    conv_channels: tuple[int, ...] = (16, 32, 32)
    """image torso only: output channels of the 3x3 stride-2 conv layers (channels)."""
    double_q: bool = True
    """Double DQN targets (flag)."""
    max_grad_norm: float = 10.0
    """clip of the global gradient L2 norm (loss units per parameter unit)."""

    def __post_init__(self) -> None:
        _check_config(self)
        if self.lstm_size < 1:
            raise ValueError(f"DRQNConfig.lstm_size must be >= 1, got {self.lstm_size!r}")


# --------------------------------------------------------------------------------------------------
# networks


def _is_image(shape: tuple[int, ...], dtype: np.dtype) -> bool:
    return len(shape) == 3 and shape[-1] == 3 and np.dtype(dtype) == np.uint8


class _Torso(nn.Module):
    """Observation -> feature vector: flatten for vectors; 3x3 stride-2 convs for uint8 HxWx3 images."""

    def __init__(self, obs_shape: tuple[int, ...], image: bool, conv_channels: tuple[int, ...],
                 hidden: tuple[int, ...]):
        super().__init__()
        self.image = image
        layers: list[nn.Module] = []
        if image:
            h, w, c = obs_shape
            for ch in conv_channels:
                layers += [nn.Conv2d(c, ch, 3, stride=2), nn.ReLU()]
                c, h, w = ch, (h - 3) // 2 + 1, (w - 3) // 2 + 1
                if h < 1 or w < 1:
                    raise ValueError(f"image {obs_shape} too small for {len(conv_channels)} conv layers")
            self.conv = nn.Sequential(*layers, nn.Flatten())
            width = c * h * w
        else:
            self.conv = None
            width = int(np.prod(obs_shape))
        mlp: list[nn.Module] = []
        for hdim in hidden:
            mlp += [nn.Linear(width, hdim), nn.ReLU()]
            width = hdim
        self.mlp = nn.Sequential(*mlp)
        self.out_features = width

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (B, *obs_shape)
        if self.image:
            x = self.conv(x.permute(0, 3, 1, 2).float() * (1.0 / 255.0))
        else:
            x = x.reshape(x.shape[0], -1).float()
        return self.mlp(x)


class QNetwork(nn.Module):
    """Mnih 2015: Q(s, .) for all actions from one forward pass."""

    def __init__(self, obs_shape, image, n_actions, hidden, conv_channels):
        super().__init__()
        self.torso = _Torso(obs_shape, image, conv_channels, hidden)
        self.head = nn.Linear(self.torso.out_features, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.torso(x))


class RecurrentQNetwork(nn.Module):
    """Hausknecht & Stone 2015, sec. 3: torso -> LSTM -> linear Q head."""

    def __init__(self, obs_shape, image, n_actions, hidden, conv_channels, lstm_size):
        super().__init__()
        self.torso = _Torso(obs_shape, image, conv_channels, hidden)
        self.lstm = nn.LSTM(self.torso.out_features, lstm_size, batch_first=True)
        self.head = nn.Linear(lstm_size, n_actions)

    def forward(self, x: torch.Tensor, state=None):  # x: (B, T, *obs_shape)
        b, t = x.shape[:2]
        z = self.torso(x.reshape(b * t, *x.shape[2:])).reshape(b, t, -1)
        y, state = self.lstm(z, state)
        return self.head(y), state


def _build_network(spec: dict) -> nn.Module:
    shape = tuple(spec["observation_shape"])
    image = _is_image(shape, np.dtype(spec["observation_dtype"]))
    if spec["algo"] == "dqn":
        return QNetwork(shape, image, spec["n_actions"], tuple(spec["hidden"]), tuple(spec["conv_channels"]))
    return RecurrentQNetwork(shape, image, spec["n_actions"], tuple(spec["hidden"]),
                             tuple(spec["conv_channels"]), spec["lstm_size"])


# --------------------------------------------------------------------------------------------------
# acting


class Policy:
    """A greedy (or epsilon-greedy, through ``act``) policy over an acting network.

    ``__call__(obs) -> int`` picks argmax_a Q(obs, a); for DRQN it reads the observation into the carried
    LSTM state, which ``reset()`` zeroes (call it at every episode start).
    """

    def __init__(self, spec: dict, network: nn.Module):
        self.spec = spec
        self.network = network
        self.recurrent = spec["algo"] == "drqn"
        self.dtype = np.dtype(spec["observation_dtype"])
        self.shape = tuple(spec["observation_shape"])
        self.n_actions = int(spec["n_actions"])
        self._state = None
        # the acting hot path calls the functions directly on the (shared, updated in place) parameters:
        # module calls cost more than the small matrix products here
        torso = network.torso
        self._image = torso.image
        self._mlp = [(m.weight, m.bias) for m in torso.mlp if isinstance(m, nn.Linear)]  # each then ReLU
        self._head = (network.head.weight, network.head.bias)
        if self.recurrent:
            lstm = network.lstm
            self._lstm = (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0)
            self._zero = torch.zeros(1, lstm.hidden_size)

    def reset(self) -> None:
        self._state = None

    def q_values(self, obs) -> np.ndarray:
        """Q(obs, .) as numpy; advances the DRQN hidden state."""
        x = torch.from_numpy(np.asarray(obs, dtype=self.dtype).reshape(self.shape))
        with torch.inference_mode():
            if self._image:
                z = self.network.torso(x[None])
            else:
                z = x.reshape(1, -1)
                for w, b in self._mlp:
                    z = F.linear(z, w, b).relu_()
            if self.recurrent:  # one LSTM step from the carried (h, c), zeros at the episode's start
                state = (self._zero, self._zero) if self._state is None else self._state
                self._state = torch.lstm_cell(z, state, *self._lstm)
                z = self._state[0]
            return F.linear(z, *self._head)[0].numpy()

    def __call__(self, obs) -> int:
        return int(np.argmax(self.q_values(obs)))

    def act(self, obs, epsilon: float, rng: np.random.Generator) -> int:
        """Epsilon-greedy: a uniform action with probability ``epsilon``. DRQN still reads ``obs``."""
        if rng.random() < epsilon:
            if self.recurrent:
                self.q_values(obs)  # the hidden state must see every observation
            return int(rng.integers(self.n_actions))
        return self(obs)


def policy_from_weights(spec: dict, weights: dict) -> Policy:
    """Rebuild the acting network a learner describes (``policy_spec()``, ``weights()``) in a remote actor."""
    if spec.get("algo") not in ("dqn", "drqn"):
        raise ValueError(f"unknown algo in policy spec: {spec.get('algo')!r}")
    net = _build_network(spec)
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
    net.eval()
    return Policy(spec, net)


# --------------------------------------------------------------------------------------------------
# replay


class _Replay:
    """Preallocated ring of observations in arrival order; row k+1 holds the next observation of row k.

    Each ``add`` writes obs at ``pos`` and next_obs at ``pos + 1``; the ring advances by one within an
    episode and by two after its last transition (so the final next_obs keeps its row). ``valid[k]`` says
    row k starts a transition whose next observation is row k+1. Per row also the episode id and the
    step index in the episode (for DRQN's sequences).
    """

    def __init__(self, capacity: int, obs_shape, obs_dtype):
        n = capacity + 1  # one spare row for the last next_obs
        self.n = n
        self.obs = np.zeros((n, *obs_shape), dtype=obs_dtype)
        self.action = np.zeros(n, dtype=np.int64)
        self.reward = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=np.float32)
        self.valid = np.zeros(n, dtype=bool)
        self.episode = np.full(n, -1, dtype=np.int64)
        self.t = np.zeros(n, dtype=np.int64)
        self.pos = 0
        self.size = 0  # rows ever written, capped at n
        self.n_valid = 0
        self.cur_episode = 0
        self.cur_t = 0

    def add(self, obs, action, reward, next_obs, terminated, done) -> None:
        p, q = self.pos, (self.pos + 1) % self.n
        self.obs[p] = obs
        self.obs[q] = next_obs
        self.action[p] = action
        self.reward[p] = reward
        self.terminated[p] = float(terminated)
        self.n_valid += int(not self.valid[p]) - int(self.valid[q])
        self.valid[p] = True
        self.valid[q] = False
        self.episode[p] = self.cur_episode
        self.t[p] = self.cur_t
        self.episode[q] = -1
        self.size = min(self.n, max(self.size, p + 2))
        if done:
            self.pos = (p + 2) % self.n
            self.cur_episode += 1
            self.cur_t = 0
        else:
            self.pos = q
            self.cur_t += 1

    def sample_indices(self, rng: np.random.Generator, k: int) -> np.ndarray:
        idx = rng.integers(0, self.size, size=k)
        bad = ~self.valid[idx]
        while bad.any():  # few rows are invalid (one per episode end): redraw them
            idx[bad] = rng.integers(0, self.size, size=int(bad.sum()))
            bad = ~self.valid[idx]
        return idx

    _ARRAYS = ("obs", "action", "reward", "terminated", "valid", "episode", "t")

    def state_dict(self) -> dict:
        d = {name: getattr(self, name)[: self.size].copy() for name in self._ARRAYS}
        d.update(pos=self.pos, size=self.size, n_valid=self.n_valid, cur_episode=self.cur_episode,
                 cur_t=self.cur_t, n=self.n)
        return d

    def load_state_dict(self, d: dict) -> None:
        if d["n"] != self.n:
            raise ValueError(f"replay capacity mismatch: checkpoint {d['n'] - 1}, config {self.n - 1}")
        for name in self._ARRAYS:
            arr = getattr(self, name)
            arr[:] = 0 if name != "episode" else -1
            arr[: d["size"]] = d[name]
        for name in ("pos", "size", "n_valid", "cur_episode", "cur_t"):
            setattr(self, name, int(d[name]))


# --------------------------------------------------------------------------------------------------
# agents


class Agent:
    """Shared surface of DQNAgent and DRQNAgent: act, observe, update on a schedule, (de)serialise."""

    algo: str = ""

    def __init__(self, observation_space, n_actions: int, *, seed: int, config):
        shape = tuple(int(s) for s in observation_space.shape)
        dtype = np.dtype(observation_space.dtype)
        if dtype != np.uint8:
            dtype = np.dtype(np.float32)
        self.config = config
        self.seed = int(seed)
        self.obs_shape, self.obs_dtype = shape, dtype
        self.n_actions = int(n_actions)
        self.steps = 0
        self.n_updates = 0  # gradient steps taken
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, 0])))
        spec = self.policy_spec()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(np.random.SeedSequence([self.seed, 1]).generate_state(1)[0]))
            self.online = _build_network(spec)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.learning_rate, fused=True)
        self._params = list(self.online.parameters())
        self.replay = _Replay(config.buffer_size, shape, dtype)
        self._actor = Policy(spec, self.online)
        self._last_update_step = -1

    # acting ----------------------------------------------------------------------------------------
    def begin_episode(self) -> None:
        self._actor.reset()

    def act(self, obs, *, epsilon: float) -> int:
        return self._actor.act(obs, epsilon, self.rng)

    def epsilon(self, step: int) -> float:
        """Linear schedule from ``start_epsilon`` to ``end_epsilon`` over ``exploration_steps`` (Mnih 2015)."""
        c = self.config
        frac = 1.0 if c.exploration_steps == 0 else min(1.0, step / c.exploration_steps)
        return c.start_epsilon + frac * (c.end_epsilon - c.start_epsilon)

    def learning_rate(self, step: int) -> float:
        """Linear step-size schedule (constant where the config has no decay)."""
        c = self.config
        decay = getattr(c, "learning_rate_decay_steps", 0)
        if not decay:
            return c.learning_rate
        frac = min(1.0, step / decay)
        return c.learning_rate + frac * (c.learning_rate_end - c.learning_rate)

    def greedy_policy(self) -> Policy:
        """A standalone copy of the current greedy policy."""
        return policy_from_weights(self.policy_spec(), self.weights())

    # learning --------------------------------------------------------------------------------------
    def observe(self, obs, action, reward, next_obs, terminated: bool, truncated: bool) -> None:
        self.replay.add(obs, action, reward, next_obs, terminated, terminated or truncated)
        self.steps += 1

    def update(self) -> dict | None:
        """Call once per env step: syncs the target and trains when the schedule says so."""
        c = self.config
        if self.steps < c.learning_starts or self.steps == self._last_update_step or not self.replay.n_valid:
            return None
        self._last_update_step = self.steps
        if self.steps % c.target_update_every == 0:
            self._sync_target()
        if self.steps % c.train_every:
            return None
        lr = self.learning_rate(self.steps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        losses, qs = [], []
        for _ in range(c.gradient_steps):
            loss, q = self._gradient_step()
            losses.append(loss)
            qs.append(q)
        return {"loss": float(np.mean(losses)), "q_mean": float(np.mean(qs)), "n_updates": self.n_updates,
                "learning_rate": lr}

    def _sync_target(self) -> None:
        tau = self.config.tau
        with torch.no_grad():
            if tau >= 1.0:
                self.target.load_state_dict(self.online.state_dict())
            else:  # Polyak soft update
                for pt, po in zip(self.target.parameters(), self.online.parameters()):
                    pt.mul_(1.0 - tau).add_(po, alpha=tau)

    def _optimise(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if math.isfinite(self.config.max_grad_norm):
            nn.utils.clip_grad_norm_(self._params, self.config.max_grad_norm, foreach=True)
        self.optimizer.step()
        self.n_updates += 1

    def _gradient_step(self) -> tuple[float, float]:
        raise NotImplementedError

    # serialisation ---------------------------------------------------------------------------------
    def policy_spec(self) -> dict:
        c = self.config
        spec = {"algo": self.algo, "observation_shape": list(self.obs_shape),
                "observation_dtype": self.obs_dtype.name, "n_actions": self.n_actions,
                "hidden": list(c.hidden), "conv_channels": list(c.conv_channels),
                "image": _is_image(self.obs_shape, self.obs_dtype)}
        if self.algo == "drqn":
            spec["lstm_size"] = c.lstm_size
        return spec

    def weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().numpy().copy() for k, v in self.online.state_dict().items()}

    def state_dict(self) -> dict:
        return {"algo": self.algo, "config": dataclasses.asdict(self.config), "seed": self.seed,
                "online": copy.deepcopy(self.online.state_dict()),
                "target": copy.deepcopy(self.target.state_dict()),
                "optimizer": copy.deepcopy(self.optimizer.state_dict()), "replay": self.replay.state_dict(),
                "rng": copy.deepcopy(self.rng.bit_generator.state), "steps": self.steps,
                "n_updates": self.n_updates, "last_update_step": self._last_update_step,
                "actor_state": None if self._actor._state is None else [t.numpy().copy() for t in self._actor._state]}

    def load_state_dict(self, d: dict) -> None:
        if d["algo"] != self.algo:
            raise ValueError(f"checkpoint is for {d['algo']!r}, agent is {self.algo!r}")
        self.online.load_state_dict(d["online"])
        self.target.load_state_dict(d["target"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.replay.load_state_dict(d["replay"])
        self.rng.bit_generator.state = d["rng"]
        self.steps, self.n_updates = int(d["steps"]), int(d["n_updates"])
        self._last_update_step = int(d["last_update_step"])
        st = d["actor_state"]
        self._actor._state = None if st is None else tuple(torch.from_numpy(np.array(t)) for t in st)


class DQNAgent(Agent):
    algo = "dqn"

    def _gradient_step(self) -> tuple[float, float]:
        c, r = self.config, self.replay
        idx = self.replay.sample_indices(self.rng, c.batch_size)
        obs = torch.from_numpy(r.obs[idx])
        action = torch.from_numpy(r.action[idx])
        # n-step return (Sutton 1988; Hessel et al. 2018, eq. 2): sum_k<m gamma^k r_t+k, then bootstrap from
        # s_t+m with gamma^m, m <= n cut at the episode's end (the stored rows of an episode are consecutive)
        rows = (idx[:, None] + np.arange(c.n_step)[None, :]) % r.n
        if c.n_step > 1:
            k = np.arange(c.n_step)[None, :]
            same = (r.episode[rows] == r.episode[idx][:, None]) & (r.t[rows] == r.t[idx][:, None] + k)
            same &= r.valid[rows]
            same[:, 1:] &= r.terminated[rows[:, :-1]] == 0  # nothing after a terminal step
            same = np.cumprod(same, axis=1).astype(bool)
        else:
            same = np.ones((len(idx), 1), dtype=bool)
        m = same.sum(axis=1)  # steps in the return, >= 1
        last = rows[np.arange(len(idx)), m - 1]
        ret = (r.reward[rows] * same * (c.gamma ** np.arange(c.n_step, dtype=np.float32))[None, :]).sum(axis=1)
        reward = torch.from_numpy(ret.astype(np.float32))
        next_obs = torch.from_numpy(r.obs[(last + 1) % r.n])
        not_done = 1.0 - torch.from_numpy(r.terminated[last])
        discount = torch.from_numpy((c.gamma ** m).astype(np.float32))
        b = len(idx)
        if c.double_q:  # one online pass over s and s' (fewer small ops: they dominate on CPU)
            q_both = self.online(torch.cat([obs, next_obs]))
            q_all = q_both[:b]
        else:
            q_all = self.online(obs)
        with torch.no_grad():
            q_next_target = self.target(next_obs)
            if c.double_q:  # van Hasselt 2016, eq. 4: online argmax, target evaluation
                a_next = q_both[b:].detach().argmax(dim=1, keepdim=True)
                q_next = q_next_target.gather(1, a_next).squeeze(1)
            else:  # Mnih 2015, eq. 2: y = r + gamma max_a' Q(s', a'; theta^-)
                q_next = q_next_target.max(dim=1).values
            y = reward + discount * not_done * q_next
        q = q_all.gather(1, action[:, None]).squeeze(1)
        loss = F.smooth_l1_loss(q, y)  # Mnih 2015, methods: error clipped to [-1, 1] = Huber loss
        self._optimise(loss)
        return loss.item(), q.detach().mean().item()


class DRQNAgent(Agent):
    algo = "drqn"

    def _gradient_step(self) -> tuple[float, float]:
        c, r = self.config, self.replay
        w = c.burn_in + c.seq_len  # transitions per window
        i = r.sample_indices(self.rng, c.batch_size)  # a trained transition per sample
        back = np.minimum(c.burn_in, r.t[i])  # clip the burn-in at the episode's start
        start = (i - back) % r.n
        ok = (r.episode[start] == r.episode[i]) & (r.t[start] == r.t[i] - back)  # not overwritten
        back = np.where(ok, back, 0)
        start = np.where(ok, start, i)
        rows = (start[:, None] + np.arange(w + 1)[None, :]) % r.n  # w obs + the last next_obs
        k = np.arange(w)[None, :]
        tr = rows[:, :w]
        # a window position holds a transition of the sampled episode, in order (Hausknecht & Stone
        # 2015, sec. 4: bootstrapped random updates; the window ends early at the episode's end)
        same = (r.episode[tr] == r.episode[start][:, None]) & (r.t[tr] == r.t[start][:, None] + k) & r.valid[tr]
        same = np.cumprod(same, axis=1).astype(bool)
        mask = same & (k >= back[:, None])  # loss on the trained part only, never on burn-in
        obs = torch.from_numpy(r.obs[rows])  # (B, w+1, *obs_shape)
        action = torch.from_numpy(r.action[tr])
        reward = torch.from_numpy(r.reward[tr])
        not_done = 1.0 - torch.from_numpy(r.terminated[tr])
        m = torch.from_numpy(mask.astype(np.float32))
        q_all, _ = self.online(obs)  # zero initial state
        with torch.no_grad():
            q_next_target, _ = self.target(obs)
            q_next_target = q_next_target[:, 1:]
            if c.double_q:
                a_next = q_all[:, 1:].detach().argmax(dim=2, keepdim=True)
                q_next = q_next_target.gather(2, a_next).squeeze(2)
            else:
                q_next = q_next_target.max(dim=2).values
            y = reward + c.gamma * not_done * q_next  # Mnih 2015, eq. 2, per step of the sequence
        q = q_all[:, :w].gather(2, action[..., None]).squeeze(2)
        loss = (F.smooth_l1_loss(q, y, reduction="none") * m).sum() / m.sum().clamp(min=1.0)
        self._optimise(loss)
        return loss.item(), ((q.detach() * m).sum() / m.sum().clamp(min=1.0)).item()


def make_agent(algo: str, observation_space, n_actions: int, *, seed: int, config=None) -> Agent:
    """A DQN (``"dqn"``) or DRQN (``"drqn"``) agent for a Box observation space and ``n_actions`` actions."""
    classes = {"dqn": (DQNAgent, DQNConfig), "drqn": (DRQNAgent, DRQNConfig)}
    if algo not in classes:
        raise ValueError(f"unknown algo {algo!r}: expected 'dqn' or 'drqn'")
    cls, cfg_cls = classes[algo]
    config = cfg_cls() if config is None else config
    if not isinstance(config, cfg_cls):
        raise ValueError(f"algo {algo!r} needs a {cfg_cls.__name__}, got {type(config).__name__}")
    shape = getattr(observation_space, "shape", None)
    if type(observation_space).__name__ != "Box" or not shape:
        raise ValueError(f"observation space must be a gymnasium Box, got {observation_space!r}")
    if isinstance(n_actions, bool) or not isinstance(n_actions, (int, np.integer)) or n_actions < 1:
        raise ValueError(f"n_actions must be a positive int, got {n_actions!r}")
    return cls(observation_space, int(n_actions), seed=seed, config=config)


# --------------------------------------------------------------------------------------------------
# training loop


@dataclasses.dataclass
class Curve:
    """Learning curve: per finished episode, the global env step at its end, its return and its length."""

    steps: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray

    def trailing_mean(self, window: int = 100) -> np.ndarray:
        """Mean return of the last ``window`` episodes at each episode (fewer at the start)."""
        if len(self.returns) == 0:
            return np.zeros(0)
        c = np.cumsum(np.concatenate([[0.0], self.returns.astype(np.float64)]))
        i = np.arange(1, len(self.returns) + 1)
        lo = np.maximum(0, i - window)
        return (c[i] - c[lo]) / (i - lo)

    def final_mean(self, window: int = 100) -> float:
        tm = self.trailing_mean(window)
        return float(tm[-1]) if len(tm) else float("nan")


def _episode_seed(seed: int, episode: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(episode), 7]).generate_state(1)[0])


def _save_atomic(path: pathlib.Path, obj: dict) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def train(make_env: Callable[[], Any], *, algo: str = "dqn", total_steps: int, seed: int, config=None,
          progress: bool = False, on_episode: Callable[[int, float, int], None] | None = None,
          checkpoint: str | pathlib.Path | None = None, checkpoint_every: int = 10_000,
          ) -> tuple[Policy, Curve]:
    """Train a DQN/DRQN agent for ``total_steps`` env steps; returns (greedy policy, curve).

    Episode k's reset is seeded from (seed, k). With ``checkpoint``, the learner state and the curve are
    written atomically at the first episode boundary after every ``checkpoint_every`` steps, and a run
    that finds the file resumes from it, ending with the curve an uninterrupted run gives. Runs with one
    torch thread (the caller's setting is restored) so results do not depend on the thread count.
    """
    if algo not in ("dqn", "drqn"):
        raise ValueError(f"unknown algo {algo!r}: expected 'dqn' or 'drqn'")
    if isinstance(total_steps, bool) or not isinstance(total_steps, (int, np.integer)) or total_steps < 1:
        raise ValueError(f"total_steps must be an int >= 1, got {total_steps!r}")
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every!r}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    env = make_env()
    try:
        if type(env.action_space).__name__ != "Discrete":
            raise ValueError(f"action space must be gymnasium Discrete, got {env.action_space!r}")
        agent = make_agent(algo, env.observation_space, int(env.action_space.n), seed=seed, config=config)
        return _train_loop(env, agent, total_steps, seed, progress, on_episode,
                           None if checkpoint is None else pathlib.Path(checkpoint), checkpoint_every)
    finally:
        env.close()
        torch.set_num_threads(threads)


def _train_loop(env, agent: Agent, total_steps, seed, progress, on_episode, ckpt, checkpoint_every):
    steps_l: list[int] = []
    returns_l: list[float] = []
    lengths_l: list[int] = []
    episode = 0
    if ckpt is not None and ckpt.exists():
        d = torch.load(ckpt, weights_only=False)
        if d["seed"] != seed or d["algo"] != agent.algo:
            raise ValueError(f"checkpoint {ckpt} is for algo={d['algo']} seed={d['seed']}")
        agent.load_state_dict(d["agent"])
        steps_l, returns_l, lengths_l = list(d["steps"]), list(d["returns"]), list(d["lengths"])
        episode = int(d["episode"])
    last_ckpt = agent.steps

    bar = task = None
    if progress:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn(f"{agent.algo}"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("{task.fields[rate]:.0f} steps/s  return(100) {task.fields[ret]:.1f}"),
                       TimeRemainingColumn())
        bar.start()
        task = bar.add_task("train", total=total_steps, completed=agent.steps, rate=0.0, ret=float("nan"))
    t0, s0 = time.perf_counter(), agent.steps
    try:
        while agent.steps < total_steps:
            obs, _ = env.reset(seed=_episode_seed(seed, episode))
            agent.begin_episode()
            ep_return, ep_len, done = 0.0, 0, False
            while not done and agent.steps < total_steps:
                action = agent.act(obs, epsilon=agent.epsilon(agent.steps))
                next_obs, reward, terminated, truncated, _ = env.step(action)
                agent.observe(obs, action, reward, next_obs, terminated, truncated)
                agent.update()
                ep_return += float(reward)
                ep_len += 1
                done = terminated or truncated
                obs = next_obs
            if not done:
                break  # out of steps mid-episode: the partial episode is not part of the curve
            episode += 1
            steps_l.append(agent.steps)
            returns_l.append(ep_return)
            lengths_l.append(ep_len)
            if ckpt is not None and agent.steps - last_ckpt >= checkpoint_every:
                _save_atomic(ckpt, {"algo": agent.algo, "seed": seed, "episode": episode,
                                    "agent": agent.state_dict(), "steps": steps_l, "returns": returns_l,
                                    "lengths": lengths_l})
                last_ckpt = agent.steps
            if bar is not None:
                rate = (agent.steps - s0) / max(time.perf_counter() - t0, 1e-9)
                bar.update(task, completed=agent.steps, rate=rate, ret=float(np.mean(returns_l[-100:])))
            if on_episode is not None:
                on_episode(agent.steps, ep_return, ep_len)
    finally:
        if bar is not None:
            bar.stop()
    curve = Curve(np.asarray(steps_l, dtype=np.int64), np.asarray(returns_l, dtype=np.float64),
                  np.asarray(lengths_l, dtype=np.int64))
    return agent.greedy_policy(), curve


def evaluate(make_env: Callable[[], Any], policy: Policy, *, episodes: int = 10, seed: int = 10_000) -> np.ndarray:
    """Returns of ``episodes`` greedy episodes, reset seeds ``seed + k``."""
    env = make_env()
    out = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            policy.reset()
            total, done = 0.0, False
            while not done:
                obs, r, term, trunc, _ = env.step(policy(obs))
                total += float(r)
                done = term or trunc
            out.append(total)
    finally:
        env.close()
    return np.asarray(out)
