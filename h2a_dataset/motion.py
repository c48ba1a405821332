"""Motion estimation from image-plane angles sampled at arbitrary times (paper §4, §5 Eq. 5).

The paper's image-plane angles θ_in, θ_out are arctangents of a ratio, so they live in
[−90°, 90°] and wrap with a period of 180°. A flatspin advances one of them linearly
(wrapping every 180 s at 1 deg/s); a cone swings both sinusoidally. The estimators here take
*any* subset of frames — whatever a bandwidth-limited downlink delivered — and so must handle
uneven gaps and the wrap explicitly:

* :func:`fit_rate` — least-squares line through the unwrapped angle (Table 4).
* :func:`fit_sinusoid` — Eq. (5) θ(t) = a·sin(b·t + c) + d (Tables 6-7), started from a
  Lomb–Scargle periodogram, which is defined for non-uniform samples.
* :func:`rate_candidates`, :func:`is_ambiguous`, :func:`alias_spacing_deg_s` — which rates
  the samples cannot tell apart (the aliasing of §4).
* :func:`kalman_rate` — a constant-rate Kalman filter that steps by the true gap between
  images (the "non-uniform Kalman filter" §4 recommends).
* :func:`motion_main` — the ``h2a motion`` command.

docs/motion.md gives the reasoning and the numbers.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import curve_fit
from scipy.signal import lombscargle

__all__ = [
    "RateFit",
    "SinusoidFit",
    "KalmanResult",
    "fit_rate",
    "fit_sinusoid",
    "rate_candidates",
    "is_ambiguous",
    "alias_spacing_deg_s",
    "kalman_rate",
    "suggest_accel_sigma",
    "wrap_angle",
    "motion_main",
]


# --------------------------------------------------------------------------- validation


def _vector(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D array of numbers, got {type(x).__name__}; "
                         "pass e.g. df['time_s'].to_numpy()") from None
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D (one value per frame), got shape {a.shape}; flatten or select one column")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}]={a[i]!r} is not finite ({bad.size} such value(s)); "
                         "drop frames without a valid time/angle before fitting")
    return a


def _series(t_s, angle_deg, min_n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validated (t, angle): equal lengths, finite, strictly increasing t, at least min_n."""
    t, a = _vector(t_s, "t_s"), _vector(angle_deg, "angle_deg")
    if t.size != a.size:
        raise ValueError(f"t_s and angle_deg must have the same length, got {t.size} and {a.size}; "
                         "pass one angle per time stamp")
    if t.size < min_n:
        raise ValueError(f"{what} needs at least {min_n} samples, got {t.size}; "
                         "pick more frames (a larger budget or another strategy)")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        raise ValueError(f"t_s must be strictly increasing: t_s[{i}]={t[i]!r} is not after t_s[{i - 1}]={t[i - 1]!r}; "
                         "sort the frames by time and drop duplicate times")
    return t, a


def _positive(x, name: str, allow_zero: bool = False) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {rel}, got {x!r}")
    return v


def wrap_angle(x, period_deg: float = 180.0):
    """Map angles to [−period/2, period/2) — the arctan range for period 180."""
    return np.mod(np.asarray(x, dtype=np.float64) + period_deg / 2.0, period_deg) - period_deg / 2.0


def _unwrap(t, a, period, rate_hint):
    """Unwrapped angle. Why a hint: between two sparse samples the angle may have advanced by
    any whole number of periods; without outside knowledge the smallest step (np.unwrap) is
    the only choice, and it is wrong whenever rate·gap exceeds half a period (120 s gaps at
    1 deg/s: 120° > 90°). With a hint ω̂ each gap takes the branch nearest ω̂·Δt."""
    if rate_hint is None:
        return np.unwrap(a, period=period)
    raw = np.diff(a)
    k = np.round((rate_hint * np.diff(t) - raw) / period)
    return a[0] + np.concatenate([[0.0], np.cumsum(raw + k * period)])


# --------------------------------------------------------------------------- rate (Table 4)


