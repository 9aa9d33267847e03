"""Policy-search optimisers: CEM and CMA-ES solve a quadratic, finite differences match the analytic gradient,
checkpoint/resume is bit-identical, bad inputs raise ValueError naming the field."""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np
import pytest

from services.learner.optimizers import CEM, CMAES, FiniteDifference, Optimizer

DIM = 10
X_STAR = np.linspace(-4.0, 5.0, DIM)
"""the optimum of the quadratic, |x* - 0| ~ 9.7: far from the start at 0 in units of the step sizes below"""


def _quadratic(x: np.ndarray) -> np.ndarray:
    """(N, DIM) -> (N,) reward -|x - x*|^2, maximal (0) at X_STAR"""
    return -np.sum((np.atleast_2d(x) - X_STAR) ** 2, axis=1)


A = np.linspace(0.5, 2.0, DIM)
B = np.linspace(-1.0, 1.0, DIM)


def _smooth(x: np.ndarray) -> np.ndarray:
    """(N, DIM) -> (N,) a smooth non-quadratic reward: -sum(a x^2) + sin(b.x) + exp(-|x|^2 / 10)"""
    x = np.atleast_2d(x)
    return -np.sum(A * x**2, axis=1) + np.sin(x @ B) + np.exp(-np.sum(x**2, axis=1) / 10)


def _smooth_grad(x: np.ndarray) -> np.ndarray:
    return -2 * A * x + np.cos(x @ B) * B - x / 5 * np.exp(-np.sum(x**2) / 10)


def _run(opt: Optimizer, reward: Callable[[np.ndarray], np.ndarray], iterations: int) -> list[np.ndarray]:
    asked = []
    for _ in range(iterations):
        c = opt.ask()
        asked.append(c)
        opt.tell(c, reward(c))
    return asked


def test_cem_solves_a_far_quadratic() -> None:
    # plain CEM (smoothing 1, no floor) collapses ~1 away on this problem; the floor and smoothing carry it there
    opt = CEM(DIM, np.zeros(DIM), 5.0, population=50, elites=5, seed=0, min_std=0.01, smoothing=0.7,
              max_iterations=150)
    while not opt.done:
        c = opt.ask()
        opt.tell(c, _quadratic(c))
    assert opt.iteration == 150
    assert np.linalg.norm(opt.mean - X_STAR) < 0.05
    assert opt.best is not None and opt.best.reward > -0.01
    assert np.all(opt.std >= 0.01)


def test_cmaes_solves_a_far_quadratic_and_leaves_numpy_global_generator_alone() -> None:
    before = np.random.get_state()[1].copy()
    opt = CMAES(np.zeros(DIM), 3.0, seed=0, max_iterations=300)
    while not opt.done and np.linalg.norm(opt.mean - X_STAR) > 1e-3:
        c = opt.ask()
        opt.tell(c, _quadratic(c))
    assert np.linalg.norm(opt.mean - X_STAR) <= 1e-3
    assert opt.iteration < 300
    assert opt.population == 10  # cma's default 4 + 3 ln(10)
    assert np.array_equal(np.random.get_state()[1], before)


def test_central_difference_matches_the_analytic_gradient_and_steps_along_it() -> None:
    theta0 = np.linspace(-1.0, 1.5, DIM)
    opt = FiniteDifference(theta0, delta=1e-4, learning_rate=0.1)
    c = opt.ask()
    assert c.shape == (2 * DIM, DIM) == (opt.population, opt.dim)
    np.testing.assert_array_equal(c[:DIM] - theta0, -(c[DIM:] - theta0))  # the pairs theta +- delta e_i
    opt.tell(c, _smooth(c))
    g = _smooth_grad(theta0)
    assert np.linalg.norm(opt.gradient - g) / np.linalg.norm(g) < 1e-6
    np.testing.assert_allclose(opt.mean, theta0 + 0.1 * opt.gradient, rtol=0, atol=1e-15)


def test_random_perturbations_match_the_gradient_with_enough_pairs() -> None:
    theta0 = np.linspace(-1.0, 1.5, DIM)
    opt = FiniteDifference(theta0, delta=1e-4, learning_rate=0.1, method="random", rollouts=4 * DIM, seed=3)
    c = opt.ask()
    opt.tell(c, _smooth(c))
    g = _smooth_grad(theta0)
    assert np.linalg.norm(opt.gradient - g) / np.linalg.norm(g) < 1e-5


def test_random_perturbations_with_few_pairs_match_the_directional_derivatives() -> None:
    theta0 = np.linspace(-1.0, 1.5, DIM)
    opt = FiniteDifference(theta0, delta=1e-4, learning_rate=0.1, method="random", rollouts=6, seed=1)
    c = opt.ask()
    assert c.shape == (6, DIM)
    d = (c[:3] - c[3:]) / 2
    opt.tell(c, _smooth(c))
    g = _smooth_grad(theta0)
    np.testing.assert_allclose(d @ opt.gradient, d @ g, rtol=1e-5)  # the minimum-norm fit of 3 pairs
    assert opt.gradient @ g > 0  # an ascent direction


