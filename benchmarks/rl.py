"""RL learner benchmark: DQN / DRQN training throughput against a CleanRL-style DQN loop, and the CartPole goal.

    python benchmarks/rl.py [--rounds 3] [--steps 4000] [--warmup 1000]
    python benchmarks/rl.py --cartpole [--seeds 0 1 2 3 4] [--total-steps 100000]

Throughput (default): on a fast symbolic environment (``RoomsEnv(obs_mode="symbolic")`` from
``services.simulator.rooms.gym_env`` when it imports, else the stand-in ``KeyDoorEnv`` below: a 9x9 key-door
grid seen through a 7x7 egocentric window, 299 float32 features, Discrete(7)). Each round runs every case
once, in an order that rotates from round to round:

- ``cleanrl``: a compact, faithful copy of CleanRL's ``dqn.py`` loop (per-step numpy replay insert, a
  120-84 MLP, Adam 2.5e-4, batch 128, train every 10 steps, target update every 500 steps, MSE loss);
- ``dqn``: ``services.learner.rl.train`` with CleanRL's schedule and network (same work per env step,
  so the ratio measures the implementation);
- ``dqn_zoo``: ``train`` with the default ``DQNConfig`` (rl-baselines3-zoo's tuned CartPole settings:
  256x256, 128 gradient steps every 256 env steps = 0.5 gradient steps per env step);
- ``drqn``: ``train(algo="drqn")`` with the default ``DRQNConfig``.

Every case first runs ``--warmup`` env steps untimed (learning starts there), then ``--steps`` timed ones
(the clock starts at the warm-up's last env step; the final greedy-policy copy is included). Reported: env steps/s
(median over rounds, [min, max]) and the ratio ours / cleanrl (median of the per-round ratios, [min, max]).
Goals on 2 cores: DQN >= 2,000 env steps/s, DRQN >= 500.

``--cartpole``: DQN with the default config on CartPole-v1 for ``--total-steps`` env steps per seed, then
the mean return of 10 greedy evaluation episodes (goal: >= 475 at 100k steps).
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402
from torch.nn import functional as F  # noqa: E402

import report  # noqa: E402
from services.learner import rl  # noqa: E402

torch.set_num_threads(1)

CASE_NAMES = {"dqn": "DQN, CleanRL's schedule and network", "dqn_zoo": "DQN, the default config (rl-baselines3-zoo's)",
              "drqn": "DRQN, the default config"}
CARTPOLE_GOAL = 475


# --------------------------------------------------------------------------------------------------
# stand-in symbolic environment


class KeyDoorEnv(gym.Env):
    """9x9 walled grid, a wall splits it with a locked door; pick up the key, open the door, reach the goal.

    Observation: a 7x7 egocentric window (agent at the bottom centre, looking up) one-hot over 6 cell
    kinds (empty, wall, key, closed door, open door, goal) = 294, plus has-key and the heading one-hot:
    299 float32. Actions (MiniGrid's): 0 left, 1 right, 2 forward, 3 pickup, 4 drop, 5 toggle, 6 done.
    Reward 1 - 0.9 t / max_steps at the goal; truncated after ``max_steps``.
    """

    EMPTY, WALL, KEY, DOOR, OPEN, GOAL = range(6)
    DIRS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # (row, col) steps: east, south, west, north

    def __init__(self, size: int = 9, max_steps: int = 100):
        self.size, self.max_steps = size, max_steps
        self.observation_space = gym.spaces.Box(0.0, 1.0, (7 * 7 * 6 + 1 + 4,), np.float32)
        self.action_space = gym.spaces.Discrete(7)
        self._eye = np.eye(6, dtype=np.float32)
        # per heading, padded-grid offsets of the 7x7 window: 6 cells ahead, 3 either side
        ahead, side = np.meshgrid(np.arange(6, -1, -1), np.arange(-3, 4), indexing="ij")
        self._window = []
        for dr, dc in self.DIRS:
            rr, rc = dc, -dr  # the heading turned right
            self._window.append((6 + ahead * dr + side * rr, 6 + ahead * dc + side * rc))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        n, r = self.size, self.np_random
        g = np.zeros((n, n), dtype=np.int64)
        g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = self.WALL
        wall = int(r.integers(3, n - 3))
        g[:, wall] = self.WALL
        g[int(r.integers(1, n - 1)), wall] = self.DOOR
        free_l = [(i, j) for i in range(1, n - 1) for j in range(1, wall)]
        free_r = [(i, j) for i in range(1, n - 1) for j in range(wall + 1, n - 1)]
        picks = r.permutation(len(free_l))[:2]
        self.pos = np.array(free_l[picks[0]])
        g[free_l[picks[1]]] = self.KEY
        g[free_r[int(r.integers(len(free_r)))]] = self.GOAL
        self.pad = np.pad(g, 6, constant_values=self.WALL)  # padded so that any window is in bounds
        self.grid = self.pad[6:-6, 6:-6]  # a view: edits show in the padded grid
        self.dir, self.has_key, self.t = int(r.integers(4)), False, 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        rows, cols = self._window[self.dir]
        view = self.pad[rows + self.pos[0], cols + self.pos[1]]  # 7x7, heading up, agent bottom centre
        out = np.zeros(self.observation_space.shape, np.float32)
        out[:294] = self._eye[view].ravel()
        out[294] = self.has_key
        out[295 + self.dir] = 1.0
        return out

    def step(self, action):
        self.t += 1
        reward, terminated = 0.0, False
        d = self.DIRS[self.dir]
        front = (self.pos[0] + d[0], self.pos[1] + d[1])
        cell = self.grid[front]
        if action == 0:
            self.dir = (self.dir - 1) % 4
        elif action == 1:
            self.dir = (self.dir + 1) % 4
        elif action == 2 and cell in (self.EMPTY, self.OPEN, self.GOAL):
            self.pos = np.array(front)
            if cell == self.GOAL:
                reward, terminated = 1.0 - 0.9 * self.t / self.max_steps, True
        elif action == 3 and cell == self.KEY and not self.has_key:
            self.has_key = True
            self.grid[front] = self.EMPTY
        elif action == 5 and cell == self.DOOR and self.has_key:
            self.grid[front] = self.OPEN
        return self._obs(), reward, terminated, self.t >= self.max_steps, {}


def make_symbolic_env():
    try:
        from services.simulator.rooms.gym_env import RoomsEnv  # the project's environment, once it exists
    except ImportError:
        return KeyDoorEnv()
    return RoomsEnv(obs_mode="symbolic")


# --------------------------------------------------------------------------------------------------
# CleanRL-style baseline (cleanrl/dqn.py, compact: one env, same data flow and hyper-parameters)


class CleanRLQNetwork(nn.Module):
    def __init__(self, n_obs: int, n_actions: int):
        super().__init__()
        self.network = nn.Sequential(nn.Linear(n_obs, 120), nn.ReLU(), nn.Linear(120, 84), nn.ReLU(),
                                     nn.Linear(84, n_actions))

    def forward(self, x):
        return self.network(x)


class CleanRLReplay:
    """What SB3's ReplayBuffer does for CleanRL: a numpy row copy per step, uniform sampling."""

    def __init__(self, size, n_obs):
        self.obs = np.zeros((size, n_obs), np.float32)
        self.next_obs = np.zeros((size, n_obs), np.float32)
        self.actions = np.zeros((size, 1), np.int64)
        self.rewards = np.zeros((size, 1), np.float32)
        self.dones = np.zeros((size, 1), np.float32)
        self.size, self.pos, self.full = size, 0, False

    def add(self, obs, next_obs, action, reward, done):
        self.obs[self.pos] = np.array(obs)
        self.next_obs[self.pos] = np.array(next_obs)
        self.actions[self.pos] = np.array(action)
        self.rewards[self.pos] = np.array(reward)
        self.dones[self.pos] = np.array(done)
        self.pos += 1
        if self.pos == self.size:
            self.full, self.pos = True, 0

    def sample(self, batch):
        idx = np.random.randint(0, self.size if self.full else self.pos, size=batch)
        return (torch.tensor(self.obs[idx]), torch.tensor(self.actions[idx]), torch.tensor(self.next_obs[idx]),
                torch.tensor(self.dones[idx]), torch.tensor(self.rewards[idx]))


def cleanrl_dqn(make_env, total_steps, seed, learning_starts, on_episode=None):
    lr, buffer_size, gamma, tau, target_freq, batch, start_e, end_e, frac, train_freq = (
        2.5e-4, 10_000, 0.99, 1.0, 500, 128, 1.0, 0.05, 0.5, 10)
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    env = make_env()
    n_obs, n_act = int(np.prod(env.observation_space.shape)), int(env.action_space.n)
    env.action_space.seed(seed)
    q_network = CleanRLQNetwork(n_obs, n_act)
    optimizer = torch.optim.Adam(q_network.parameters(), lr=lr)
    target_network = CleanRLQNetwork(n_obs, n_act)
    target_network.load_state_dict(q_network.state_dict())
    rb = CleanRLReplay(buffer_size, n_obs)
    obs, _ = env.reset(seed=seed)
    ep_ret, ep_len = 0.0, 0
    for global_step in range(total_steps):
        slope = (end_e - start_e) / (frac * total_steps)
        epsilon = max(slope * global_step + start_e, end_e)
        if random.random() < epsilon:
            action = env.action_space.sample()
        else:
            q_values = q_network(torch.Tensor(obs[None]))
            action = int(torch.argmax(q_values, dim=1).cpu().numpy()[0])
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rb.add(obs, next_obs, action, reward, terminated)
        ep_ret += reward
        ep_len += 1
        obs = next_obs
        if terminated or truncated:
            if on_episode is not None:
                on_episode(global_step + 1, ep_ret, ep_len)
            obs, _ = env.reset()
            ep_ret, ep_len = 0.0, 0
        if global_step > learning_starts:
            if global_step % train_freq == 0:
                b_obs, b_act, b_next, b_done, b_rew = rb.sample(batch)
                with torch.no_grad():
                    target_max, _ = target_network(b_next).max(dim=1)
                    td_target = b_rew.flatten() + gamma * target_max * (1 - b_done.flatten())
                old_val = q_network(b_obs).gather(1, b_act).squeeze()
                loss = F.mse_loss(td_target, old_val)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
            if global_step % target_freq == 0:
                for tp, qp in zip(target_network.parameters(), q_network.parameters()):
                    tp.data.copy_(tau * qp.data + (1.0 - tau) * tp.data)
    env.close()


# --------------------------------------------------------------------------------------------------
# cases


def cleanrl_schedule(warmup: int) -> rl.DQNConfig:
    """Our DQN doing CleanRL's work per env step (its network, batch, lr, train and target frequencies)."""
    return rl.DQNConfig(learning_rate=2.5e-4, batch_size=128, buffer_size=10_000, learning_starts=warmup,
                        target_update_every=500, train_every=10, gradient_steps=1, hidden=(120, 84),
                        end_epsilon=0.05, exploration_steps=50_000)


class Clock(gym.Wrapper):
    """Counts env steps across episodes and notes the time at step ``warmup``."""

    def __init__(self, env, warmup: int):
        super().__init__(env)
        self.warmup, self.n, self.t0 = warmup, 0, None

    def step(self, action):
        self.n += 1
        if self.n == self.warmup:
            self.t0 = time.perf_counter()
        return self.env.step(action)


def make_cases(warmup: int, steps: int):
    """name -> run(): each trains for warmup + steps env steps and returns the timed env steps/s."""
    total = warmup + steps

    def clocked(train_fn):
        def run():
            clocks = []

            def make():
                clocks.append(Clock(make_symbolic_env(), warmup))
                return clocks[-1]

            train_fn(make, total)
            t1 = time.perf_counter()
            return (clocks[0].n - warmup) / (t1 - clocks[0].t0)
        return run

    def ours(algo, config):
        return clocked(lambda make, n: rl.train(make, algo=algo, total_steps=n, seed=0, config=config))

    from dataclasses import replace
    return {
        "cleanrl": clocked(lambda make, n: cleanrl_dqn(make, n, 0, warmup)),
        "dqn": ours("dqn", cleanrl_schedule(warmup)),
        "dqn_zoo": ours("dqn", replace(rl.DQNConfig(), learning_starts=warmup)),
        "drqn": ours("drqn", replace(rl.DRQNConfig(), learning_starts=warmup)),
    }


def throughput(rounds: int, warmup: int, steps: int) -> None:
    env = make_symbolic_env()
    print(f"env: {type(env).__name__}, obs {env.observation_space.shape} {env.observation_space.dtype}, "
          f"actions {env.action_space}; torch {torch.__version__}, {torch.get_num_threads()} thread(s), "
          f"{os.cpu_count()} cores; {warmup} warm-up + {steps} timed env steps per case and round")
    cases = make_cases(warmup, steps)
    names = list(cases)
    rates: dict[str, list[float]] = {n: [] for n in names}
    for r in range(rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        for n in order:
            rates[n].append(cases[n]())
        print(f"round {r + 1}: " + "  ".join(f"{n} {rates[n][-1]:.0f}" for n in names), flush=True)
    goals = {"dqn": 2000, "dqn_zoo": 2000, "drqn": 500}

    def spread(v: list[float], digits: int) -> tuple[str, str]:
        return f"{statistics.median(v):.{digits}f}", f"[{min(v):.{digits}f}, {max(v):.{digits}f}]"

    print(f"\n{'case':<10}{'steps/s median':>16}  {'[min, max]':<16}{'ours/cleanrl':>13}  {'[min, max]':<14}goal")
    baseline = " ".join(spread(rates["cleanrl"], 0))
    report_rows = []
    for n in names:
        v = rates[n]
        rate, span = spread(v, 0)
        line = f"{n:<10}{rate:>16}  {span}".ljust(44)
        if n != "cleanrl":
            ratio, ratio_span = spread([a / b for a, b in zip(v, rates["cleanrl"])], 2)
            met = statistics.median(v) >= goals[n]
            line += f"{ratio + 'x':>12}  {ratio_span}".ljust(28)
            line += f">= {goals[n]} steps/s: {'met' if met else 'NOT met'}"
            report_rows.append(report.Row(f"{CASE_NAMES[n]} vs a CleanRL-style loop, env steps/s", f"{rate} {span}", baseline,
                                          f"{ratio}x {ratio_span}", f">= {goals[n]:,}", met))
        print(line)
    report.emit("rl", report_rows)


def cartpole(seeds, total_steps: int) -> None:
    make = lambda: gym.make("CartPole-v1")  # noqa: E731
    results = []
    for s in seeds:
        t = time.perf_counter()
        policy, curve = rl.train(make, algo="dqn", total_steps=total_steps, seed=s)
        dt = time.perf_counter() - t
        ev = rl.evaluate(make, policy, episodes=10)
        results.append(ev.mean())
        print(f"seed {s}: greedy return {ev.mean():.1f} (10 episodes, min {ev.min():.0f}) after {total_steps} "
              f"steps; trailing-100 training return {curve.final_mean(100):.1f}; {dt:.0f} s "
              f"({total_steps / dt:.0f} steps/s)", flush=True)
    solved = sum(r >= CARTPOLE_GOAL for r in results)
    summary = f"mean over seeds {np.mean(results):.1f}; seeds >= {CARTPOLE_GOAL}: {solved}/{len(results)}"
    print(summary)
    report.emit("rl", [report.Row(f"CartPole-v1 greedy return (mean of 10 episodes) after {total_steps:,} steps", summary, "", "",
                                  f">= {CARTPOLE_GOAL} each seed at 100k steps",
                                  bool(solved == len(results)) if total_steps >= 100_000 else None)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=4000, help="timed env steps per case and round")
    ap.add_argument("--warmup", type=int, default=1000, help="untimed env steps first (learning starts there)")
    ap.add_argument("--cartpole", action="store_true", help="run the CartPole-v1 goal instead")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--total-steps", type=int, default=100_000)
    a = ap.parse_args()
    if a.cartpole:
        cartpole(a.seeds, a.total_steps)
    else:
        throughput(a.rounds, a.warmup, a.steps)


if __name__ == "__main__":
    main()