@dataclass(frozen=True)
class RateFit:
    """θ(t) ≈ rate·t + intercept on the unwrapped angle. ``rate_se_deg_s`` is NaN for n = 2
    (two points fix a line exactly and leave no residual to estimate the noise from)."""

    rate_deg_s: float
    rate_se_deg_s: float
    intercept_deg: float
    rmse_deg: float
    n: int


def fit_rate(t_s, angle_deg, period_deg: float = 180.0, rate_hint_deg_s: float | None = None) -> RateFit:
    """Least-squares rate of a (wrapping) angle from any subset of frames (paper Table 4).

    ``period_deg`` is the wrap period (180 for θ_in/θ_out). ``rate_hint_deg_s`` picks, gap by
    gap, the branch consistent with a prior rate (see ``_unwrap``); give it whenever a gap
    can exceed half a period at the expected rate. The intercept refers to t = 0.
    """
    t, a = _series(t_s, angle_deg, 2, "fit_rate")
    period = _positive(period_deg, "period_deg")
    if rate_hint_deg_s is not None:
        rate_hint_deg_s = float(rate_hint_deg_s)
        if not math.isfinite(rate_hint_deg_s):
            raise ValueError(f"rate_hint_deg_s must be finite or None, got {rate_hint_deg_s!r}")
    u = _unwrap(t, a, period, rate_hint_deg_s)
    tm, um = t.mean(), u.mean()
    sxx = float(np.sum((t - tm) ** 2))
    rate = float(np.sum((t - tm) * (u - um)) / sxx)
    res = u - (um + rate * (t - tm))
    ssr = float(np.sum(res**2))
    n = t.size
    se = math.sqrt(ssr / (n - 2) / sxx) if n > 2 else float("nan")
    return RateFit(rate, se, float(um - rate * tm), math.sqrt(ssr / n), n)


# --------------------------------------------------------------------------- sinusoid (Eq. 5)


@dataclass(frozen=True)
class SinusoidFit:
    """Eq. (5) θ(t) = a·sin(b·t + c) + d, canonical: a > 0, b > 0, c in [0, 2π).

    a, d in deg; b in rad/s; inv_b = 1/b in s (the unit of the paper's Tables 6-7); c in rad.
    ``*_se`` are 1-σ standard errors from the curve_fit covariance (scaled by the residual);
    ``inv_b_se`` follows by error propagation (b_se / b²). RMSE = sqrt(mean residual²).
    """

    a_deg: float
    b_rad_s: float
    inv_b_s: float
    c_rad: float
    d_deg: float
    r2: float
    rmse_deg: float
    n: int
    a_se: float
    b_se: float
    inv_b_se: float
    c_se: float
    d_se: float

    def predict(self, t_s) -> np.ndarray:
        return self.a_deg * np.sin(self.b_rad_s * np.asarray(t_s, dtype=np.float64) + self.c_rad) + self.d_deg


def _sine(t, a, b, c, d):
    return a * np.sin(b * t + c) + d


def _periodogram_grid(t, oversample: float, max_freqs: int) -> np.ndarray:
    """Angular frequencies for the start search. Why these limits: below half a cycle per span
    a sinusoid cannot be told from a trend; above π/min_gap even the closest pair of samples
    cannot resolve it; the step 2π/(oversample·span) is a fraction of the peak width 2π/span so
    the peak cannot fall between grid points. The grid stops at ``max_freqs`` points (cost is
    n × freqs); with 1 s frames over an orbit that still reaches periods of ~10 s."""
    span = t[-1] - t[0]
    lo, step = math.pi / span, 2 * math.pi / (oversample * span)
    hi = min(math.pi / float(np.min(np.diff(t))), lo + step * (max_freqs - 1))
    return lo + step * np.arange(max(int((hi - lo) / step) + 1, 2))


