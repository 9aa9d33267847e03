"""Benchmark the gait planner against a plain, loop-based Kajita 2003 preview controller written here, both run
in the same process.

    python benchmarks/gait.py              # 30 rounds
    python benchmarks/gait.py --rounds 60
    python benchmarks/gait.py --stages     # also: per-stage timings and the numpy/scipy alternatives behind them
    python benchmarks/gait.py --physics    # also: the walking world running a planned 20-step walk against raw
                                           # mujoco.mj_step on its model with the same controls

Walk: 0.05 m steps, 0.074 m width, 0.5 s period, 20 % double support, CoM height 0.21 m, 5 ms dt, 12 supports.
Each round times every case once, in an order rotated per round; the table gives medians and [min, max] ranges
(time.perf_counter). The baseline is Kajita 2003 as published: integrator (Katayama) form, Q = 1, R = 1e-6,
linear ZMP transfers, Python loops over samples for the controller, the reference and the swing.
Goals: (1) 12-support trajectory plan <= 3 ms; (2) replan p99 <= 2 ms; (3) mid-single-support ZMP tracking RMS
<= 2 mm at preview <= 1.2 s; (4) ZMP inside the support polygon shrunk by 5 mm at 1 ms sampling 100 % of the time.
"""

from __future__ import annotations

import argparse
import sys
import time
import timeit
from pathlib import Path

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.signal

try:
    from services.gait import lipm, planner, preview, support, swing
except ImportError:  # run from a checkout without the editable install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from services.gait import lipm, planner, preview, support, swing

import report

WALK = dict(steps=12, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
            swing_height=0.03, dt=0.005, method="preview")
G = 9.81


# --- the baseline: plain Kajita 2003, loops -----------------------------------------------------------------------

def kajita2003_gains(dt: float, zc: float, n: int, q: float = 1.0, r: float = 1e-6):
    a = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
    b = np.array([dt ** 3 / 6, dt * dt / 2, dt])
    c = np.array([1, 0, -zc / G])
    a1 = np.zeros((4, 4))
    a1[0, 0], a1[0, 1:], a1[1:, 1:] = 1.0, c @ a, a
    b1 = np.r_[c @ b, b]
    i1 = np.r_[1.0, 0, 0, 0]
    f1 = np.vstack([c @ a, a])
    p = scipy.linalg.solve_discrete_are(a1, b1[:, None], q * np.outer(i1, i1), np.array([[r]]))
    den = r + b1 @ p @ b1
    gi, gx = (b1 @ p @ i1) / den, (b1 @ p @ f1) / den
    ac = a1 - np.outer(b1, b1 @ p @ a1 / den)
    x1 = -ac.T @ p @ i1
    gd = np.empty(n)
    gd[0] = -gi
    for j in range(1, n):
        gd[j] = (b1 @ x1) / den
        x1 = ac.T @ x1
    return a, b, c, gi, gx, gd


def baseline_plan(dt=0.005, preview_s=1.2, zc=0.21, steps=12, ts_per=0.5, ds=0.2, width=0.074, length=0.05,
                  h=0.03, gains=None):
    """Footsteps, ZMP reference (linear transfers), Kajita 2003 preview CoM and swing ankles, all by loops."""
    fs = [(0.0, -width / 2), (0.0, width / 2)]
    for k in range(steps):  # each landing advances past the stance foot; the last one closes
        fs.append((fs[-1][0] + (length if k < steps - 1 else 0.0), -width / 2 if k % 2 == 0 else width / 2))
    phases = [(ts_per, (0.0, 0.0), (0.0, 0.0)), (ts_per, (0.0, 0.0), fs[1])]
    for k in range(1, steps + 1):
        if k > 1:
            phases.append((ds * ts_per, fs[k - 1], fs[k]))
        phases.append(((1 - ds) * ts_per, fs[k], fs[k]))
    mid = ((fs[-1][0] + fs[-2][0]) / 2, 0.0)
    phases += [(ts_per, fs[steps], mid), (ts_per, mid, mid)]
    total = sum(p[0] for p in phases)
    nt = int(round(total / dt)) + 1
    ref = []
    for k in range(nt):
        t, t0 = k * dt, 0.0
        for i, (dur, a, b) in enumerate(phases):
            if t < t0 + dur or i == len(phases) - 1:
                s = min(max((t - t0) / dur, 0.0), 1.0)
                ref.append((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))
                break
            t0 += dur
    n = int(round(preview_s / dt))
    a, b, c, gi, gx, gd = gains or kajita2003_gains(dt, zc, n)
    ref = np.array(ref)
    x = np.zeros((3, 2))
    es = np.zeros(2)
    zmp = np.empty_like(ref)
    com = np.empty_like(ref)
    for k in range(nt):
        zmp[k], com[k] = c @ x, x[0]
        fut = ref[min(k + 1, nt - 1):min(k + 1 + n, nt)]
        fut = np.concatenate([fut, np.repeat(ref[-1:], n - len(fut), 0)])
        u = -gi * es - gx @ x - gd @ fut
        x = a @ x + np.outer(b, u)
        es += c @ x - ref[min(k + 1, nt - 1)]
    swing = []
    for k in range(nt):
        s = (k * dt % ts_per) / ts_per
        swing.append((10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, 64 * h * (s * (1 - s)) ** 3))
    return com, zmp, ref, np.array(swing)


