"""A run's metrics at once (:func:`compute_metrics`): every registered metric
(:mod:`validation.metrics.registry`) evaluated on a :class:`RunView` of the estimate and its log, and
the per-epoch series; the JSON sets of ``fastslam-bench metrics``.

**Without ground truth** (:func:`reference_metrics`, ``fastslam-bench metrics LOG EST --reference
REF``): the same keys with a reference estimate made from the same log (the GTSAM smoother's: the
information limit) in place of the truth: ``x_i`` is the reference's pose at epoch ``k_i`` (every
epoch of the estimate must be one of the reference's) and ``l_j`` the reference's landmark mean;
the map metrics are over the landmarks both estimates have. The errors are then *relative* errors
(the reference has its own), and the pose and landmark NEES use the estimate's covariance only:
they measure the distance to the reference in the estimate's own units, not consistency. What
needs no truth is the **NIS** consistency: ``nis_share_in_band``, the share of the NIS values
inside the two-sided (1 - alpha) chi-square(2) interval, and ``nis_mean_in_band`` whether the
mean of the n NIS values lies inside ``chi2.ppf([a/2, 1-a/2], 2 n) / n`` (the values treated as
independent).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from datasets import Estimate, Log
from datasets.errors import EstimateFormatError
from datasets.se2 import align_se2, apply_se2
from validation.encoding import json_number
from validation.stats import chi2_band

from .functions import (
    DEFAULT_ASSIGNMENT_GATE,
    DEFAULT_DIVERGENCE_THRESHOLD,
    DEFAULT_OSPA_CUTOFF,
    DEFAULT_OSPA_ORDER,
    NIS_DOF,
    POSE_DOF,
    assign_landmarks,
    association_scores,
    check_pair,
    landmark_errors,
    nees,
    observed_landmarks,
    pose_errors,
    rmse,
)
from .registry import CLI_METRICS, COMPUTED, METRICS

#: The scalar metrics printed by ``fastslam-bench metrics --json``.
CLI_KEYS = CLI_METRICS
#: What ``--reference`` adds: NIS consistency (no truth needed) and how many landmarks were compared.
REFERENCE_KEYS = ("n_nis", "nis_share_in_band", "nis_mean_in_band", "n_landmarks_compared")


class RunView:
    """The quantities a run's metrics share, each computed once when first asked for (the formulas:
    :mod:`validation.metrics.functions`). A registry entry's ``fn`` reads them."""

    def __init__(self, log: Log, est: Estimate, divergence_threshold: float, alpha: float, ospa_cutoff: float,
                 ospa_order: float, assignment_gate: float):
        self.log, self.est = log, est
        self.divergence_threshold, self.alpha = divergence_threshold, alpha
        self.ospa_cutoff, self.ospa_order, self.assignment_gate = ospa_cutoff, ospa_order, assignment_gate

    @cached_property
    def epochs(self) -> np.ndarray:
        return np.asarray(self.est.epochs)

    @cached_property
    def pose_err(self) -> np.ndarray:
        return pose_errors(self.log, self.est)

    @cached_property
    def pos_err(self) -> np.ndarray:
        e = self.pose_err
        return np.hypot(e[:, 0], e[:, 1])

    @cached_property
    def pose_nees(self) -> np.ndarray:
        return nees(self.pose_err, self.est.pose_cov)

    @cached_property
    def alignment(self):
        """(theta, t, p, q): the SE(2) alignment of the estimated positions p to the true ones q."""
        p = np.asarray(self.est.pose_mean, dtype=float)[:, :2]
        q = self.log.true_poses[self.epochs, :2]
        theta, t = align_se2(p, q)
        return theta, t, p, q

    @cached_property
    def pos_err_aligned(self) -> np.ndarray:
        theta, t, p, q = self.alignment
        return np.hypot(*(apply_se2(theta, t, p) - q).T)

    @cached_property
    def true_pos(self) -> np.ndarray:
        return observed_landmarks(self.log)[1]

    @cached_property
    def est_pos(self) -> np.ndarray:
        return np.asarray(self.est.landmark_mean, dtype=float)

    @cached_property
    def assignment(self):
        """(ai, aj): the optimal assignment within the gate of estimated to observed true landmarks."""
        return assign_landmarks(self.est_pos, self.true_pos, self.assignment_gate)

    @cached_property
    def landmarks(self):
        """(errors, covariances, estimated positions) of the landmarks compared with the truth: by id, or
        (internal ids, ``obs_assoc``) over the pairs of the assignment."""
        est = self.est
        if est.obs_assoc is None:
            return landmark_errors(self.log, est), est.landmark_cov, self.est_pos
        ai, aj = self.assignment
        order = np.argsort(ai)
        return (self.est_pos[ai[order]] - self.true_pos[aj[order]],
                np.asarray(est.landmark_cov, dtype=float)[ai[order]], self.est_pos[ai[order]])

    @cached_property
    def landmark_nees(self) -> np.ndarray:
        l_err, l_cov, _ = self.landmarks
        return nees(l_err, l_cov)

    @cached_property
    def map_errors(self) -> tuple[float, float]:
        """(map RMSE raw, under the trajectory's alignment)."""
        l_err, _, m = self.landmarks
        if not len(l_err):
            return float("nan"), float("nan")
        theta, t, _, _ = self.alignment
        truth_l = m - l_err
        return rmse(np.hypot(*l_err.T)), rmse(np.hypot(*(apply_se2(theta, t, m) - truth_l).T))

    @cached_property
    def association(self) -> dict:
        """The drift-free association metrics (:func:`association_scores`)."""
        return association_scores(self.log, self.est)

    @cached_property
    def assigned_rmse(self) -> float:
        ai, aj = self.assignment
        return rmse(np.hypot(*(self.est_pos[ai] - self.true_pos[aj]).T)) if len(ai) else float("nan")

    @cached_property
    def nis(self) -> tuple[float, int]:
        """(mean of the finite NIS values, their count)."""
        if self.est.nis_value is None:
            return float("nan"), 0
        nis = np.asarray(self.est.nis_value, dtype=float)
        n_nis = int(np.isfinite(nis).sum())
        return (float(nis[np.isfinite(nis)].mean()) if n_nis else float("nan")), n_nis

    @cached_property
    def max_err(self) -> float:
        return float(np.max(self.pos_err)) if np.all(np.isfinite(self.pos_err)) else float("inf")

    @cached_property
    def diverged(self) -> bool:
        est = self.est
        finite = all(np.all(np.isfinite(np.asarray(a))) for a in
                     (est.pose_mean, est.pose_cov, est.landmark_mean, est.landmark_cov))
        return (not finite) or self.max_err > self.divergence_threshold

    @cached_property
    def nees_band(self):
        """(the defined pose NEES values, the single-run chi-square(3) band lo, hi, their count)."""
        lo, hi = chi2_band(1, POSE_DOF, self.alpha)
        defined = ~np.isnan(self.pose_nees)
        return self.pose_nees[defined], lo, hi, int(defined.sum())