def _linear_at(t, y, b):
    """Best a, c, d at fixed b (linear in sin, cos, 1)."""
    m = np.column_stack([np.sin(b * t), np.cos(b * t), np.ones_like(t)])
    (p, q, d), *_ = np.linalg.lstsq(m, y, rcond=None)
    return math.hypot(p, q), math.atan2(q, p), d


def fit_sinusoid(t_s, angle_deg, *, unwrap_period_deg: float | None = None, n_starts: int = 3,
                 oversample: float = 5.0, max_freqs: int = 2000) -> SinusoidFit:
    """Fit Eq. (5) to samples at arbitrary times (paper Tables 6-7).

    A least-squares sinusoid fit has many local minima in b, so the start matters: the
    Lomb–Scargle periodogram (valid for uneven sampling) proposes the ``n_starts`` strongest
    peaks, a, c, d follow linearly at each, curve_fit refines all four, and the lowest
    residual wins. ``unwrap_period_deg`` (e.g. 180) unwraps first, for a cone whose swing
    crosses ±90°. Time is used as given, so c refers to t = 0 as in the paper.
    """
    t, y = _series(t_s, angle_deg, 5, "fit_sinusoid (4 parameters + 1 for the residual)")
    if unwrap_period_deg is not None:
        y = np.unwrap(y, period=_positive(unwrap_period_deg, "unwrap_period_deg"))
    freqs = _periodogram_grid(t, oversample, max_freqs)
    yc = y - y.mean()
    power = np.concatenate([lombscargle(t, yc, freqs[i:i + 64]) for i in range(0, freqs.size, 64)])
    peaks = np.flatnonzero(np.r_[True, power[1:] > power[:-1]] & np.r_[power[:-1] >= power[1:], True])
    starts = freqs[peaks[np.argsort(power[peaks])[::-1][:n_starts]]]
    best = None
    for b0 in starts:
        a0, c0, d0 = _linear_at(t, y, b0)
        try:
            p, cov = curve_fit(_sine, t, y, p0=[a0, b0, c0, d0], maxfev=4000)
        except RuntimeError:
            continue
        ssr = float(np.sum((y - _sine(t, *p)) ** 2))
        if best is None or ssr < best[0]:
            best = (ssr, p, cov)
    if best is None:
        raise RuntimeError("fit_sinusoid: curve_fit did not converge from any periodogram peak; "
                           "the samples may not contain a full half cycle")
    ssr, (a, b, c, d), cov = best
    if b < 0:  # a·sin(−|b|t + c) = −a·sin(|b|t − c)
        a, b, c = -a, -b, -c
    if a < 0:  # −a·sin(x) = a·sin(x + π)
        a, c = -a, c + math.pi
    c = math.fmod(c, 2 * math.pi) % (2 * math.pi)
    c = 0.0 if c >= 2 * math.pi else c  # −1e-17 % 2π rounds up to 2π
    se = np.sqrt(np.abs(np.diag(cov))) if np.all(np.isfinite(cov)) else np.full(4, np.nan)
    sst = float(np.sum((y - y.mean()) ** 2))
    return SinusoidFit(
        a_deg=float(a), b_rad_s=float(b), inv_b_s=float(1 / b), c_rad=float(c), d_deg=float(d),
        r2=float(1 - ssr / sst) if sst > 0 else float("nan"), rmse_deg=math.sqrt(ssr / t.size), n=t.size,
        a_se=float(se[0]), b_se=float(se[1]), inv_b_se=float(se[1] / b**2), c_se=float(se[2]), d_se=float(se[3]),
    )


# --------------------------------------------------------------------------- aliasing (§4)


