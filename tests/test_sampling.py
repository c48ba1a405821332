"""Sampling strategies: budgets, eclipse gaps, the paper presets, the registry, reproducibility."""
from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.random import default_rng

from h2a_dataset import sampling as S

ORBIT_S = 5800  # ~one LEO orbit of 1 s frames, as the paper's flatspin sequences


def _eclipse_mask(n, start, stop):
    m = np.ones(n, dtype=bool)
    m[start:stop] = False
    return m


ALL_KINDS = [
    S.All(), S.FirstLast(), S.LastN(36), S.EveryDt(120.0), S.UniformRandom(), S.Jittered(),
    S.LowDiscrepancy(), S.LowDiscrepancy(shift=0.25),
]


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 400),
    frame_dt=st.sampled_from([0.5, 1.0, 7.0]),
    ecl=st.tuples(st.floats(0, 1), st.floats(0, 0.6)),
    budget=st.one_of(st.none(), st.integers(1, 80)),
    seed=st.integers(0, 2**31),
    kind=st.sampled_from(range(len(ALL_KINDS))),
)
def test_budget_and_eclipse_respected(n, frame_dt, ecl, budget, seed, kind):
    t = np.arange(n) * frame_dt + 3.0
    start = int(ecl[0] * n)
    mask = _eclipse_mask(n, start, start + int(ecl[1] * n))
    idx = ALL_KINDS[kind].select(t, mask, budget, default_rng(seed))
    assert idx.dtype == np.int64
    assert np.all(np.diff(idx) > 0), "indices must be sorted and unique"
    assert np.all(mask[idx]), "an eclipse frame was picked"
    if budget is not None:
        assert idx.size <= budget
    if mask.any():
        assert idx.size >= 1
    else:
        assert idx.size == 0


@pytest.mark.parametrize("strategy", [S.All(), S.UniformRandom(), S.Jittered(), S.LowDiscrepancy()])
def test_budgeted_strategies_fill_the_budget(strategy):
    t = np.arange(1000.0)
    mask = _eclipse_mask(1000, 300, 650)
    for budget in (1, 2, 17, 100, 650, 2000):
        idx = strategy.select(t, mask, budget, default_rng(1))
        assert idx.size == min(budget, mask.sum())
    assert strategy.select(t, mask, None, default_rng(1)).size == mask.sum()  # None = unlimited


def test_paper_presets():
    t = np.arange(float(ORBIT_S))
    mask = _eclipse_mask(ORBIT_S, 2000, 4000)
    avail = np.flatnonzero(mask)
    p = S.PAPER_STRATEGIES
    assert set(p) == {"Ideal", "A", "B", "C"}
    np.testing.assert_array_equal(p["Ideal"].select(t, mask, None, None), avail)
    np.testing.assert_array_equal(p["A"].select(t, mask, None, None), [avail[0], avail[-1]])
    np.testing.assert_array_equal(p["B"].select(t, mask, None, None), avail[-36:])
    assert p["B"] == S.LastN(36) and p["C"] == S.EveryDt(120.0)


def test_strategy_c_one_frame_every_120_s():
    t = np.arange(float(ORBIT_S))
    idx = S.PAPER_STRATEGIES["C"].select(t, None, None, None)
    assert idx.size == ORBIT_S // 120 + 1  # t = 0, 120, ..., 5760
    np.testing.assert_array_equal(np.diff(t[idx]), 120.0)
    # with an eclipse: never inside it, still exactly on the lattice (shots in eclipse are lost)
    mask = _eclipse_mask(ORBIT_S, 1000, 3100)
    idx = S.PAPER_STRATEGIES["C"].select(t, mask, None, None)
    assert np.all(mask[idx])
    np.testing.assert_array_equal(t[idx], [x for x in range(0, ORBIT_S, 120) if not 1000 <= x < 3100])
    # with a tolerance, the targets in eclipse move to its edges; still one per target window
    mask = _eclipse_mask(ORBIT_S, 1050, 3150)
    idx = S.EveryDt(120.0, tol_s=60.0).select(t, mask, None, None)
    assert np.all(mask[idx]) and {1049, 3150} <= set(idx.tolist())  # for targets 1080 and 3120
    assert np.unique(np.floor((t[idx] + 60.0) / 120.0)).size == idx.size
    # budget below the natural count: thinned but spanning the sequence
    few = S.EveryDt(120.0).select(t, None, 5, None)
    assert few.size == 5 and few[0] == 0 and few[-1] == 5760


