"""services.learner.dmp: imitation of a 14-D demonstration, spatial and temporal scaling, the integrator
against the closed-form solution, batched against single rollouts, parameter vectors, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.learner.dmp import DMP, DmpParams

T = 350
DT = 0.02
TAU = (T - 1) * DT


def make_demo(n_dims: int = 14, seed: int = 0) -> np.ndarray:
    """(T, n_dims): minimum-jerk moves from a to b, each with a wavy bump at rest at both ends."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, T)[:, None]
    a, b = rng.uniform(-1.0, 1.0, n_dims), rng.uniform(-1.0, 1.0, n_dims)
    c, phase = rng.uniform(-0.5, 0.5, n_dims), rng.uniform(0.0, 2 * np.pi, n_dims)
    min_jerk = 10 * u**3 - 15 * u**4 + 6 * u**5
    bump = 64 * (u * (1 - u)) ** 3 * np.sin(3 * np.pi * u + phase)  # zero velocity and acceleration at the ends
    return a + (b - a) * min_jerk + c * bump


@pytest.fixture(scope="module")
def demo() -> np.ndarray:
    return make_demo()


@pytest.fixture(scope="module")
def fitted(demo) -> tuple[DMP, DmpParams]:
    dmp = DMP()
    return dmp, dmp.fit(demo)


def rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(((a - b) ** 2).mean(axis=0))


# ------------------------------------------------------------------------------------------
# imitation
# ------------------------------------------------------------------------------------------


def test_fit_takes_start_goal_and_duration_from_the_demo(demo, fitted) -> None:
    dmp, params = fitted
    assert params.weights.shape == (14, 50) and params.n_dims == 14 and params.n_basis == 50
    np.testing.assert_array_equal(params.x0, demo[0])
    np.testing.assert_array_equal(params.goal, demo[-1])
    assert params.tau == pytest.approx(TAU)
    assert not params.weights.flags.writeable


@pytest.mark.parametrize("substeps", [1, 4])
def test_rollout_reproduces_the_demo_and_ends_at_rest_on_its_goal(demo, fitted, substeps) -> None:
    _, params = fitted
    out = DMP(substeps=substeps).rollout(params)
    span = np.ptp(demo, axis=0)
    assert out.shape == demo.shape
    np.testing.assert_array_equal(out[0], demo[0])
    assert (rms(out, demo) < 0.01 * span).all()
    assert (np.abs(out[-1] - demo[-1]) < 1e-3 * span).all()
    end_velocity = (out[-1] - out[-2]) / DT
    typical_velocity = span / TAU
    assert (np.abs(end_velocity) < 1e-2 * typical_velocity).all()


def test_rollout_past_the_duration_settles_on_the_goal(demo, fitted) -> None:
    dmp, params = fitted
    out = dmp.rollout(params, 3 * T)
    span = np.ptp(demo, axis=0)
    # The fit's residual forcing at tau (about 0.4% of K * range) fades with s: a drift of ~0.15% of the range.
    assert (np.abs(out[T:] - params.goal) < 5e-3 * span).all()
    assert (np.abs(out[-1] - params.goal) < 1e-5 * span).all()


def test_a_constant_dimension_gets_zero_weights_and_stays_put(demo) -> None:
    held = demo.copy()
    held[:, 3] = 0.25
    params = DMP().fit(held)
    np.testing.assert_array_equal(params.weights[3], 0.0)
    np.testing.assert_allclose(DMP().rollout(params)[:, 3], 0.25, atol=1e-15)


def test_a_dimension_that_returns_to_its_start_is_refused(demo) -> None:
    loop = demo.copy()
    loop[:, 5] = np.sin(np.linspace(0.0, np.pi, T))  # moves, ends where it started: g - x0 = 0
    with pytest.raises(ValueError, match=r"^demo: dimensions \[5\]"):
        DMP().fit(loop)


# ------------------------------------------------------------------------------------------
# generalisation: goal (space) and tau (time)
# ------------------------------------------------------------------------------------------


def test_a_new_goal_scales_the_path_in_space(demo, fitted) -> None:
    dmp, params = fitted
    x0 = params.x0
    new_goal = x0 + (params.goal - x0) * np.linspace(0.5, 1.5, 14)
    moved = dmp.rollout(DmpParams(params.weights, x0, new_goal, params.tau))
    original = dmp.rollout(params)
    ratio = (new_goal - x0) / (params.goal - x0)
    span = np.ptp(moved, axis=0)
    # The system is linear in (g - x0): the same shape, stretched about x0 in each dimension.
    np.testing.assert_allclose(moved, x0 + ratio * (original - x0), rtol=0, atol=1e-9)
    assert (np.abs(moved[-1] - new_goal) < 1e-3 * span).all()