def alias_spacing_deg_s(t_s, period_deg: float = 180.0, atol_s: float = 1e-6) -> float | None:
    """Rate spacing of exact aliases, or None when the times share no lattice.

    If every time is t0 + (integer)·Δ, rates ω and ω + period/Δ move the wrapped angle
    identically at every sample — no estimator can separate them. Δ is the approximate
    greatest common divisor of the gaps (Euclid with tolerance ``atol_s``). A 1 s clock gives
    180 deg/s for θ_in/θ_out; paper strategy C (120 s) gives 1.5 deg/s. None: the largest
    common Δ is below 1000·atol_s, i.e. no lattice coarser than the time-stamp resolution.
    """
    t = _vector(t_s, "t_s")
    period = _positive(period_deg, "period_deg")
    gaps = np.diff(t)
    if gaps.size == 0 or np.any(gaps <= 0):
        raise ValueError(f"alias_spacing_deg_s needs at least 2 strictly increasing times, got {t.size} "
                         f"(non-increasing at {np.flatnonzero(gaps <= 0)[:3].tolist()}); sort and drop duplicates")
    g = float(gaps.min())
    for x in gaps:
        a, b = float(x), g
        while b > atol_s:
            r = abs(a - b * round(a / b))
            if r <= atol_s:
                break
            a, b = b, r
        g = b
        if g < 1000 * atol_s:
            return None
    off = np.abs(gaps / g - np.round(gaps / g)) * g
    return period / g if np.all(off <= 10 * atol_s) else None


