"""hg-DAgger/Q (services/learner/hierarchy.py): Algorithm 2's bookkeeping, learning a two-subgoal corridor,
determinism whatever runs the actors, checkpoint resume, and the flat DAgger baseline."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

from services.learner import hierarchy, rl
from services.learner.hierarchy import Episode, HgConfig, HgDaggerQ, Segment

torch.set_num_threads(1)
FAST_DQN = rl.DQNConfig(learning_starts=100, train_every=4, gradient_steps=1, batch_size=32, target_update_every=100,
                        start_epsilon=1.0, end_epsilon=0.05, exploration_steps=2000, hidden=(32, 32))


class Corridor(gymnasium.Env):
    """Cells 0..n-1, start at 1: subgoal "right" is reaching cell n-1, then subgoal "back" is reaching cell 0 (the
    goal). Actions: 0 left, 1 right, 2 stay. Reward only at the goal (+1), -1 at the time limit."""

    subgoals = ("right", "back")

    def __init__(self, n: int = 6, limit: int = 60):
        self.n, self.limit = n, limit
        self.observation_space = gymnasium.spaces.Box(0.0, 1.0, (n + 2,), np.float32)
        self.action_space = gymnasium.spaces.Discrete(3)

    def _obs(self):
        o = np.zeros(self.n + 2, np.float32)
        o[self.x] = 1.0
        o[self.n], o[self.n + 1] = self.done_right, self.done_back
        return o

    def _info(self):
        return {"subgoals": (self.done_right, self.done_back), "task_success": self.done_back}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t, self.done_right, self.done_back = 1, 0, False, False
        return self._obs(), self._info()

    def step(self, a):
        self.x = int(np.clip(self.x + (-1, 1, 0)[int(a)], 0, self.n - 1))
        self.t += 1
        self.done_right |= self.x == self.n - 1
        self.done_back |= self.done_right and self.x == 0
        trunc = self.t >= self.limit and not self.done_back
        return self._obs(), float(self.done_back) - float(trunc), self.done_back, trunc, self._info()


def expert(env: Corridor, g: int) -> int:
    return 1 if g == 0 else 0


def _segment(goal: int, flags, steps: int = 3, success: bool = True) -> Segment:
    obs = np.zeros((steps + 1, 8), np.float32)
    return Segment(goal, tuple(flags), obs, np.zeros(steps, np.int64), np.full(steps, -0.01, np.float32),
                   np.zeros(steps, np.float32), success, False)


def test_label_hi_and_the_pseudo_reward_of_eq_2():
    assert hierarchy.label_hi((False, False)) == 0 and hierarchy.label_hi((True, False)) == 1
    assert hierarchy.label_hi((True, True)) == 1
    assert hierarchy.pseudo_reward(True, True, 0.01) == 1.0
    assert hierarchy.pseudo_reward(False, True, 0.01) == -1.0
    assert hierarchy.pseudo_reward(False, False, 0.01) == -0.01


def test_a_failed_episode_is_labelled_and_keeps_only_the_segments_before_the_first_wrong_subgoal():
    hg = HgDaggerQ(Corridor, seed=0, config=HgConfig(low_config=FAST_DQN))
    # right (correct), back (correct, but failed), right again (wrong: "back" was due): the episode failed
    ep = Episode(0, [_segment(0, (False, False)), _segment(1, (True, False), success=False),
                     _segment(0, (True, False), success=False)], -1.0, 9, False, (True, False))
    hg.process(ep)
    assert hg.labels == 3 and hg.d_hi_y == [0, 1, 1]  # Label_HI of every s_HI, all aggregated
    assert [a.steps for a in hg.agents] == [3, 3]  # segments 0 and 1 went to D_right and D_back; segment 2 did not
    good = Episode(1, [_segment(0, (False, False)), _segment(1, (True, False))], 1.0, 6, True, (True, True))
    hg.process(good)
    assert hg.labels == 3  # Inspect_FULL passed: no labels
    assert [a.steps for a in hg.agents] == [6, 6]
    assert hg.curve.labels == [3, 3] and hg.curve.success == [False, True] and hg.curve.steps == [9, 15]
    assert hg.goal_stats.tolist() == [[3, 2], [2, 1]]


def test_hg_dagger_dqn_learns_the_corridor_with_few_labels():
    hg = HgDaggerQ(Corridor, seed=1, config=HgConfig(low_config=FAST_DQN, segment_steps=30))
    curve = hg.run(6000)
    assert curve.trailing_success(50)[-1] >= 0.9, curve.trailing_success(50)[-1]
    assert hg.labels <= 200  # a label per segment of a failed episode, and few episodes fail once mu is learned
    ep = hg.greedy()(Corridor(), 123)
    assert ep.success and [s.goal for s in ep.segments] == [0, 1]


def _reversed_actors(hg: HgDaggerQ):
    """Actors that run a round's jobs in reverse order, on their own environment (as another worker would)."""
    env = Corridor()

    def start(jobs):
        eps = [hierarchy.act(env, j) for j in reversed(jobs)]
        return lambda: eps[::-1]

    return start


