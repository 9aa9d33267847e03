"""The shared GP-LVM on synthetic two-view data: shared and private factors, gradients, back-constraint, dynamics."""

import numpy as np
import pytest
import torch

from services.estimator.model import SharedGPLVM, SharedGPLVMConfig

torch.set_num_threads(1)
T = 50
"""frames per synthetic sequence (two sequences)"""


def two_views(seed=0, noise=0.05):
    """Y (40-D) varies with a shared factor s and a private py; Z (6-D) with s and a private pz."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, T)
    s = np.concatenate([np.sin(2 * np.pi * u), np.sin(2 * np.pi * u + 0.5)])
    py = np.concatenate([np.cos(3 * np.pi * u), np.cos(5 * np.pi * u)])
    pz = np.concatenate([np.linspace(-1, 1, T), np.linspace(1, -1, T)])
    Y = np.tanh(np.stack([s, py], 1) @ rng.normal(size=(2, 40))) + noise * rng.normal(size=(2 * T, 40))
    Z = np.tanh(np.stack([s, pz], 1) @ rng.normal(size=(2, 6))) + noise * rng.normal(size=(2 * T, 6))
    return Y, Z, {"s": s, "py": py, "pz": pz}


def _corr(a, b):
    return abs(np.corrcoef(a, b)[0, 1])


def _cfg(**kw):
    base = dict(shared_dim=1, private_y_dim=1, private_z_dim=1, back_constraint=False, dynamics=False, iterations=150)
    return SharedGPLVMConfig(**{**base, **kw})


def test_shared_and_private_factors_are_recovered_in_their_own_dimensions():
    Y, Z, f = two_views()
    m = SharedGPLVM(Y, Z, _cfg(), sequences=(T, T)).fit()
    X = m.X.detach().numpy()
    assert m.history[-1] > m.history[0] + 100  # the fit moved far from its PCA start
    assert _corr(X[:, 0], f["s"]) > 0.95, "X_S is the shared factor"
    assert _corr(X[:, 1], f["py"]) > 0.9, "X_Y is Y's private factor"
    assert _corr(X[:, 2], f["pz"]) > 0.9, "X_Z is Z's private factor"
    assert _corr(X[:, 0], f["pz"]) < 0.2  # the shared dimension does not carry Z's private factor
    # the pose is reproduced from the latent points it was fitted to, with a small predictive variance
    mean, var = m.predict_z(X)
    assert np.sqrt(((mean - Z) ** 2).mean()) < 0.15 * Z.std() + 0.05 and (var > 0).all()


def test_gradients_match_central_finite_differences():
    Y, Z, _ = two_views(seed=1)
    m = SharedGPLVM(Y[::5], Z[::5], _cfg(back_constraint=True, dynamics=True), sequences=(10, 10))
    ll = m.log_likelihood()
    params = [p for p in m.parameters()]
    grads = torch.autograd.grad(ll, params)
    rng = np.random.default_rng(0)
    eps = 1e-6
    for p, g in zip(params, grads):
        flat = p.data.view(-1)
        for idx in rng.choice(flat.numel(), size=min(3, flat.numel()), replace=False):
            old = float(flat[idx])
            with torch.no_grad():
                flat[idx] = old + eps
                up = float(m.log_likelihood())
                flat[idx] = old - eps
                down = float(m.log_likelihood())
                flat[idx] = old
            fd = (up - down) / (2 * eps)
            assert abs(fd - float(g.view(-1)[idx])) <= 1e-4 * max(1.0, abs(fd)), (p.shape, idx, fd, float(g.view(-1)[idx]))


def test_back_constraint_gives_equal_poses_equal_latent_points():
    Y, Z, _ = two_views(seed=2)
    Z[7] = Z[60]  # two frames, one pose, different depth features
    free = SharedGPLVM(Y, Z, _cfg(iterations=60), sequences=(T, T)).fit()
    bc = SharedGPLVM(Y, Z, _cfg(iterations=60, back_constraint=True), sequences=(T, T)).fit()
    Xf, Xb = free.X.detach().numpy(), bc.X.detach().numpy()
    spread = Xb.std()
    assert np.linalg.norm(Xb[7] - Xb[60]) < 1e-9 * max(1.0, spread)  # X = K_bc(Z, Z) A: a function of the pose
    assert np.linalg.norm(Xf[7] - Xf[60]) > 0.05 * Xf.std()  # free points follow the features too
    assert bc.history[-1] > bc.history[0]


def test_dynamics_make_the_latent_trajectory_smoother():
    Y, Z, _ = two_views(seed=3, noise=0.25)
    plain = SharedGPLVM(Y, Z, _cfg(), sequences=(T, T)).fit()
    dyn = SharedGPLVM(Y, Z, _cfg(dynamics=True), sequences=(T, T)).fit()

    def roughness(m):
        X = m.X.detach().numpy()
        steps = np.concatenate([np.diff(X[:T], axis=0), np.diff(X[T:], axis=0)])
        return (steps ** 2).sum(axis=1).mean() / X.var(axis=0).sum()

    assert roughness(dyn) < 0.7 * roughness(plain), (roughness(dyn), roughness(plain))


def test_bad_data_and_configs_are_refused_with_the_reason():
    Y, Z, _ = two_views()
    with pytest.raises(ValueError, match="same N"):
        SharedGPLVM(Y[:-1], Z)
    Y[3, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        SharedGPLVM(Y, Z)
    with pytest.raises(ValueError, match="sequences"):
        SharedGPLVM(Z, Z, sequences=(T, T + 1))
    with pytest.raises(ValueError, match="at least one latent dimension"):
        SharedGPLVMConfig(shared_dim=0, private_y_dim=0).validate()


def test_pose_from_new_features_exhaustive_bounds_map():
    Y, Z, _ = two_views(seed=0)
    m = SharedGPLVM(Y, Z, _cfg(back_constraint=True, dynamics=True), sequences=(T, T)).fit()
    noisy = Y + 0.05 * np.random.default_rng(5).normal(size=Y.shape)  # the same frames, seen again
    err_map, err_exh = [], []
    for i in range(0, 2 * T, 7):
        x = m.infer_shared(noisy[i])
        z_map, v_map = m.map_pose(x)
        z_exh, _ = m.exhaustive_pose(x, Z[i])
        assert v_map > 0
        err_map.append(np.sqrt(((z_map - Z[i]) ** 2).mean()))
        err_exh.append(np.sqrt(((z_exh - Z[i]) ** 2).mean()))
    # the shared part is found from the features alone: the best X_Z then gives the pose closely
    assert np.mean(err_exh) < 0.25 * Z.std(), np.mean(err_exh)
    assert np.mean(err_exh) <= np.mean(err_map)  # exhaustive search is the lower bound of MAP's error


def test_temporal_tracking_without_ground_truth_beats_map():
    Y, Z, _ = two_views(seed=0)
    m = SharedGPLVM(Y, Z, _cfg(back_constraint=True, dynamics=True), sequences=(T, T)).fit()
    noisy = Y + 0.05 * np.random.default_rng(5).normal(size=Y.shape)
    seq = slice(T, 2 * T)
    poses, var, path = m.track(noisy[seq])
    assert poses.shape == Z[seq].shape and path.shape == (T, 3) and (var > 0).all()
    assert np.abs(np.diff(path, axis=0)).mean() < 0.5 * np.abs(np.diff(m.X.detach().numpy()[T:], axis=0)).mean() + 0.05
    err_t = np.sqrt(((poses - Z[seq]) ** 2).mean(axis=1)).mean()
    err_map = np.mean([np.sqrt(((m.map_pose(m.infer_shared(noisy[i]))[0] - Z[i]) ** 2).mean()) for i in range(T, 2 * T, 5)])
    err_exh = np.mean([np.sqrt(((m.exhaustive_pose(m.infer_shared(noisy[i]), Z[i])[0] - Z[i]) ** 2).mean())
                       for i in range(T, 2 * T, 5)])
    assert err_t < 0.5 * err_map, (err_t, err_map)  # the dynamics carry X_Z, which the features cannot tell
    assert err_t < 3.0 * err_exh, (err_t, err_exh)
    with pytest.raises(ValueError, match="without dynamics"):
        SharedGPLVM(Y, Z, _cfg(iterations=10)).fit().predict_next(path[0])


def test_a_model_file_round_trips_and_refuses_other_features(tmp_path):
    from services.estimator.model import ModelFile

    Y, Z, _ = two_views(seed=4)
    m = SharedGPLVM(Y, Z, _cfg(back_constraint=True, dynamics=True, iterations=30), sequences=(T, T)).fit()
    path = tmp_path / "model.pt"
    ModelFile(m, "esf", "topology", {"train_rmse": 0.1}).save(path)
    back = ModelFile.load(path)
    assert back.kind == "esf" and back.pose == "topology" and back.metrics == {"train_rmse": 0.1}
    x = m.X.detach().numpy()[:5]
    assert np.allclose(back.model.predict_z(x)[0], m.predict_z(x)[0]) and back.feature_length == Y.shape[1]
    back.check_features("esf", Y.shape[1])
    with pytest.raises(ValueError, match="reads esf features of length 40, got vfh of length 308"):
        back.check_features("vfh", 308)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a model file"):
        ModelFile.load(tmp_path / "junk.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a valet.shared_gplvm/1 model file"):
        ModelFile.load(tmp_path / "other.pt")


def test_inference_objective_gradient_matches_finite_differences_and_predictions_match_the_gp():
    Y, Z, _ = two_views(seed=6)
    m = SharedGPLVM(Y, Z, _cfg(back_constraint=True, dynamics=True, iterations=30), sequences=(T, T)).fit()
    post = m.posterior()
    frame = post.frame(Y[11] + 0.1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = post.y.X[rng.integers(len(Y))] + 0.3 * rng.normal(size=post.sy)
        value, grad = frame.nll(x)
        eps = 1e-6
        fd = np.array([(frame.nll(x + eps * e)[0] - frame.nll(x - eps * e)[0]) / (2 * eps) for e in np.eye(len(x))])
        assert np.allclose(grad, fd, rtol=1e-5, atol=1e-6 * max(1.0, abs(value))), (grad, fd)
    # the numpy posterior is the GP's: mean K*(K + s2 I)^-1 Z and variance, written out in torch here
    with torch.no_grad():
        _, xz = m.split(m.X)
        p = m.z_kernel
        K = m._view_kernel(p, xz) + (torch.exp(p["log_noise"]) + m.JITTER) * torch.eye(len(xz), dtype=xz.dtype)
        xnew = xz[:4] + 0.2
        Ks = m._view_kernel(p, xnew, xz)
        mean = Ks @ torch.linalg.solve(K, m.Z)
        var = torch.exp(p["log_variance"]) - (Ks * torch.linalg.solve(K, Ks.T).T).sum(1) + torch.exp(p["log_noise"])
    x_full = np.hstack([xnew[:, :1].numpy(), np.zeros((4, 1)), xnew[:, 1:].numpy()])
    got_mean, got_var = m.predict_z(x_full)
    assert np.allclose(got_mean, mean.numpy() * m.z_scale + m.z_mean, atol=1e-8)
    assert np.allclose(got_var, var.numpy(), atol=1e-8)
    # the factored candidate search is the pose mapping at (x_S, X_Z_i) for every training X_Z_i
    x_sy = post.y.X[3] + 0.1
    cand = np.hstack([np.repeat(x_sy[None], len(Y), axis=0), m.candidates_x_z()])
    mean_c, var_c = post.z_at_candidates(x_sy)
    want_mean, want_var = m.predict_z(cand)
    assert np.allclose(mean_c * m.z_scale + m.z_mean, want_mean, atol=1e-8) and np.allclose(var_c, want_var, atol=1e-8)
