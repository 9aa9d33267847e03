"""Latent spaces of 14-D joint vectors: PCA, GP-LVM and Bayesian GP-LVM recover a known 2-D structure; the Bayesian
GP-LVM's bound, gradients and one-point bound equal GPy 1.15's; bad inputs are refused naming the argument."""

import GPy
import numpy as np
import pytest
import torch
from GPy.inference.latent_function_inference.inferenceX import InferenceX

from services.learner import latent
from services.learner.latent import GPLVM, PCA, BayesianGPLVM, reconstruction_rms

torch.set_num_threads(1)
D = 14
NOISE = 0.05
"""observation noise of the synthetic data, per joint"""


def plane(n: int, *, seed: int = 0, linear: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """n points of a 2-D latent plane, uniform on [-1, 1]^2, through a random map to 14-D plus noise: linear
    (Y = X W) or smooth and nonlinear (Y = sin(X A + b)); the map is the same for every n and seed."""
    maps = np.random.default_rng(1234)
    A, b = 1.5 * maps.normal(size=(2, D)), maps.uniform(0.0, 2.0 * np.pi, D)
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 2))
    Y = X @ A if linear else np.sin(X @ A + b)
    return Y + NOISE * rng.standard_normal(Y.shape), X


@pytest.fixture(scope="module")
def data():
    Y, _ = plane(200)
    Y_test, _ = plane(50, seed=1)
    return Y, Y_test


@pytest.fixture(scope="module")
def bgplvm(data):
    """q = 5 on the 2-D plane (N = 200, 30 inducing points): 250 evaluations switch off the unused dimensions."""
    return BayesianGPLVM(5, evaluations=250).fit(data[0])


def gpy_model(m: BayesianGPLVM) -> GPy.models.BayesianGPLVM:
    """GPy's Bayesian GP-LVM on our centred data with our parameters, all given to its constructor: set on a built
    model (``g.likelihood.variance[:] = ...``), GPy's bound is right but the gradients it then holds are stale
    until its parameter vector is set again."""
    p = m.parameters()
    kern = GPy.kern.RBF(m.q, variance=p.kernel_variance, lengthscale=p.lengthscales, ARD=True)
    return GPy.models.BayesianGPLVM(m.Y.numpy(), m.q, X=p.mean, X_variance=p.variance, Z=p.inducing,
                                    num_inducing=len(p.inducing), kernel=kern,
                                    likelihood=GPy.likelihoods.Gaussian(variance=p.noise))


# ---------------------------------------------------------------------- recovering the structure
def test_pca_recovers_a_linear_plane():
    Y, X = plane(200, linear=True)
    Y_test, _ = plane(50, seed=1, linear=True)
    m = PCA(2).fit(Y)
    # what is left is the noise off the plane: 12 of 14 dimensions' worth
    assert reconstruction_rms(m, Y_test) < 1.1 * NOISE * np.sqrt(12 / 14)
    assert m.explained.sum() > 0.95
    # the principal directions span the map's rows: projecting them onto the components loses almost nothing
    A = np.linalg.lstsq(X - X.mean(0), Y - Y.mean(0), rcond=None)[0]  # (2, D), the map as estimated
    off = A - (A @ m.components.T) @ m.components
    assert np.linalg.norm(off) < 0.02 * np.linalg.norm(A)


def test_gplvm_recovers_a_nonlinear_plane(data):
    Y, Y_test = data
    m = GPLVM(2, evaluations=300).fit(Y)
    assert m.report.objective > 3000.0  # from about -4900 at the PCA start
    assert reconstruction_rms(m, Y_test) < 1.3 * NOISE
    assert reconstruction_rms(PCA(2).fit(Y), Y_test) > 4 * NOISE  # the plane is far from flat


def test_bgplvm_recovers_a_nonlinear_plane_and_switches_off_the_unused_dimensions(data, bgplvm):
    Y, Y_test = data
    assert reconstruction_rms(bgplvm, Y_test) < 1.2 * NOISE
    w = np.sort(bgplvm.relevance())[::-1] / bgplvm.relevance().max()
    assert w[1] > 0.1, "both dimensions of the plane stay on"
    assert w[2] < 0.01 * w[1], "the three unused dimensions are switched off"
    # the residual variance off the plane: 12 of 14 dimensions' worth of the noise (0.93 of that here)
    assert bgplvm.noise == pytest.approx(NOISE ** 2 * 12 / 14, rel=0.15)


def test_encode_and_decode_shapes(data, bgplvm):
    Y, Y_test = data
    for m in (PCA(2).fit(Y), bgplvm):
        assert m.encode(Y_test[0]).shape == (m.q,)
        assert m.encode(Y_test[:3]).shape == (3, m.q)
        assert m.decode(m.encode(Y_test[:3])).shape == (3, D)
        assert m.decode(np.zeros(m.q)).shape == (D,)
    mu, S = bgplvm.infer(Y_test[0])
    assert mu.shape == S.shape == (5,) and (S > 0).all()
    np.testing.assert_allclose(bgplvm.encode(Y_test[0]), mu)


