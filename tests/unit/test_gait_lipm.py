"""The 3D LIPM closed forms (Yu 2018, eq. 7-11; Kajita 2001) against numerical integration and their symmetries."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from services.gait import lipm, preview

TC = lipm.time_constant(0.21)


def test_closed_form_matches_integration_of_x_ddot():
    x0, v0, p = 0.02, -0.15, 0.005
    t = np.linspace(0.0, 0.5, 51)
    sol = solve_ivp(lambda _, s: [s[1], (s[0] - p) / TC ** 2], (0, 0.5), [x0, v0], t_eval=t, rtol=1e-11, atol=1e-13)
    x, v = lipm.lipm_state(x0, v0, t, TC, p)
    np.testing.assert_allclose(x, sol.y[0], atol=1e-8)
    np.testing.assert_allclose(v, sol.y[1], atol=1e-8)


def test_orbital_energy_is_conserved():
    t = np.linspace(0.0, 0.6, 200)
    x, v = lipm.lipm_state(-0.03, 0.25, t, TC, 0.01)
    e = lipm.orbital_energy(x, v, TC, 0.01)
    assert np.ptp(e) < 1e-12 * max(1.0, abs(e[0]))
    assert abs(e[0] - (0.5 * 0.25 ** 2 - 0.5 * (0.04 / TC) ** 2)) < 1e-15


def test_walk_primitive_is_symmetric():
    t_sup = 0.5
    (xb, yb), (vxb, vyb) = lipm.walk_primitive(0.025, -0.037, t_sup, TC)
    # started at (-x_bar, y_bar) with (vx_bar, -vy_bar), the primitive ends at (x_bar, y_bar) with (vx_bar, vy_bar)
    x, vx = lipm.lipm_state(-xb, vxb, t_sup, TC)
    y, vy = lipm.lipm_state(yb, -vyb, t_sup, TC)
    np.testing.assert_allclose([x, vx, y, vy], [xb, vxb, yb, vyb], atol=1e-12)


def test_modified_placement_minimises_the_weighted_error():
    args = (0.01, 0.2, 0.08, 0.3, 0.5, TC)
    best = lipm.modified_placement(*args, a=10.0, b=1.0)

    def cost(p):
        x, v = lipm.lipm_state(args[0], args[1], args[4], TC, p)
        return 10.0 * (args[2] - x) ** 2 + (args[3] - v) ** 2

    assert cost(best) < cost(best + 1e-4) and cost(best) < cost(best - 1e-4)


def test_footsteps_alternate_and_close():
    fs = lipm.footsteps([0.05, 0.05, 0.0], 0.074)
    np.testing.assert_allclose(fs[:, 1], [-0.037, 0.037, -0.037, 0.037, -0.037])
    np.testing.assert_allclose(fs[:, 0], [0.0, 0.0, 0.05, 0.10, 0.10])
    turned = lipm.footsteps([0.05] * 4 + [0.0], 0.074, turn=0.1)
    np.testing.assert_allclose(turned[-2:, 2], [0.4, 0.4])  # the closing step keeps the heading
    np.testing.assert_allclose(np.linalg.norm(turned[-1, :2] - turned[-2, :2]), 0.074)


def test_cart_table_zmp_of_lipm_motion_is_the_support_point():
    t = np.linspace(0, 0.4, 30)
    x, _ = lipm.lipm_state(0.01, 0.1, t, TC, 0.02)
    acc = (x - 0.02) / TC ** 2
    np.testing.assert_allclose(lipm.cart_table_zmp(x, acc, 0.21), 0.02, atol=1e-12)


def test_preview_matches_a_plain_loop():
    dt, zc, n = 0.005, 0.21, 120
    t = np.arange(400) * dt
    ref = np.stack([np.where(t > 0.5, 0.03, 0.0), np.where(t > 1.0, -0.02, 0.0)], 1)
    x, zmp = preview.track(ref, dt=dt, com_height=zc, preview_s=n * dt)
    g = preview.gains(dt, zc, preview.Q_WEIGHT, preview.R_WEIGHT, n)
    a, b, c = preview.cart_table(dt, zc)
    pad = np.concatenate([ref, np.repeat(ref[-1:], n, 0)])
    s = np.zeros((3, 2))
    for k in range(t.size):  # Kajita 2003: u_k = -K x_k + sum_j f_j p_ref[k + j]
        np.testing.assert_allclose(s, x[k], atol=1e-10)
        s = a @ s + np.outer(b, -g.k @ s + g.f @ pad[k + 1:k + 1 + n])
    np.testing.assert_allclose(zmp, x[:, 0] - zc / 9.81 * x[:, 2], atol=1e-15)


def test_time_constant_rejects_bad_height():
    with pytest.raises(ValueError, match="com_height"):
        lipm.time_constant(-0.2)


def test_footsteps_are_cached_but_returned_fresh():
    a = lipm.footsteps([0.05] * 5 + [0.0], 0.074, turn=0.1)
    a[:] = 0.0  # the caller's copy: the cache must not see it
    b = lipm.footsteps(np.array([0.05] * 5 + [0.0]), 0.074, turn=0.1)
    np.testing.assert_array_equal(b, lipm._footsteps(np.array([0.05] * 5 + [0.0]), 0.074, 0.1))
    assert b[-1, 0] > 0.2 and b.flags.writeable


@pytest.mark.parametrize("dt, n, samples", [(0.005, 240, 400), (0.005, 80, 1581), (0.001, 1200, 3000)])
def test_track_matches_the_direct_correlation(dt, n, samples):
    """The FFT correlation gives the states of np.correlate + lfilter (the direct form) to within 1e-9."""
    import scipy.signal

    rng = np.random.default_rng(3)
    t = np.arange(samples) * dt
    ref = np.stack([0.02 * np.sin(3 * t) + 0.01 * rng.standard_normal(samples), np.where(t > 0.3, -0.03, 0.01)], 1)
    x, _ = preview.track(ref, dt=dt, com_height=0.21, preview_s=n * dt)
    g = preview.gains(dt, 0.21, preview.Q_WEIGHT, preview.R_WEIGHT, n)
    d = ref - ref[0]
    pad = np.concatenate([d, np.repeat(d[-1:], n, 0)])
    w = np.stack([np.correlate(pad[1:, a], g.f, "valid")[:samples] for a in range(2)], 1)
    direct = np.stack([scipy.signal.lfilter(g.num[i], g.den, w, axis=0) for i in range(3)], 1)
    direct[:, 0] += ref[0]
    np.testing.assert_allclose(x, direct, rtol=0, atol=1e-9)


def test_shift_state_free_response_matches_matrix_powers():
    dt, zc, n = 0.005, 0.21, 240
    g = preview.gains(dt, zc, preview.Q_WEIGHT, preview.R_WEIGHT, n)
    x0 = np.array([[0.01, -0.02], [0.1, 0.05], [0.3, -0.2]])
    cached = preview._free(g, x0, 37, (dt, zc, preview.Q_WEIGHT, preview.R_WEIGHT, n))
    s, loop = x0.copy(), []
    for _ in range(37):
        loop.append(s)
        s = g.a_cl @ s
    np.testing.assert_allclose(cached, np.array(loop), atol=1e-12)
    np.testing.assert_array_equal(cached, preview._free(g, x0, 37))


def test_profiles_vectorised_equal_their_scalar_form():
    from services.gait import swing

    s = np.linspace(-0.2, 1.2, 57)
    h, z = swing.polynomial_profile(s)
    hs = np.array([float(swing.polynomial_profile(v)[0]) for v in s])
    zs = np.array([float(swing.polynomial_profile(v)[1]) for v in s])
    np.testing.assert_array_equal(h, hs)
    np.testing.assert_allclose(z, zs, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(preview.smoothstep(s), [float(preview.smoothstep(v)) for v in s])
    np.testing.assert_array_equal(h, preview.smoothstep(s))


def test_swing_ankle_broadcasts_one_start_and_end():
    from services.gait import swing

    s = np.linspace(0.0, 1.0, 11)
    start, end = np.array([0.0, 0.037, 3.0]), np.array([0.1, 0.037, -3.0])
    pos, yaw = swing.swing_ankle(s, start, end, 0.03)
    pos_n, yaw_n = swing.swing_ankle(s, np.tile(start, (11, 1)), np.tile(end, (11, 1)), 0.03)
    np.testing.assert_array_equal(pos, pos_n)
    np.testing.assert_array_equal(yaw, yaw_n)
    assert pos.shape == (11, 3) and abs(pos[5, 2] - 0.03) < 1e-15
    assert abs(yaw[-1] - (3.0 + 2 * np.pi - 6.0)) < 1e-12  # the shorter way, through pi