def test_normalised_step_has_the_learning_rate_as_length() -> None:
    theta0 = np.ones(DIM)
    opt = FiniteDifference(theta0, delta=1e-3, learning_rate=0.05, normalize=True)
    _run(opt, _smooth, 1)
    assert np.linalg.norm(opt.mean - theta0) == pytest.approx(0.05, rel=1e-12)


def test_finite_difference_ascends_the_quadratic() -> None:
    opt = FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.25, max_iterations=30)
    _run(opt, _quadratic, 30)
    assert opt.done
    assert np.linalg.norm(opt.mean - X_STAR) < 1e-6  # step 0.25 on -|x - x*|^2 halves the error each time


FACTORIES: dict[str, Callable[[], Optimizer]] = {
    "cem": lambda: CEM(DIM, np.zeros(DIM), 2.0, seed=7, min_std=1e-3, smoothing=0.8),
    "fd_central": lambda: FiniteDifference(np.zeros(DIM), delta=0.05, learning_rate=0.1),
    "fd_random": lambda: FiniteDifference(np.zeros(DIM), delta=0.05, learning_rate=0.1, method="random",
                                          rollouts=8, seed=7, normalize=True),
    "cmaes": lambda: CMAES(np.zeros(DIM), 2.0, seed=7),
}


@pytest.mark.parametrize("name", list(FACTORIES))
def test_resume_from_a_checkpoint_is_bit_identical(name: str) -> None:
    straight = FACTORIES[name]()
    asked_straight = _run(straight, _quadratic, 6)

    first = FACTORIES[name]()
    asked = _run(first, _quadratic, 3)
    state = pickle.loads(pickle.dumps(first.state_dict()))  # as the learner would write it to disk
    resumed = FACTORIES[name]()
    resumed.load_state_dict(state)
    assert resumed.iteration == 3
    asked += _run(resumed, _quadratic, 3)

    for a, b in zip(asked, asked_straight, strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(resumed.mean, straight.mean)
    assert resumed.best.reward == straight.best.reward and np.array_equal(resumed.best.params, straight.best.params)
    assert np.array_equal(resumed.ask(), straight.ask())  # the generators agree too


@pytest.mark.parametrize("name", list(FACTORIES))
def test_a_checkpoint_between_ask_and_tell_takes_the_pending_tell(name: str) -> None:
    straight = FACTORIES[name]()
    _run(straight, _quadratic, 2)
    first = FACTORIES[name]()
    _run(first, _quadratic, 1)
    c = first.ask()
    resumed = FACTORIES[name]()
    resumed.load_state_dict(pickle.loads(pickle.dumps(first.state_dict())))
    resumed.tell(c, _quadratic(c))
    assert np.array_equal(resumed.mean, straight.mean)
    assert np.array_equal(resumed.ask(), straight.ask())


def test_state_dict_is_a_copy() -> None:
    opt = FACTORIES["cem"]()
    _run(opt, _quadratic, 1)
    state = opt.state_dict()
    saved = state["mean"].copy()
    _run(opt, _quadratic, 1)
    assert np.array_equal(state["mean"], saved)


@pytest.mark.parametrize(
    "make,field",
    [
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, population=50, elites=60), "elites"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, elites=0), "elites"),
        (lambda: CEM(DIM, np.zeros(DIM - 1), 1.0), "mean0"),
        (lambda: CEM(DIM, np.full(DIM, np.nan), 1.0), "mean0"),
        (lambda: CEM(DIM, np.zeros(DIM), -1.0), "std0"),
        (lambda: CEM(DIM, np.zeros(DIM), np.ones(3)), "std0"),
        (lambda: CEM(0, np.zeros(0), 1.0), "dim"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, population=1, elites=1), "population"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, smoothing=0.0), "smoothing"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, min_std=-1.0), "min_std"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, seed=-1), "seed"),
        (lambda: CEM(DIM, np.zeros(DIM), 1.0, max_iterations=-1), "max_iterations"),
        (lambda: FiniteDifference(np.zeros((2, 2)), delta=0.1, learning_rate=0.1), "theta0"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.0, learning_rate=0.1), "delta"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.0), "learning_rate"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.1, method="newton"), "method"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.1, method="random"), "rollouts"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.1, method="random", rollouts=7),
         "rollouts"),
        (lambda: FiniteDifference(np.zeros(DIM), delta=0.1, learning_rate=0.1, rollouts=4), "rollouts"),
        (lambda: CMAES(np.zeros((2, 2)), 1.0), "mean0"),
        (lambda: CMAES(np.zeros(DIM), 0.0), "std0"),
        (lambda: CMAES(np.zeros(DIM), 1.0, population=1), "population"),
        (lambda: CMAES(np.zeros(DIM), 1.0, options={"popsize": 4}), "options"),
    ],
)
def test_bad_constructor_arguments_name_the_field(make: Callable[[], Optimizer], field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}:"):
        make()


