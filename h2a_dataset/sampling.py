"""Which frames to downlink: image sampling strategies for limited-bandwidth motion estimation.

Paper §4 compares four ways of choosing the images a motion fit gets — (Ideal) all, (A) first
and last, (B) the last 36, (C) one every 120 s — and concludes that spanning a long time
improves accuracy while *non-uniform* sampling can exclude the aliases a uniform clock admits.
This module makes those choices explicit, comparable objects so that the benchmark can sweep
them (docs/motion.md).

Every strategy is a small frozen dataclass with one method::

    select(t_s, available_mask, budget, rng) -> sorted int64 indices into t_s

* ``t_s``: strictly increasing frame times of one sequence (s).
* ``available_mask``: False where a frame cannot be used (eclipse: the target is dark, or no
  prediction exists). Such frames are **never** returned. ``None`` means all are available.
* ``budget``: the most frames that may be returned; ``None`` means unlimited. Strategies whose
  rule fixes the count (FirstLast, LastN, EveryDt and the paper presets) may return fewer.
* ``rng``: a ``numpy.random.Generator`` supplied by the caller, so that a benchmark run is
  reproducible from one seed. Only the random strategies use it; there is deliberately no use
  of global random state anywhere in this module.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.random import Generator

__all__ = [
    "All",
    "FirstLast",
    "LastN",
    "EveryDt",
    "UniformRandom",
    "Jittered",
    "LowDiscrepancy",
    "PAPER_STRATEGIES",
    "STRATEGY_NAMES",
    "get_strategy",
    "parse_strategy",
]

#: 1/φ, the golden-ratio step of the additive recurrence (the most irrational step: its
#: continued fraction is all ones, so the points fill [0, 1) as evenly as any sequence can).
GOLDEN_STEP = (math.sqrt(5.0) - 1.0) / 2.0


def _check_inputs(t_s, available_mask, budget):
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t_s must be 1-D (one time per frame), got shape {t.shape}; pass df['time_s'].to_numpy()")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"t_s[{i}]={t[i]!r} is not finite; drop frames without a time stamp")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ValueError(f"t_s must be strictly increasing: t_s[{i}]={t[i]!r} is not after "
                         f"t_s[{i - 1}]={t[i - 1]!r}; sort the frames by time and drop duplicate times")
    if available_mask is None:
        avail = np.ones(t.size, dtype=bool)
    else:
        avail = np.asarray(available_mask)
        if avail.shape != t.shape:
            raise ValueError(f"available_mask has shape {avail.shape} but t_s has {t.shape}; "
                             "pass one flag per frame (e.g. ~df['in_eclipse'].to_numpy())")
        if avail.dtype != bool:
            if not np.all(np.isin(avail, (0, 1))):
                raise ValueError(f"available_mask must be boolean, got dtype {avail.dtype} with values "
                                 "other than 0/1; pass a bool array (True = frame may be picked)")
            avail = avail.astype(bool)
    if budget is not None:
        if isinstance(budget, (bool, np.bool_)) or not isinstance(budget, (int, np.integer)) or budget < 1:
            raise ValueError(f"budget must be a positive integer or None (unlimited), got {budget!r}")
        budget = int(budget)
    return t, np.flatnonzero(avail), budget


def _check_rng(rng, who: str) -> Generator:
    if not isinstance(rng, Generator):
        raise ValueError(f"{who} is random and needs rng=numpy.random.default_rng(seed), got {rng!r}")
    return rng


def _thin(idx: np.ndarray, budget: int | None) -> np.ndarray:
    """Keep ``budget`` of ``idx`` evenly by rank, first and last included.

    floor(x + 0.5) rather than np.round: round-half-even can map two neighbours to one index.
    """
    if budget is None or idx.size <= budget:
        return idx
    if budget == 1:
        return idx[:1]
    ranks = np.floor(np.linspace(0.0, idx.size - 1, budget) + 0.5).astype(np.int64)
    return idx[ranks]


def _nearest(t: np.ndarray, avail: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index (into t) of the available frame nearest to each target time."""
    ta = t[avail]
    j = np.clip(np.searchsorted(ta, targets), 1, ta.size - 1) if ta.size > 1 else np.zeros(targets.size, int)
    if ta.size > 1:
        left_closer = np.abs(targets - ta[j - 1]) <= np.abs(ta[j] - targets)
        j = np.where(left_closer, j - 1, j)
    return avail[j]


