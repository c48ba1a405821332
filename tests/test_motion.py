"""Motion estimators: exact recovery, noise scaling, the wrap, aliasing, the Kalman filter, the CLI."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.random import default_rng

from h2a_dataset import motion as M
from h2a_dataset import sampling as S

ORBIT_S = 5800.0
# Paper Tables 6-7 ground truth (1/b in s); c, d are not tabulated, so plausible values are used.
CONE_IN = dict(a=30.5, b=1 / 660.6, c=1.2, d=-4.0)
CONE_OUT = dict(a=30.6, b=1 / 571.4, c=5.9, d=2.5)


def _wrap(x):
    return M.wrap_angle(x, 180.0)


def _cone(t, a, b, c, d):
    return a * np.sin(b * t + c) + d


# --------------------------------------------------------------------------- rate


@settings(max_examples=40, deadline=None)
@given(rate=st.floats(-5, 5).filter(lambda r: abs(r) > 1e-3), theta0=st.floats(-90, 90),
       n=st.integers(2, 60), seed=st.integers(0, 2**31))
def test_fit_rate_exact_on_any_subset_with_hint(rate, theta0, n, seed):
    t = np.sort(default_rng(seed).choice(int(ORBIT_S), size=n, replace=False)).astype(float)
    hint = rate + 0.9 * 90.0 / max(np.max(np.diff(t)), 1.0)  # wrong by < half a period per gap
    f = M.fit_rate(t, _wrap(theta0 + rate * t), rate_hint_deg_s=hint)
    assert f.rate_deg_s == pytest.approx(rate, abs=1e-9)
    assert f.n == n and f.rmse_deg < 1e-7
    assert _wrap(f.intercept_deg - theta0) == pytest.approx(0.0, abs=1e-6)


def test_fit_rate_dense_needs_no_hint_sparse_does():
    t = np.arange(ORBIT_S)
    a = _wrap(17.0 + 1.0 * t)
    assert M.fit_rate(t, a).rate_deg_s == pytest.approx(1.0, abs=1e-12)
    c = t[::120]  # paper C: 120° per gap > 90°, so the smallest-step unwrap takes the alias
    assert M.fit_rate(c, a[::120]).rate_deg_s == pytest.approx(-0.5, abs=1e-12)
    assert M.fit_rate(c, a[::120], rate_hint_deg_s=1.2).rate_deg_s == pytest.approx(1.0, abs=1e-12)
    two = M.fit_rate(t[[0, -1]], a[[0, -1]], rate_hint_deg_s=1.0004)  # paper A
    assert two.rate_deg_s == pytest.approx(1.0, abs=1e-12) and math.isnan(two.rate_se_deg_s)
    # period 360 for a full-circle angle
    assert M.fit_rate(c, M.wrap_angle(1.0 * c, 360.0), period_deg=360.0).rate_deg_s == pytest.approx(1.0)


def test_fit_rate_noise_scaling_and_standard_error():
    """std of the estimate ∝ noise σ, and the reported standard error matches that std."""
    t = np.arange(0.0, ORBIT_S, 120.0)
    stds, ses = [], []
    for sigma in (0.5, 1.0, 2.0):
        rng = default_rng(42)
        fits = [M.fit_rate(t, _wrap(3.0 + t + rng.normal(0, sigma, t.size)), rate_hint_deg_s=1.0)
                for _ in range(400)]
        est = np.array([f.rate_deg_s for f in fits])
        assert abs(est.mean() - 1.0) < 4 * est.std() / math.sqrt(est.size)  # unbiased
        stds.append(est.std(ddof=1))
        ses.append(np.mean([f.rate_se_deg_s for f in fits]))
    stds, ses = np.array(stds), np.array(ses)
    np.testing.assert_allclose(stds[1:] / stds[:-1], 2.0, rtol=0.12)
    np.testing.assert_allclose(ses / stds, 1.0, rtol=0.12)
    theory = 1.0 * math.sqrt(1.0 / np.sum((t - t.mean()) ** 2))  # σ / sqrt(Sxx) at σ = 1
    assert stds[1] == pytest.approx(theory, rel=0.12)


def test_longer_baseline_beats_burst():
    """Paper §4: B (last 36 at 1 s) is much worse than C (every 120 s) for the same noise."""
    t = np.arange(ORBIT_S)
    rng = default_rng(5)
    err = {"B": [], "C": []}
    for _ in range(50):
        a = _wrap(t + rng.normal(0, 1.9, t.size))
        for k in err:
            idx = S.PAPER_STRATEGIES[k].select(t, None, None, None)
            err[k].append(M.fit_rate(t[idx], a[idx], rate_hint_deg_s=1.0).rate_deg_s - 1.0)
    assert np.std(err["C"]) * 20 < np.std(err["B"])


# --------------------------------------------------------------------------- sinusoid


@pytest.mark.parametrize("cone", [CONE_IN, CONE_OUT])
@pytest.mark.parametrize("sampling", ["dense", "every_dt", "random"])
def test_fit_sinusoid_exact_recovery(cone, sampling):
    t = np.arange(ORBIT_S)
    if sampling == "every_dt":
        t = t[::120]
    elif sampling == "random":
        t = np.sort(default_rng(0).choice(t, 80, replace=False))
    f = M.fit_sinusoid(t, _cone(t, **cone))
    assert f.a_deg == pytest.approx(cone["a"], rel=1e-8)
    assert f.b_rad_s == pytest.approx(cone["b"], rel=1e-8)
    assert f.inv_b_s == pytest.approx(1 / cone["b"], rel=1e-8)
    assert f.c_rad == pytest.approx(cone["c"], abs=1e-7)
    assert f.d_deg == pytest.approx(cone["d"], abs=1e-7)
    assert f.r2 == pytest.approx(1.0, abs=1e-12) and f.rmse_deg < 1e-6 and f.n == t.size
    np.testing.assert_allclose(f.predict(t), _cone(t, **cone), atol=1e-6)


def test_fit_sinusoid_canonical_form():
    t = np.arange(0.0, ORBIT_S, 30.0)
    y = -20.0 * np.sin(-0.002 * t + 0.3) + 1.0  # = 20·sin(0.002 t − 0.3) + 1 = 20·sin(0.002 t + 2π − 0.3) + 1
    f = M.fit_sinusoid(t, y)
    assert f.a_deg == pytest.approx(20.0) and f.b_rad_s == pytest.approx(0.002)
    assert f.c_rad == pytest.approx(2 * math.pi - 0.3, abs=1e-7) and 0 <= f.c_rad < 2 * math.pi


def test_fit_sinusoid_noise_scaling():
    t = np.arange(0.0, ORBIT_S, 60.0)
    clean = _cone(t, **CONE_IN)
    out = {}
    for sigma in (0.5, 2.0):
        rng = default_rng(11)
        fits = [M.fit_sinusoid(t, clean + rng.normal(0, sigma, t.size)) for _ in range(60)]
        out[sigma] = {k: np.std([getattr(f, k) for f in fits], ddof=1) for k in ("a_deg", "inv_b_s", "d_deg")}
        out[sigma]["se_a"] = np.mean([f.a_se for f in fits])
        assert abs(np.mean([f.inv_b_s for f in fits]) - 660.6) < 1.0
    for k in ("a_deg", "inv_b_s", "d_deg"):
        assert out[2.0][k] / out[0.5][k] == pytest.approx(4.0, rel=0.3), k
    assert out[2.0]["se_a"] == pytest.approx(out[2.0]["a_deg"], rel=0.3)


# --------------------------------------------------------------------------- aliasing


def test_paper_aliases_one_image_per_second():
    t = np.arange(60.0)
    a = _wrap(5.0 + t)
    np.testing.assert_allclose(M.rate_candidates(t, a, 400.0), [1, -179, 181, -359, 361], atol=1e-9)
    full = M.wrap_angle(5.0 + t, 360.0)
    np.testing.assert_allclose(M.rate_candidates(t, full, 400.0, period_deg=360.0), [1, -359, 361], atol=1e-9)
    assert M.alias_spacing_deg_s(t) == pytest.approx(180.0)  # safe for |rate| < 90 only (Nyquist)
    fast = _wrap(70.0 * t)  # its alias −110 deg/s lies within ±120 but not within ±100
    assert M.is_ambiguous(t, fast, 120.0) and not M.is_ambiguous(t, fast, 100.0)
    assert not M.is_ambiguous(t, a, 178.0)  # 1 deg/s: first alias at −179


def test_jitter_removes_the_aliases():
    rng = default_rng(2)
    t = np.arange(60.0) + rng.uniform(-0.3, 0.3, 60)
    a = _wrap(5.0 + t)
    assert M.rate_candidates(t, a, 400.0) == pytest.approx([1.0], abs=1e-9)
    assert not M.is_ambiguous(t, a, 400.0)
    assert M.alias_spacing_deg_s(t) is None


def test_strategy_c_is_ambiguous_jittered_is_not():
    """On a 1 s frame clock C sits on a 120 s lattice (aliases every 1.5 deg/s); Jittered with
    the same budget only on the 1 s lattice (aliases every 180 deg/s)."""
    t = np.arange(ORBIT_S)
    a = _wrap(1.0 * t)
    mask = np.ones(t.size, bool)
    mask[2000:4000] = False  # an eclipse keeps C on its lattice
    c = S.PAPER_STRATEGIES["C"].select(t, mask, None, None)
    assert M.alias_spacing_deg_s(t[c]) == pytest.approx(1.5)
    assert M.is_ambiguous(t[c], a[c], 10.0)
    np.testing.assert_allclose(sorted(M.rate_candidates(t[c], a[c], 3.9)), [-3.5, -2, -0.5, 1, 2.5], atol=1e-9)
    j = S.Jittered().select(t, mask, c.size, default_rng(0))
    assert M.alias_spacing_deg_s(t[j]) == pytest.approx(180.0)
    assert M.rate_candidates(t[j], a[j], 10.0) == pytest.approx([1.0], abs=1e-9)
    assert not M.is_ambiguous(t[j], a[j], 10.0)
    # with noise the true rate still wins and the aliases are still rejected
    noisy = _wrap(t + default_rng(1).normal(0, 1.9, t.size))
    assert M.rate_candidates(t[j], noisy[j], 10.0) == pytest.approx([1.0], abs=1e-3)


# --------------------------------------------------------------------------- Kalman


def _uneven_times(rng, n, lo, hi):
    return np.cumsum(np.r_[0.0, rng.uniform(lo, hi, n - 1)])


def test_kalman_uneven_gaps_converges_with_honest_sigma():
    z = []
    for seed in range(60):
        rng = default_rng(seed)
        t = _uneven_times(rng, 300, 0.5, 30.0)
        a = _wrap(10.0 + 1.0 * t + rng.normal(0, 2.0, t.size))
        # a rough prior (a hint) keeps the first long gap on the right branch
        k = M.kalman_rate(t, a, meas_sigma_deg=2.0, accel_sigma_deg_s2=0.0, rate0_deg_s=1.1, rate0_sigma_deg_s=0.2)
        assert not k.branch_ambiguous.any()
        assert k.final_rate_sigma_deg_s < 3e-4
        z.append((k.final_rate_deg_s - 1.0) / k.final_rate_sigma_deg_s)
        assert k.rate_sigma_deg_s[-1] < k.rate_sigma_deg_s[10] < k.rate_sigma_deg_s[1]
    z = np.array(z)
    assert np.all(np.abs(z) < 4.5)
    assert np.std(z) == pytest.approx(1.0, rel=0.3)  # the reported sigma is the real spread


def test_kalman_process_noise_is_the_documented_continuous_model():
    """Truth drawn from the documented model — white acceleration of density accel_sigma²·1 s,
    discretised exactly over uneven gaps — must give z-scores of unit spread: a Q scaled
    wrongly with the gap (e.g. the piecewise-constant Δ⁴/4 form) would not."""
    sa, sm = 0.001, 0.5  # rate-dominated regime: the Δ⁴/4 form gives a z spread of ~0.7
    z_rate, z_angle = [], []
    for seed in range(80):
        rng = default_rng(100 + seed)
        t = _uneven_times(rng, 120, 1.0, 60.0)
        x = np.array([0.0, 1.0])
        truth = [x]
        for dt in np.diff(t):
            q = sa**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            x = np.array([x[0] + dt * x[1], x[1]]) + rng.multivariate_normal([0, 0], q)
            truth.append(x)
        truth = np.array(truth)
        z = _wrap(truth[:, 0] + rng.normal(0, sm, t.size))
        k = M.kalman_rate(t, z, sm, sa, rate0_deg_s=1.0, rate0_sigma_deg_s=0.05)
        z_rate.append((k.final_rate_deg_s - truth[-1, 1]) / k.final_rate_sigma_deg_s)
        z_angle.append((k.angle_deg[-1] - truth[-1, 0]) / k.angle_sigma_deg[-1])
    assert np.std(z_rate) == pytest.approx(1.0, rel=0.2)
    assert np.std(z_angle) == pytest.approx(1.0, rel=0.2)


def test_kalman_flags_a_branch_it_cannot_resolve():
    """A 0.5 s first gap with 2° noise leaves the rate uncertain by ~6 deg/s; a 60 s gap next
    cannot be unwrapped, and the filter says so instead of silently trusting the branch."""
    t = np.r_[0.0, 0.5, 60.5, 61.0, 61.5]
    k = M.kalman_rate(t, _wrap(t), 2.0, 0.0)
    assert k.branch_ambiguous.tolist() == [False, True, True, False, False]
    t = np.arange(0.0, 100.0, 5.0)
    assert M.kalman_rate(t, _wrap(t), 2.0, 0.0).branch_ambiguous.sum() == 1  # only the first step


def test_kalman_zero_process_noise_equals_least_squares():
    rng = default_rng(4)
    t = _uneven_times(rng, 200, 1.0, 40.0)
    a = _wrap(t * -0.7 + rng.normal(0, 1.0, t.size))
    k = M.kalman_rate(t, a, 1.0, 0.0)
    f = M.fit_rate(t, a, rate_hint_deg_s=-0.7)
    assert k.final_rate_deg_s == pytest.approx(f.rate_deg_s, abs=1e-9)
    assert k.final_rate_sigma_deg_s == pytest.approx(f.rate_se_deg_s, rel=0.15)  # known σ vs estimated σ


def test_kalman_crosses_long_gaps_after_converging():
    """Gaps of 150-250 s at 1 deg/s move the angle by more than the ±90° wrap; the filter's
    prediction, not the wrap, decides the branch, so no revolution is lost."""
    rng = default_rng(9)
    t = np.r_[np.arange(60.0), 59.0 + np.cumsum(rng.uniform(150, 250, 25))]
    a = _wrap(1.0 * t + rng.normal(0, 0.5, t.size))
    k = M.kalman_rate(t, a, 0.5, 1e-5)
    assert k.final_rate_deg_s == pytest.approx(1.0, abs=5 * k.final_rate_sigma_deg_s)
    np.testing.assert_allclose(k.angle_deg[-1], t[-1], atol=3.0)  # unwrapped: every half turn counted
    assert np.max(np.abs(k.innovation_deg[60:])) < 5.0
    with pytest.raises(ValueError):
        k.angle_deg[0] = 0.0  # results are read-only


def test_kalman_tracks_a_cone_with_the_suggested_noise():
    rng = default_rng(3)
    t = _uneven_times(rng, 400, 2.0, 25.0)
    a = _cone(t, **CONE_IN) + rng.normal(0, 1.9, t.size)
    q = M.suggest_accel_sigma(CONE_IN["a"], CONE_IN["b"])
    assert q == pytest.approx(1.3e-3, rel=0.1)  # the number quoted in the docstring and docs
    k = M.kalman_rate(t, a, 1.9, q)
    true_rate = CONE_IN["a"] * CONE_IN["b"] * np.cos(CONE_IN["b"] * t + CONE_IN["c"])
    err = (k.rate_deg_s - true_rate)[100:]
    assert np.sqrt(np.mean(err**2)) < 0.25 * CONE_IN["a"] * CONE_IN["b"]
    assert np.mean(np.abs(err) < 3 * k.rate_sigma_deg_s[100:]) > 0.9


# --------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize("fn, min_n", [
    (lambda t, a: M.fit_rate(t, a), 2),
    (lambda t, a: M.fit_sinusoid(t, a), 5),
    (lambda t, a: M.kalman_rate(t, a, 1.0, 0.0), 2),
    (lambda t, a: M.rate_candidates(t, a, 10.0), 3),
])
def test_bad_inputs_get_clear_errors(fn, min_n):
    t = np.arange(10.0)
    a = np.zeros(10)
    with pytest.raises(ValueError, match=rf"needs at least {min_n} samples, got {min_n - 1}.*pick more frames"):
        fn(t[:min_n - 1], a[:min_n - 1])
    with pytest.raises(ValueError, match=r"t_s must be strictly increasing: t_s\[3\]=1\.0.*sort the frames"):
        fn(np.r_[0.0, 1.0, 2.0, 1.0, 4, 5, 6, 7, 8, 9], a)
    with pytest.raises(ValueError, match=r"t_s\[2\]=2\.0 is not after t_s\[1\]=2\.0.*drop duplicate"):
        fn(np.r_[0.0, 2.0, 2.0, 3, 4, 5, 6, 7, 8, 9], a)
    with pytest.raises(ValueError, match=r"angle_deg\[4\]=nan is not finite.*drop frames"):
        fn(t, np.r_[0.0, 0, 0, 0, np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match=r"t_s\[0\]=inf is not finite"):
        fn(np.r_[np.inf, t[1:]], a)
    with pytest.raises(ValueError, match="same length, got 10 and 9"):
        fn(t, a[:9])
    with pytest.raises(ValueError, match="angle_deg must be 1-D"):
        fn(t, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="t_s must be a 1-D array of numbers"):
        fn(["a", "b"], a[:2])


def test_bad_parameters_get_clear_errors():
    t, a = np.arange(10.0), np.zeros(10)
    with pytest.raises(ValueError, match="period_deg must be finite and > 0, got -180"):
        M.fit_rate(t, a, period_deg=-180)
    with pytest.raises(ValueError, match="rate_hint_deg_s must be finite"):
        M.fit_rate(t, a, rate_hint_deg_s=float("nan"))
    with pytest.raises(ValueError, match="meas_sigma_deg must be finite and > 0"):
        M.kalman_rate(t, a, 0.0, 0.0)
    with pytest.raises(ValueError, match="accel_sigma_deg_s2 must be finite and >= 0"):
        M.kalman_rate(t, a, 1.0, -1.0)
    with pytest.raises(ValueError, match="max_rate_deg_s must be finite and > 0"):
        M.rate_candidates(t, a, 0.0)


# --------------------------------------------------------------------------- CLI


@pytest.fixture()
def frames_file(tmp_path):
    t = np.arange(0.0, 1200.0)
    rows = []
    for seq, kind in (("flatspin_a-A", "flatspin_a"), ("conic-A", "conic")):
        if kind == "conic":
            th_in, th_out = _cone(t, **CONE_IN), _cone(t, **CONE_OUT)
            om = [0.0, 0.0, 0.0]
        else:
            th_in, th_out = _wrap(20.0 + 1.0 * t), np.zeros_like(t)
            om = [0.0, math.radians(1.0), 0.0]
        for i, ti in enumerate(t):
            rows.append(dict(sequence_id=seq, tumble=kind, frame_id=f"{seq}-{i:06d}", time_s=ti,
                             theta_in_deg=th_in[i], theta_out_deg=th_out[i], in_eclipse=bool(400 <= i < 700),
                             omega_body_rad_s=om))
    path = tmp_path / "frames.parquet"
    pd.DataFrame(rows).sample(frac=1.0, random_state=0).to_parquet(path)  # shuffled: the CLI sorts
    return path


def test_cli_rate_strategy_c(frames_file, capsys):
    rc = M.motion_main(["--frames", str(frames_file), "--sequence", "flatspin_a-A", "--strategy", "C"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "frames       8 used of 1200" in out  # 0..1080 every 120 s, minus 480 and 600 (eclipse)
    assert "rate = 1.000000" in out and "|omega_body| = 1.000000" in out


@pytest.mark.parametrize("extra", [["--model", "kalman", "--strategy", "jittered", "--budget", "50"],
                                   ["--model", "rate", "--strategy", "A", "--rate-hint", "0.99"]])
def test_cli_other_models(frames_file, capsys, extra):
    rc = M.motion_main(["--frames", str(frames_file), "--sequence", "flatspin_a-A", *extra])
    out = capsys.readouterr().out
    assert rc == 0 and "true rate" in out
    est = float(out.split("estimate     rate = ")[1].split()[0])
    assert est == pytest.approx(1.0, abs=1e-3)


def test_cli_sinusoid_with_predictions(frames_file, tmp_path, capsys):
    t = np.arange(0.0, 1200.0)
    noisy = _cone(t, **CONE_IN) + default_rng(0).normal(0, 1.8, t.size)
    pred = pd.DataFrame({"frame_id": [f"conic-A-{i:06d}" for i in range(0, 1200, 2)], "theta_in_deg": noisy[::2]})
    ppath = tmp_path / "pred.csv"
    pred.to_csv(ppath, index=False)
    rc = M.motion_main(["--frames", str(frames_file), "--predictions", str(ppath), "--sequence", "conic-A",
                        "--model", "sinusoid", "--strategy", "every_dt:20"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "1/b = 660" in out.split("reference")[1] and "predictions" in out
    assert "true rate" not in out


@pytest.mark.parametrize("argv, match", [
    (["--sequence", "x"], "the following arguments are required: --frames"),
    (["--frames", "nope.parquet", "--sequence", "x"], "frames file 'nope.parquet' does not exist"),
    (["--sequence", "flatspin_a-A", "--predictions", "p.txt"], "does not exist"),
    (["--sequence", "flatspin_z"], "sequence 'flatspin_z' not in"),
    (["--sequence", "flatspin_a-A", "--strategy", "bogus"], "unknown sampling strategy 'bogus'"),
    (["--sequence", "flatspin_a-A", "--budget", "0"], "budget must be a positive integer"),
    (["--sequence", "flatspin_a-A", "--model", "sinusoid", "--strategy", "A"], "needs at least 5 samples, got 2"),
    (["--sequence", "flatspin_a-A", "--rate-hint", "fast"], "--rate-hint must be"),
    (["--sequence", "flatspin_a-A", "--model", "magic"], "invalid choice: 'magic'"),
])
def test_cli_errors_are_one_line_exit_2(frames_file, capsys, argv, match):
    full = argv if "--frames" in argv or argv == ["--sequence", "x"] else ["--frames", str(frames_file), *argv]
    rc = M.motion_main(full)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("h2a motion: error: ")
    assert match in err


def test_cli_prediction_file_checks(frames_file, tmp_path, capsys):
    bad = tmp_path / "p.csv"
    pd.DataFrame({"frame_id": ["a", "a"], "theta_in_deg": [1.0, 2.0]}).to_csv(bad, index=False)
    base = ["--frames", str(frames_file), "--sequence", "conic-A", "--predictions", str(bad)]
    assert M.motion_main(base) == 2 and "repeats frame_id 'a'" in capsys.readouterr().err
    pd.DataFrame({"frame_id": ["a"], "theta_out_deg": [1.0]}).to_csv(bad, index=False)
    assert M.motion_main(base) == 2 and "lacks column(s) ['theta_in_deg']" in capsys.readouterr().err
    pd.DataFrame({"frame_id": ["zz"], "theta_in_deg": [1.0]}).to_csv(bad, index=False)
    assert M.motion_main(base) == 2 and "has no theta_in_deg for sequence" in capsys.readouterr().err


def test_cli_help_exits_zero(capsys):
    assert M.motion_main(["--help"]) == 0
    assert "--strategy" in capsys.readouterr().out