def rate_candidates(t_s, angle_deg, max_rate_deg_s: float, period_deg: float = 180.0,
                    tol_deg: float | None = None, oversample: float = 8.0) -> list[float]:
    """Every rate in [−max, max] deg/s that the samples fit as well as the best one.

    Scan: the phase coherence |mean exp(i·2π(θ_k − ω·t_k)/P)| (1 for a perfect fit at some
    offset) on a grid finer than its peak width P/span; each local maximum above half the
    highest (noise lowers all peaks alike; uniform-sampling sidelobes stay below ~0.22) is
    refined by :func:`fit_rate` with that rate as hint, and kept if its residual RMSE is
    within ``tol_deg`` (default 2 × the best RMSE + 1e-6·P, so noiseless aliases pass and
    noisy ones are judged relative to the noise). Sorted by |rate|, positive first on ties.

    With an image every 1 s and P = 180 a true 1 deg/s spin admits 1, 181, 361 … and
    −179, −359 … deg/s; with P = 360, 1, 361, … (the paper's "[1, 2 … 10 …]" list is loose).
    """
    t, a = _series(t_s, angle_deg, 3, "rate_candidates (2 samples fit any rate)")
    period = _positive(period_deg, "period_deg")
    wmax = _positive(max_rate_deg_s, "max_rate_deg_s")
    span = t[-1] - t[0]
    step = period / (oversample * span)
    grid = np.linspace(-wmax, wmax, int(math.ceil(2 * wmax / step)) + 1)
    z = np.exp(2j * np.pi * a / period)
    chunk = max(1, int(4e6 // t.size))
    coh = np.concatenate([np.abs(np.exp(-2j * np.pi * np.outer(grid[i:i + chunk], t) / period) @ z) / t.size
                          for i in range(0, grid.size, chunk)])
    peaks = np.flatnonzero(np.r_[True, coh[1:] > coh[:-1]] & np.r_[coh[:-1] >= coh[1:], True] & (coh >= 0.5 * coh.max()))
    fits = []
    for w in grid[peaks]:
        f = fit_rate(t, a, period, rate_hint_deg_s=w)
        if abs(f.rate_deg_s) <= wmax * (1 + 1e-9) + 1e-12:
            fits.append((f.rate_deg_s, f.rmse_deg))
    if not fits:
        return []
    tol = 2 * min(r for _, r in fits) + 1e-6 * period if tol_deg is None else _positive(tol_deg, "tol_deg", True)
    out: list[float] = []
    for w, r in sorted(fits, key=lambda x: (abs(x[0]), -x[0])):
        if r <= tol and all(abs(w - o) > step for o in out):
            out.append(float(w))
    return out


def is_ambiguous(t_s, angle_deg, max_rate_deg_s: float, period_deg: float = 180.0,
                 tol_deg: float | None = None) -> bool:
    """True when more than one rate within ±max fits (see :func:`rate_candidates`).

    It judges the data: samples on a lattice of step Δ alias the actual rate ω with
    ω + k·P/Δ, so they are flagged when one of those lies within ±max. Whether a sampling
    design is safe for *every* rate up to max is the Nyquist condition P/Δ > 2·max on
    :func:`alias_spacing_deg_s` (uniform sampling below Nyquist fails it). Samples with
    uneven gaps share no lattice coarser than the frame clock, so those aliases vanish.
    """
    return len(rate_candidates(t_s, angle_deg, max_rate_deg_s, period_deg, tol_deg)) > 1


# --------------------------------------------------------------------------- Kalman filter


@dataclass(frozen=True, eq=False)
class KalmanResult:
    """Per-step filtered estimates (after each measurement update) of a constant-rate filter.

    ``angle_deg`` is unwrapped (continuous); ``innovation_deg`` is the wrapped innovation
    actually used. ``branch_ambiguous`` is True where the prediction's 3σ (measurement
    included) exceeds half the wrap period, i.e. the filter could not tell which revolution
    the measurement belongs to and took the nearest one on trust — always the first step
    under the default diffuse rate prior. The final rate and its 1-σ are the last step's.
    """

    t_s: np.ndarray
    angle_deg: np.ndarray
    rate_deg_s: np.ndarray
    angle_sigma_deg: np.ndarray
    rate_sigma_deg_s: np.ndarray
    innovation_deg: np.ndarray
    branch_ambiguous: np.ndarray
    meas_sigma_deg: float = field(default=0.0)
    accel_sigma_deg_s2: float = field(default=0.0)

    @property
    def final_rate_deg_s(self) -> float:
        return float(self.rate_deg_s[-1])

    @property
    def final_rate_sigma_deg_s(self) -> float:
        return float(self.rate_sigma_deg_s[-1])


def suggest_accel_sigma(a_deg: float, b_rad_s: float) -> float:
    """accel_sigma for tracking a sinusoid a·sin(b·t + c) with the constant-rate model.

    Why: the rate a·b·cos(·) wanders by about its own RMS a·b/√2 within 1/b seconds, so a
    rate random walk with variance growth q·Δ needs q ≈ a²·b³/2 (deg²/s³); with the 1 s
    reference of :func:`kalman_rate`, accel_sigma = sqrt(q). Paper θ_in cone (a = 30.5°,
    1/b = 660.6 s): ≈ 1.3e-3 deg/s².
    """
    return math.sqrt(_positive(a_deg, "a_deg") ** 2 * _positive(b_rad_s, "b_rad_s") ** 3 / 2.0)


def kalman_rate(t_s, angle_deg, meas_sigma_deg: float, accel_sigma_deg_s2: float, period_deg: float = 180.0, *,
                rate0_deg_s: float = 0.0, rate0_sigma_deg_s: float = 1e3) -> KalmanResult:
    """Constant-rate Kalman filter on (angle, rate) stepping by the true gap between images.

    Model (documented in docs/motion.md):

    * state x = [θ (deg, unwrapped), θ̇ (deg/s)], F(Δ) = [[1, Δ], [0, 1]] for the actual gap Δ;
    * process noise: white angular acceleration of spectral density q = accel_sigma² × 1 s
      (deg²/s³), integrated exactly over the gap: Q(Δ) = q·[[Δ³/3, Δ²/2], [Δ²/2, Δ]]. This is
      the only Q whose effect is independent of how a stretch of time is split into steps,
      which is what makes uneven gaps correct. accel_sigma = 0 gives recursive least squares
      (identical to :func:`fit_rate` with a hint); for cones use :func:`suggest_accel_sigma`.
    * measurement z = wrap(θ) + v, v ~ N(0, meas_sigma²); the innovation is wrapped to
      [−P/2, P/2), which is how the 180° jump of the arctan is crossed.
    * prior: θ0 = first sample (σ = meas_sigma), rate0 ± rate0_sigma (default diffuse). The
      wrap means a gap with |rate error|·Δ > P/2 lands on an alias branch: give a tight
      rate prior (a hint) before long first gaps, and check ``branch_ambiguous``.
    """
    t, z = _series(t_s, angle_deg, 2, "kalman_rate")
    r = _positive(meas_sigma_deg, "meas_sigma_deg") ** 2
    q = _positive(accel_sigma_deg_s2, "accel_sigma_deg_s2", allow_zero=True) ** 2 * 1.0
    period = _positive(period_deg, "period_deg")
    s0 = _positive(rate0_sigma_deg_s, "rate0_sigma_deg_s")
    n = t.size
    x = np.array([z[0], float(rate0_deg_s)])
    p = np.diag([r, s0**2])
    out = np.empty((n, 6))
    out[0] = [x[0], x[1], math.sqrt(p[0, 0]), math.sqrt(p[1, 1]), 0.0, 0.0]
    h = np.array([1.0, 0.0])
    eye = np.eye(2)
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        f = np.array([[1.0, dt], [0.0, 1.0]])
        x = f @ x
        p = f @ p @ f.T + q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        nu = float(wrap_angle(z[k] - x[0], period))
        s = p[0, 0] + r
        gain = p[:, 0] / s
        x = x + gain * nu
        a = eye - np.outer(gain, h)
        p = a @ p @ a.T + r * np.outer(gain, gain)  # Joseph form: stays symmetric PSD
        out[k] = [x[0], x[1], math.sqrt(p[0, 0]), math.sqrt(p[1, 1]), nu, 3 * math.sqrt(s) > period / 2]
    cols = [out[:, i].copy() for i in range(5)] + [out[:, 5] > 0]
    for c in cols:
        c.setflags(write=False)
    tt = t.copy()
    tt.setflags(write=False)
    return KalmanResult(tt, *cols, meas_sigma_deg=math.sqrt(r), accel_sigma_deg_s2=math.sqrt(q))


# --------------------------------------------------------------------------- CLI


_ANGLES = ("theta_in_deg", "theta_out_deg")


class _CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage + message and sys.exit(2)
        raise _CliError(message)


def _cli_parser() -> _Parser:
    p = _Parser(prog="h2a motion", description=(
        "Estimate a sequence's motion from a subset of its frames (paper §4-5) and compare it with "
        "the same model fitted to all ground-truth frames."))
    p.add_argument("--frames", required=True, help="frame table (Parquet) with time_s, theta_*_deg, in_eclipse, ...")
    p.add_argument("--predictions", help="CSV/Parquet with frame_id and theta_in_deg/theta_out_deg; replaces the angles")
    p.add_argument("--sequence", required=True, help="sequence_id to analyse, e.g. flatspin_a-C")
    p.add_argument("--angle", default="theta_in_deg", choices=_ANGLES)
    p.add_argument("--model", default="rate", choices=("rate", "sinusoid", "kalman"))
    p.add_argument("--strategy", default="Ideal",
                   help="Ideal, A, B, C or NAME[:VALUE | :key=value,...], e.g. every_dt:60, jittered (needs --budget)")
    p.add_argument("--budget", type=int, default=None, help="most frames to use (default: unlimited)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random strategies")
    p.add_argument("--rate-hint", default="gt", help=(
        "rate prior for unwrapping sparse samples: 'gt' (the all-ground-truth-frame rate, default, "
        "as the paper's Table 4 implicitly assumes), 'none', or a number in deg/s"))
    p.add_argument("--meas-sigma", type=float, default=2.0, help="kalman: angle noise, deg (paper: ~1.9 deg)")
    p.add_argument("--accel-sigma", type=float, default=1e-3, help="kalman: deg/s^2 over 1 s (see docs/motion.md)")
    return p


def _read_table(path: str, columns: list[str] | None, what: str):
    import os

    import pandas as pd

    if not os.path.isfile(path):
        raise _CliError(f"{what} file {path!r} does not exist")
    low = path.lower()
    try:
        if low.endswith(".csv"):
            df = pd.read_csv(path)
        elif low.endswith((".parquet", ".pq")):
            import pyarrow.parquet as pq

            names = pq.read_schema(path).names
            df = pq.read_table(path, columns=[c for c in (columns or names) if c in names]).to_pandas()
        else:
            raise _CliError(f"{what} file {path!r} must end in .parquet or .csv")
    except _CliError:
        raise
    except Exception as e:  # unreadable file: say which and why, in one line
        raise _CliError(f"cannot read {what} file {path!r}: {type(e).__name__}: {e}".splitlines()[0]) from None
    return df


def _need(df, cols, what, path):
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise _CliError(f"{what} file {path!r} lacks column(s) {missing}; it has {list(df.columns)[:12]}")


def _load_sequence(args):
    base = ["sequence_id", "frame_id", "time_s", "in_eclipse", args.angle]
    df = _read_table(args.frames, base + ["omega_body_rad_s", "tumble"], "frames")
    _need(df, base, "frames", args.frames)
    seq = df[df["sequence_id"] == args.sequence]
    if seq.empty:
        ids = sorted(map(str, df["sequence_id"].unique()))
        raise _CliError(f"sequence {args.sequence!r} not in {args.frames!r}; it has {ids[:10]}")
    seq = seq.sort_values("time_s", kind="stable").reset_index(drop=True)
    dup = seq["time_s"].duplicated()
    if dup.any():
        raise _CliError(f"sequence {args.sequence!r} has duplicate time_s {float(seq['time_s'][dup].iloc[0])}; "
                        "drop duplicate frames first")
    gt = seq[args.angle].to_numpy(np.float64)
    if not np.all(np.isfinite(gt)):
        raise _CliError(f"frames column {args.angle} has non-finite ground truth in sequence {args.sequence!r}")
    meas = gt
    if args.predictions:
        pred = _read_table(args.predictions, ["frame_id", args.angle], "predictions")
        _need(pred, ["frame_id", args.angle], "predictions", args.predictions)
        if pred["frame_id"].duplicated().any():
            raise _CliError(f"predictions file {args.predictions!r} repeats frame_id "
                            f"{pred['frame_id'][pred['frame_id'].duplicated()].iloc[0]!r}; keep one row per frame")
        m = dict(zip(pred["frame_id"].astype(str), pred[args.angle].astype(np.float64)))
        meas = np.array([m.get(str(f), np.nan) for f in seq["frame_id"]], dtype=np.float64)
        if not np.any(np.isfinite(meas)):
            raise _CliError(f"predictions file {args.predictions!r} has no {args.angle} for sequence {args.sequence!r}")
    available = ~seq["in_eclipse"].to_numpy(bool) & np.isfinite(meas)
    true_rate = None
    kind = str(seq["tumble"].iloc[0]) if "tumble" in seq.columns else args.sequence
    if kind.startswith("flatspin") and "omega_body_rad_s" in seq.columns:
        om = np.stack(seq["omega_body_rad_s"].to_numpy()).astype(np.float64)
        true_rate = float(np.degrees(np.linalg.norm(om, axis=1)).mean())
    return seq["time_s"].to_numpy(np.float64), gt, meas, available, true_rate


def _fit(model, t, a, args, hint):
    if model == "rate":
        return fit_rate(t, a, 180.0, hint)
    if model == "sinusoid":
        return fit_sinusoid(t, a)
    big = float(np.max(np.diff(t))) if t.size > 1 else 1.0
    # a hint fixes the branch of the largest gap at 2σ: 2σ·gap = P/2
    r0, s0 = (hint, 180.0 / (4 * big)) if hint is not None else (0.0, 1e3)
    return kalman_rate(t, a, args.meas_sigma, args.accel_sigma, 180.0, rate0_deg_s=r0, rate0_sigma_deg_s=s0)


def _report(model, est, ref, true_rate, t_all) -> list[str]:
    if model == "sinusoid":
        rms = float(np.sqrt(np.mean((est.predict(t_all) - ref.predict(t_all)) ** 2)))
        return [
            f"estimate     a = {est.a_deg:.4f} ± {est.a_se:.4f} deg, 1/b = {est.inv_b_s:.3f} ± {est.inv_b_se:.3f} s, "
            f"c = {est.c_rad:.5f} rad, d = {est.d_deg:.4f} deg, R2 = {est.r2:.4f}, RMSE = {est.rmse_deg:.4f} deg",
            f"reference    a = {ref.a_deg:.4f} deg, 1/b = {ref.inv_b_s:.3f} s, c = {ref.c_rad:.5f} rad, "
            f"d = {ref.d_deg:.4f} deg (all {ref.n} ground-truth frames)",
            f"error        da = {est.a_deg - ref.a_deg:+.4f} deg, d(1/b) = {est.inv_b_s - ref.inv_b_s:+.3f} s, "
            f"dd = {est.d_deg - ref.d_deg:+.4f} deg, curve RMS difference = {rms:.4f} deg",
        ]
    if model == "rate":
        rate, sig, n_ref = est.rate_deg_s, est.rate_se_deg_s, ref.n
        extra = f", RMSE = {est.rmse_deg:.4f} deg"
        rref = ref.rate_deg_s
    else:
        rate, sig, n_ref, extra = est.final_rate_deg_s, est.final_rate_sigma_deg_s, ref.t_s.size, " (final step)"
        rref = ref.final_rate_deg_s
    lines = [
        f"estimate     rate = {rate:.6f} ± {sig:.6f} deg/s{extra}",
        f"reference    rate = {rref:.6f} deg/s (all {n_ref} ground-truth frames)",
        f"error        {rate - rref:+.6f} deg/s vs the all-frame fit",
    ]
    if true_rate is not None:
        lines.append(f"true rate    |omega_body| = {true_rate:.6f} deg/s; |estimate| - true = {abs(rate) - true_rate:+.6f} deg/s")
    return lines


def motion_main(argv: list[str]) -> int:
    """``h2a motion``: sample one sequence's frames with a strategy, fit, report the errors.

    Exit status 0 on success, 2 on any input error (one line on stderr).
    """
    from numpy.random import default_rng

    from .sampling import parse_strategy

    try:
        args = _cli_parser().parse_args(argv)
    except SystemExit as e:  # --help
        return int(e.code or 0)
    except _CliError as e:
        print(f"h2a motion: error: {e}", file=sys.stderr)
        return 2
    try:
        t, gt, meas, available, true_rate = _load_sequence(args)
        strategy = parse_strategy(args.strategy)
        idx = strategy.select(t, available, args.budget, default_rng(args.seed))
        if args.rate_hint.lower() == "gt":
            hint = fit_rate(t, gt, 180.0).rate_deg_s
        elif args.rate_hint.lower() == "none":
            hint = None
        else:
            try:
                hint = float(args.rate_hint)
            except ValueError:
                raise _CliError(f"--rate-hint must be 'gt', 'none' or a number in deg/s, got {args.rate_hint!r}") from None
        est = _fit(args.model, t[idx], meas[idx], args, hint)
        ref = _fit(args.model, t, gt, args, hint)
    except (_CliError, ValueError, RuntimeError) as e:
        print(f"h2a motion: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    src = f"predictions {args.predictions}" if args.predictions else "ground truth"
    budget = "unlimited" if args.budget is None else args.budget
    print(f"sequence     {args.sequence} ({args.angle}, {src})")
    print(f"strategy     {strategy!r}, budget {budget}, seed {args.seed}")
    print(f"frames       {idx.size} used of {t.size} ({int(available.sum())} available, "
          f"{int((~available).sum())} in eclipse or without prediction)")
    hint_s = "none" if hint is None else f"{hint:.6f} deg/s" + (" (all ground-truth frames)" if args.rate_hint.lower() == "gt" else "")
    print(f"model        {args.model}; rate hint {hint_s}")
    for line in _report(args.model, est, ref, true_rate, t):
        print(line)
    return 0
