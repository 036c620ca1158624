"""Statistics over trials: means, Student-t confidence intervals, and the comparisons that decide
a verdict.

`mean_ci(values, level)` is the one implementation of an interval: mean over axis 0 and the
half-width t_{(1+level)/2, n-1} * s / sqrt(n), with s the sample standard deviation (ddof = 1).
With one trial the half-width is NaN (no spread to estimate); NaN entries (a trial that never
got there) are left out of their column. An interval is shown only from MIN_INTERVAL_N trials
on: with two, t_{0.95, 1} = 6.3 makes it mostly noise.

`welch(a, b, level)` compares two rows from their summaries (mean, sd, n): Welch's t-test
(unequal variances), two-sided at 1 - level. +1: a is larger, -1: a is smaller, 0: the test
does not decide. `within(stat, lo, hi)` places a row's one-sample interval against a range the
paper states: +1 inside it, -1 wholly outside, 0 overlapping its edge. `half_width(stat)` is that
one-sample half-width from a summary (mean_ci's formula); `apart(a, b)` says whether two rows'
intervals are disjoint (the learners' rule, tools.report); `fewer(k_a, n_a, k_b, n_b)` is
Fisher's exact test, one-sided, of one row succeeding in fewer trials than another.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats

LEVEL = 0.90
#: Fewer trials than this: the mean only, no interval (report.md says "n<3").
MIN_INTERVAL_N = 3


def mean_ci(values, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, half-width, n) over axis 0 of `values` ([trials, ...]), ignoring NaNs."""
    v = np.asarray(values, dtype=np.float64)
    n = np.sum(~np.isnan(v), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: handled below
        mean = np.nanmean(v, axis=0) if v.size else np.full(v.shape[1:], np.nan)
        sd = np.nanstd(v, axis=0, ddof=1)
        t = stats.t.ppf(0.5 + level / 2.0, np.maximum(n - 1, 1))
        half = np.where(n > 1, t * sd / np.sqrt(np.maximum(n, 1)), np.nan)
    mean = np.where(n > 0, mean, np.nan)
    return mean, half, n


def shown_half(half: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The half-widths that are shown: NaN where fewer than MIN_INTERVAL_N trials count."""
    return np.where(np.asarray(n) >= MIN_INTERVAL_N, half, np.nan)


def welch(a: dict, b: dict, level: float = LEVEL) -> int:
    """Welch's t-test of two summaries {"mean", "sd", "n"}: +1 a > b, -1 a < b, 0 undecided.

    Decided when the two-sided p-value is below 1 - level, which is the same as the `level`
    interval of mean(a) - mean(b) (Welch-Satterthwaite degrees of freedom) excluding 0. Fewer
    than MIN_INTERVAL_N values on either side never decide. Two rows without spread (every trial
    the same value) are decided by their means alone."""
    if min(a["n"], b["n"]) < MIN_INTERVAL_N or math.isnan(a["mean"]) or math.isnan(b["mean"]):
        return 0
    diff = a["mean"] - b["mean"]
    if a["sd"] == 0 and b["sd"] == 0:
        return 0 if diff == 0 else (1 if diff > 0 else -1)
    res = stats.ttest_ind_from_stats(a["mean"], a["sd"], a["n"], b["mean"], b["sd"], b["n"], equal_var=False)
    if not res.pvalue < 1.0 - level:  # NaN p-values do not decide either
        return 0
    return 1 if diff > 0 else -1


def within(stat: dict, lo: float, hi: float, level: float = LEVEL) -> int:
    """A summary {"mean", "sd", "n"} against [lo, hi]: +1 its one-sample `level` interval (Student t)
    lies inside, -1 wholly outside, 0 it overlaps an edge. Fewer than MIN_INTERVAL_N values never decide."""
    m, h = stat["mean"], half_width(stat, level)
    if math.isnan(m) or math.isnan(h):
        return 0
    if lo <= m - h and m + h <= hi:
        return 1
    if m + h < lo or m - h > hi:
        return -1
    return 0


def half_width(stat: dict, level: float = LEVEL) -> float:
    """The one-sample `level` half-width (Student t) of a summary {"sd", "n"}; NaN below MIN_INTERVAL_N."""
    n, sd = stat["n"], stat["sd"]
    if n < MIN_INTERVAL_N or math.isnan(sd):
        return float("nan")
    return float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * sd / math.sqrt(n)


def apart(a: dict, b: dict, level: float = LEVEL) -> int:
    """Do the one-sample `level` intervals of two summaries {"mean", "sd", "n"} overlap?

    +1: a's interval lies wholly above b's, -1 wholly below, 0 they overlap (or touch), or either
    side has fewer than MIN_INTERVAL_N values (no interval, nothing decided). Stricter than
    `welch` at the same level: two intervals can overlap while Welch's test still separates them."""
    ha, hb = half_width(a, level), half_width(b, level)
    if math.isnan(ha) or math.isnan(hb) or math.isnan(a["mean"]) or math.isnan(b["mean"]):
        return 0
    if a["mean"] - ha > b["mean"] + hb:
        return 1
    if a["mean"] + ha < b["mean"] - hb:
        return -1
    return 0


def fewer(k_a: int, n_a: int, k_b: int, n_b: int, level: float = LEVEL) -> tuple[bool, float]:
    """Did a succeed in fewer of its trials than b (k of n each)? Fisher's exact test, one-sided:
    (decided at `level`, i.e. p < 1 - level; the p-value)."""
    p = float(stats.fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]], alternative="less")[1])
    return p < 1.0 - level, p