@dataclass(frozen=True)
class RunMetrics:
    """Every metric of one run: ``scalars`` (name -> float/int/bool) and per-epoch ``series``."""

    scalars: dict
    series: dict = field(default_factory=dict)  # epoch, time_s, pose_nees, position_error, heading_error


def compute_metrics(log: Log, est: Estimate, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
                    alpha: float = 0.05, check: bool = True, ospa_cutoff: float = DEFAULT_OSPA_CUTOFF,
                    ospa_order: float = DEFAULT_OSPA_ORDER,
                    assignment_gate: float = DEFAULT_ASSIGNMENT_GATE) -> RunMetrics:
    """All metrics of ``est`` on ``log``: :data:`validation.metrics.registry.COMPUTED` in order."""
    if check:
        check_pair(log, est)
    with np.errstate(invalid="ignore", over="ignore"):  # a diverged (non-finite) estimate is scored, not warned
        v = RunView(log, est, divergence_threshold, alpha, ospa_cutoff, ospa_order, assignment_gate)
        scalars = {k: METRICS[k].fn(v) for k in COMPUTED}
        cov = np.asarray(est.pose_cov, dtype=float)
        series = {
            "epoch": v.epochs.astype(np.int64),
            "time_s": v.epochs * log.dt,
            "pose_nees": v.pose_nees,
            "position_error": v.pos_err,
            "heading_error": v.pose_err[:, 2].copy(),
            # sqrt(trace) of the position covariance: a consistent estimator's RMS radial error
            "position_sigma": np.sqrt(np.abs(cov[:, 0, 0] + cov[:, 1, 1])),
        }
    return RunMetrics(scalars, series)


