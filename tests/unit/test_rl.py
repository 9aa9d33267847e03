"""DQN / DRQN (services.learner.rl): learning on tiny tasks, memory, determinism, resume, remote policies, bad input."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from services.learner import rl


class Chain(gym.Env):
    """5 states in a row, one-hot; action 1 moves right, 0 left; reward 1 on reaching the right end."""

    n = 5

    def __init__(self):
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.n,), np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def _obs(self):
        return np.eye(self.n, dtype=np.float32)[self.s]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s, self.t = int(self.np_random.integers(0, self.n - 1)), 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        self.s = min(self.n - 1, self.s + 1) if action == 1 else max(0, self.s - 1)
        done = self.s == self.n - 1
        return self._obs(), float(done), done, self.t >= 20, {}


class Cue(gym.Env):
    """A memory task: a cue (which of 2 actions will pay) shown only at step 0, the choice made at step 3.

    Observation [cue is 0, cue is 1, choose now]; blank at steps 1-2, only the flag at step 3. The choice
    step looks the same whatever the cue, so a memoryless policy gets 0.5 on average; one that remembers
    the cue gets 1.
    """

    delay = 3

    def __init__(self, cue: int | None = None):
        self.fixed_cue = cue
        self.observation_space = gym.spaces.Box(0.0, 1.0, (3,), np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cue = int(self.np_random.integers(2)) if self.fixed_cue is None else self.fixed_cue
        self.t = 0
        obs = np.zeros(3, np.float32)
        obs[self.cue] = 1.0
        return obs, {}

    def step(self, action):
        if self.t == self.delay:
            return np.zeros(3, np.float32), float(action == self.cue), True, False, {}
        self.t += 1
        obs = np.zeros(3, np.float32)
        obs[2] = float(self.t == self.delay)
        return obs, 0.0, False, False, {}


class Image(gym.Env):
    """16x16x3 uint8 frames; reward 1 for action 1."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.integers(0, 256, (16, 16, 3), dtype=np.uint8), {}

    def step(self, action):
        self.t += 1
        frame = self.np_random.integers(0, 256, (16, 16, 3), dtype=np.uint8)
        return frame, float(action == 1), False, self.t >= 10, {}


class BoxActions(Chain):
    def __init__(self):
        super().__init__()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


CHAIN_DQN = rl.DQNConfig(learning_rate=1e-3, batch_size=32, buffer_size=5_000, learning_starts=200,
                         target_update_every=50, train_every=4, gradient_steps=1, exploration_steps=1_000,
                         end_epsilon=0.05, hidden=(32,))
CUE_DRQN = rl.DRQNConfig(learning_rate=2e-3, batch_size=32, seq_len=4, burn_in=4, buffer_size=5_000,
                         learning_starts=200, target_update_every=100, train_every=2, gradient_steps=1,
                         exploration_steps=1_500, end_epsilon=0.05, hidden=(32,), lstm_size=32, gamma=0.9)
CUE_DQN = rl.DQNConfig(learning_rate=2e-3, batch_size=32, buffer_size=5_000, learning_starts=200,
                       target_update_every=100, train_every=2, gradient_steps=1, exploration_steps=1_500,
                       end_epsilon=0.05, hidden=(32,), gamma=0.9)


def cue_success(policy: rl.Policy) -> float:
    """Mean greedy return over both cues."""
    return float(np.mean([rl.evaluate(lambda c=c: Cue(c), policy, episodes=1)[0] for c in (0, 1)]))


def test_dqn_learns_chain():
    policy, curve = rl.train(Chain, total_steps=3_000, seed=0, config=CHAIN_DQN)
    eye = np.eye(Chain.n, dtype=np.float32)
    assert [policy(eye[s]) for s in range(Chain.n - 1)] == [1] * (Chain.n - 1)  # always right
    assert curve.returns[-20:].mean() > 0.9
    assert np.all(np.diff(curve.steps) == curve.lengths[1:])