def test_tau_scales_the_path_in_time(demo, fitted) -> None:
    dmp, params = fitted
    original = dmp.rollout(params)
    span = np.ptp(demo, axis=0)
    slow = dmp.rollout(params, tau=2 * TAU)
    assert slow.shape == (2 * (T - 1) + 1, 14)
    assert (np.abs(slow[::2] - original) < 1e-3 * span).all()
    fast = dmp.rollout(params, tau=TAU / 2)  # round(174.5) + 1 = 175 samples, t = 0 .. 3.48 s
    assert fast.shape == (175, 14)
    assert (np.abs(fast - original[: 2 * 175 : 2]) < 1e-2 * span).all()


# ------------------------------------------------------------------------------------------
# the integrator
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tau", [TAU, 0.05])
def test_without_forcing_it_is_the_critically_damped_closed_form(tau) -> None:
    """Zero weights: x(t) = g + (x0 - g)(1 + w t) exp(-w t), w = sqrt(K) / tau. The step is exact, so it
    matches to rounding, also at tau = 0.05 s where w dt = 5 (Euler would diverge)."""
    dmp = DMP()
    x0, goal = np.array([0.3, -1.0, 2.0]), np.array([1.3, -1.5, 2.0])
    out = dmp.rollout_batch(np.zeros((1, 3, dmp.n_basis)), x0, goal, T, tau=tau)[0]
    omega = math.sqrt(dmp.K) / tau
    t = np.arange(T)[:, None] * DT
    np.testing.assert_allclose(out, goal + (x0 - goal) * (1 + omega * t) * np.exp(-omega * t), rtol=0, atol=1e-12)


def test_a_short_tau_stays_bounded_and_settles(fitted) -> None:
    dmp, params = fitted
    out = dmp.rollout(params, 100, tau=0.1)  # lambda dt = 2.5 per step: past explicit Euler's limit
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out[-1], params.goal, atol=1e-9)


def test_basis_centres_are_even_in_time_and_neighbours_cross_at_half_height() -> None:
    dmp = DMP()
    np.testing.assert_allclose(-np.log(dmp.centres) / dmp.alpha_s, np.linspace(0.0, 1.0, 50), atol=1e-15)
    c, h = dmp.centres, dmp.widths
    mid = (c[:-1] + c[1:]) / 2
    np.testing.assert_allclose(np.exp(-h[:-1] * (mid - c[:-1]) ** 2), 0.5)
    t = np.linspace(0.0, 3 * TAU, 500)
    phi = dmp.features(t, TAU)
    assert np.isfinite(phi).all()
    np.testing.assert_allclose(phi.sum(axis=1), np.exp(-dmp.alpha_s * t / TAU))  # normalised basis times s


# ------------------------------------------------------------------------------------------
# batches and parameter vectors
# ------------------------------------------------------------------------------------------


def test_batched_rollout_equals_single_rollouts(fitted) -> None:
    dmp, params = fitted
    rng = np.random.default_rng(1)
    theta = params.to_vector(goal=True)
    thetas = theta + rng.normal(0.0, 1.0, (50, theta.size)) * np.maximum(np.abs(theta), 0.1) * 0.2
    weights, goals = params.split_vectors(thetas, goal=True)
    assert weights.shape == (50, 14, 50) and goals.shape == (50, 14)
    batch = dmp.rollout_batch(weights, params.x0, goals, T, tau=params.tau)
    assert batch.shape == (50, T, 14)
    singles = np.stack([dmp.rollout(params.from_vector(row, goal=True)) for row in thetas])
    np.testing.assert_allclose(batch, singles, rtol=0, atol=1e-10)
    starts = np.broadcast_to(params.x0, (50, 14)) + 0.1
    np.testing.assert_allclose(
        dmp.rollout_batch(weights, starts, goals, T)[7],
        dmp.rollout(DmpParams(weights[7], starts[7], goals[7], params.tau)),
        rtol=0,
        atol=1e-10,
    )