# --- per stage (--stages) -------------------------------------------------------------------------------------------

def _best_us(fn, number: int = 50, repeat: int = 15) -> tuple[float, float]:
    """(min, median) microseconds per call over `repeat` runs of `number` calls (timeit)."""
    v = np.array(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6
    return float(v.min()), float(np.median(v))


def stage_inputs() -> dict:
    """The 12-support walk's inputs to each stage of the trajectory plan, from public functions only."""
    p = planner.WalkParams(**WALK, with_joints=False)
    traj = planner.plan(p)
    fs = np.array(traj.footsteps)
    phases = []  # the preview plan's phases (services.gait.planner._timeline): stand, shift, steps, close, stand
    xy = fs[:, :2]
    mid0, mid_end = xy[:2].mean(0), xy[p.steps:p.steps + 2].mean(0)
    phases += [(p.period, mid0, mid0), (p.period, mid0, xy[1])]
    for k in range(1, p.steps + 1):
        if k > 1:
            phases.append((p.period * p.double_support, xy[k - 1], xy[k]))
        phases.append((p.single_support, xy[k], xy[k]))
    phases += [(p.period, xy[p.steps], mid_end), (p.period, mid_end, mid_end)]
    dur = np.array([ph[0] for ph in phases])
    starts = np.concatenate([[0.0], np.cumsum(dur)[:-1]])
    # one foot's swings: footsteps[k] -> footsteps[k + 2] for the left foot's k = 1, 3, ...
    t = traj.t
    k = np.clip(2 * ((t // p.period).astype(int) // 2) + 1, 1, p.steps - 1)
    s = np.clip((t % p.period) / p.single_support, 0.0, 1.0)
    x = np.stack([traj.com[:, :2], traj.com_vel[:, :2], traj.com_acc[:, :2]], 1)
    return dict(p=p, traj=traj, fs=fs, t=t, starts=starts, dur=dur, frm=np.array([ph[1] for ph in phases]),
                to=np.array([ph[2] for ph in phases]), s=s, start=fs.take(k, 0), end=fs.take(k + 2, 0), x=x)


def print_stages() -> None:
    """Per-stage timeit (min and median of 15 runs of 50 calls) of the trajectory plan's stages in the modules this
    benchmark's goals depend on, and the alternatives their comments compare against."""
    d = stage_inputs()
    p, traj, t = d["p"], d["traj"], d["t"]
    ref = np.array(traj.zmp_ref)
    n = preview.horizon(p.preview_s, p.dt)
    g = preview.gains(p.dt, p.com_height, preview.Q_WEIGHT, preview.R_WEIGHT, n)
    tn = t.size
    pad = np.empty((2, tn + n - 1))
    pad[:, :tn - 1] = (ref[1:] - ref[0]).T
    pad[:, tn - 1:] = (ref[-1] - ref[0])[:, None]
    size = scipy.fft.next_fast_len(tn + n - 1, real=True)
    spec = np.conj(scipy.fft.rfft(g.f, size))
    x, k0 = d["x"], tn // 2
    xn = x[k0] + [[0.002, -0.001], [0.0, 0.0], [0.0, 0.0]]
    i = np.searchsorted(d["starts"], t, side="right") - 1
    u = np.random.default_rng(0).random(tn)
    rows = [
        ("stage", "lipm.footsteps (cached)", lambda: lipm.footsteps(p.step_lengths, p.step_width, p.turn)),
        ("alt", "lipm._footsteps (uncached)", lambda: lipm._footsteps(p.step_lengths, p.step_width, p.turn)),
        ("stage", "preview.zmp_reference", lambda: preview.zmp_reference(t, d["starts"], d["frm"], d["to"], d["dur"])),
        ("stage", "preview.track", lambda: preview.track(ref, dt=p.dt, com_height=p.com_height, preview_s=p.preview_s)),
        ("stage", "swing.swing_ankle (one foot)", lambda: swing.swing_ankle(d["s"], d["start"], d["end"], p.swing_height)),
        ("stage", "swing.polynomial_profile", lambda: swing.polynomial_profile(d["s"])),
        ("stage", "preview.shift_state (replan)", lambda: preview.shift_state(x, k0, xn, dt=p.dt, com_height=p.com_height,
                                                                              preview_s=p.preview_s)),
        ("alt", "preview correlation: np.correlate x 2 axes",
         lambda: [np.correlate(pad[a], g.f, "valid") for a in range(2)]),
        ("alt", "preview correlation: scipy.fft, both axes",
         lambda: scipy.fft.irfft(scipy.fft.rfft(pad, size) * spec, size)[:, :tn]),
        ("alt", "gather (P, 2) rows: a[i]", lambda: d["frm"][i]),
        ("alt", "gather (P, 2) rows: a.take(i, axis=0)", lambda: d["frm"].take(i, axis=0)),
        ("alt", "u ** 3", lambda: u ** 3),
        ("alt", "u * u * u", lambda: u * u * u),
        ("alt", "np.clip(u, 0, 1)", lambda: np.clip(u, 0.0, 1.0)),
        ("alt", "np.minimum(np.maximum(u, 0), 1, out=)", lambda: _clip01(u)),
        ("alt", "pole powers p ** k, T / 2 samples", lambda: g.poles[None, :] ** np.arange(tn - k0)[:, None]),
        ("alt", "shift_state's free response, uncached powers", lambda: preview._free(g, xn - x[k0], tn - k0)),
        ("alt", "(T, 2) = h[:, None] * (T, 3)[:, :2]", lambda: np.multiply(u[:, None], d["start"][:, :2])),
        ("alt", "(T, 2) the same, column by column", lambda: [np.multiply(u, d["start"][:, j]) for j in (0, 1)]),
    ]
    print(f"\nper stage, {tn} samples (timeit: min / median of 15 x 50 calls, microseconds)")
    for kind, name, fn in rows:
        lo, med = _best_us(fn)
        print(f"  {kind:5s} {name:48s} {lo:8.1f} {med:8.1f}")


def _clip01(x: np.ndarray) -> np.ndarray:
    c = np.maximum(x, 0.0)
    return np.minimum(c, 1.0, out=c)


# --- measurements ---------------------------------------------------------------------------------------------------

def mid_single_rms(plan_t, zmp, ref, support_arr, dt) -> float:
    """RMS (mm) of |zmp - ref| over the central half of each single-support phase."""
    single = support_arr != 2
    edges = np.flatnonzero(np.diff(np.r_[0, single.astype(int), 0]))
    mask = np.zeros(single.size, bool)
    for a, b in zip(edges[::2], edges[1::2]):
        q = (b - a) // 4
        mask[a + q:b - q] = True
    return float(np.sqrt(np.mean(np.sum((zmp - ref)[mask] ** 2, 1))) * 1000)


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=30, help="rounds of every timed case")
    ap.add_argument("--stages", action="store_true", help="also time each stage and the alternatives behind them")
    ap.add_argument("--physics", action="store_true", help="also time the walking world on a planned walk against raw "
                                                          "mj_step (--physics-rounds rounds)")
    ap.add_argument("--physics-rounds", type=int, default=6)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    traj = planner.plan_walk(**WALK, with_joints=False)
    planner.plan_walk(**WALK)  # warm caches (gains, standing pose, reach)
    bgains = kajita2003_gains(0.005, 0.21, 240)
    cases = {
        "plan, trajectory (ours)": lambda: planner.plan_walk(**WALK, with_joints=False),
        "plan, with joints (ours)": lambda: planner.plan_walk(**WALK),
        "plan, trajectory (baseline loops)": lambda: baseline_plan(gains=bgains),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    names = list(cases)
    for r in range(args.rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:
            times[name].append(timed(cases[name]))
    replan_ms = []
    ks = rng.integers(10, traj.t.size - 10, size=max(200, 10 * args.rounds))
    for k in ks:
        replan_ms.append(timed(lambda: planner.replan(traj, t=float(traj.t[k]), com=traj.com[k] + [0.002, -0.001, 0],
                                                      com_vel=traj.com_vel[k])))
    rows = []
    for name, v in times.items():
        v = np.array(v)
        rows.append((name, f"{np.median(v):.2f} ms [{v.min():.2f}, {v.max():.2f}]"))
    rp = np.array(replan_ms)
    rows.append(("replan (ours)", f"p50 {np.median(rp):.3f} ms, p99 {np.percentile(rp, 99):.3f} ms"))

    print(f"rounds: {args.rounds}, samples per plan: {traj.t.size}")
    print(f"{'case':40s} time")
    for name, v in rows:
        print(f"{name:40s} {v}")
    # tracking RMS vs preview horizon (same walk, same mid-single-support mask)
    print(f"\n{'preview s':>10s} {'ours RMS mm':>12s} {'Kajita 2003 RMS mm':>19s}")
    rms_ours, rms_kajita = {}, {}
    for ps in (0.4, 0.6, 0.8, 1.2):
        ours = planner.plan_walk(**{**WALK, "preview_s": ps}, with_joints=False)
        rms_ours[ps] = mid_single_rms(ours.t, ours.zmp, ours.zmp_ref, ours.support, 0.005)
        _, bz, bref, _ = baseline_plan(preview_s=ps)
        rms_base = mid_single_rms(ours.t, bz, bref, ours.support, 0.005)
        rms_kajita[ps] = rms_base
        print(f"{ps:10.1f} {rms_ours[ps]:12.3f} {rms_base:19.3f}")
    # feasibility at 1 ms
    fine = planner.plan_walk(**{**WALK, "dt": 0.001}, with_joints=False)
    share_ref = support.inside_share(fine.zmp_ref, fine.t, fine, 0.005)
    share_zmp = support.inside_share(fine.zmp, fine.t, fine, 0.005)
    _, bz, bref, _ = baseline_plan(dt=0.001)
    share_base = support.inside_share(bz, fine.t, fine, 0.005)
    turn = planner.plan_walk(**{**WALK, "dt": 0.001, "turn": 0.15}, with_joints=False)
    share_turn = support.inside_share(turn.zmp, turn.t, turn, 0.005)
    traj = np.array(times["plan, trajectory (ours)"])
    traj_ms = float(np.median(traj))
    p99 = float(np.percentile(rp, 99))
    spans = traj.min() <= 3.0 < traj.max()
    goals = [
        ("(1) 12-support trajectory plan <= 3 ms", f"median {traj_ms:.2f} ms [{traj.min():.2f}, {traj.max():.2f}]"
         + (" (range spans the goal)" if spans else ""), traj_ms <= 3.0),
        ("(2) replan p99 <= 2 ms", f"{p99:.3f} ms", p99 <= 2.0),
        ("(3) mid-SS ZMP RMS <= 2 mm at 1.2 s", f"{rms_ours[1.2]:.3f} mm", rms_ours[1.2] <= 2.0),
        ("(4) ZMP inside (5 mm margin), 1 ms", f"ref {share_ref:.4f}, cart-table {share_zmp:.4f}, turning "
         f"{share_turn:.4f}; baseline {share_base:.4f}", min(share_ref, share_zmp, share_turn) == 1.0),
    ]
    print(f"\n{'goal':42s} {'measured':55s} result")
    for g, m, ok in goals:
        print(f"{g:42s} {m:55s} {'PASS' if ok else 'FAIL'}")
    shown = dict(rows)
    baseline_ms = float(np.median(times["plan, trajectory (baseline loops)"]))
    report_rows = [
        report.Row("12-support trajectory plan vs plain-loop Kajita 2003, ms", goals[0][1], shown["plan, trajectory (baseline loops)"],
                   report.ratio(traj_ms, baseline_ms), "<= 3 ms", goals[0][2]),
        report.Row("replan from a measured state, ms", shown["replan (ours)"], "", "", "p99 <= 2 ms", goals[1][2]),
    ]
    for ps, rms in rms_ours.items():
        goal, met = ("<= 2 mm", goals[2][2]) if ps == 1.2 else ("", None)
        report_rows.append(report.Row(f"mid-single-support ZMP tracking RMS at a {ps:g} s preview vs Kajita 2003, mm", f"{rms:.3f}",
                                      f"{rms_kajita[ps]:.3f}", report.ratio(rms, rms_kajita[ps]), goal, met))
    report_rows.append(report.Row("ZMP inside the support polygon shrunk by 5 mm, share of 1 ms samples: reference, cart-table, "
                                  "turning walk vs Kajita 2003's cart-table", f"{share_ref:.4f}, {share_zmp:.4f}, {share_turn:.4f}",
                                  f"{share_base:.4f}", "", "100 %", goals[3][2]))
    if args.stages:
        print_stages()
    if args.physics:
        report_rows.append(print_physics(args.physics_rounds))
    report.emit("gait", report_rows)


def print_physics(rounds: int) -> report.Row:
    """The walking world (run_rollout of a planned 20-step walk: the stabiliser, sensors, observations) against a raw
    mujoco.mj_step loop on the world's own model from the same start state with the plan's rows as controls, in
    rounds that alternate their order; medians of the rounds with their ranges. Returns the comparison as a table row."""
    import copy

    import mujoco

    from services.simulator import world as worlds
    from services.simulator.rollout import run_rollout

    plan = planner.plan_walk(**{**WALK, "steps": 20})
    w = worlds.make_world("walking")
    p = w.params
    start = w.reset(0)
    rows = np.asarray(plan.joints)
    n_phys = rows.shape[0] * p.substeps

    def raw() -> None:
        d = copy.copy(start.data)
        for row in rows:
            d.ctrl[:] = row
            mujoco.mj_step(w.model, d, nstep=p.substeps)

    def world() -> None:
        run_rollout(w, p, 0, rows)

    t_raw, t_world = [], []
    for r in range(rounds):
        for name in (("raw", "world") if r % 2 == 0 else ("world", "raw")):
            (t_raw if name == "raw" else t_world).append(timed(raw if name == "raw" else world) / 1e3)
    sim_s = rows.shape[0] * p.control_dt_s
    ratio = [b / a for a, b in zip(t_raw, t_world)]

    def med(v: list[float]) -> str:
        return f"{np.median(v):.2f} s [{min(v):.2f}, {max(v):.2f}]"

    print(f"\nwalking world: a 20-step walk, {rows.shape[0]} control steps x {p.substeps} physics steps of "
          f"{p.timestep_s * 1e3:g} ms = {sim_s:.1f} s simulated; {rounds} rounds in alternating order")
    print(f"{'case':40s} {'time':24s} {'physics steps/s':>16s} {'real-time factor':>17s}")
    for name, v in (("raw mujoco.mj_step loop", t_raw), ("run_rollout (the walking world)", t_world)):
        m = float(np.median(v))
        print(f"{name:40s} {med(v):24s} {n_phys / m:16,.0f} {sim_s / m:16.1f}x")
    against = f"x{np.median(ratio):.2f} [{min(ratio):.2f}, {max(ratio):.2f}]"
    print(f"the world against raw: {against} (the stabiliser, the sensors and the observations each control step)")
    return report.Row("walking world on a planned 20-step walk: run_rollout vs a raw mj_step loop, s", med(t_world), med(t_raw),
                      against, "", None)


if __name__ == "__main__":
    main()
