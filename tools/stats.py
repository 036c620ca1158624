"""Statistics over trials: means and Student-t confidence intervals, per tick and per trial.

`mean_ci(values, level)` is the one implementation: mean over axis 0 and the half-width
t_{(1+level)/2, n-1} * s / sqrt(n), with s the sample standard deviation (ddof = 1). With one
trial the half-width is NaN (no spread to estimate); NaN entries (a trial that never got there)
are left out of their column.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats

LEVEL = 0.90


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