class _Strategy:
    """Shared ``select``: validate, then let the subclass pick among the available frames."""

    def select(self, t_s, available_mask=None, budget=None, rng=None) -> np.ndarray:
        t, avail, budget = _check_inputs(t_s, available_mask, budget)
        if avail.size == 0:
            return np.zeros(0, dtype=np.int64)
        out = np.asarray(self._pick(t, avail, budget, rng), dtype=np.int64)
        return np.unique(out)  # sorted, and a guard against duplicates

    def _pick(self, t, avail, budget, rng):  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class All(_Strategy):
    """Every available frame (paper: Ideal). Over budget: thinned evenly by rank."""

    def _pick(self, t, avail, budget, rng):
        return _thin(avail, budget)


@dataclass(frozen=True)
class FirstLast(_Strategy):
    """The first and last available frames (paper: A): the longest baseline for two images.

    With budget 1 only the last (most recent) frame is returned.
    """

    def _pick(self, t, avail, budget, rng):
        if budget == 1:
            return avail[-1:]
        return np.array([avail[0], avail[-1]])


@dataclass(frozen=True)
class LastN(_Strategy):
    """The last ``n`` available frames (paper B: n = 36), i.e. a short burst at the full rate."""

    n: int = 36

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"LastN.n must be a positive integer, got {self.n!r}")

    def _pick(self, t, avail, budget, rng):
        k = self.n if budget is None else min(self.n, budget)
        return avail[-k:]


@dataclass(frozen=True)
class EveryDt(_Strategy):
    """One frame per ``dt_s`` (paper C: dt = 120 s).

    Targets sit on the lattice ``t0_s + k·dt_s`` within the sequence's time span (t0 defaults
    to the first frame's time, i.e. the sequence clock, so an eclipse does not shift the
    lattice). By default (``tol_s=None``) each target takes the frame nearest to it and is
    skipped if that frame is unavailable — a camera clock that simply loses the shots taken in
    eclipse, so a uniform frame table gives picks exactly on the lattice (which is what makes
    C alias; docs/motion.md). With ``tol_s`` set, a target instead takes the nearest
    *available* frame within ±tol_s, which can move picks to the eclipse edges. Either way no
    two picks share a target. Over budget: thinned evenly by rank.
    """

    dt_s: float = 120.0
    t0_s: float | None = None
    tol_s: float | None = None

    def __post_init__(self):
        if not (isinstance(self.dt_s, (int, float)) and math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"EveryDt.dt_s must be a positive finite number of seconds, got {self.dt_s!r}")
        if self.tol_s is not None and not (math.isfinite(self.tol_s) and 0 <= self.tol_s <= self.dt_s / 2):
            raise ValueError(f"EveryDt.tol_s must lie in [0, dt_s/2] = [0, {self.dt_s / 2}], got {self.tol_s!r}")

    def _pick(self, t, avail, budget, rng):
        t0 = t[0] if self.t0_s is None else float(self.t0_s)
        k = np.arange(math.ceil((t[0] - t0) / self.dt_s - 1e-9), math.floor((t[-1] - t0) / self.dt_s + 1e-9) + 1)
        targets = t0 + self.dt_s * k
        if self.tol_s is None:
            near = _nearest(t, np.arange(t.size), targets)
            mask = np.zeros(t.size, dtype=bool)
            mask[avail] = True
            near = near[mask[near]]
        else:
            near = _nearest(t, avail, targets)
            near = near[np.abs(t[near] - targets) <= self.tol_s]
        return _thin(np.unique(near), budget)


@dataclass(frozen=True)
class UniformRandom(_Strategy):
    """``budget`` available frames drawn uniformly without replacement (all if unlimited)."""

    def _pick(self, t, avail, budget, rng):
        rng = _check_rng(rng, "UniformRandom")
        k = avail.size if budget is None else min(budget, avail.size)
        return rng.choice(avail, size=k, replace=False)


@dataclass(frozen=True)
class Jittered(_Strategy):
    """Stratified ("jittered") sampling: one random frame from each of ``budget`` strata.

    Strata are contiguous runs holding equal numbers of *available* frames — equal visible
    time for a uniform frame clock — so an eclipse costs no picks and exactly ``budget``
    frames come back. The spacing stays near-uniform (coverage, like C) while the gaps vary
    (which breaks C's aliases; docs/motion.md).
    """

    def _pick(self, t, avail, budget, rng):
        rng = _check_rng(rng, "Jittered")
        k = avail.size if budget is None else min(budget, avail.size)
        edges = np.floor(np.linspace(0.0, avail.size, k + 1) + 0.5).astype(np.int64)
        lo, hi = edges[:-1], edges[1:]
        return avail[lo + np.floor(rng.random(k) * (hi - lo)).astype(np.int64)]


