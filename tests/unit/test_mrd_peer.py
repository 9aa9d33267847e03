"""benchmarks.mrd_peer: GPy's MRD fitted on two synthetic aligned views, poses predicted from held-out features."""

import numpy as np
import pytest

from benchmarks.mrd_peer import fit_mrd


def two_views(n: int, dy: int, dz: int, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Y (n, dy) a random nonlinear map of (shared s, private_y) plus noise, Z (n, dz) one of (s, private_z)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    shared = np.sin(2 * np.pi * t)
    private_y = np.cos(6 * np.pi * t + 0.3)
    private_z = 0.3 * np.cos(3 * np.pi * t) + 0.1 * rng.standard_normal(n)

    def view(a: np.ndarray, b: np.ndarray, d: int) -> np.ndarray:
        X = np.stack([a, b], axis=1)
        W, V = rng.standard_normal((2, d)), rng.standard_normal((2, d))
        return np.sin(X @ W + rng.uniform(0.0, 2 * np.pi, d)) + 0.5 * X @ V

    Y = view(shared, private_y, dy) + 0.05 * rng.standard_normal((n, dy))
    Z = view(shared, private_z, dz) + 0.02 * rng.standard_normal((n, dz))
    return Y, Z


@pytest.fixture(scope="module")
def fitted():
    Y, Z = two_views(132, 60, 6)
    test = np.arange(5, 132, 11)  # 12 frames between training frames, none at the ends
    train = np.setdiff1d(np.arange(132), test)
    # 100 iterations and 20 inducing inputs keep the fit near 2 s; each pose is one infer_newX (~0.2-0.5 s)
    peer = fit_mrd(Y[train], Z[train], shared_dim=2, private_y_dim=2, private_z_dim=2,
                   iterations=100, inducing=20, seed=0)
    return peer, Y[train], Z[train], Y[test], Z[test]


def test_mrd_peer_predicts_held_out_poses_better_than_the_mean_pose(fitted):
    peer, _, Z_train, Y_test, Z_test = fitted
    assert peer.fit_seconds > 0.0
    assert np.isfinite(peer.model.log_likelihood())
    poses = peer.predict_poses(Y_test)
    assert poses.shape == Z_test.shape
    rmse = np.sqrt(np.mean((poses - Z_test) ** 2))
    rmse_mean_pose = np.sqrt(np.mean((Z_train.mean(axis=0) - Z_test) ** 2))
    # measured: 0.21-0.29 of the mean pose's RMSE over 3 data and 2 fit seeds; 0.7 leaves room
    # without letting a fit that learnt nothing pass
    assert rmse < 0.7 * rmse_mean_pose, (rmse, rmse_mean_pose)


def test_relevance_is_one_inverse_lengthscale_per_latent_dim_and_view(fitted):
    peer = fitted[0]
    relevance = peer.relevance()
    assert set(relevance) == {"y", "z"}
    for w in relevance.values():
        assert w.shape == (6,) and np.all(np.isfinite(w)) and np.all(w > 0.0)


def test_predict_pose_refuses_a_wrong_shaped_frame(fitted):
    peer, Y_train = fitted[0], fitted[1]
    with pytest.raises(ValueError, match=r"y must have shape \(60,\).*got \(59,\)"):
        peer.predict_pose(Y_train[0, :59])
    with pytest.raises(ValueError, match=r"y must have shape \(60,\)"):
        peer.predict_pose(Y_train[:2])
    with pytest.raises(ValueError, match="finite"):
        peer.predict_pose(np.full(60, np.nan))


def test_fit_mrd_refuses_views_of_different_lengths():
    with pytest.raises(ValueError, match="same N"):
        fit_mrd(np.zeros((10, 3)), np.zeros((9, 2)))