def test_drqn_remembers_cue_dqn_cannot():
    drqn, _ = rl.train(Cue, algo="drqn", total_steps=2_000, seed=0, config=CUE_DRQN)
    dqn, _ = rl.train(Cue, algo="dqn", total_steps=1_000, seed=0, config=CUE_DQN)
    assert cue_success(drqn) == 1.0
    assert cue_success(dqn) == 0.5  # the choice step looks the same for both cues: one is always wrong


def test_same_seed_same_curve_whatever_the_threads():
    threads = torch.get_num_threads()
    try:
        runs = []
        for n in (1, 2):
            torch.set_num_threads(n)
            runs.append(rl.train(Chain, total_steps=600, seed=3, config=CHAIN_DQN))
            assert torch.get_num_threads() == n  # restored
    finally:
        torch.set_num_threads(threads)
    (p1, c1), (p2, c2) = runs
    np.testing.assert_array_equal(c1.steps, c2.steps)
    np.testing.assert_array_equal(c1.returns, c2.returns)
    for k, v in p1.network.state_dict().items():
        assert torch.equal(v, p2.network.state_dict()[k]), k
    _, c3 = rl.train(Chain, total_steps=600, seed=4, config=CHAIN_DQN)
    assert not np.array_equal(c1.steps, c3.steps) or not np.array_equal(c1.returns, c3.returns)


class Stop(Exception):
    pass


@pytest.mark.parametrize("algo, env, config", [
    ("dqn", Chain, dataclasses.replace(CHAIN_DQN, learning_starts=100)),
    ("drqn", Cue, dataclasses.replace(CUE_DRQN, learning_starts=100, train_every=4))])
def test_checkpoint_resume_equals_uninterrupted(tmp_path, algo, env, config):
    total = 800
    full_policy, full = rl.train(env, algo=algo, total_steps=total, seed=1, config=config)

    def stop_late(step, ret, length):
        if step >= 500:
            raise Stop

    ckpt = tmp_path / "run.ckpt"
    with pytest.raises(Stop):
        rl.train(env, algo=algo, total_steps=total, seed=1, config=config, checkpoint=ckpt,
                 checkpoint_every=150, on_episode=stop_late)
    assert ckpt.exists() and not list(tmp_path.glob("*.tmp*"))
    seen = []
    policy, resumed = rl.train(env, algo=algo, total_steps=total, seed=1, config=config, checkpoint=ckpt,
                               checkpoint_every=150, on_episode=lambda s, r, n: seen.append(s))
    assert 300 <= seen[0] < total  # it resumed from a checkpoint, did not restart
    np.testing.assert_array_equal(resumed.steps, full.steps)
    np.testing.assert_array_equal(resumed.returns, full.returns)
    np.testing.assert_array_equal(resumed.lengths, full.lengths)
    for k, v in policy.network.state_dict().items():
        assert torch.equal(v, full_policy.network.state_dict()[k]), k


@pytest.mark.parametrize("algo, config", [("dqn", CUE_DQN), ("drqn", CUE_DRQN)])
def test_policy_from_weights_acts_like_the_agent(algo, config):
    env = Cue()
    agent = rl.make_agent(algo, env.observation_space, 2, seed=0, config=config)
    rng = np.random.default_rng(0)
    for ep in range(120):  # some training, so that the weights are not the initial ones
        obs, _ = env.reset(seed=ep)
        agent.begin_episode()
        done = False
        while not done:
            a = agent.act(obs, epsilon=1.0)
            nxt, r, term, trunc, _ = env.step(a)
            agent.observe(obs, a, r, nxt, term, trunc)
            agent.update()
            obs, done = nxt, term or trunc
    assert agent.n_updates > 0
    spec = agent.policy_spec()
    json.dumps(spec)
    assert spec["algo"] == algo and spec["n_actions"] == 2 and spec["observation_shape"] == [3]
    remote = rl.policy_from_weights(json.loads(json.dumps(spec)), agent.weights())
    for ep in range(5):
        agent.begin_episode()
        remote.reset()
        for _ in range(6):
            obs = rng.random(3).astype(np.float32)
            np.testing.assert_array_equal(agent._actor.q_values(obs), remote.q_values(obs))
    agent.begin_episode()
    remote.reset()
    for _ in range(6):
        obs = rng.random(3).astype(np.float32)
        assert agent.act(obs, epsilon=0.0) == remote(obs)
    assert remote.act(obs, 1.0, np.random.default_rng(0)) in (0, 1)