def _json(s: dict, keys) -> dict:
    return {k: json_number(s[k]) if isinstance(s[k], float | np.floating) else s[k] for k in keys}


def cli_metrics(log: Log, est: Estimate, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD) -> dict:
    """The metric set of ``fastslam-bench metrics``, JSON-ready
    (:func:`validation.encoding.json_number`: NaN -> None, infinity -> "inf")."""
    return _json(compute_metrics(log, est, divergence_threshold).scalars, CLI_KEYS)


# ------------------------------------------------------------------------------- without truth


def nis_consistency(est: Estimate, alpha: float = 0.05) -> dict:
    """NIS consistency of one run (needs no truth): count, mean, share of values inside the two-sided
    chi-square(2) interval, and whether the mean lies inside the band of the mean of n values."""
    nis = np.asarray(est.nis_value if est.nis_value is not None else [], dtype=float)
    nis = nis[np.isfinite(nis)]
    n = int(nis.size)
    if n == 0:
        return {"n_nis": 0, "mean_nis": float("nan"), "nis_share_in_band": float("nan"), "nis_mean_in_band": None}
    lo1, hi1 = chi2_band(1, NIS_DOF, alpha)
    lo, hi = chi2_band(n, NIS_DOF, alpha)
    m = float(nis.mean())
    return {"n_nis": n, "mean_nis": m, "nis_share_in_band": float(np.mean((nis >= lo1) & (nis <= hi1))),
            "nis_mean_in_band": bool(lo <= m <= hi)}


def reference_view(log: Log, est: Estimate, ref: Estimate) -> tuple[Log, Estimate]:
    """(a log whose "truth" is the reference, the estimate restricted to the landmarks both have).

    Only for the metrics: the returned log is not a valid log file (steps that are not reference
    epochs have NaN poses)."""
    check_pair(log, est)
    check_pair(log, ref)
    missing = np.setdiff1d(np.asarray(est.epochs), np.asarray(ref.epochs))
    if missing.size:
        raise EstimateFormatError(f"epoch {int(missing[0])} of the estimate is not an epoch of the reference",
                                  field="epochs")
    poses = np.full((log.n_steps + 1, 3), np.nan)
    poses[np.asarray(ref.epochs)] = np.asarray(ref.pose_mean, dtype=float)
    ref_lm = dict(zip(np.asarray(ref.landmark_ids).tolist(), np.asarray(ref.landmark_mean, dtype=float),
                      strict=True))
    landmarks = np.array([ref_lm.get(int(i), (np.nan, np.nan)) for i in log.landmark_ids]).reshape(-1, 2)
    if est.obs_assoc is not None:  # internal ids: the map is compared through the assignment
        return log.replace(true_poses=poses, landmarks=landmarks), est
    keep = np.isin(np.asarray(est.landmark_ids), np.asarray(ref.landmark_ids))
    est_c = est.replace(landmark_ids=np.asarray(est.landmark_ids)[keep],
                        landmark_mean=np.asarray(est.landmark_mean)[keep],
                        landmark_cov=np.asarray(est.landmark_cov)[keep])
    return log.replace(true_poses=poses, landmarks=landmarks), est_c


def reference_metrics(log: Log, est: Estimate, ref: Estimate,
                      divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD, alpha: float = 0.05) -> dict:
    """:data:`CLI_KEYS` with ``ref`` in place of the truth, plus :data:`REFERENCE_KEYS` (NaN -> None,
    infinity -> "inf", as :func:`cli_metrics`)."""
    view, est_c = reference_view(log, est, ref)
    s = compute_metrics(view, est_c, divergence_threshold, alpha, check=False).scalars
    s.update(nis_consistency(est, alpha))
    s["n_landmarks_compared"] = int(len(est_c.landmark_ids))
    return _json(s, (*CLI_KEYS, *REFERENCE_KEYS))
