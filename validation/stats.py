"""The suite's statistics: confidence intervals (used by the claims, the report and the gate) and the
chi-square band of NEES consistency.

- Percentile bootstrap of a statistic over independent runs (seeds), vectorised: ``B`` resamples of
  the run indices drawn from a seeded ``numpy.random.Generator``, the statistic evaluated along the
  resample axis, the ``(1-level)/2`` and ``(1+level)/2`` percentiles of its bootstrap distribution.
- Paired bootstrap: two estimators run on the same trials (the same logs) are resampled with the same
  trial indices, so the trial-to-trial variation they share cancels in a ratio or a difference.
- Binomial intervals (divergence rates): Wilson score and Clopper-Pearson (exact), from scipy.stats.
- Paired comparisons of two estimators on the same logs (the claims): :func:`median_log_ratio`, the
  median over trials of ``ln(a / b)`` with the **exact sign-test interval of the median** of the paired
  log ratios (distribution-free order statistics; the paired bootstrap over trials is available as
  ``method="bootstrap"`` but under-covers at small n), and :func:`mcnemar`, the discordant counts of a binary outcome
  (divergence) with the exact binomial test and a Clopper-Pearson interval of the share of discordant
  pairs in which ``a`` is the one that diverged.
- Repeated looks (``sweep --until-decided``): :func:`look_level`, the Bonferroni split of alpha over
  the planned looks.

Non-finite values (a diverged run's error can be inf or NaN) are treated as +inf, so a median or a
share is still defined; a statistic that is itself undefined in a resample is dropped from the
percentiles (``nanpercentile``).
"""

from __future__ import annotations

import functools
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
    """A statistic's point estimate with its interval [lo, hi] at the caller's confidence level (nan
    where undefined); ``n``: how many values (trials, logs, runs) it was computed from."""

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


#: errors are floored/capped here before a logarithm (a perfect or an unbounded run stays comparable)
LOG_FLOOR, LOG_CAP = 1e-9, 1e3


def log_ratios(a, b) -> np.ndarray:
    """Per-trial ``ln(a / b)`` with both sides clipped to [LOG_FLOOR, LOG_CAP] (an undefined error, NaN,
    counts as the cap: a diverged run against a finite one is a large positive log ratio)."""
    a = np.clip(as_finite_or_inf(a), LOG_FLOOR, LOG_CAP)
    b = np.clip(as_finite_or_inf(b), LOG_FLOOR, LOG_CAP)
    return np.log(a) - np.log(b)


def median_interval(x, level: float = DEFAULT_LEVEL) -> Interval:
    """The median of ``x`` with the distribution-free interval of the sign test: the order statistics
    ``[x_(k), x_(n+1-k)]`` with the largest k such that ``P(Binomial(n, 1/2) < k) <= (1 - level) / 2``.
    Its coverage is at least ``level`` at any n for any continuous distribution (exact, no resampling);
    where n is too small for the level the interval is (-inf, inf)."""
    v = np.sort(as_finite_or_inf(x))
    n = v.size
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    est = float(np.median(v))
    q = (1 - level) / 2
    k = int(stats.binom.ppf(q, n, 0.5))  # smallest k with P(B <= k) >= q
    while k > 0 and stats.binom.cdf(k - 1, n, 0.5) > q:
        k -= 1
    while stats.binom.cdf(k, n, 0.5) <= q:
        k += 1
    # now P(B <= k-1) <= q < P(B <= k): the interval [x_(k), x_(n+1-k)] (1-based), k >= 1
    if k < 1:
        return Interval(est, -np.inf, np.inf, n)
    return Interval(est, float(v[k - 1]), float(v[n - k]), n)