@pytest.mark.parametrize("algo", ["dqn", "drqn"])
def test_image_observations(algo):
    env = Image()
    base = rl.DQNConfig() if algo == "dqn" else rl.DRQNConfig()
    config = dataclasses.replace(base, learning_starts=20, train_every=20, gradient_steps=1, batch_size=4,
                                 buffer_size=100, hidden=(16,), conv_channels=(8, 8))
    agent = rl.make_agent(algo, env.observation_space, 3, seed=0, config=config)
    assert agent.policy_spec()["image"] is True
    obs, _ = env.reset(seed=0)
    stats = None
    for _ in range(20):
        a = agent.act(obs, epsilon=0.5)
        nxt, r, term, trunc, _ = env.step(a)
        agent.observe(obs, a, r, nxt, term, trunc)
        stats = agent.update()
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
            agent.begin_episode()
    assert stats is not None and np.isfinite(stats["loss"])
    assert agent.replay.obs.dtype == np.uint8
    remote = rl.policy_from_weights(agent.policy_spec(), agent.weights())
    assert remote(obs) in (0, 1, 2)


def test_epsilon_schedule_and_curve():
    agent = rl.make_agent("dqn", Chain().observation_space, 2, seed=0,
                          config=rl.DQNConfig(start_epsilon=1.0, end_epsilon=0.1, exploration_steps=100))
    assert agent.epsilon(0) == 1.0 and agent.epsilon(50) == pytest.approx(0.55) and agent.epsilon(10**6) == pytest.approx(0.1)
    c = rl.Curve(np.array([1, 2, 3]), np.array([1.0, 2.0, 6.0]), np.array([1, 1, 1]))
    np.testing.assert_allclose(c.trailing_mean(2), [1.0, 1.5, 4.0])
    assert c.final_mean(3) == 3.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="unknown algo"):
        rl.make_agent("ppo", Chain().observation_space, 2, seed=0)
    with pytest.raises(ValueError, match="unknown algo"):
        rl.train(Chain, algo="ppo", total_steps=10, seed=0)
    with pytest.raises(ValueError, match="Discrete"):
        rl.train(BoxActions, total_steps=10, seed=0)
    with pytest.raises(ValueError, match="total_steps"):
        rl.train(Chain, total_steps=0, seed=0)
    with pytest.raises(ValueError, match="finite"):
        rl.DQNConfig(learning_rate=float("nan"))
    with pytest.raises(ValueError, match="finite"):
        rl.DRQNConfig(gamma=float("inf"))
    with pytest.raises(ValueError):
        rl.DQNConfig(batch_size=0)
    with pytest.raises(ValueError, match="DRQNConfig"):
        rl.make_agent("drqn", Chain().observation_space, 2, seed=0, config=rl.DQNConfig())
    with pytest.raises(ValueError, match="n_actions"):
        rl.make_agent("dqn", Chain().observation_space, 0, seed=0)
    with pytest.raises(ValueError, match="Box"):
        rl.make_agent("dqn", gym.spaces.Discrete(3), 2, seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_dqn_solves_cartpole_in_100k_steps(seed):
    make = lambda: gym.make("CartPole-v1")  # noqa: E731
    policy, _ = rl.train(make, algo="dqn", total_steps=100_000, seed=seed)
    assert rl.evaluate(make, policy, episodes=10).mean() >= 475