# ---------------------------------------------------------------------- the bound against GPy's
def test_bound_equals_gpys_at_the_start_and_at_the_fit(data, bgplvm):
    start = BayesianGPLVM(5, seed=3).initialise(data[0])
    for m in (start, bgplvm):
        g = gpy_model(m)
        # terms of ~3e5 nats cancel to ~1e3: 7e-8 relative apart at the fit, 3e-12 at the start
        assert m.elbo() == pytest.approx(float(np.squeeze(g.log_likelihood())), rel=1e-6)


def _gradients(m: BayesianGPLVM) -> tuple[dict, dict]:
    """Autograd's gradient of our bound (through the custom backward of psi2's sum) and GPy's hand-derived one, in
    GPy's natural parameters: ours are in log units, d/dlog v = v d/dv."""
    g = gpy_model(m)
    params = [m._mu, m._log_S, m._Z, m._log_variance, m._log_lengthscales, m._log_noise]
    grads = torch.autograd.grad(m._bound(), params)
    p = m.parameters()
    ours = {"mean": grads[0].numpy(), "variance": grads[1].numpy() / p.variance, "Z": grads[2].numpy(),
            "kernel variance": float(grads[3]) / p.kernel_variance, "lengthscales": grads[4].numpy() / p.lengthscales,
            "noise": float(grads[5]) / (p.noise - latent.NOISE_FLOOR)}
    theirs = {"mean": g.X.mean.gradient, "variance": g.X.variance.gradient, "Z": g.Z.gradient,
              "kernel variance": float(g.kern.variance.gradient[0]), "lengthscales": g.kern.lengthscale.gradient,
              "noise": float(g.likelihood.variance.gradient[0])}
    return ours, theirs


def test_bound_gradients_equal_gpys_at_the_start(data):
    ours, theirs = _gradients(BayesianGPLVM(5, seed=3).initialise(data[0]))
    for name in ours:  # 1e-11 apart, relative to each block's largest entry
        b = np.asarray(theirs[name])
        assert np.abs(np.asarray(ours[name]) - b).max() <= 1e-9 * np.abs(b).max(), name


def test_bound_gradients_equal_gpys_at_the_fit(bgplvm):
    """At the fit the noise is small and K_ZZ ill-conditioned (three dimensions switched off): the two gradients
    stay within 2e-7 of the gradient's largest entry, but for the noise's: GPy's is 3e-5 to 3e-4 (relative) from
    ours, and central differences of our bound side with ours (3e-6 to 2e-5). Both spreads depend on the machine's
    BLAS kernels (the smaller ones measured on an earlier machine, the larger on an AVX2 AMD EPYC)."""
    m = bgplvm
    ours, theirs = _gradients(m)
    scale = max(np.abs(np.asarray(v)).max() for v in theirs.values())
    for name in ours:
        if name != "noise":
            assert np.abs(np.asarray(ours[name]) - np.asarray(theirs[name])).max() <= 1e-6 * scale, name
    assert ours["noise"] == pytest.approx(theirs["noise"], rel=1e-3)
    noise = m.parameters().noise
    h = 5e-5 * noise
    with torch.no_grad():
        start = m._log_noise.clone()
        values = []
        for step in (h, -h):
            m._log_noise.copy_(torch.log(torch.tensor(noise + step - latent.NOISE_FLOOR, dtype=torch.float64)))
            values.append(float(m._bound()))
        m._log_noise.copy_(start)
    assert (values[0] - values[1]) / (2 * h) == pytest.approx(ours["noise"], rel=1e-4)


def test_exp_sum_backward_matches_autograd():
    rng = np.random.default_rng(0)
    G = torch.tensor(rng.normal(size=(7, 3)) * 0.5, requires_grad=True)
    H = torch.tensor(rng.normal(size=(3, 5)) * 0.5, requires_grad=True)
    assert torch.autograd.gradcheck(latent._ExpSum.apply, (G, H))


def test_point_bound_equals_gpys_and_infer_reaches_gpys_optimum(data, bgplvm):
    m = bgplvm
    g = gpy_model(m)
    y = data[1][0]
    yc = (y - m.y_mean)[None, :]
    mu, S = m.infer(y)
    at_ours = InferenceX(g, yc)
    at_ours.X.mean[:] = mu[None]
    at_ours.X.variance[:] = S[None]
    assert m.point_bound(y, mu, S) == pytest.approx(float(np.squeeze(at_ours.log_likelihood())), rel=1e-9)
    qx, opt = g.infer_newX(yc, optimize=True)  # GPy's search, from the same nearest training point
    theirs = m.point_bound(y, qx.mean.values[0], qx.variance.values[0])
    assert m.point_bound(y, mu, S) >= theirs - 1e-6 * abs(theirs)
    np.testing.assert_allclose(mu, qx.mean.values[0], atol=0.02)