def test_every_dt_on_uneven_frames_and_tolerance():
    t = np.array([0.0, 50.0, 95.0, 130.0, 300.0, 359.0])
    # targets 0, 100, 200, 300 (400 is past the end): nearest frames 0, 95, 130, 300
    np.testing.assert_array_equal(S.EveryDt(100.0).select(t, None, None, None), [0, 2, 3, 4])
    mask = np.array([True, True, True, False, True, True])
    np.testing.assert_array_equal(S.EveryDt(100.0).select(t, mask, None, None), [0, 2, 4])  # lost, not moved
    np.testing.assert_array_equal(S.EveryDt(100.0, tol_s=50.0).select(t, mask, None, None), [0, 2, 4])
    np.testing.assert_array_equal(S.EveryDt(100.0, tol_s=1.0).select(t, None, None, None), [0, 4])
    np.testing.assert_array_equal(S.EveryDt(100.0, t0_s=50.0).select(t, None, None, None), [1, 3, 4, 5])


def test_jittered_is_one_per_stratum_and_not_a_lattice():
    t = np.arange(1200.0)
    idx = S.Jittered().select(t, None, 10, default_rng(3))
    np.testing.assert_array_equal(idx // 120, np.arange(10))
    assert np.unique(np.diff(idx)).size > 1


def test_low_discrepancy_spreads_evenly():
    t = np.arange(10000.0)
    idx = S.LowDiscrepancy(shift=0.0).select(t, None, 50, None)
    assert idx.size == 50
    gaps = np.diff(np.r_[0, idx, 9999])
    assert gaps.max() <= 3 * 10000 / 50  # three-gap theorem: no big holes
    assert np.unique(np.diff(idx)).size <= 6  # few distinct gaps, but more than one


def test_random_strategies_are_reproducible_and_need_an_rng():
    t = np.arange(500.0)
    for s in (S.UniformRandom(), S.Jittered(), S.LowDiscrepancy()):
        a = s.select(t, None, 20, default_rng(7))
        b = s.select(t, None, 20, default_rng(7))
        c = s.select(t, None, 20, default_rng(8))
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)
        with pytest.raises(ValueError, match="rng"):
            s.select(t, None, 20, None)
        with pytest.raises(ValueError, match="rng"):
            s.select(t, None, 20, 7)


def test_registry_and_parse():
    assert S.get_strategy("C") == S.EveryDt(120.0)
    assert S.get_strategy("ideal") == S.All()
    assert S.get_strategy("every-dt", dt_s=60) == S.EveryDt(60)
    assert S.get_strategy("LAST_N", n=5) == S.LastN(5)
    assert S.parse_strategy("last_n:12") == S.LastN(12)
    assert S.parse_strategy("every_dt:dt_s=30,tol_s=2") == S.EveryDt(30.0, tol_s=2.0)
    assert S.parse_strategy("B") == S.LastN(36)
    assert set(S.STRATEGY_NAMES) >= {"Ideal", "A", "B", "C", "jittered", "low_discrepancy"}
    with pytest.raises(ValueError, match=r"unknown sampling strategy 'bogus'.*Ideal.*jittered"):
        S.get_strategy("bogus")
    with pytest.raises(ValueError, match="takes no parameters"):
        S.get_strategy("C", dt_s=60)
    with pytest.raises(ValueError, match=r"no parameter\(s\) \['m'\].*\['n'\]"):
        S.get_strategy("last_n", m=3)
    with pytest.raises(ValueError, match="not a valid int"):
        S.parse_strategy("last_n:abc")
    with pytest.raises(ValueError, match="takes no parameters"):
        S.parse_strategy("C:5")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(t_s=[0.0, 2.0, 1.0]), r"t_s must be strictly increasing.*t_s\[2\]=1\.0"),
        (dict(t_s=[0.0, 1.0, 1.0]), "drop duplicate times"),
        (dict(t_s=[0.0, np.nan]), r"t_s\[1\]=nan is not finite"),
        (dict(available_mask=[True, False]), "available_mask has shape"),
        (dict(available_mask=[2, 0, 1]), "available_mask must be boolean"),
        (dict(budget=0), "budget must be a positive integer or None"),
        (dict(budget=2.5), "budget must be a positive integer"),
        (dict(budget=True), "budget must be a positive integer"),
    ],
)
def test_bad_inputs(kwargs, match):
    args = dict(t_s=[0.0, 1.0, 2.0], available_mask=None, budget=None, rng=default_rng(0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        S.All().select(**args)


def test_bad_parameters():
    with pytest.raises(ValueError, match="LastN.n must be a positive integer"):
        S.LastN(0)
    with pytest.raises(ValueError, match="EveryDt.dt_s must be a positive"):
        S.EveryDt(-1.0)
    with pytest.raises(ValueError, match="tol_s must lie in"):
        S.EveryDt(10.0, tol_s=6.0)
    with pytest.raises(ValueError, match="step must lie in"):
        S.LowDiscrepancy(step=1.5)


def test_no_global_random_state():
    src = pathlib.Path(S.__file__).read_text() + pathlib.Path(S.__file__).with_name("motion.py").read_text()
    assert not re.search(r"np\.random\.\w+\(|^\s*import random|^\s*from random import", src, re.M)