def test_the_curve_depends_on_the_seed_alone_not_on_who_acts_and_a_resumed_run_matches(tmp_path):
    cfg = HgConfig(low_config=FAST_DQN, segment_steps=30, episodes_per_round=3)
    a = HgDaggerQ(Corridor, seed=2, config=cfg).run(1500)
    b_run = HgDaggerQ(Corridor, seed=2, config=cfg)
    b_run.actors = _reversed_actors(b_run)
    b = b_run.run(1500)
    assert a.steps == b.steps and a.returns == b.returns and a.labels == b.labels
    ckpt = tmp_path / "hg.pkl"
    HgDaggerQ(Corridor, seed=2, config=cfg).run(700, checkpoint=ckpt, checkpoint_every=300)  # "killed" after 700 samples
    resumed = HgDaggerQ(Corridor, seed=2, config=cfg).run(1500, checkpoint=ckpt, checkpoint_every=300)
    assert resumed.steps == a.steps and resumed.returns == a.returns and resumed.labels == a.labels
    assert len(a.steps) > 20 and a.labels[-1] > 0
    other = HgDaggerQ(Corridor, seed=3, config=cfg).run(1500)
    assert other.returns != a.returns


def test_flat_dagger_counts_a_label_for_every_visited_state():
    res = hierarchy.flat_dagger(Corridor, expert, seed=0, iterations=10, eval_episodes=5)
    assert res["labels"][0] == 9  # the expert's episode: 5 steps right, 4 back
    assert np.all(np.diff(res["labels"]) > 0) and res["success_rate"][-1] >= 0.9


def test_bad_configs_raise_one_clear_error():
    with pytest.raises(ValueError, match="low"):
        HgDaggerQ(Corridor, seed=0, config=HgConfig(low="ppo"))
    with pytest.raises(ValueError, match="kappa"):
        HgConfig(kappa=float("nan")).validate()
    with pytest.raises(ValueError, match="total_samples"):
        HgDaggerQ(Corridor, seed=0, config=HgConfig(low_config=FAST_DQN)).run(0)


def test_exploration_holds_random_actions_and_mu_0_is_plain_epsilon_greedy():
    policy = rl.policy_from_weights(*_spec_and_weights())
    held = hierarchy.Explorer(np.random.default_rng(0), mu=2.0, max_repeat=30)
    acts = [held(policy, np.zeros(8, np.float32), 1.0) for _ in range(2000)]
    runs = np.diff(np.flatnonzero(np.diff(acts) != 0))
    plain = hierarchy.Explorer(np.random.default_rng(0), mu=0.0, max_repeat=1)
    flat = [plain(policy, np.zeros(8, np.float32), 1.0) for _ in range(2000)]
    flat_runs = np.diff(np.flatnonzero(np.diff(flat) != 0))
    assert runs.mean() > 1.5 * flat_runs.mean() and runs.max() <= 30 * 3  # held for a while (repeats may chain)
    assert abs(flat_runs.mean() - 1.5) < 0.2  # one draw a step, 3 actions: runs of 1 / (1 - 1/3) on average
    greedy = [held(policy, np.zeros(8, np.float32), 0.0) for _ in range(50)][40:]
    assert len(set(greedy)) == 1 and greedy[0] == policy(np.zeros(8, np.float32))


def _spec_and_weights():
    agent = rl.make_agent("dqn", Corridor().observation_space, 3, seed=0, config=FAST_DQN)
    return agent.policy_spec(), agent.weights()


def test_the_flat_baseline_learns_from_the_task_reward_and_asks_for_no_labels():
    hg = HgDaggerQ(lambda: hierarchy.FlatTask(Corridor()), seed=0,
                   config=HgConfig(low_config=FAST_DQN, flat=True, segment_steps=10_000))
    curve = hg.run(1000)
    assert hg.labels == 0 and not hg.d_hi_y and len(hg.agents) == 1
    assert all(len(s) == 2 for s in curve.subgoals)  # the wrapped task's own subgoals are kept
    ep = hierarchy.act(hg.env, hg.jobs(0)[0])
    assert len(ep.segments) == 1 and ep.segments[0].steps == ep.steps  # the whole episode is one segment
    np.testing.assert_array_equal(ep.segments[0].rewards[-1:], [float(ep.success) - float(not ep.success)])
