#!/usr/bin/env python
"""Limited-bandwidth motion estimation study (paper §4 Table 4, §5 Eq. 5 Tables 6-7).

Runs on the ground-truth frame table of a preset (``generator.plan.plan_frames``), with the
angles optionally corrupted by white Gaussian noise of ``--sigma`` degrees (then wrapped to the
arctan range [-90, 90)), and writes

* Table 4: the paper's four strategies (Ideal, A, B, C) on flatspin_a / flatspin_b, least
  squares with and without a rate hint, noiseless and noisy (mean ± std over seeds);
* the downlink study: error against the frame budget K for every strategy and estimator
  (batch least squares / sinusoid fit, Kalman filter) -> docs/figures/downlink_error_vs_budget.png
  and markdown tables;
* Tables 6-7 on ground truth: Eq. (5) fits of the conic sequence;
* aliasing: residual against candidate rate for uniform vs non-uniform sampling of the same
  budget -> docs/figures/downlink_aliasing.png, and a table of rate_candidates.

The markdown goes between ``<!-- table4:* -->``, ``<!-- downlink:* -->`` and
``<!-- aliasing:* -->`` markers of ``--out`` (read-modify-write, other sections untouched).

    python scripts/downlink_study.py [--preset paper] [--seeds 10] [--sigma 2.0] [--out docs/REPRODUCTION.md]
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from h2a_dataset.motion import (  # noqa: E402
    alias_spacing_deg_s,
    fit_rate,
    fit_sinusoid,
    is_ambiguous,
    kalman_rate,
    rate_candidates,
    suggest_accel_sigma,
    wrap_angle,
)
from h2a_dataset.sampling import (  # noqa: E402
    PAPER_STRATEGIES,
    All,
    EveryDt,
    FirstLast,
    Jittered,
    LastN,
    LowDiscrepancy,
    UniformRandom,
)

PERIOD = 180.0
BUDGETS = (4, 8, 16, 36, 64, 128, 256)
STRATEGY_ORDER = ("All", "FirstLast", "LastN", "EveryDt", "UniformRandom", "Jittered", "LowDiscrepancy")
PAPER_T4 = {  # paper Table 4, deg/s
    "Ideal": (1.0004, 0.9995), "A": (1.0004, 1.0039), "B": (0.9970, 0.9880), "C": (1.0004, 1.0001)}
PAPER_T67 = {"theta_in_deg": (30.5, 660.6), "theta_out_deg": (30.6, 571.4)}
#: accel_sigma of the flatspin Kalman filter: a mild random-walk allowance (deg/s^2 over 1 s).
FLATSPIN_ACCEL_SIGMA = 1e-4
#: the unhinted estimator scans rates up to this (deg/s); the 5 s frame clock aliases at 36 deg/s.
SCAN_MAX_RATE = 10.0
FIG_DIR = os.path.join(ROOT, "docs", "figures")


def log(msg: str) -> None:
    print(f"[downlink {time.strftime('%H:%M:%S')}] {msg}", flush=True)


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Case:
    """One sequence and angle: t, ground-truth angle, availability (not in eclipse)."""

    name: str
    kind: str  # "rate" or "sinusoid"
    t: np.ndarray
    gt: np.ndarray
    avail: np.ndarray
    true_rate: float  # |rate| for flatspin (deg/s); NaN for sinusoid

    @property
    def frame_step(self) -> float:
        return float(np.median(np.diff(self.t)))


def load_plan(preset: str) -> pd.DataFrame:
    from generator.config import load_preset
    from generator.plan import plan_frames

    table = plan_frames(load_preset(preset))
    cols = ["sequence_id", "tumble", "sun_case", "split", "time_s", "theta_in_deg", "theta_out_deg",
            "in_eclipse", "omega_body_rad_s"]
    df = table.select(cols).to_pandas()
    df["omega_deg_s"] = [float(np.degrees(np.linalg.norm(np.asarray(list(v), dtype=float)))) for v in df["omega_body_rad_s"]]
    return df.drop(columns=["omega_body_rad_s"])


def make_case(df: pd.DataFrame, sequence_id: str, angle: str, kind: str, name: str | None = None) -> Case:
    g = df[df["sequence_id"] == sequence_id].sort_values("time_s", kind="stable")
    if g.empty:
        raise SystemExit(f"downlink_study: sequence {sequence_id!r} not in the plan; it has "
                         f"{sorted(df['sequence_id'].unique())}")
    t = g["time_s"].to_numpy(np.float64)
    rate = float(g["omega_deg_s"].mean()) if kind == "rate" and "omega_deg_s" in g else float("nan")
    return Case(name or f"{sequence_id}:{angle}", kind, t, g[angle].to_numpy(np.float64),
                ~g["in_eclipse"].to_numpy(bool), rate)


def noisy(case: Case, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma <= 0:
        return case.gt.copy()
    return wrap_angle(case.gt + sigma * rng.standard_normal(case.gt.size), PERIOD)


# --------------------------------------------------------------------------- estimators


def rate_ls(t, a, hint):
    return fit_rate(t, a, PERIOD, rate_hint_deg_s=hint).rate_deg_s


def rate_scan(t, a):
    """Unhinted rate: rate_candidates within ±SCAN_MAX_RATE, the smallest |rate| among the
    rates that fit equally well (an Occam prior). Two samples fit any rate: the smallest-step
    unwrap (np.unwrap) is the only choice."""
    if t.size < 3:
        return fit_rate(t, a, PERIOD).rate_deg_s
    c = rate_candidates(t, a, SCAN_MAX_RATE, PERIOD)
    return c[0] if c else fit_rate(t, a, PERIOD).rate_deg_s


def rate_kalman(t, a, sigma, hint, accel=FLATSPIN_ACCEL_SIGMA):
    """Kalman filter with the rate prior the h2a motion CLI uses for a hint: σ such that 2σ
    fixes the branch over the largest gap."""
    big = float(np.max(np.diff(t))) if t.size > 1 else 1.0
    res = kalman_rate(t, a, max(sigma, 0.05), accel, PERIOD, rate0_deg_s=hint,
                      rate0_sigma_deg_s=PERIOD / (4 * big))
    return res.final_rate_deg_s


def strategies_for_budget(case: Case, k: int) -> dict[str, tuple[object, int | None]]:
    """Each strategy configured for budget k. EveryDt: the smallest whole number of frame
    steps whose lattice gives at most k available frames (pure uniform sampling, no thinning)."""
    step = case.frame_step
    m = max(1, int(math.floor((case.t[-1] - case.t[0]) / step / max(k, 1))))
    while True:
        s = EveryDt(dt_s=m * step, tol_s=None)
        n = s.select(case.t, case.avail, None).size
        if n <= k or m > case.t.size:
            break
        m += 1
    while m > 1 and EveryDt(dt_s=(m - 1) * step).select(case.t, case.avail, None).size <= k:
        m -= 1
    return {
        "All": (All(), k),
        "FirstLast": (FirstLast(), k),
        "LastN": (LastN(k), k),
        "EveryDt": (EveryDt(dt_s=m * step), k),
        "UniformRandom": (UniformRandom(), k),
        "Jittered": (Jittered(), k),
        "LowDiscrepancy": (LowDiscrepancy(), k),
    }


def _true_rate_track(case: Case) -> np.ndarray:
    u = np.unwrap(case.gt, period=PERIOD)
    return np.gradient(u, case.t)


def downlink_errors(cases, budgets=BUDGETS, seeds=10, sigma=2.0, base_seed=0,
                    strategies=STRATEGY_ORDER, progress=True) -> pd.DataFrame:
    """The study's core: one row per case × estimator × strategy × budget × seed.

    Rate cases (flatspin): estimators ``LS+hint`` (fit_rate, hint = all-frame GT rate),
    ``LS scan`` (no hint: rate_scan) and ``KF`` (kalman_rate, hinted prior); error = ||est| − true|.
    Sinusoid cases (conic): ``sine a`` / ``sine 1/b`` (fit_sinusoid, |a − a_ref|, |1/b − 1/b_ref|
    against the all-frame ground-truth fit; NaN when fewer than 5 frames or no convergence) and
    ``KF`` (kalman_rate with suggest_accel_sigma; error = RMS of filtered rate − true dθ/dt from
    the third sample on). The noise realisation is shared by all strategies of a seed.
    """
    rows = []
    for ci, case in enumerate(cases):
        t0 = time.perf_counter()
        if case.kind == "rate":
            hint = fit_rate(case.t[case.avail], case.gt[case.avail], PERIOD).rate_deg_s
            truth = abs(hint) if not math.isfinite(case.true_rate) else case.true_rate
        else:
            ref = fit_sinusoid(case.t[case.avail], case.gt[case.avail])
            accel = suggest_accel_sigma(ref.a_deg, ref.b_rad_s)
            true_rate = _true_rate_track(case)
        for seed in range(seeds):
            meas = noisy(case, sigma, np.random.default_rng(np.random.SeedSequence([base_seed, seed, 7, ci])))
            for si, sname in enumerate(strategies):
                for k in budgets:
                    strat, budget = strategies_for_budget(case, k)[sname]
                    rng = np.random.default_rng(np.random.SeedSequence([base_seed, seed, si, k, ci]))
                    idx = strat.select(case.t, case.avail, budget, rng)
                    t, a = case.t[idx], meas[idx]
                    base = dict(case=case.name, strategy=sname, K=k, seed=seed, n=int(idx.size))
                    if case.kind == "rate":
                        if idx.size < 2:
                            errs = {"LS+hint": np.nan, "LS scan": np.nan, "KF": np.nan}
                        else:
                            errs = {
                                "LS+hint": abs(abs(rate_ls(t, a, hint)) - truth),
                                "LS scan": abs(abs(rate_scan(t, a)) - truth),
                                "KF": abs(abs(rate_kalman(t, a, sigma, hint)) - truth),
                            }
                    else:
                        errs = {"sine a": np.nan, "sine 1/b": np.nan, "KF": np.nan}
                        if idx.size >= 5:
                            try:
                                with warnings.catch_warnings():
                                    warnings.simplefilter("ignore")
                                    f = fit_sinusoid(t, a)
                                errs["sine a"] = abs(f.a_deg - ref.a_deg)
                                errs["sine 1/b"] = abs(f.inv_b_s - ref.inv_b_s)
                            except (RuntimeError, ValueError):
                                pass
                        if idx.size >= 3:
                            big = float(np.max(np.diff(t)))
                            kr = kalman_rate(t, a, max(sigma, 0.05), accel, PERIOD, rate0_deg_s=0.0,
                                             rate0_sigma_deg_s=min(0.2, PERIOD / (4 * big)))
                            d = kr.rate_deg_s[2:] - true_rate[idx][2:]
                            errs["KF"] = float(np.sqrt(np.mean(d**2)))
                    for est, e in errs.items():
                        rows.append({**base, "estimator": est, "error": float(e)})
        if progress:
            log(f"downlink: {case.name} done ({seeds} seeds × {len(strategies)} strategies × {len(budgets)} budgets) "
                f"in {time.perf_counter() - t0:.1f} s")
    return pd.DataFrame(rows)


def summarize(errors: pd.DataFrame) -> pd.DataFrame:
    """Median |error| over seeds per case × estimator × strategy × K, with the frame count."""
    g = errors.groupby(["case", "estimator", "strategy", "K"], sort=False)
    out = g.agg(median=("error", lambda e: float(np.nanmedian(e)) if np.isfinite(e).any() else np.nan),
                n=("n", "median"), fail=("error", lambda e: float(np.mean(~np.isfinite(e)))))
    return out.reset_index()


# --------------------------------------------------------------------------- Table 4


def table4(cases: dict[str, Case], seeds: int, sigma: float) -> list[dict]:
    rows = []
    for label, key in (("Ideal", "Ideal"), ("A", "A"), ("B", "B"), ("C", "C")):
        strat = PAPER_STRATEGIES[key]
        row = {"strategy": label}
        for ci, (cname, case) in enumerate(cases.items()):
            idx = strat.select(case.t, case.avail, None, np.random.default_rng(0))
            hint = fit_rate(case.t[case.avail], case.gt[case.avail], PERIOD).rate_deg_s
            t = case.t[idx]
            row[f"{cname}_n"] = idx.size
            row[f"{cname}_gt_hint"] = abs(rate_ls(t, case.gt[idx], hint))
            row[f"{cname}_gt_nohint"] = abs(rate_ls(t, case.gt[idx], None))
            h, nh = [], []
            for s in range(seeds):
                m = noisy(case, sigma, np.random.default_rng(np.random.SeedSequence([0, s, 7, ci])))[idx]
                h.append(abs(rate_ls(t, m, hint)))
                nh.append(abs(rate_ls(t, m, None)))
            row[f"{cname}_noisy_hint"] = (float(np.mean(h)), float(np.std(h)))
            row[f"{cname}_noisy_nohint"] = (float(np.mean(nh)), float(np.std(nh)))
            row[f"{cname}_paper"] = PAPER_T4[label][ci]
            row[f"{cname}_span"] = float(t[-1] - t[0])
        rows.append(row)
    return rows


def table4_md(rows, cases, seeds, sigma, sun, preset) -> str:
    names = list(cases)
    c0 = cases[names[0]]
    lines = [
        "## Table 4 (our run): flatspin rate from the paper's four sampling strategies",
        "",
        f"- ground truth of preset **{preset}**, sun case **{sun}** (the test sun case; the paper does not say which), "
        f"{c0.t.size} frames at {c0.frame_step:g} s over one orbit ({c0.t[-1] - c0.t[0]:.0f} s); "
        f"{int((~c0.avail).sum())} frames in eclipse (one contiguous block at the end) are unavailable to every strategy, "
        f"so the usable span is {c0.t[c0.avail][-1] - c0.t[c0.avail][0]:.0f} s",
        "- flatspin_a: θ_in advances; flatspin_b: θ_out advances. The sign depends on the viewpoint, so |rate| is reported",
        "- estimator: `motion.fit_rate` (least squares on the unwrapped angle, wrap period 180°). "
        "**hint**: each gap takes the branch nearest ω̂·Δt with ω̂ = the all-frame ground-truth rate "
        "(what `h2a motion --rate-hint gt` does and what the paper's Table 4 implicitly assumes); "
        "**no hint**: smallest-step `np.unwrap`",
        f"- noisy: ground truth + N(0, {sigma:g}°) white noise, wrapped to [−90°, 90°), {seeds} seeds, mean ± std",
        "",
        "| strategy | frames (a / b) | paper a | paper b | GT hint a | GT hint b | GT no hint a | GT no hint b "
        f"| σ={sigma:g}° hint a | σ={sigma:g}° hint b | σ={sigma:g}° no hint a | σ={sigma:g}° no hint b |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        "| Ground truth | — | 1.0000 | 1.0000 | " + " | ".join(f"{cases[n].true_rate:.4f}" for n in names) + " | — | — | — | — | — | — |",
    ]
    label = {"Ideal": "(Ideal) All", "A": "(A) First/Last", "B": "(B) Last 36", "C": "(C) Every 120 s"}
    for r in rows:
        pm = lambda v: f"{v[0]:.5f} ± {v[1]:.5f}"  # noqa: E731
        lines.append(
            f"| {label[r['strategy']]} | {r[names[0] + '_n']} / {r[names[1] + '_n']} "
            f"| {r[names[0] + '_paper']:.4f} | {r[names[1] + '_paper']:.4f} "
            f"| {r[names[0] + '_gt_hint']:.4f} | {r[names[1] + '_gt_hint']:.4f} "
            f"| {r[names[0] + '_gt_nohint']:.4f} | {r[names[1] + '_gt_nohint']:.4f} "
            f"| {pm(r[names[0] + '_noisy_hint'])} | {pm(r[names[1] + '_noisy_hint'])} "
            f"| {pm(r[names[0] + '_noisy_nohint'])} | {pm(r[names[1] + '_noisy_nohint'])} |")
    lines += [
        "",
        "All values in deg/s. **Reading.** On noiseless ground truth every hinted strategy returns the true rate "
        "exactly (the motion is an exact constant-rate spin), so the paper's spread (0.9880 … 1.0039) comes from its "
        "network's prediction errors, which are correlated in time, not from the sampling itself. With white noise the "
        "ranking the paper reports appears: the long-baseline strategies (Ideal, A, C) stay within ~1e-3 deg/s, and "
        "B (36 consecutive frames spanning only "
        f"{rows[2][names[0] + '_span']:.0f} s) is worst by an order of magnitude. **Without a hint A and C are aliased**: C's "
        "120 s gaps move the angle by 120° > 90°, so the smallest-step unwrap returns 0.5 deg/s (the −0.5 deg/s alias; "
        "C's samples are on a 120 s lattice, whose aliases are 1.5 deg/s apart), and A's two frames fit any rate "
        "(Δθ + k·180°)/Δt, so the unwrap returns the k = 0 branch, ≈ 0.02 deg/s. The paper's C = 1.0004 therefore "
        "needs prior knowledge of the branch.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- Tables 6-7


def table67_rows(df: pd.DataFrame, seq: str):
    g = df[df["sequence_id"] == seq].sort_values("time_s")
    t = g["time_s"].to_numpy(float)
    masks = {
        "whole sequence, all frames": np.ones(t.size, bool),
        "whole sequence, out of eclipse": ~g["in_eclipse"].to_numpy(bool),
        "test block, all frames": g["split"].to_numpy() == "test",
        "test block, out of eclipse": (g["split"].to_numpy() == "test") & ~g["in_eclipse"].to_numpy(bool),
    }
    rows = []
    for ang in ("theta_in_deg", "theta_out_deg"):
        a = g[ang].to_numpy(float)
        for mname, m in masks.items():
            f = fit_sinusoid(t[m], a[m])
            rows.append(dict(angle=ang, frames=mname, n=int(m.sum()), span=float(t[m][-1] - t[m][0]), fit=f))
    return rows


def table67_md(rows, seq) -> str:
    lines = [
        f"### Tables 6-7 on ground truth: Eq. (5) fit of `{seq}`",
        "",
        "`motion.fit_sinusoid` (Lomb–Scargle start, curve_fit) of the ground-truth angles; the paper's GT column "
        "next to ours. R² and RMSE are of the fit to the ground-truth series (the paper leaves them blank for GT).",
        "",
        "| angle | frames | n | span (s) | a [°] ours | a [°] paper | 1/b [s] ours | 1/b [s] paper | c [rad] | d [°] | R² | RMSE [°] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        f = r["fit"]
        pa, pb = PAPER_T67[r["angle"]]
        name = "θ_in" if r["angle"] == "theta_in_deg" else "θ_out"
        lines.append(f"| {name} | {r['frames']} | {r['n']} | {r['span']:.0f} | {f.a_deg:.2f} ± {f.a_se:.2f} | {pa} "
                     f"| {f.inv_b_s:.1f} ± {f.inv_b_se:.1f} | {pb} | {f.c_rad:.3f} | {f.d_deg:.2f} | {f.r2:.4f} | {f.rmse_deg:.2f} |")
    lines += [
        "",
        "θ_in matches the paper (a ≈ 30.5-30.7°, 1/b ≈ 660.5 s). Our θ_out has the same frequency as θ_in "
        "(1/b ≈ 660 s, not the paper's 571.4 s): in our conic model (docs/conventions.md) both image angles are "
        "driven by the same precession-rate harmonic; the paper's different θ_out frequency implies a tumble or "
        "camera geometry it does not describe. The fit is not exactly sinusoidal (R² 0.9994, RMSE ≈ 0.5°): the "
        "arctan projection of the cone adds harmonics.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- aliasing


def residual_scan(t, a, rates, period=PERIOD):
    """RMS wrapped residual of θ − ω·t about its best offset, per candidate ω (vectorised)."""
    out = np.empty(rates.size)
    chunk = max(1, int(2e6 // t.size))
    for i in range(0, rates.size, chunk):
        w = rates[i:i + chunk, None]
        r = a[None, :] - w * t[None, :]
        ph = np.exp(2j * np.pi * r / period)
        off = np.angle(ph.mean(axis=1)) * period / (2 * np.pi)
        out[i:i + chunk] = np.sqrt(np.mean(wrap_angle(r - off[:, None], period) ** 2, axis=1))
    return out


def aliasing(cases: dict[str, Case], sigma: float, fig_path: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    case = cases["flatspin_a"]
    c_idx = PAPER_STRATEGIES["C"].select(case.t, case.avail, None)
    k = int(c_idx.size)
    rng = np.random.default_rng(np.random.SeedSequence([0, 11]))
    j_idx = Jittered().select(case.t, case.avail, k, rng)
    ld_idx = LowDiscrepancy(shift=0.0).select(case.t, case.avail, k)
    meas = noisy(case, sigma, np.random.default_rng(np.random.SeedSequence([0, 0, 7])))
    # a 1 s clock over 10 min at 1 deg/s, and the same count at irregular (continuous) times
    t1 = np.arange(0.0, 600.0, 1.0)
    t1j = np.sort(np.random.default_rng(np.random.SeedSequence([0, 12])).uniform(0.0, 600.0, t1.size))
    true1 = float(np.sign(fit_rate(case.t[case.avail], case.gt[case.avail]).rate_deg_s))
    rng_n = np.random.default_rng(np.random.SeedSequence([0, 13]))
    designs = [
        ("C: every 120 s (flatspin_a, GT)", case.t[c_idx], case.gt[c_idx], 5.0),
        (f"C: every 120 s, σ={sigma:g}°", case.t[c_idx], meas[c_idx], 5.0),
        (f"Jittered, same budget ({k}), GT", case.t[j_idx], case.gt[j_idx], 5.0),
        (f"Jittered, same budget, σ={sigma:g}°", case.t[j_idx], meas[j_idx], 5.0),
        (f"LowDiscrepancy, same budget, σ={sigma:g}°", case.t[ld_idx], meas[ld_idx], 5.0),
        ("A: first/last (2 frames), GT", case.t[[c_idx[0], case.avail.nonzero()[0][-1]]], None, 5.0),
        ("every 1 s, 600 frames, 1 deg/s", t1, wrap_angle(true1 * t1), 400.0),
        (f"every 1 s, σ={sigma:g}°", t1, wrap_angle(true1 * t1 + sigma * rng_n.standard_normal(t1.size)), 400.0),
        ("600 irregular times in 600 s, 1 deg/s", t1j, wrap_angle(true1 * t1j), 400.0),
    ]
    rows = []
    for name, t, a, wmax in designs:
        if a is None:  # two frames: rate_candidates needs 3; list the branches directly
            ai = case.gt[[c_idx[0], case.avail.nonzero()[0][-1]]]
            dt = t[1] - t[0]
            cands = sorted(((ai[1] - ai[0]) + kk * PERIOD) / dt for kk in range(-200, 201)
                           if abs(((ai[1] - ai[0]) + kk * PERIOD) / dt) <= wmax)
            rows.append(dict(design=name, n=2, spacing=PERIOD / dt, amb=True, cands=sorted(cands, key=abs), wmax=wmax))
            continue
        sp = alias_spacing_deg_s(t, PERIOD)
        cands = rate_candidates(t, a, wmax, PERIOD)
        rows.append(dict(design=name, n=int(t.size), spacing=sp, amb=is_ambiguous(t, a, wmax, PERIOD),
                         cands=cands, wmax=wmax))
        log(f"aliasing: {name}: {len(cands)} candidate(s) within ±{wmax:g} deg/s")

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    w = np.linspace(-4.0, 4.0, 16001)
    for (name, t, a), style in zip([designs[0][:3], designs[1][:3], designs[2][:3], designs[3][:3]],
                                   ["C0-", "C0:", "C3-", "C3:"]):
        axes[0].plot(w, residual_scan(t, a, w), style, lw=1, label=name)
    axes[0].set_xlabel("candidate rate ω (deg/s)")
    axes[0].set_ylabel("RMS wrapped residual of θ − ωt (deg)")
    axes[0].set_title(f"one orbit of flatspin_a (true {true1:+.0f} deg/s), {k} frames")
    axes[0].axvline(true1, color="k", lw=0.5)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_ylim(0, 60)
    w1 = np.linspace(-400.0, 400.0, 40001)
    for (name, t, a, _), style in zip([designs[6], designs[8]], ["C0-", "C3-"]):
        axes[1].plot(w1, residual_scan(t, a, w1), style, lw=0.8, label=name)
    axes[1].set_xlabel("candidate rate ω (deg/s)")
    axes[1].set_title("an image every 1 s vs irregular times (wrap period 180°)")
    axes[1].axvline(true1, color="k", lw=0.5)
    axes[1].legend(fontsize=7, loc="upper right")
    axes[1].set_ylim(0, 60)
    fig.tight_layout()
    fig.savefig(fig_path, dpi=110)
    plt.close(fig)
    return rows, k


def aliasing_md(rows, k, fig_rel, sigma) -> str:
    lines = [
        "## Aliasing: uniform vs non-uniform sampling (paper §4)",
        "",
        f"![residual vs candidate rate]({fig_rel})",
        "",
        "Left: the RMS wrapped residual of θ − ω·t (best offset) against the candidate rate ω, for paper C "
        f"(one frame per 120 s, {k} frames out of eclipse) and for `Jittered` with the same budget, on flatspin_a. "
        "C's samples sit on a 120 s lattice, so every ω + k·1.5 deg/s fits exactly as well as the true rate "
        "(zero residual on ground truth); the jittered picks share only the 5 s frame clock (aliases 36 deg/s "
        "apart) and leave one minimum in ±4 deg/s. Right: the same with an image every 1 s at 1 deg/s: aliases every "
        "180 deg/s (the wrap period over the 1 s step), not the paper's loose \"[1, 2 … 10 …]\"; 600 irregular time stamps "
        "over the same 600 s leave only the true rate.",
        "",
        "`rate_candidates` (all rates within ±max that fit as well as the best, `motion.py`) and "
        "`alias_spacing_deg_s` (P/Δ of the common lattice Δ of the sample times; none = no lattice):",
        "",
        "| design | frames | alias spacing (deg/s) | scan ±max (deg/s) | ambiguous | candidate rates (deg/s) |",
        "|---|---:|---:|---:|---|---|",
    ]
    for r in rows:
        sp = "none" if r["spacing"] is None else f"{r['spacing']:.4g}"
        c = r["cands"]
        cs = ", ".join(f"{x:+.4f}" for x in c[:8]) + (f", … ({len(c)} in all)" if len(c) > 8 else "")
        lines.append(f"| {r['design']} | {r['n']} | {sp} | {r['wmax']:g} | {'yes' if r['amb'] else 'no'} | {cs} |")
    lines += [
        "",
        "The true rate is −1 deg/s in this viewpoint's θ_in (the 1 s designs use the same sign). Uniform sampling below "
        "Nyquist (C: |ω| must stay under 0.75 deg/s) cannot be rescued by more data of the same design, only by a "
        f"prior (the Table 4 hint) or by breaking the lattice. With {sigma:g}° noise the jittered design still "
        "returns a single candidate. That is what the paper means by \"a non uniform sampling rate could "
        "theoretically exclude higher order harmonics\". In the downlink study this shows as the `LS scan` "
        "(no hint) panel: EveryDt stays at its alias while Jittered/LowDiscrepancy/UniformRandom converge.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- downlink report


PANELS = [  # (case, estimator, ylabel)
    ("flatspin_a", "LS+hint", "||ω̂| − 1| (deg/s)"),
    ("flatspin_a", "LS scan", "||ω̂| − 1| (deg/s)"),
    ("flatspin_a", "KF", "||ω̂| − 1| (deg/s)"),
    ("flatspin_b", "LS+hint", "||ω̂| − 1| (deg/s)"),
    ("flatspin_b", "LS scan", "||ω̂| − 1| (deg/s)"),
    ("flatspin_b", "KF", "||ω̂| − 1| (deg/s)"),
    ("conic θ_in", "sine a", "|a − a_ref| (deg)"),
    ("conic θ_in", "sine 1/b", "|1/b − 1/b_ref| (s)"),
    ("conic θ_in", "KF", "RMS rate error (deg/s)"),
]


def plot_downlink(summary: pd.DataFrame, path: str, sigma: float, seeds: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(15, 12))
    markers = dict(zip(STRATEGY_ORDER, "os^vDxP"))
    for ax, (case, est, ylab) in zip(axes.ravel(), PANELS):
        sub = summary[(summary["case"] == case) & (summary["estimator"] == est)]
        for s in STRATEGY_ORDER:
            d = sub[sub["strategy"] == s].sort_values("K")
            d = d[np.isfinite(d["median"]) & (d["median"] > 0)]
            if len(d):
                ax.loglog(d["K"], d["median"], marker=markers[s], ms=4, lw=1, label=s,
                          color=f"C{STRATEGY_ORDER.index(s)}")
        ax.set_title(f"{case}: {est}", fontsize=10)
        ax.set_xlabel("budget K (frames)")
        ax.set_ylabel(ylab)
        ax.grid(True, which="both", lw=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Downlink study: median error over {seeds} seeds vs frame budget, noise σ = {sigma:g}° "
                 "(paper preset ground truth, sun case C)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fmt(v, est):
    if not np.isfinite(v):
        return "—"
    return f"{v:.3g}" if est in ("sine a", "sine 1/b") else f"{v:.2e}"


def downlink_md(summary, budgets, seeds, sigma, fig_rel, t67, preset, runtime_s, cmd) -> str:
    lines = [
        "## Downlink study (our run): motion error against the frame budget",
        "",
        f"- command: `{cmd}` ({runtime_s:.0f} s on this machine, CPU)",
        f"- ground truth of preset **{preset}**, sun case C, plus white noise σ = {sigma:g}° wrapped to [−90°, 90°); "
        f"{seeds} seeds, the same noise realisation for every strategy of a seed (independent between cases); "
        "eclipse frames are unavailable",
        "- cases: flatspin_a θ_in and flatspin_b θ_out (one orbit, 5 s frames, usable span ≈ 3700 s), "
        "conic θ_in (≈ 3 orbits, 5.2 s frames, three eclipse gaps)",
        "- strategies at budget K: All (thinned evenly by rank), FirstLast (always 2), LastN(K), EveryDt (the "
        "smallest whole number of frame steps whose lattice gives ≤ K available frames), UniformRandom, Jittered, "
        "LowDiscrepancy (golden step, random shift)",
        "- estimators, flatspin: **LS+hint** `fit_rate` with the all-frame ground-truth rate as unwrap hint; "
        f"**LS scan** no hint: `rate_candidates` within ±{SCAN_MAX_RATE:g} deg/s, smallest |rate| among the equally "
        "good fits (two frames: smallest-step unwrap); **KF** `kalman_rate`, σ_meas = σ, "
        f"accel σ = {FLATSPIN_ACCEL_SIGMA:g} deg/s², rate prior = hint ± 180°/(4·largest gap) (as `h2a motion`); "
        "error = ||ω̂| − 1 deg/s|",
        "- estimators, conic: **sine** `fit_sinusoid` (Eq. 5), errors |a − a_ref| and |1/b − 1/b_ref| against the fit "
        "to all ground-truth frames out of eclipse (needs ≥ 5 frames: '—' otherwise); **KF** `kalman_rate` with "
        "`suggest_accel_sigma(a_ref, b_ref)`, rate prior 0 ± min(0.2, 180°/(4·largest gap)) deg/s, error = RMS of "
        "the filtered rate minus the true dθ/dt from the third sample on",
        "- table cells: **median** |error| over seeds (robust to the few alias/failed fits; the figure shows the same)",
        "",
        f"![error vs budget]({fig_rel})",
        "",
    ]
    for case, est, ylab in PANELS:
        sub = summary[(summary["case"] == case) & (summary["estimator"] == est)]
        lines += [f"**{case}, {est}** — median {ylab}", "",
                  "| strategy | " + " | ".join(f"K={k}" for k in budgets) + " |",
                  "|---|" + "---:|" * len(budgets)]
        for s in STRATEGY_ORDER:
            d = sub[sub["strategy"] == s].set_index("K")
            cells = []
            for k in budgets:
                if k in d.index:
                    v, n = float(d.loc[k, "median"]), int(d.loc[k, "n"])
                    cells.append(_fmt(v, est) + (f" (n={n})" if s in ("FirstLast", "EveryDt") and n != k else ""))
                else:
                    cells.append("—")
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [_downlink_findings(summary, budgets), "", t67]
    return "\n".join(lines)


def _med(summary, case, est, strat, k):
    d = summary[(summary["case"] == case) & (summary["estimator"] == est) & (summary["strategy"] == strat) & (summary["K"] == k)]
    return float(d["median"].iloc[0]) if len(d) else float("nan")


def _downlink_findings(summary, budgets) -> str:
    kmax, k36 = max(budgets), 36 if 36 in budgets else budgets[len(budgets) // 2]
    f = "flatspin_a"
    parts = [
        "**Findings.**",
        f"(1) With a hint, the batch fit's error is set by the time baseline, not the frame count: at K={k36} "
        f"EveryDt/Jittered/LowDiscrepancy reach {_med(summary, f, 'LS+hint', 'Jittered', k36):.1e} deg/s, "
        f"LastN {_med(summary, f, 'LS+hint', 'LastN', k36):.1e} (paper B), and FirstLast with only 2 frames "
        f"{_med(summary, f, 'LS+hint', 'FirstLast', k36):.1e}. Spread strategies fall roughly as K^-1/2 "
        f"(K={kmax}: {_med(summary, f, 'LS+hint', 'Jittered', kmax):.1e}); LastN improves as K^-3/2 only because its "
        "span grows with K.",
        f"(2) Without a hint (LS scan), EveryDt stays aliased whenever its step exceeds 90 s at 1 deg/s "
        f"(K={k36}: {_med(summary, f, 'LS scan', 'EveryDt', k36):.2f} deg/s error; All thinned evenly by rank is "
        f"nearly a lattice and fails the same way: {_med(summary, f, 'LS scan', 'All', k36):.2f}) while the non-uniform strategies "
        f"recover the rate once K is moderate (Jittered K={k36}: {_med(summary, f, 'LS scan', 'Jittered', k36):.1e}); "
        "at very small K every design is ambiguous (too few samples to exclude the aliases).",
        f"(3) The Kalman filter (true gaps, hinted prior, accel σ {FLATSPIN_ACCEL_SIGMA:g} deg/s²) reaches "
        f"{_med(summary, f, 'KF', 'Jittered', k36):.1e} deg/s at K={k36} (Jittered) and "
        f"{_med(summary, f, 'KF', 'Jittered', kmax):.1e} at K={kmax}: its final rate is a filtered, instantaneous "
        "estimate whose random-walk allowance makes it noisier than the batch fit of an exactly constant spin; "
        "its advantage is that it runs online on whatever gaps arrive, and it picks the branch from its own "
        "prediction.",
        f"(4) Conic: the sinusoid needs coverage of several cycles. At K={k36} Jittered gives |Δa| = "
        f"{_med(summary, 'conic θ_in', 'sine a', 'Jittered', k36):.2g}° and |Δ(1/b)| = "
        f"{_med(summary, 'conic θ_in', 'sine 1/b', 'Jittered', k36):.2g} s; LastN (a burst covering a fraction of a "
        f"cycle) gives {_med(summary, 'conic θ_in', 'sine 1/b', 'LastN', k36):.3g} s, and EveryDt at K=8 "
        f"{_med(summary, 'conic θ_in', 'sine 1/b', 'EveryDt', 8):.3g} s.",
        f"(5) The constant-rate Kalman filter on the cone keeps an RMS rate error of "
        f"{_med(summary, 'conic θ_in', 'KF', 'Jittered', kmax):.1e} deg/s even at K={kmax}, against a true rate RMS of "
        "a·b/√2 ≈ 0.033 deg/s: with 2° noise it follows the cone's rate only coarsely, and the batch sinusoid "
        "(Eq. 5) is the better estimator for a periodic motion.",
    ]
    return " ".join(parts)


# --------------------------------------------------------------------------- markdown sections


def replace_section(text: str, name: str, body: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    pat = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if pat.search(text):
        return pat.sub(lambda _: block, text, count=1)
    return text.rstrip("\n") + "\n\n" + block + "\n"


def write_sections(path: str, sections: dict[str, str]) -> None:
    """Read-modify-write just before writing: only our marked sections change."""
    text = open(path, encoding="utf-8").read() if os.path.exists(path) else "# Reproduction\n"
    for name, body in sections.items():
        text = replace_section(text, name, body)
    tmp = path + ".downlink.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--sigma", type=float, default=2.0, help="angle noise, deg (the baseline error level)")
    p.add_argument("--sun", default="C", help="sun case of the sequences (default C, the test sun case)")
    p.add_argument("--budgets", default=",".join(map(str, BUDGETS)))
    p.add_argument("--out", default=os.path.join("docs", "REPRODUCTION.md"))
    p.add_argument("--fig-dir", default=FIG_DIR)
    args = p.parse_args(argv)
    if args.seeds < 1 or args.sigma < 0:
        p.error("--seeds must be >= 1 and --sigma >= 0")
    budgets = tuple(int(x) for x in args.budgets.split(","))
    t_start = time.perf_counter()
    os.makedirs(args.fig_dir, exist_ok=True)

    log(f"planning preset {args.preset!r} (ground truth only, no rendering)")
    df = load_plan(args.preset)
    sun = args.sun
    cases = {
        "flatspin_a": make_case(df, f"flatspin_a-{sun}", "theta_in_deg", "rate", "flatspin_a"),
        "flatspin_b": make_case(df, f"flatspin_b-{sun}", "theta_out_deg", "rate", "flatspin_b"),
    }
    conic = make_case(df, f"conic-{sun}", "theta_in_deg", "sinusoid", "conic θ_in")
    log(f"planned {len(df)} frames in {time.perf_counter() - t_start:.1f} s")

    t4 = table4(cases, args.seeds, args.sigma)
    for r in t4:
        log("table4 " + r["strategy"] + ": " + ", ".join(
            f"{n} hint {r[n + '_gt_hint']:.4f} nohint {r[n + '_gt_nohint']:.4f} noisy {r[n + '_noisy_hint'][0]:.4f}"
            f"±{r[n + '_noisy_hint'][1]:.4f}" for n in cases))
    t4md = table4_md(t4, cases, args.seeds, args.sigma, sun, args.preset)

    t67 = table67_rows(df, f"conic-{sun}")
    for r in t67:
        log(f"table67 {r['angle']} {r['frames']}: a={r['fit'].a_deg:.2f} 1/b={r['fit'].inv_b_s:.1f} R2={r['fit'].r2:.4f}")
    t67md = table67_md(t67, f"conic-{sun}")

    alias_fig = os.path.join(args.fig_dir, "downlink_aliasing.png")
    arows, k = aliasing(cases, args.sigma, alias_fig)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    rel = lambda pth: os.path.relpath(os.path.abspath(pth), out_dir).replace(os.sep, "/")  # noqa: E731
    amd = aliasing_md(arows, k, rel(alias_fig), args.sigma)
    log(f"aliasing figure -> {alias_fig}")

    errors = downlink_errors([cases["flatspin_a"], cases["flatspin_b"], conic], budgets, args.seeds, args.sigma)
    summary = summarize(errors)
    dl_fig = os.path.join(args.fig_dir, "downlink_error_vs_budget.png")
    plot_downlink(summary, dl_fig, args.sigma, args.seeds)
    log(f"downlink figure -> {dl_fig}")
    runtime = time.perf_counter() - t_start
    cmd = "python scripts/downlink_study.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in (("preset", args.preset), ("seeds", args.seeds), ("sigma", args.sigma)))
    dmd = downlink_md(summary, budgets, args.seeds, args.sigma, rel(dl_fig), t67md, args.preset, runtime, cmd)
    write_sections(args.out, {"table4": t4md, "downlink": dmd, "aliasing": amd})
    log(f"wrote table4/downlink/aliasing sections of {args.out} in {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