def test_point_objective_matches_autograd_of_the_psi_statistics(data, bgplvm):
    """The compiled one-point bound and its gradient against the batch psi statistics on a single q(x*), in torch:
    beta wv y . psi1 + sum(beta/2 (D W - wv wv^T) * psi2) - beta D s2 / 2 - KL."""
    m = bgplvm
    y = data[1][1] - m.y_mean
    rng = np.random.default_rng(0)
    theta = np.concatenate([m.latent[3], np.log(m.latent_variance[3])]) + 0.1 * rng.standard_normal(10)
    grad = np.empty(10)
    value = -latent._point_objective(theta, *m._point_args(y), grad)

    t = torch.tensor(theta, requires_grad=True)
    mu, S = t[:5], torch.exp(t[5:])
    beta, wv, W = 1.0 / m.noise, torch.as_tensor(m._wv), torch.as_tensor(m._W)
    variance = torch.tensor(m.variance, dtype=torch.float64)
    _, psi1, psi2 = latent.psi_statistics(variance, torch.as_tensor(m.lengthscales), torch.as_tensor(m.Z), mu[None], S[None])
    kl = 0.5 * (mu * mu + S - t[5:] - 1.0).sum()
    bound = (beta * (wv @ torch.as_tensor(y)) * psi1[0]).sum() + (0.5 * beta * (D * W - wv @ wv.T) * psi2).sum() \
        - 0.5 * beta * D * m.variance - kl
    (reference,) = torch.autograd.grad(bound, t)
    assert value == pytest.approx(float(bound.detach()), rel=1e-9)
    np.testing.assert_allclose(-grad, reference.numpy(), rtol=1e-7, atol=1e-9 * np.abs(grad).max())


def test_gplvm_encoding_gradient_matches_central_differences(data):
    m = GPLVM(2, evaluations=20).fit(data[0])
    y = data[1][2] - m.y_mean
    x = m.latent[5] + 0.05
    _, grad = m._encoding_objective(x, y)
    for k in range(2):
        e = np.zeros(2)
        e[k] = 1e-6
        fd = (m._encoding_objective(x + e, y)[0] - m._encoding_objective(x - e, y)[0]) / 2e-6
        assert fd == pytest.approx(grad[k], rel=1e-5, abs=1e-6)


# ---------------------------------------------------------------------- bad inputs
MODELS = [lambda q: PCA(q), lambda q: GPLVM(q, evaluations=2), lambda q: BayesianGPLVM(q, inducing=10, evaluations=2)]


@pytest.mark.parametrize("make", MODELS, ids=["pca", "gplvm", "bgplvm"])
def test_bad_training_data_is_refused_naming_the_argument(make):
    Y, _ = plane(40)
    bad = Y.copy()
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="^Y: .*finite"):
        make(2).fit(bad)
    with pytest.raises(ValueError, match=r"^Y: .*\(N, D\)"):
        make(2).fit(Y[0])
    with pytest.raises(ValueError, match="^Y: .*numbers"):
        make(2).fit([["a"] * D] * 40)
    with pytest.raises(ValueError, match="^Y: all rows are equal"):
        make(2).fit(np.ones((40, D)))
    with pytest.raises(ValueError, match=r"^q: .*D = 14"):
        make(15).fit(Y)
    for q in (0, 1.5, True):
        with pytest.raises(ValueError, match="^q: "):
            make(q)


@pytest.mark.parametrize("make", MODELS, ids=["pca", "gplvm", "bgplvm"])
def test_bad_points_to_encode_or_decode_are_refused_naming_the_argument(make):
    Y, _ = plane(40)
    m = make(2)
    with pytest.raises(RuntimeError, match="fit"):
        m.encode(Y[0])
    m.fit(Y)
    with pytest.raises(ValueError, match=r"^Y: must have shape \(14,\) or \(M, 14\)"):
        m.encode(Y[:, :5])
    with pytest.raises(ValueError, match="^Y: .*finite"):
        m.encode(np.full(D, np.inf))
    with pytest.raises(ValueError, match=r"^X: must have shape \(2,\) or \(M, 2\)"):
        m.decode(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="^X: .*finite"):
        m.decode([np.nan, 0.0])


def test_bgplvm_argument_checks():
    Y, _ = plane(20)
    with pytest.raises(ValueError, match="^inducing: .*N = 20"):
        BayesianGPLVM(2, inducing=30).fit(Y)
    for bad in ({"inducing": 0}, {"evaluations": 0}):
        with pytest.raises(ValueError, match=f"^{next(iter(bad))}: "):
            BayesianGPLVM(2, **bad)
    m = BayesianGPLVM(2, inducing=10, evaluations=2).fit(Y)
    with pytest.raises(ValueError, match=r"^y: must have shape \(14,\)"):
        m.infer(Y[:2])
    with pytest.raises(ValueError, match="^S: .*> 0"):
        m.point_bound(Y[0], np.zeros(2), np.array([0.1, 0.0]))
    with pytest.raises(ValueError, match=r"^mu: must have shape \(2,\)"):
        m.point_bound(Y[0], np.zeros(3), np.ones(2))