def median_log_ratio(a, b, rng: np.random.Generator | None = None, n_boot: int = DEFAULT_BOOT,
                     level: float = DEFAULT_LEVEL, method: str = "sign") -> Interval:
    """The median over trials of ``ln(a_i / b_i)`` (a, b: one value per trial, the same trial order).
    Negative: ``a`` has the smaller error on the typical log.

    Interval (``method``): "sign" (default), the exact distribution-free interval of the median of the
    paired log ratios (:func:`median_interval`; coverage >= level at any number of trials, which the
    repeated looks of ``sweep --until-decided`` need); "bootstrap", the percentile interval of the
    paired bootstrap over trials (each resample draws trials keeping each trial's pair; it under-covers
    at small n, docs/measurements.md)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError("paired samples must have the same length")
    if method == "sign":
        return median_interval(log_ratios(a, b), level)
    if method == "bootstrap":
        return bootstrap(log_ratios(a, b), rng, n_boot=n_boot, level=level)
    raise ValueError(f"unknown method {method!r}")


@dataclass(frozen=True)
class McNemar:
    """Discordant pairs of a binary outcome on paired trials: ``only_a`` trials where only ``a`` has it,
    ``only_b`` where only ``b`` has it, ``both``, ``n`` trials; ``p_value``: the exact two-sided binomial
    test of ``only_a ~ Binomial(only_a + only_b, 1/2)``; ``share``: only_a / (only_a + only_b) with
    its Clopper-Pearson interval (> 1/2: ``a`` has the outcome more often)."""

    only_a: int
    only_b: int
    both: int
    n: int
    p_value: float
    share: Interval

    @property
    def discordant(self) -> int:
        return self.only_a + self.only_b

    def direction(self, alpha: float = 1 - DEFAULT_LEVEL) -> str:
        """"a" / "b": that side has the outcome significantly more often; "" if not shown."""
        if self.discordant == 0 or self.p_value >= alpha:
            return ""
        return "a" if self.only_a > self.only_b else "b"

    def fmt(self) -> str:
        return (f"only a {self.only_a}, only b {self.only_b}, both {self.both} of {self.n} "
                f"(exact binomial p = {self.p_value:.3g})")


def mcnemar(a, b, level: float = DEFAULT_LEVEL) -> McNemar:
    """McNemar-style exact test on paired booleans ``a``, ``b`` (e.g. diverged per trial)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError("paired samples must have the same length")
    oa, ob, both = int(np.sum(a & ~b)), int(np.sum(~a & b)), int(np.sum(a & b))
    d = oa + ob
    if d == 0:
        return McNemar(oa, ob, both, int(a.size), 1.0, Interval(np.nan, np.nan, np.nan, 0))
    # exact two-sided binomial test at 1/2 (symmetric: twice the smaller tail), Clopper-Pearson interval
    p = float(min(1.0, 2 * stats.binom.cdf(min(oa, ob), d, 0.5)))
    q = (1 - level) / 2
    lo = float(stats.beta.ppf(q, oa, d - oa + 1)) if oa > 0 else 0.0
    hi = float(stats.beta.ppf(1 - q, oa + 1, d - oa)) if oa < d else 1.0
    return McNemar(oa, ob, both, int(a.size), p, Interval(oa / d, lo, hi, d))


def report_streams(seed: int = DEFAULT_SEED) -> tuple[int, int, int]:
    """The report's three seeds (claims and map, tables, figures), spawned from ``seed``: every reader
    that judges a sweep as the report does (the until-decided looks, map-only scripts) takes them here."""
    return tuple(int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(3))


def look_level(level: float, n_looks: int) -> float:
    """Confidence level of each of ``n_looks`` planned looks so that all of them cover together with
    probability >= ``level`` (Bonferroni: alpha / n_looks per look)."""
    return 1 - (1 - level) / max(1, int(n_looks))


def binomial(k: int, n: int, method: str = "wilson", level: float = DEFAULT_LEVEL) -> Interval:
    """Rate k/n with a Wilson (default) or Clopper-Pearson ("exact") interval."""
    return _binomial(int(k), int(n), str(method), float(level))


@functools.lru_cache(maxsize=4096)
def _binomial(k: int, n: int, method: str, level: float) -> Interval:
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


#: a threshold-based verdict must hold over [THRESHOLD_SPAN[0] x, THRESHOLD_SPAN[1] x] the configured threshold
THRESHOLD_SPAN = (0.5, 2.0)
#: thresholds tried over that span (geometric, the configured one among them: factor 2^(1/6) apart)
THRESHOLD_STEPS = 13


def threshold_grid(t0: float, span=THRESHOLD_SPAN, steps: int = THRESHOLD_STEPS) -> np.ndarray:
    """Geometric grid of ``steps`` thresholds from span[0] t0 to span[1] t0 (t0 itself in the middle when
    the span is symmetric in the logarithm, as the default is)."""
    g = float(t0) * np.geomspace(span[0], span[1], int(steps))
    g[int(steps) // 2] = float(t0) if np.isclose(span[0] * span[1], 1.0) else g[int(steps) // 2]
    return g


def exceedance(max_errors, thresholds) -> np.ndarray:
    """Survival curve: for each threshold t, the share of runs whose maximum error exceeds t (an
    undefined error, NaN, counts as +inf: always above). The divergence rate as a function of t."""
    x = as_finite_or_inf(max_errors)
    t = np.asarray(thresholds, dtype=float)
    if x.size == 0:
        return np.full(t.shape, np.nan)
    return (x[None, :] > t.reshape(-1, 1)).mean(axis=1).reshape(t.shape)
