"""The suite's statistics: confidence intervals (used by the claims, the report and the gate) and the
chi-square band of NEES consistency.

- Percentile bootstrap of a statistic over independent runs (seeds), vectorised: ``B`` resamples of
  the run indices drawn from a seeded ``numpy.random.Generator``, the statistic evaluated along the
  resample axis, the ``(1-level)/2`` and ``(1+level)/2`` percentiles of its bootstrap distribution.
- Paired bootstrap: two estimators run on the same trials (the same logs) are resampled with the same
  trial indices, so the trial-to-trial variation they share cancels in a ratio or a difference.
- Binomial intervals (divergence rates): Wilson score and Clopper-Pearson (exact), from scipy.stats.

Non-finite values (a diverged run's error can be inf or NaN) are treated as +inf, so a median or a
share is still defined; a statistic that is itself undefined in a resample is dropped from the
percentiles (``nanpercentile``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from validation.encoding import fmt, json_number

DEFAULT_BOOT = 2000
#: the default seed of the suite's bootstrap streams (report, gate); any fixed value makes them reproducible
DEFAULT_SEED = 20261213
DEFAULT_LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    estimate: float
    lo: float
    hi: float
    n: int = 0

    def straddles(self, x: float) -> bool:
        return self.lo <= x <= self.hi

    def as_list(self) -> list:
        return [json_number(self.lo), json_number(self.hi)]

    def fmt(self, digits: int = 3) -> str:
        return f"{fmt(self.estimate, digits)} [{fmt(self.lo, digits)}, {fmt(self.hi, digits)}]"


def as_finite_or_inf(values) -> np.ndarray:
    """Float array with NaN mapped to +inf (an undefined error counts as an unbounded one)."""
    a = np.asarray(values, dtype=float).copy()
    a[np.isnan(a)] = np.inf
    return a


def resample_indices(n: int, rng: np.random.Generator, n_boot: int = DEFAULT_BOOT) -> np.ndarray:
    return rng.integers(0, n, size=(n_boot, n))


def _percentiles(boot: np.ndarray, level: float) -> tuple[float, float]:
    boot = np.asarray(boot, dtype=float)
    ok = ~np.isnan(boot)
    if not ok.any():
        return np.nan, np.nan
    q = 100 * np.array([(1 - level) / 2, (1 + level) / 2])
    # "nearest" never interpolates, so +-inf resamples give +-inf bounds rather than NaN.
    lo, hi = np.percentile(boot[ok], q, method="nearest")
    return float(lo), float(hi)


def _median_axis(x: np.ndarray) -> np.ndarray:
    # np.median along axis handles +inf correctly (sorted), NaN would poison: inputs are NaN-free.
    return np.median(x, axis=-1)


def bootstrap(values, rng: np.random.Generator, stat=_median_axis, n_boot: int = DEFAULT_BOOT,
              level: float = DEFAULT_LEVEL) -> Interval:
    """Percentile bootstrap interval of ``stat`` (a function reducing the last axis) over ``values``."""
    v = as_finite_or_inf(values)
    n = v.size
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    est = float(stat(v[None, :])[0])
    if n == 1:
        return Interval(est, est, est, 1)
    boot = stat(v[resample_indices(n, rng, n_boot)])
    lo, hi = _percentiles(boot, level)
    return Interval(est, lo, hi, n)


def paired_bootstrap(a, b, rng: np.random.Generator, combine, n_boot: int = DEFAULT_BOOT,
                     level: float = DEFAULT_LEVEL) -> Interval:
    """Interval of ``combine(a_resampled, b_resampled)`` where both use the same resampled indices.

    ``combine`` takes two arrays of shape (B, n) and returns (B,).
    """
    a = as_finite_or_inf(a)
    b = as_finite_or_inf(b)
    if a.shape != b.shape:
        raise ValueError("paired samples must have the same length")
    n = a.size
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    with np.errstate(all="ignore"):
        est = float(combine(a[None, :], b[None, :])[0])
        if n == 1:
            return Interval(est, est, est, 1)
        idx = resample_indices(n, rng, n_boot)
        boot = combine(a[idx], b[idx])
    lo, hi = _percentiles(boot, level)
    return Interval(est, lo, hi, n)


def ratio_of_medians(a, b):
    with np.errstate(all="ignore"):
        return np.median(a, axis=-1) / np.median(b, axis=-1)


def binomial(k: int, n: int, method: str = "wilson", level: float = DEFAULT_LEVEL) -> Interval:
    """Rate k/n with a Wilson (default) or Clopper-Pearson ("exact") interval."""
    k, n = int(k), int(n)
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method=method)
    return Interval(k / n, float(ci.low), float(ci.high), n)


def fisher_greater(k_new: int, n_new: int, k_ref: int, n_ref: int) -> float:
    """One-sided p-value that the new rate exceeds the reference rate (Fisher's exact test)."""
    table = [[int(k_new), int(n_new) - int(k_new)], [int(k_ref), int(n_ref) - int(k_ref)]]
    return float(stats.fisher_exact(table, alternative="greater").pvalue)


def chi2_band(n_runs, dof: int, alpha: float = 0.05):
    """Two-sided (1 - alpha) band of the average of ``n_runs`` NEES values of ``dof`` degrees of freedom
    each: ``chi2.ppf([alpha/2, 1 - alpha/2], N dof) / N`` (N = 1: the band of a single NEES).

    ``n_runs`` may be an array (one N per epoch): returns (lo, hi) arrays of its shape; for a scalar,
    two floats."""
    n = np.asarray(n_runs, dtype=float)
    lo = stats.chi2.ppf(alpha / 2, n * dof) / n
    hi = stats.chi2.ppf(1 - alpha / 2, n * dof) / n
    if n.ndim == 0:
        return float(lo), float(hi)
    return lo, hi