@pytest.mark.parametrize("name", list(FACTORIES))
def test_bad_tells_name_the_field_and_leave_the_optimiser_unchanged(name: str) -> None:
    opt = FACTORIES[name]()
    with pytest.raises(ValueError, match=r"^candidates: tell\(\) without"):
        opt.tell(np.zeros((opt.population, DIM)), np.zeros(opt.population))
    c = opt.ask()
    r = _quadratic(c)
    before = opt.state_dict()
    bad = [
        (c[:-1], r, "candidates"),
        (c[:, :-1], r, "candidates"),
        (np.where(np.arange(DIM) == 0, np.inf, c), r, "candidates"),
        (c, r[:-1], "rewards"),
        (c, np.where(np.arange(len(r)) == 2, np.nan, r), "rewards"),  # one worker's NaN refuses the tell
        (c, np.where(np.arange(len(r)) == 0, -np.inf, r), "rewards"),
        (c, ["x"] * len(r), "rewards"),
    ]
    for cand, rew, field in bad:
        with pytest.raises(ValueError, match=rf"^{field}:"):
            opt.tell(cand, rew)
    after = opt.state_dict()
    assert after["iteration"] == before["iteration"] == 0 and after["best"] is None
    opt.tell(c, r)  # the optimiser is still usable
    assert opt.iteration == 1


def test_nan_reward_message_says_which_rollout_and_what_to_do() -> None:
    opt = FACTORIES["cem"]()
    c = opt.ask()
    r = _quadratic(c)
    r[3] = np.nan
    with pytest.raises(ValueError, match=r"^rewards: nan at index 3 .*re-run"):
        opt.tell(c, r)


def test_finite_difference_refuses_candidates_of_another_ask() -> None:
    opt = FACTORIES["fd_random"]()
    stale = opt.ask()
    opt.ask()
    with pytest.raises(ValueError, match=r"^candidates: not the antithetic pairs"):
        opt.tell(stale, _quadratic(stale))
    fresh = FACTORIES["fd_central"]()
    c = fresh.ask()
    with pytest.raises(ValueError, match=r"^candidates: not the antithetic pairs"):
        fresh.tell(c[::-1], _quadratic(c[::-1]))
    fresh.tell(c.astype(np.float32), _quadratic(c))  # a float32 wire is close enough


def test_load_state_dict_refuses_another_optimiser_and_names_the_field() -> None:
    cem = FACTORIES["cem"]()
    _run(cem, _quadratic, 1)
    state = cem.state_dict()
    with pytest.raises(ValueError, match=r"^state\.kind:"):
        FACTORIES["fd_central"]().load_state_dict(state)
    with pytest.raises(ValueError, match=r"^state\.config\.elites:"):
        CEM(DIM, np.zeros(DIM), 2.0, elites=6, min_std=1e-3, smoothing=0.8).load_state_dict(state)
    with pytest.raises(ValueError, match=r"^state\.dim:"):
        CEM(DIM + 1, np.zeros(DIM + 1), 2.0, min_std=1e-3, smoothing=0.8).load_state_dict(state)
    with pytest.raises(ValueError, match=r"^state\.rng:"):
        FACTORIES["cem"]().load_state_dict({**state, "rng": {"bit_generator": "MT19937"}})
    with pytest.raises(ValueError, match=r"^state\.mean:"):
        FACTORIES["cem"]().load_state_dict({**state, "mean": np.zeros(3)})
    fresh = FACTORIES["cem"]()
    with pytest.raises(ValueError, match=r"^state\.std:"):
        fresh.load_state_dict({**state, "std": -np.ones(DIM)})
    assert fresh.iteration == 0  # unchanged


def test_done_by_target() -> None:
    opt = CEM(DIM, X_STAR, 0.1, seed=0, target=-1.0)
    assert not opt.done
    _run(opt, _quadratic, 1)
    assert opt.done and opt.best.iteration == 0


def test_cem_with_one_elite_and_no_floor_collapses_and_still_checkpoints() -> None:
    opt = CEM(DIM, np.zeros(DIM), 1.0, population=4, elites=1, seed=0)
    _run(opt, _quadratic, 1)
    assert np.all(opt.std == 0)
    resumed = CEM(DIM, np.zeros(DIM), 1.0, population=4, elites=1, seed=0)
    resumed.load_state_dict(opt.state_dict())
    assert np.array_equal(resumed.ask(), opt.ask())


def test_cmaes_refuses_an_unknown_option_by_name() -> None:
    with pytest.raises(ValueError, match=r"^options: bogus is not a valid option"):
        CMAES(np.zeros(DIM), 1.0, options={"bogus": 1})
    opt = CMAES(np.zeros(DIM), 1.0, options={"CMA_diagonal": True}, seed=1)
    _run(opt, _quadratic, 2)
    assert opt.iteration == 2
