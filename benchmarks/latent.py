"""Benchmark our Bayesian GP-LVM (services/learner/latent.py) against GPy 1.15's BayesianGPLVM on 14-D joint trajectories.

    python benchmarks/latent.py            # 3 rounds
    python benchmarks/latent.py --quick    # 1 round

Goals (issue 12): ours fits at least 2x faster than GPy, reaches a bound within 1% of GPy's, and encodes a new
point in at most 5 ms. The data stand in for the seed's kinesthetic demonstrations (Koganti et al., NIPS 2016
workshop, slides 9 and 13: 14 joint angles, trajectories at several shoulder postures): 8 demonstrations of 50
frames, each a smooth random map of a 2-D latent (the motion's phase, the posture) to 14 joint angles plus
0.02 rad of noise; 2 more demonstrations at postures between them are held out. Both models get the same
centred data, Q = 3 and 30 inducing points, and the same start in every round (ours: PCA, S = 0.05, a subset of
the PCA points as Z drawn with the round's seed); GPy optimises with its defaults (L-BFGS-B, at most 1000
evaluations), ours with the same optimiser and stopping rule on PyTorch's gradients.

Each round fits both, in an order that alternates from round to round, then encodes the same held-out frames
with each (GPy: ``infer_newX``, then the predictive mean at q(x*)'s mean; ours: ``encode``, then ``decode``),
methods in rotating order; a round's encoding time is the median over its frames. The tables give medians and
ranges over the rounds. A second table compares the seed's three latent spaces (PCA, GP-LVM, Bayesian GP-LVM,
all ours, 3-D) on the held-out demonstrations. The process runs on one core with one BLAS and one torch thread.
"""

from __future__ import annotations

import os

os.environ["OMP_NUM_THREADS"] = "1"  # before numpy: OpenBLAS's threads slow both fits on two busy cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import GPy  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import report  # noqa: E402

from services.learner.latent import GPLVM, PCA, BayesianGPLVM, reconstruction_rms  # noqa: E402

Q = 3
INDUCING = 30
FRAMES = 50
"""frames of one demonstration"""
TRAIN_POSTURES = np.linspace(-1.0, 1.0, 8)
"""the latent posture of each training demonstration"""
TEST_POSTURES = np.array([-0.45, 0.6])
"""held-out demonstrations, between training postures"""
NOISE = 0.02
"""joint noise, rad"""
ENCODE_EVERY = 5
"""held-out frames encoded by both (GPy's infer_newX takes a fraction of a second a frame)"""
GOAL_FIT_RATIO = 2.0
GOAL_ELBO = 0.01
GOAL_ENCODE_MS = 5.0


def demonstrations(postures: np.ndarray, *, seed: int = 0, noise_seed: int = 1) -> np.ndarray:
    """(len(postures) * FRAMES, 14) joint angles, rad: each demonstration a sweep of the phase t over [0, 1] at
    one posture s, through the same random map y_j = 0.6 sin(a_j t + b_j s + c_j) + 0.2 s d_j + noise."""
    rng = np.random.default_rng(seed)
    a, b, c, d = rng.uniform(2.0, 5.0, 14), rng.normal(0.0, 1.5, 14), rng.uniform(0, 2 * np.pi, 14), rng.normal(size=14)
    t = np.tile(np.linspace(0.0, 1.0, FRAMES), len(postures))[:, None]
    s = np.repeat(postures, FRAMES)[:, None]
    Y = 0.6 * np.sin(a * t + b * s + c) + 0.2 * s * d
    return Y + NOISE * np.random.default_rng(noise_seed).standard_normal(Y.shape)


def fmt(values: list[float], digits: int = 2) -> str:
    return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def fit_gpy(model: BayesianGPLVM) -> GPy.models.BayesianGPLVM:
    """GPy's model on our centred data from our model's starting parameters, optimised with GPy's defaults."""
    p = model.parameters()
    kern = GPy.kern.RBF(Q, variance=p.kernel_variance, lengthscale=p.lengthscales, ARD=True)
    g = GPy.models.BayesianGPLVM(model.Y.numpy(), Q, X=p.mean, X_variance=p.variance, Z=p.inducing,
                                 num_inducing=INDUCING, kernel=kern, likelihood=GPy.likelihoods.Gaussian(variance=p.noise))
    g.optimize(messages=False)
    return g


