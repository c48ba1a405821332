"""Smoke tests of scripts/downlink_study.py on small synthetic sequences (no planning)."""
from __future__ import annotations

import importlib.util
import math
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def ds():
    spec = importlib.util.spec_from_file_location("downlink_study", os.path.join(ROOT, "scripts", "downlink_study.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _flatspin(ds, rate=1.0, span=2400.0, step=5.0):
    t = np.arange(0.0, span + 1e-9, step)
    avail = np.ones(t.size, bool)
    avail[int(0.8 * t.size):] = False  # an eclipse block at the end, as in the paper preset
    return ds.Case("flat", "rate", t, ds.wrap_angle(rate * t + 10.0), avail, abs(rate))


def _conic(ds):
    t = np.arange(0.0, 8000.0, 5.2)
    avail = np.ones(t.size, bool)
    avail[600:900] = False
    return ds.Case("cone", "sinusoid", t, 30.0 * np.sin(t / 660.0 + 0.3) + 1.0, avail, float("nan"))


def test_error_table_complete_and_ideal_exact(ds):
    flat, cone = _flatspin(ds), _conic(ds)
    budgets = (4, 16, 64)
    err = ds.downlink_errors([flat, cone], budgets, seeds=2, sigma=0.0, progress=False)
    for case, ests in (("flat", ("LS+hint", "LS scan", "KF")), ("cone", ("sine a", "sine 1/b", "KF"))):
        sub = err[err["case"] == case]
        got = set(zip(sub["estimator"], sub["strategy"], sub["K"]))
        want = {(e, s, k) for e in ests for s in ds.STRATEGY_ORDER for k in budgets}
        assert got == want
        assert len(sub) == len(want) * 2  # two seeds
    flat_ls = err[(err["case"] == "flat") & (err["estimator"] == "LS+hint")]
    # noiseless ground truth: every hinted strategy recovers |rate| = 1 (Ideal within 1e-3)
    assert flat_ls[flat_ls["strategy"] == "All"]["error"].max() < 1e-3
    assert np.nanmax(flat_ls["error"]) < 1e-6
    # the sinusoid fit recovers a and 1/b from a spread sample of a clean sinusoid
    cone_b = err[(err["case"] == "cone") & (err["estimator"] == "sine 1/b") & (err["strategy"] == "Jittered") & (err["K"] == 64)]
    assert cone_b["error"].max() < 1.0
    # 2 frames cannot fit Eq. 5
    assert err[(err["case"] == "cone") & (err["strategy"] == "FirstLast") & (err["estimator"] == "sine a")]["error"].isna().all()
    summ = ds.summarize(err)
    assert set(summ["strategy"]) == set(ds.STRATEGY_ORDER) and set(summ["K"]) == set(budgets)


def test_noise_makes_errors_and_lastn_worst(ds):
    flat = _flatspin(ds)
    err = ds.downlink_errors([flat], (16,), seeds=4, sigma=2.0, progress=False)
    med = ds.summarize(err).set_index(["estimator", "strategy"])["median"]
    assert med[("LS+hint", "All")] > 0
    assert med[("LS+hint", "LastN")] > 5 * med[("LS+hint", "Jittered")]


def test_paper_c_one_frame_per_120s_and_table4_aliases(ds):
    flat = _flatspin(ds)
    idx = ds.PAPER_STRATEGIES["C"].select(flat.t, flat.avail, None)
    assert np.allclose(np.diff(flat.t[idx]), 120.0)
    assert idx.size == int(flat.t[flat.avail][-1] // 120) + 1
    rows = {r["strategy"]: r for r in ds.table4({"a": flat, "b": flat}, seeds=2, sigma=2.0)}
    assert rows["C"]["a_n"] == idx.size
    assert abs(rows["Ideal"]["a_gt_hint"] - 1.0) < 1e-9
    assert abs(rows["C"]["a_gt_hint"] - 1.0) < 1e-9
    assert abs(rows["C"]["a_gt_nohint"] - 0.5) < 1e-9  # the -0.5 deg/s alias of a 120 s lattice
    assert abs(rows["B"]["a_noisy_hint"][0] - 1.0) < 0.05
    assert rows["A"]["a_n"] == 2


def test_every_dt_meets_budget(ds):
    flat = _flatspin(ds)
    for k in (4, 8, 36, 100):
        strat, budget = ds.strategies_for_budget(flat, k)["EveryDt"]
        n = strat.select(flat.t, flat.avail, None).size
        assert n <= k
        assert n >= min(k, flat.avail.sum()) // 2  # the smallest step that fits, not a tiny sample


def test_replace_section_keeps_other_sections(ds):
    text = "# R\n\n<!-- table3:start -->\nkeep\n<!-- table3:end -->\n\n<!-- table4:start -->\nold\n<!-- table4:end -->\n"
    out = ds.replace_section(text, "table4", "new")
    assert "keep" in out and "new" in out and "old" not in out
    out2 = ds.replace_section(out, "aliasing", "alias body")
    assert out2.count("<!-- aliasing:start -->") == 1 and out2.endswith("<!-- aliasing:end -->\n")
    assert ds.replace_section(out2, "aliasing", "alias body") == out2
    assert not math.isnan(len(out2))
