"""Consistency of an estimator over N Monte Carlo runs: average NEES against the chi-square band.

For runs r = 1..N with NEES ``eps_r(k)`` at epoch k (``dof`` degrees of freedom each), the average
NEES is ``ANEES(k) = (1/N) sum_r eps_r(k)``. If the estimator is consistent (errors zero-mean with the
stated covariance, independent runs), ``N * ANEES(k)`` is chi-square with ``N * dof`` degrees of
freedom, so ANEES(k) lies in the two-sided band

    [lo, hi] = scipy.stats.chi2.ppf([alpha/2, 1 - alpha/2], N * dof) / N

with probability 1 - alpha. We report the share of epochs inside, below (over-cautious: covariance
too large) and above (over-confident: covariance too small) the band.

Undefined NEES values (NaN, e.g. the known start pose with zero covariance and zero error) are left
out: at an epoch the average and the band use the number N_k of runs defined there, and an epoch
where no run is defined does not count. An infinite NEES (a run claiming certainty while wrong) is
defined: it makes that epoch's ANEES infinite, above the band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from validation.stats import chi2_band


@dataclass(frozen=True)
class Consistency:
    anees: np.ndarray  # (K,) average NEES per epoch (NaN where no run is defined)
    n_runs: np.ndarray  # (K,) runs defined at each epoch
    lower: np.ndarray  # (K,) band
    upper: np.ndarray
    share_inside: float
    share_below: float
    share_above: float
    dof: int
    alpha: float

    @property
    def mean_anees(self) -> float:
        a = self.anees[np.isfinite(self.anees)]
        return float(a.mean()) if a.size else float("nan")

    def as_dict(self) -> dict:
        return {"share_inside": self.share_inside, "share_below": self.share_below,
                "share_above": self.share_above, "mean_anees": self.mean_anees, "dof": self.dof,
                "alpha": self.alpha, "n_runs_max": int(self.n_runs.max()) if self.n_runs.size else 0}


def consistency(nees_runs, dof: int, alpha: float = 0.05) -> Consistency:
    """ANEES per epoch of ``nees_runs`` (N runs, K epochs) and the shares against the chi-square band."""
    x = np.asarray(nees_runs, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2:
        raise ValueError(f"nees_runs must be (N runs, K epochs), got shape {x.shape}")
    defined = ~np.isnan(x)
    n = defined.sum(axis=0)
    total = np.where(defined, x, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        anees = np.where(n > 0, total / np.maximum(n, 1), np.nan)
    lo = np.full(x.shape[1], np.nan)
    hi = np.full(x.shape[1], np.nan)
    has = n > 0
    if has.any():
        lo[has], hi[has] = chi2_band(n[has], dof, alpha)
    k = int(has.sum())
    if k:
        a = anees[has]
        below = float(np.sum(a < lo[has]) / k)
        above = float(np.sum(a > hi[has]) / k)
        inside = 1.0 - below - above
    else:
        inside = below = above = float("nan")
    return Consistency(anees, n, lo, hi, inside, below, above, dof, alpha)


@dataclass(frozen=True)
class EpochShares:
    """NEES that survives collapse: per epoch the median NEES across runs and the shares of runs below /
    inside / above the two-sided (1 - alpha) band of a single NEES, ``chi2.ppf([alpha/2, 1-alpha/2], dof)``.

    A collapsed particle filter's NEES (1e8, inf) moves a mean without bound but a median or a share by
    at most one run, so these are robust where ANEES is not. Undefined values (NaN) are left out.
    """

    median: np.ndarray  # (K,) median NEES across the runs defined at the epoch (NaN if none)
    below: np.ndarray  # (K,) shares of the defined runs
    inside: np.ndarray
    above: np.ndarray
    n_runs: np.ndarray  # (K,)
    lower: float
    upper: float
    defined_cells: np.ndarray  # (N, K) bool
    below_cells: np.ndarray
    inside_cells: np.ndarray
    above_cells: np.ndarray

    def _pooled(self, cells) -> float:
        d = self.defined_cells.sum()
        return float(cells.sum() / d) if d else float("nan")

    @property
    def share_below(self) -> float:
        return self._pooled(self.below_cells)

    @property
    def share_inside(self) -> float:
        return self._pooled(self.inside_cells)

    @property
    def share_above(self) -> float:
        return self._pooled(self.above_cells)


def epoch_shares(nees_runs, dof: int, alpha: float = 0.05) -> EpochShares:
    """Per-epoch median NEES and shares of runs against the single-run band (see :class:`EpochShares`)."""
    x = np.asarray(nees_runs, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    lo, hi = chi2_band(1, dof, alpha)
    defined = ~np.isnan(x)
    n = defined.sum(axis=0)
    with np.errstate(invalid="ignore"):
        below, above = defined & (x < lo), defined & (x > hi)
    inside = defined & ~below & ~above
    with np.errstate(invalid="ignore", divide="ignore"):
        med = np.full(x.shape[1], np.nan)
        has = n > 0
        if has.any():
            # nanmedian handles +inf (sorted last); all-NaN columns are skipped
            med[has] = np.nanmedian(x[:, has], axis=0)
        frac = lambda c: np.where(n > 0, c.sum(axis=0) / np.maximum(n, 1), np.nan)  # noqa: E731
    return EpochShares(med, frac(below), frac(inside), frac(above), n, lo, hi, defined, below, inside, above)