def gpy_encode_decode(g: GPy.models.BayesianGPLVM, y_mean: np.ndarray, y: np.ndarray) -> np.ndarray:
    qx, _ = g.infer_newX((y - y_mean)[None, :], optimize=True)
    mean, _ = g.predict(np.asarray(qx.mean.values))
    return mean[0] + y_mean


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cpu", type=int, default=-1, help="core to pin to (default: the last one allowed)")
    args = ap.parse_args()
    rounds = 1 if args.quick else args.rounds
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1] if args.cpu < 0 else args.cpu
    os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    Y = demonstrations(TRAIN_POSTURES)
    Y_test = demonstrations(TEST_POSTURES, noise_seed=2)
    frames = Y_test[::ENCODE_EVERY]
    print(f"# latent: {len(Y)} training frames ({len(TRAIN_POSTURES)} demonstrations), {len(Y_test)} held out "
          f"({len(frames)} encoded by both), D = {Y.shape[1]}, Q = {Q}, {INDUCING} inducing points; pinned to cpu {cpu}; "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.2f}; "
          f"GPy {GPy.__version__}, torch {torch.__version__}")
    BayesianGPLVM(Q).initialise(Y).infer(Y_test[0])  # numba's kernels compiled or loaded from the cache, untimed

    fit_s: dict[str, list[float]] = {"ours": [], "gpy": []}
    elbo: dict[str, list[float]] = {"ours": [], "gpy": []}
    evals: dict[str, list[float]] = {"ours": [], "gpy": []}
    rms: dict[str, list[float]] = {"ours": [], "gpy": []}
    enc_ms: dict[str, list[float]] = {"ours": [], "gpy": []}
    for r in range(rounds):
        ours = gpy = None
        for who in (("ours", "gpy") if r % 2 == 0 else ("gpy", "ours")):
            t0 = time.perf_counter()
            if who == "ours":
                ours = BayesianGPLVM(Q, INDUCING, seed=r).fit(Y)
            else:
                gpy = fit_gpy(BayesianGPLVM(Q, INDUCING, seed=r).initialise(Y))  # the same start as ours
            fit_s[who].append(time.perf_counter() - t0)
        elbo["ours"].append(ours.elbo())
        elbo["gpy"].append(float(np.squeeze(gpy.log_likelihood())))
        evals["ours"].append(ours.report.evaluations)
        evals["gpy"].append(gpy.optimization_runs[-1].funct_eval)
        per: dict[str, list[float]] = {"ours": [], "gpy": []}
        err: dict[str, list[np.ndarray]] = {"ours": [], "gpy": []}
        for i, y in enumerate(frames):
            for who in (("ours", "gpy") if (r + i) % 2 == 0 else ("gpy", "ours")):
                t0 = time.perf_counter()
                y_hat = ours.decode(ours.encode(y)) if who == "ours" else gpy_encode_decode(gpy, ours.y_mean, y)
                per[who].append(1e3 * (time.perf_counter() - t0))
                err[who].append(y_hat - y)
        for who in per:
            enc_ms[who].append(statistics.median(per[who]))
            rms[who].append(float(np.sqrt(np.mean(np.square(err[who])))))
        print(f"# round {r + 1}: fit ours {fit_s['ours'][-1]:.1f} s ({evals['ours'][-1]:.0f} evaluations, bound "
              f"{elbo['ours'][-1]:.1f}), GPy {fit_s['gpy'][-1]:.1f} s ({evals['gpy'][-1]:.0f}, {elbo['gpy'][-1]:.1f}); "
              f"encode ours {enc_ms['ours'][-1]:.2f} ms, GPy {enc_ms['gpy'][-1]:.0f} ms", flush=True)

    # the seed's comparison: three latent spaces of the same data, all ours, on every held-out frame
    spaces = {"PCA": PCA(Q), "GP-LVM": GPLVM(Q), "Bayesian GP-LVM": BayesianGPLVM(Q, INDUCING)}
    seed_rows = []
    for name, model in spaces.items():
        t0 = time.perf_counter()
        model.fit(Y)
        seconds = time.perf_counter() - t0
        seed_rows.append((name, seconds, reconstruction_rms(model, Y), reconstruction_rms(model, Y_test)))

    speedup = [g / o for o, g in zip(fit_s["ours"], fit_s["gpy"])]
    gap = [(g - o) / abs(g) for o, g in zip(elbo["ours"], elbo["gpy"])]  # > 0: ours lower
    met = {"fit": min(speedup) >= GOAL_FIT_RATIO, "elbo": max(gap) <= GOAL_ELBO, "encode": max(enc_ms["ours"]) <= GOAL_ENCODE_MS}
    elbo_gap = f"{fmt([-100 * x for x in gap], 2)}%"
    print()
    print(f"| Q = {Q}, N = {len(Y)}, D = {Y.shape[1]}, {INDUCING} inducing | ours | GPy 1.15 BayesianGPLVM | goal | |")
    print("|---|---|---|---|---|")
    print(f"| fit, s (median of {rounds}, range) | {fmt(fit_s['ours'], 1)} | {fmt(fit_s['gpy'], 1)} "
          f"| ours >= {GOAL_FIT_RATIO:g}x faster | {'met' if met['fit'] else 'not met'} ({fmt(speedup, 1)}x) |")
    print(f"| bound evaluations | {fmt(evals['ours'], 0)} | {fmt(evals['gpy'], 0)} | | |")
    print(f"| ELBO reached, nats | {fmt(elbo['ours'], 1)} | {fmt(elbo['gpy'], 1)} | ours within {100 * GOAL_ELBO:g}% "
          f"| {'met' if met['elbo'] else 'not met'} (ours - GPy: {elbo_gap}) |")
    print(f"| held-out reconstruction RMS, rad ({len(frames)} frames) | {fmt(rms['ours'], 4)} | {fmt(rms['gpy'], 4)} | "
          f"(noise {NOISE:g}) | |")
    print(f"| encode + decode a new point, ms (median a round) | {fmt(enc_ms['ours'])} | {fmt(enc_ms['gpy'], 0)} "
          f"| <= {GOAL_ENCODE_MS:g} ms | {'met' if met['encode'] else 'not met'} |")
    print()
    print(f"| latent space (ours, Q = {Q}) | fit, s | training RMS, rad | held-out RMS, rad ({len(Y_test)} frames) |")
    print("|---|---|---|---|")
    for name, seconds, train, test in seed_rows:
        print(f"| {name} | {seconds:.1f} | {train:.4f} | {test:.4f} |")

    def median_ratio(values: dict[str, list[float]]) -> str:
        return report.ratio(statistics.median(values["ours"]), statistics.median(values["gpy"]))

    report.emit("latent", [
        report.Row(f"Bayesian GP-LVM fit vs GPy's, s (median of {rounds})", fmt(fit_s["ours"], 1), fmt(fit_s["gpy"], 1),
                   f"{fmt(speedup, 1)}x faster", f"ours >= {GOAL_FIT_RATIO:g}x faster", met["fit"]),
        report.Row("bound evaluations of the fit vs GPy's", fmt(evals["ours"], 0), fmt(evals["gpy"], 0), median_ratio(evals),
                   "", None),
        report.Row("ELBO reached vs GPy's, nats", fmt(elbo["ours"], 1), fmt(elbo["gpy"], 1), f"ours - GPy: {elbo_gap}",
                   f"ours within {100 * GOAL_ELBO:g}%", met["elbo"]),
        report.Row(f"held-out reconstruction RMS vs GPy's, rad ({len(frames)} frames)", fmt(rms["ours"], 4), fmt(rms["gpy"], 4),
                   median_ratio(rms), "", None),
        report.Row("encode + decode a new point vs GPy's, ms (median a round)", fmt(enc_ms["ours"]), fmt(enc_ms["gpy"], 0),
                   median_ratio(enc_ms), f"<= {GOAL_ENCODE_MS:g} ms", met["encode"]),
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())
