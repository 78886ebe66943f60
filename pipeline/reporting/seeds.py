"""Several seeds of several variants: means with 95 % intervals, ratios, and curves with bands.

Two kinds of interval are used, and the tables say which:

* across seeds, the Student-t interval of the mean of the per-seed values (the seed-to-seed
  spread of an asynchronous run is part of what is measured; with 3 seeds it is wide);
* within pooled episodes, the Wilson interval of all held-out episodes of a variant.

A ratio of two variants' states is the ratio of their geometric means, with the Welch
t-interval of the difference of the mean logarithms carried back (``exp``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from envs.evaluation import wilson_interval  # noqa: F401  (re-exported)


#: Two-sided 95 % quantiles of Student's t, degrees of freedom 1..30 (beyond: 1.96).
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
        2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
        2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t95(df: float) -> float:
    """The two-sided 95 % quantile of Student's t with ``df`` degrees of freedom (df >= 1;
    fractional df, from Welch, is rounded down: the wider interval)."""
    if not df >= 1:
        raise ValueError(f"df={df} must be at least 1 (two or more seeds)")
    k = int(math.floor(df))
    return _T95[k - 1] if k <= len(_T95) else 1.96


def mean_interval(values) -> tuple[float, float, float]:
    """(mean, low, high): the t-interval of the mean of ``values``; one value gives NaN bounds."""
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(v.mean())
    if v.size < 2:
        return mean, math.nan, math.nan
    half = t95(v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return mean, mean - half, mean + half


def ratio_interval(a, b) -> tuple[float, float, float]:
    """(ratio, low, high) of geometric mean(a) / geometric mean(b), Welch interval on logs."""
    la, lb = (np.log(np.asarray([x for x in v if x > 0], float)) for v in (a, b))
    if la.size == 0 or lb.size == 0:
        return math.nan, math.nan, math.nan
    ratio = math.exp(la.mean() - lb.mean())
    if la.size < 2 or lb.size < 2:
        return ratio, math.nan, math.nan
    va, vb = la.var(ddof=1) / la.size, lb.var(ddof=1) / lb.size
    se = math.sqrt(va + vb)
    if se == 0:
        return ratio, ratio, ratio
    df = (va + vb) ** 2 / (va ** 2 / (la.size - 1) + vb ** 2 / (lb.size - 1))
    half = t95(max(1.0, df)) * se
    return ratio, math.exp(la.mean() - lb.mean() - half), math.exp(la.mean() - lb.mean() + half)


@dataclass
class SeedResult:
    """What one seed of one variant ended with."""

    seed: int
    successes: int
    episodes: int
    states: float = math.nan
    """States in the dataset at the end (imitation) or env frames collected (RL)."""
    to_level: float = math.nan
    """x (states or frames) of the first in-training evaluation at or above the level."""
    updates: float = math.nan
    """Learner updates at the end: what the budget (in minutes) bought on the host."""

    @property
    def success(self) -> float:
        return self.successes / self.episodes if self.episodes else math.nan


@dataclass
class VariantSummary:
    name: str
    results: list[SeedResult] = field(default_factory=list)

    def success(self) -> tuple[float, float, float]:
        return mean_interval([r.success for r in self.results])

    def pooled(self) -> tuple[int, int, float, float]:
        """(successes, episodes, Wilson low, high) over every seed's episodes."""
        k, n = sum(r.successes for r in self.results), sum(r.episodes for r in self.results)
        lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
        return k, n, lo, hi

    def states(self) -> tuple[float, float, float]:
        return mean_interval([r.states for r in self.results])

    def reached(self) -> list[float]:
        return [r.to_level for r in self.results if math.isfinite(r.to_level)]


#: A run whose learner updates end below this share of its variant's median ran slower than its
#: siblings (a slow spell of the host, another process): its figures are not the budget's.
SLOW_SHARE = 0.7


def slow_runs(summaries: dict, share: float = SLOW_SHARE) -> list[tuple[str, int, float, float]]:
    """(variant, seed, updates, the variant's median) of every run whose learner updates end
    below ``share`` of its variant's median; variants with fewer than two runs that report
    updates, or a median of 0 (a variant that trains nothing), are not judged."""
    out = []
    for name, summary in summaries.items():
        known = [r for r in summary.results if math.isfinite(r.updates)]
        median = float(np.median([r.updates for r in known])) if len(known) >= 2 else 0.0
        out += [(name, r.seed, r.updates, median) for r in known
                if median > 0 and r.updates < share * median]
    return out


def first_reaching(x, y, level: float) -> float:
    """The first ``x`` at which ``y >= level``; NaN if it never does."""
    hits = np.flatnonzero(np.asarray(y, float) >= level)
    return float(np.asarray(x, float)[hits[0]]) if hits.size else math.nan


def banded(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 60, log: bool = False):
    """Curves of several seeds on one grid: (grid, mean, low, high), the t-interval of the
    seeds' mean at each grid point (NaN bounds with one seed). The grid runs from the latest
    first x to the largest last x; past its own last point a seed's curve keeps its last value
    (what that seed had reached with fewer states or frames). ``log`` spaces the grid
    logarithmically."""
    curves = [(np.asarray(x, float), np.asarray(y, float)) for x, y in curves]
    curves = [(x[np.isfinite(y) & np.isfinite(x)], y[np.isfinite(y) & np.isfinite(x)])
              for x, y in curves]
    curves = [(x, y) for x, y in curves if x.size]
    if not curves:
        empty = np.zeros(0)
        return empty, empty, empty, empty
    lo_x, hi_x = max(x.min() for x, _ in curves), max(x.max() for x, _ in curves)
    if hi_x <= lo_x:
        grid = np.array([hi_x])
    elif log and lo_x > 0:
        grid = np.geomspace(lo_x, hi_x, points)
    else:
        grid = np.linspace(lo_x, hi_x, points)
    values = np.stack([np.interp(grid, x, y) for x, y in curves])  # flat past either end
    stats = np.array([mean_interval(column) for column in values.T])
    return grid, stats[:, 0], stats[:, 1], stats[:, 2]


def fmt_interval(mean: float, lo: float, hi: float, scale: float = 1.0, digits: int = 0) -> str:
    """'m (lo–hi)' with ``scale`` applied; 'm' alone without bounds; n/a without a mean."""
    if not math.isfinite(mean):
        return "n/a"
    f = lambda v: f"{v * scale:,.{digits}f}"
    return f(mean) if not math.isfinite(lo) else f"{f(mean)} ({f(lo)}–{f(hi)})"