def test_parameter_vectors_round_trip_dimension_major(fitted) -> None:
    _, params = fitted
    theta = params.to_vector()
    assert theta.shape == (14 * 50,) == (params.vector_size(),)
    np.testing.assert_array_equal(theta[50:100], params.weights[1])
    with_goal = params.to_vector(goal=True)
    assert with_goal.shape == (params.vector_size(goal=True),) == (14 * 51,)
    np.testing.assert_array_equal(with_goal[-14:], params.goal)
    back = params.from_vector(with_goal * 2, goal=True)
    np.testing.assert_array_equal(back.weights, params.weights * 2)
    np.testing.assert_array_equal(back.goal, params.goal * 2)
    np.testing.assert_array_equal(back.x0, params.x0)
    assert back.tau == params.tau
    kept = params.from_vector(theta + 1)
    np.testing.assert_array_equal(kept.goal, params.goal)
    weights, goal = params.split_vectors(theta[None])
    np.testing.assert_array_equal(weights[0], params.weights)
    assert goal is params.goal


# ------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------


def test_bad_config_is_refused_naming_the_field() -> None:
    for kwargs, name in [
        ({"n_basis": 0}, "n_basis"),
        ({"n_basis": 2.5}, "n_basis"),
        ({"substeps": 0}, "substeps"),
        ({"dt": float("nan")}, "dt"),
        ({"K": -1.0}, "K"),
        ({"D": 0.0}, "D"),
        ({"alpha_s": float("inf")}, "alpha_s"),
    ]:
        with pytest.raises(ValueError, match=rf"^{name}:"):
            DMP(**kwargs)


def test_bad_fit_input_is_refused_naming_the_argument(demo) -> None:
    with_nan = demo.copy()
    with_nan[10, 2] = np.nan
    for args, name in [
        ((with_nan,), "demo"),
        ((demo[:, 0],), "demo"),
        ((demo[:2],), "demo"),
        ((np.zeros((T, 0)),), "demo"),
        ((demo, 0.0), "dt"),
        ((demo, float("nan")), "dt"),
    ]:
        with pytest.raises(ValueError, match=rf"^{name}:"):
            DMP().fit(*args)


def test_bad_rollout_input_is_refused_naming_the_argument(fitted) -> None:
    dmp, params = fitted
    w = np.zeros((3, 14, 50))
    x0, goal = params.x0, params.goal
    bad_weights = w.copy()
    bad_weights[1, 2, 3] = np.inf
    for args, kwargs, name in [
        ((w[0], x0, goal, T), {}, "weights"),
        ((np.zeros((3, 14, 49)), x0, goal, T), {}, "weights"),
        ((bad_weights, x0, goal, T), {}, "weights"),
        ((w, x0[:13], goal, T), {}, "x0"),
        ((w, np.zeros((2, 14)), goal, T), {}, "x0"),
        ((w, x0, np.full(14, np.nan), T), {}, "goal"),
        ((w, x0, goal, 0), {}, "steps"),
        ((w, x0, goal, 10.0), {}, "steps"),
        ((w, x0, goal, T), {"tau": -1.0}, "tau"),
    ]:
        with pytest.raises(ValueError, match=rf"^{name}:"):
            dmp.rollout_batch(*args, **kwargs)
    with pytest.raises(ValueError, match=r"^params:"):
        DMP(n_basis=10).rollout(params)
    with pytest.raises(ValueError, match=r"^tau:"):
        dmp.rollout(params, tau=0.0)
    assert dmp.rollout_batch(w, x0, goal, 1).shape == (3, 1, 14)


def test_bad_parameters_are_refused_naming_the_argument(fitted) -> None:
    _, params = fitted
    for kwargs, name in [
        ({"weights": np.full((14, 50), np.nan)}, "weights"),
        ({"weights": np.zeros(50)}, "weights"),
        ({"x0": np.zeros(13)}, "x0"),
        ({"goal": np.zeros((14, 1))}, "goal"),
        ({"tau": 0.0}, "tau"),
    ]:
        fields = {"weights": params.weights, "x0": params.x0, "goal": params.goal, "tau": params.tau} | kwargs
        with pytest.raises(ValueError, match=rf"^{name}:"):
            DmpParams(**fields)
    with pytest.raises(ValueError, match=r"^theta:"):
        params.from_vector(np.zeros(params.vector_size() + 1))
    with pytest.raises(ValueError, match=r"^theta:"):
        params.from_vector(np.full(params.vector_size(goal=True), np.nan), goal=True)
    with pytest.raises(ValueError, match=r"^thetas:"):
        params.split_vectors(np.zeros((4, params.vector_size())), goal=True)