@dataclass(frozen=True)
class LowDiscrepancy(_Strategy):
    """Additive-recurrence (Kronecker) times ``frac(shift + k·step)`` over the visible span.

    Each time maps to the nearest available frame; repeats are dropped and the recurrence
    continues until ``budget`` distinct frames are found. ``shift=None`` draws the shift from
    ``rng`` (a Cranley–Patterson rotation, so repeated trials differ); a float fixes it and
    then no rng is needed. Gaps take at most three distinct lengths (three-gap theorem) in
    irrational ratios, so the picks are evenly spread yet not on one lattice.
    """

    step: float = GOLDEN_STEP
    shift: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.step) and 0 < self.step < 1):
            raise ValueError(f"LowDiscrepancy.step must lie in (0, 1) (an irrational such as 0.618...), got {self.step!r}")
        if self.shift is not None and not (math.isfinite(self.shift) and 0 <= self.shift < 1):
            raise ValueError(f"LowDiscrepancy.shift must lie in [0, 1) or be None (random), got {self.shift!r}")

    def _pick(self, t, avail, budget, rng):
        if budget is None or budget >= avail.size:
            return avail
        shift = _check_rng(rng, "LowDiscrepancy(shift=None)").random() if self.shift is None else self.shift
        lo, span = t[avail[0]], t[avail[-1]] - t[avail[0]]
        picked: dict[int, None] = {}  # insertion-ordered set
        start = 0
        while len(picked) < budget and start < 1000 * budget:
            k = np.arange(start, start + 4 * budget)
            u = np.mod(shift + k * self.step, 1.0)
            for i in _nearest(t, avail, lo + u * span).tolist():
                picked.setdefault(i, None)
                if len(picked) == budget:
                    break
            start += 4 * budget
        return np.fromiter(picked, dtype=np.int64)


#: The paper's four strategies (Table 4).
PAPER_STRATEGIES: dict[str, _Strategy] = {
    "Ideal": All(),
    "A": FirstLast(),
    "B": LastN(36),
    "C": EveryDt(120.0),
}

_REGISTRY: dict[str, type] = {
    "all": All,
    "first_last": FirstLast,
    "last_n": LastN,
    "every_dt": EveryDt,
    "uniform_random": UniformRandom,
    "jittered": Jittered,
    "low_discrepancy": LowDiscrepancy,
}

#: Names ``get_strategy`` accepts: the paper presets, then the parametrised strategies.
STRATEGY_NAMES: tuple[str, ...] = tuple(PAPER_STRATEGIES) + tuple(_REGISTRY)


def get_strategy(name: str, **kw) -> _Strategy:
    """A strategy by name: a paper preset ("Ideal", "A", "B", "C") or a registry name.

    Names are case-insensitive and '-' equals '_'. Keyword arguments go to the strategy's
    dataclass, e.g. ``get_strategy("every_dt", dt_s=60)``.
    """
    key = str(name).strip()
    presets = {k.lower(): v for k, v in PAPER_STRATEGIES.items()}
    norm = key.lower().replace("-", "_")
    if norm in presets:
        if kw:
            raise ValueError(f"strategy preset {name!r} takes no parameters (got {sorted(kw)}); "
                             "use a registry name instead, e.g. get_strategy('every_dt', dt_s=60)")
        return presets[norm]
    if norm not in _REGISTRY:
        raise ValueError(f"unknown sampling strategy {name!r}; choose one of {', '.join(STRATEGY_NAMES)}")
    cls = _REGISTRY[norm]
    fields = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(kw) - set(fields))
    if unknown:
        raise ValueError(f"strategy {norm!r} has no parameter(s) {unknown}; its parameters are {fields or 'none'}")
    return cls(**kw)


def parse_strategy(spec: str) -> _Strategy:
    """Parse a command-line spec ``NAME`` or ``NAME:VALUE`` or ``NAME:key=value[,key=value]``.

    ``last_n:36`` and ``every_dt:120`` set the first parameter; values are converted with the
    parameter's declared type (int or float).
    """
    name, _, rest = str(spec).partition(":")
    kw: dict = {}
    if rest:
        norm = name.strip().lower().replace("-", "_")
        cls = _REGISTRY.get(norm)
        if cls is None:
            get_strategy(name)  # raises the unknown-name / preset error
            raise ValueError(f"strategy preset {name!r} takes no parameters, got {spec!r}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for item in rest.split(","):
            k, eq, v = item.partition("=")
            if not eq:
                if not fields:
                    raise ValueError(f"strategy {norm!r} takes no parameters, got {spec!r}")
                k, v = next(iter(fields)), k
            k = k.strip()
            if k not in fields:
                raise ValueError(f"strategy {norm!r} has no parameter {k!r}; its parameters are {list(fields)}")
            conv = int if "int" in str(fields[k].type) else float
            try:
                kw[k] = conv(v)
            except ValueError:
                raise ValueError(f"strategy parameter {k}={v!r} in {spec!r} is not a valid {conv.__name__}") from None
    return get_strategy(name, **kw)
