"""Metrics of one estimate against the log it was made from: pure functions, inputs never mutated.

Notation: the estimate reports K epochs k_1..k_K (control steps) with pose mean ``xhat_i = (x, y, phi)``
and world-frame covariance ``P_i``; the truth is ``x_i = log.true_poses[k_i]``. The pose error is

    e_i = (xhat_i - x_i) with the heading component wrap_angle(phihat_i - phi_i).

* **pose NEES** (3 dof): ``eps_i = e_i^T P_i^{-1} e_i``. When ``P_i`` is not positive definite
  (smallest eigenvalue <= 1e-12 x the largest), the estimator claims (near) certainty: the NEES is
  ``+inf`` if the error is not zero (some component above 1e-9 m or rad: a collapsed particle cloud,
  a one-particle filter), and *undefined* (NaN) if it is (0/0, e.g. the known start pose with zero
  covariance). It is also NaN when the mean or covariance is non-finite (the run is diverged anyway).
  ``mean_pose_nees`` is the mean over the defined epochs (``inf`` if any is infinite),
  ``median_pose_nees`` their median, ``n_nees_undefined`` counts the NaN epochs and ``n_nees_inf``
  the infinite ones.
* **landmark NEES** (2 dof), per estimated landmark j with estimate ``m_j``, covariance ``C_j`` and
  true position ``l_j``: ``(m_j - l_j)^T C_j^{-1} (m_j - l_j)`` (same definedness rule).
* **NIS**: the estimator's own normalised innovations (``nis_value``), if it reports them; the mean
  over the finite values.
* **position error** per epoch: ``d_i = ||(xhat_i, yhat_i) - (x_i, y_i)||``; **heading error**
  ``wrap_angle(phihat_i - phi_i)``.
* **ATE raw** = ``sqrt(mean_i d_i^2)`` (shared origin: every estimator starts at the known start pose).
* **SE(2) alignment**: the rotation R(theta) and translation t minimising
  ``sum_i ||R p_i + t - q_i||^2`` over estimated positions p_i and true positions q_i (closed form,
  Kabsch/Umeyama in 2-D without scale): with centroids pbar, qbar and centred a_i = p_i - pbar,
  b_i = q_i - qbar, ``theta = atan2(sum a_i x b_i, sum a_i . b_i)`` (2-D cross and dot products),
  ``t = qbar - R pbar``. **ATE aligned** is the RMSE after applying (R, t).
* **map RMSE** over the estimated landmarks: ``sqrt(mean_j ||m_j - l_j||^2)``, raw and under the
  *same* trajectory alignment (R m_j + t). NaN when the estimate has no map.
* **final pose error**: position and (wrapped, absolute) heading error at the last epoch.
* **divergence**: a run is diverged when any reported mean or covariance is non-finite, or when the
  position error exceeds ``divergence_threshold`` metres (default 10 m) at any epoch.
* **RPE** (relative pose error, as ``evo_rpe``): for pose pairs (i, j) the relative error pose
  ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` of true poses Q and estimated poses P; its translation norm
  (m) and the absolute wrapped angle (rad). Pairs as evo picks them: ``delta`` frames apart (every
  ``delta``-th pose, or all pairs), or ``delta`` metres of travelled path (consecutive segments of
  at least delta m; all pairs within 10 % of delta), the path measured on the estimate unless
  ``pairs_from_reference``.
* **error statistics** (as evo): rmse, mean, median, std (population), max, min of the ATE (per-epoch
  position errors, raw and aligned) and of the RPE's translation and rotation errors.
* **time association** of a trajectory written by another tool with the log (``associate_stamps``,
  evo's nearest-time matching): each pose of the shorter list is matched to the nearest stamp of the
  longer one within ``max_diff`` seconds (default 0.01 s); unmatched poses are dropped.
* **single-run NEES band shares**: the share of defined epochs whose pose NEES lies inside, below or
  above the two-sided (1 - alpha) chi-square(3) interval (alpha = 0.05).

Map metrics when the estimated and true landmark sets differ (unknown association). The true set
``Y`` is the log's landmarks observed at least once (no estimator can map the others); ``X`` the
estimated landmark means, in the shared (raw) frame.

* **OSPA** (Schuhmacher, Vo & Vo 2008, "A consistent metric for performance evaluation of multi-object
  filters"), cut-off ``c`` (``ospa_cutoff``, default 5 m) and order ``p`` (``ospa_order``, default 2):
  with ``|X| = m <= n = |Y|`` (else swap) and ``d_c(x, y) = min(c, ||x - y||)``,
  ``ospa = ( (min over injections pi of sum_i d_c(x_i, y_pi(i))^p + c^p (n - m)) / n )^(1/p)``;
  0 when both sets are empty, ``c`` when exactly one is. The minimum is a linear assignment
  (``scipy.optimize.linear_sum_assignment``) on the cost ``d_c^p``. It is a metric on finite sets
  (identity, symmetry, triangle inequality), bounded by ``c``: a missed or spurious landmark costs
  ``c``, a matched one its (cut-off) distance.
* **optimal assignment within a gate** (``assignment_gate``, default 5 m): the pairing of estimated
  and true landmarks that has the most pairs closer than the gate and, among those, the smallest sum
  of distances (a linear assignment whose out-of-gate cost exceeds any in-gate total, then the
  out-of-gate pairs dropped). **map_rmse_assigned** is the RMSE over the pairs (NaN with none);
  **n_missed_landmarks** the true landmarks left unpaired; **n_spurious_landmarks** the estimated
  ones left unpaired. It is made from positions only, for every estimator (ids are not read).
* **association error rate** (estimates with ``obs_assoc``; NaN for known association): the share of
  observations whose association disagrees with the truth under that assignment: an observation of
  true landmark t is right when it was associated with the estimated landmark paired with t; a false
  return (``obs_landmark = -1``) is right only when it was treated as clutter (``obs_assoc = -1``).
* An estimate with ``obs_assoc`` has internal landmark ids: its landmark errors, landmark NEES and the
  id-based map RMSE (raw and aligned) are computed over the pairs of the assignment instead of by id.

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

import numpy as np
from scipy.optimize import linear_sum_assignment

from datasets import Estimate, Log, wrap_angle
from datasets.errors import EstimateFormatError
from datasets.se2 import align_se2, apply_se2, between
from validation.schema import CLI_METRICS, METRICS

from .stats import chi2_band

DEFAULT_DIVERGENCE_THRESHOLD = 10.0  # metres of position error
#: k of the relative divergence (issue 11): a run's maximum position error above k times the GTSAM
#: smoother's on the same log. Chosen from data (README "Divergence"): at nominal noise a filter's
#: maximum error is above 3x the smoother's on 30-50 % of logs, so 3 would call ordinary filtering
#: "diverged"; 10 is far out in that distribution's tail and stays so over [0.5x, 2x] = [5, 20].
DEFAULT_RELATIVE_DIVERGENCE = 10.0
POSE_DOF = 3
LANDMARK_DOF = 2
_PD_RTOL = 1e-12
_ZERO_ERROR = 1e-9  # an error this small (m, rad) counts as zero for a zero covariance
DEFAULT_OSPA_CUTOFF = 5.0  # metres (c)
DEFAULT_OSPA_ORDER = 2  # p
DEFAULT_ASSIGNMENT_GATE = 5.0  # metres

#: The scalar metrics printed by ``fastslam-bench metrics --json`` (validation.schema).
CLI_KEYS = CLI_METRICS
#: What ``--reference`` adds: NIS consistency (no truth needed) and how many landmarks were compared.
REFERENCE_KEYS = ("n_nis", "nis_share_in_band", "nis_mean_in_band", "n_landmarks_compared")
NIS_DOF = 2


# ----------------------------------------------------------------------------------- building blocks


def check_pair(log: Log, est: Estimate) -> None:
    """Refuse an estimate that was not made from this log (digest, epoch range, landmark ids; with
    ``obs_assoc`` the ids are the estimator's own and ``obs_assoc`` must cover the log's observations)."""
    if est.log_sha256 != log.sha256:
        raise EstimateFormatError(f"estimate was made from log {est.log_sha256[:12]}..., not this log "
                                  f"({log.sha256[:12]}...)", field="log_sha256")
    ep = np.asarray(est.epochs)
    if ep.size and (ep[0] < 0 or ep[-1] > log.n_steps):
        raise EstimateFormatError(f"epochs outside the log's steps 0..{log.n_steps}", field="epochs")
    if est.obs_assoc is not None:
        if len(est.obs_assoc) != len(log.obs_step):
            raise EstimateFormatError(f"obs_assoc has {len(est.obs_assoc)} entries, the log "
                                      f"{len(log.obs_step)} observations", field="obs_assoc")
        return
    unknown = np.setdiff1d(np.asarray(est.landmark_ids), log.landmark_ids)
    if unknown.size:
        raise EstimateFormatError(f"landmark id {int(unknown[0])} is not in the log", field="landmark_ids")


def pose_errors(log: Log, est: Estimate) -> np.ndarray:
    """(K, 3) estimated minus true pose at the estimate's epochs, heading wrapped to [-pi, pi)."""
    truth = log.true_poses[np.asarray(est.epochs)]
    e = np.asarray(est.pose_mean, dtype=float) - truth
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def position_errors(log: Log, est: Estimate) -> np.ndarray:
    """(K,) Euclidean position error at each epoch."""
    e = pose_errors(log, est)
    return np.hypot(e[:, 0], e[:, 1])


def nees(errors: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """``e^T P^{-1} e`` for stacked errors (N, d) and covariances (N, d, d).

    Where P is not positive definite: ``inf`` for a non-zero error, NaN for a zero one; NaN for
    non-finite input (see the module docstring)."""
    errors = np.asarray(errors, dtype=float)
    covs = np.asarray(covs, dtype=float)
    out = np.full(errors.shape[0], np.nan)
    if errors.shape[0] == 0:
        return out
    sym = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    finite = np.all(np.isfinite(sym), axis=(-2, -1)) & np.all(np.isfinite(errors), axis=-1)
    ok = finite.copy()
    if finite.any():
        eig = np.linalg.eigvalsh(sym[finite])
        ok[finite] = (eig[:, -1] > 0) & (eig[:, 0] > _PD_RTOL * eig[:, -1])
    if ok.any():
        sol = np.linalg.solve(sym[ok], errors[ok][..., None])[..., 0]
        out[ok] = np.einsum("ni,ni->n", errors[ok], sol)
    certain = finite & ~ok  # claims certainty: infinitely over-confident unless the error is zero too
    out[certain & (np.max(np.abs(errors), axis=-1, initial=0.0) > _ZERO_ERROR)] = np.inf
    return out


def pose_nees(log: Log, est: Estimate) -> np.ndarray:
    """(K,) pose NEES per epoch (3 dof), NaN where the covariance is not positive definite."""
    return nees(pose_errors(log, est), est.pose_cov)


def _true_landmarks(log: Log, ids: np.ndarray) -> np.ndarray:
    order = np.argsort(log.landmark_ids, kind="stable")
    pos = np.searchsorted(log.landmark_ids[order], ids)
    return log.landmarks[order[pos]]


def landmark_errors(log: Log, est: Estimate) -> np.ndarray:
    """(L, 2) estimated minus true position of each estimated landmark (with ``obs_assoc``: of each
    landmark paired by :func:`assign_landmarks`, in the order of the estimate's landmarks)."""
    if est.obs_assoc is not None:
        ei, ti = map_assignment(log, est)
        order = np.argsort(ei)
        return np.asarray(est.landmark_mean, dtype=float)[ei[order]] - observed_landmarks(log)[1][ti[order]]
    ids = np.asarray(est.landmark_ids)
    if ids.size == 0:
        return np.zeros((0, 2))
    return np.asarray(est.landmark_mean, dtype=float) - _true_landmarks(log, ids)


def _landmark_covs(log: Log, est: Estimate) -> np.ndarray:
    """The covariances in the order of :func:`landmark_errors`."""
    if est.obs_assoc is not None:
        ei = np.sort(map_assignment(log, est)[0])
        return np.asarray(est.landmark_cov, dtype=float)[ei]
    return est.landmark_cov


def landmark_nees(log: Log, est: Estimate) -> np.ndarray:
    """(L,) landmark NEES (2 dof each), NaN where a covariance is not positive definite."""
    return nees(landmark_errors(log, est), _landmark_covs(log, est))


# ---------------------------------------------------------------------------- maps as sets of points


def observed_landmarks(log: Log) -> tuple[np.ndarray, np.ndarray]:
    """Ids and positions of the log's landmarks observed at least once (false returns excluded; with
    a reference in place of the truth, the landmarks the reference has)."""
    if log.landmarks is None:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    seen = np.unique(log.obs_landmark[log.obs_landmark >= 0])
    keep = np.isin(log.landmark_ids, seen) & np.all(np.isfinite(log.landmarks), axis=1)  # (a reference's gaps)
    return np.asarray(log.landmark_ids)[keep], np.asarray(log.landmarks, dtype=float)[keep]


def _distances(X, Y) -> np.ndarray:
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    Y = np.asarray(Y, dtype=float).reshape(-1, 2)
    return np.hypot(X[:, None, 0] - Y[None, :, 0], X[:, None, 1] - Y[None, :, 1])


def ospa(X, Y, c: float = DEFAULT_OSPA_CUTOFF, p: float = DEFAULT_OSPA_ORDER) -> float:
    """OSPA distance between point sets X (m, 2) and Y (n, 2) with cut-off ``c`` > 0 and order
    ``p`` >= 1 (module docstring). Non-finite points are at the cut-off from everything."""
    if not (c > 0 and p >= 1):
        raise ValueError(f"OSPA needs c > 0 and p >= 1, got c={c!r}, p={p!r}")
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    Y = np.asarray(Y, dtype=float).reshape(-1, 2)
    m, n = len(X), len(Y)
    if m > n:
        X, Y, m, n = Y, X, n, m
    if n == 0:
        return 0.0
    if m == 0:
        return float(c)
    D = np.minimum(_distances(X, Y), c)
    D[~np.isfinite(D)] = c
    cost = D**p
    r, k = linear_sum_assignment(cost)
    return float(((cost[r, k].sum() + c**p * (n - m)) / n) ** (1.0 / p))


def assign_landmarks(X, Y, gate: float = DEFAULT_ASSIGNMENT_GATE) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i into X, j into Y) of the optimal assignment within ``gate``: the most pairs closer
    than the gate, then the smallest sum of distances (module docstring)."""
    D = _distances(X, Y)
    if D.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    inside = np.isfinite(D) & (D <= gate)
    big = (min(D.shape) + 1) * gate + 1.0  # one more pair inside the gate always beats any distances
    cost = np.where(inside, D, big)
    r, k = linear_sum_assignment(cost)
    ok = inside[r, k]
    return r[ok].astype(np.int64), k[ok].astype(np.int64)


def map_assignment(log: Log, est: Estimate, gate: float = DEFAULT_ASSIGNMENT_GATE):
    """:func:`assign_landmarks` of the estimate's landmarks to the observed true ones."""
    return assign_landmarks(est.landmark_mean, observed_landmarks(log)[1], gate)


def association_error_rate(log: Log, est: Estimate, gate: float = DEFAULT_ASSIGNMENT_GATE) -> float:
    """Share of observations associated against the truth under the map assignment (NaN without
    ``obs_assoc`` or observations)."""
    if est.obs_assoc is None or len(log.obs_step) == 0:
        return float("nan")
    ids = observed_landmarks(log)[0]
    ei, ti = map_assignment(log, est, gate)
    truth_of = np.full(len(est.landmark_ids) + 1, -2, dtype=np.int64)  # -2: paired with no true landmark
    truth_of[ei] = ids[ti]
    truth_of[-1] = -1  # obs_assoc -1 (clutter) indexes the last entry: right only for a false return
    a = np.asarray(est.obs_assoc, dtype=np.int64)
    return float(np.mean(truth_of[a] != np.asarray(log.obs_landmark)))


def rmse(d: np.ndarray) -> float:
    """sqrt(mean(d^2)) of distances (NaN for none)."""
    d = np.asarray(d, dtype=float)
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


def ate(log: Log, est: Estimate, aligned: bool = False) -> float:
    """Absolute trajectory error: RMSE of the position error, raw or after SE(2) alignment."""
    p = np.asarray(est.pose_mean, dtype=float)[:, :2]
    q = log.true_poses[np.asarray(est.epochs), :2]
    if aligned:
        theta, t = align_se2(p, q)
        p = apply_se2(theta, t, p)
    return rmse(np.hypot(*(p - q).T))


def _nanmean(x) -> float:
    """Mean over the values that are not NaN (an infinite value makes it infinite)."""
    x = np.asarray(x, dtype=float)
    x = x[~np.isnan(x)]
    return float(x.mean()) if x.size else float("nan")


def _nanmedian(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[~np.isnan(x)]
    return float(np.median(x)) if x.size else float("nan")


# --------------------------------------------------------------------------------------- all at once


@dataclass(frozen=True)
class RunMetrics:
    """Every metric of one run: ``scalars`` (name -> float/int/bool) and per-epoch ``series``."""

    scalars: dict
    series: dict = field(default_factory=dict)  # epoch, time_s, pose_nees, position_error, heading_error


def compute_metrics(log: Log, est: Estimate, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
                    alpha: float = 0.05, check: bool = True, ospa_cutoff: float = DEFAULT_OSPA_CUTOFF,
                    ospa_order: float = DEFAULT_OSPA_ORDER,
                    assignment_gate: float = DEFAULT_ASSIGNMENT_GATE) -> RunMetrics:
    """All metrics of ``est`` on ``log`` (see the module docstring for the formulas)."""
    if check:
        check_pair(log, est)
    with np.errstate(invalid="ignore", over="ignore"):  # a diverged (non-finite) estimate is scored, not warned
        return _compute(log, est, divergence_threshold, alpha, ospa_cutoff, ospa_order, assignment_gate)


def _compute(log: Log, est: Estimate, divergence_threshold: float, alpha: float, ospa_cutoff: float,
             ospa_order: float, assignment_gate: float) -> RunMetrics:
    epochs = np.asarray(est.epochs)
    e = pose_errors(log, est)
    pos_err = np.hypot(e[:, 0], e[:, 1])
    p_nees = nees(e, est.pose_cov)
    p = np.asarray(est.pose_mean, dtype=float)[:, :2]
    q = log.true_poses[epochs, :2]
    theta, t = align_se2(p, q)
    pos_err_aligned = np.hypot(*(apply_se2(theta, t, p) - q).T)

    true_ids, true_pos = observed_landmarks(log)
    est_pos = np.asarray(est.landmark_mean, dtype=float)
    ai, aj = assign_landmarks(est_pos, true_pos, assignment_gate)
    if est.obs_assoc is None:
        l_err = landmark_errors(log, est)
        l_cov = est.landmark_cov
        m = est_pos
    else:  # internal ids: the assignment pairs the landmarks
        order = np.argsort(ai)
        l_err = est_pos[ai[order]] - true_pos[aj[order]]
        l_cov = np.asarray(est.landmark_cov, dtype=float)[ai[order]]
        m = est_pos[ai[order]]
    l_nees = nees(l_err, l_cov)
    if len(l_err):
        truth_l = m - l_err
        map_raw = rmse(np.hypot(*l_err.T))
        map_aligned = rmse(np.hypot(*(apply_se2(theta, t, m) - truth_l).T))
    else:
        map_raw = map_aligned = float("nan")

    mean_nis = float("nan")
    n_nis = 0
    if est.nis_value is not None:
        nis = np.asarray(est.nis_value, dtype=float)
        n_nis = int(np.isfinite(nis).sum())
        mean_nis = float(nis[np.isfinite(nis)].mean()) if n_nis else float("nan")

    finite = all(np.all(np.isfinite(np.asarray(a))) for a in
                 (est.pose_mean, est.pose_cov, est.landmark_mean, est.landmark_cov))
    max_err = float(np.max(pos_err)) if np.all(np.isfinite(pos_err)) else float("inf")
    diverged = (not finite) or max_err > divergence_threshold

    lo, hi = chi2_band(1, POSE_DOF, alpha)
    defined = ~np.isnan(p_nees)
    nd = int(defined.sum())
    vals = p_nees[defined]
    share = (lambda mask: float(mask.sum() / nd)) if nd else (lambda mask: float("nan"))

    scalars = {
        "ate_raw": rmse(pos_err),
        "ate_aligned": rmse(pos_err_aligned),
        "map_rmse_raw": map_raw,
        "map_rmse_aligned": map_aligned,
        "final_position_error": float(pos_err[-1]),
        "final_heading_error": float(abs(e[-1, 2])),
        "max_position_error": max_err,
        "mean_pose_nees": _nanmean(p_nees),
        "median_pose_nees": _nanmedian(p_nees),
        "mean_landmark_nees": _nanmean(l_nees),
        "mean_nis": mean_nis,
        "nees_share_in_band": share((vals >= lo) & (vals <= hi)),
        "nees_share_below": share(vals < lo),
        "nees_share_above": share(vals > hi),
        "n_nees_undefined": int(len(p_nees) - nd),
        "n_nees_inf": int(np.isinf(p_nees).sum()),
        "n_epochs": int(len(epochs)),
        "n_landmarks_est": int(len(est_pos)),
        "n_nis": n_nis,
        "align_theta": float(theta),
        "diverged": bool(diverged),
        "map_ospa": ospa(est_pos, true_pos, ospa_cutoff, ospa_order),
        "map_rmse_assigned": rmse(np.hypot(*(est_pos[ai] - true_pos[aj]).T)) if len(ai) else float("nan"),
        "n_missed_landmarks": int(len(true_pos) - len(aj)),
        "n_spurious_landmarks": int(len(est_pos) - len(ai)),
        "association_error_rate": association_error_rate(log, est, assignment_gate),
    }
    scalars = {k: scalars[k] for k in METRICS}  # the schema's order (and a KeyError if one is missing)
    series = {
        "epoch": epochs.astype(np.int64),
        "time_s": epochs * log.dt,
        "pose_nees": p_nees,
        "position_error": pos_err,
        "heading_error": e[:, 2].copy(),
        # sqrt(trace) of the position covariance: a consistent estimator's RMS radial error
        "position_sigma": np.sqrt(np.abs(np.asarray(est.pose_cov, dtype=float)[:, 0, 0]
                                         + np.asarray(est.pose_cov, dtype=float)[:, 1, 1])),
    }
    return RunMetrics(scalars, series)


def cli_metrics(log: Log, est: Estimate, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD) -> dict:
    """The issue's metric set for ``fastslam-bench metrics``, JSON-ready
    (:func:`validation.encoding.json_number`: NaN -> None, infinity -> "inf")."""
    from ..encoding import json_number

    s = compute_metrics(log, est, divergence_threshold).scalars
    return {k: json_number(v) if isinstance(v, float | np.floating) else v for k, v in ((k, s[k]) for k in CLI_KEYS)}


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
    from ..encoding import json_number

    view, est_c = reference_view(log, est, ref)
    s = compute_metrics(view, est_c, divergence_threshold, alpha, check=False).scalars
    s.update(nis_consistency(est, alpha))
    s["n_landmarks_compared"] = int(len(est_c.landmark_ids))
    return {k: json_number(s[k]) if isinstance(s[k], float | np.floating) else s[k]
            for k in (*CLI_KEYS, *REFERENCE_KEYS)}


# ------------------------------------------------------------------- trajectory statistics and RPE

STAT_KEYS = ("rmse", "mean", "median", "std", "max", "min")
RPE_UNITS = ("frames", "m")


def error_stats(x) -> dict:
    """evo's statistics of an error vector: rmse, mean, median, std (population), max, min (NaN if empty)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return dict.fromkeys(STAT_KEYS, float("nan"))
    return {"rmse": float(np.sqrt(np.mean(x**2))), "mean": float(np.mean(x)), "median": float(np.median(x)),
            "std": float(np.std(x)), "max": float(np.max(x)), "min": float(np.min(x))}


def associate_stamps(stamps_ref, stamps_est, max_diff: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (into ``stamps_ref``, into ``stamps_est``) matched by nearest time within ``max_diff``,
    exactly as ``evo.core.sync.associate_trajectories`` (the shorter list is matched into the longer)."""
    a = np.asarray(stamps_ref, dtype=float)
    b = np.asarray(stamps_est, dtype=float)
    ref_short = len(b) > len(a)  # evo: the second trajectory is the short one unless it is longer
    short, long_ = (a, b) if ref_short else (b, a)
    if not len(long_) or not len(short):
        e = np.zeros(0, dtype=np.int64)
        return e, e
    # O(n log n) on any order: unsorted stamps are matched in sorted order (stable, so equal stamps
    # keep their order) and the indices mapped back
    order = None if np.all(np.diff(long_) >= 0) else np.argsort(long_, kind="stable")
    srt = long_ if order is None else long_[order]
    j = np.minimum(np.searchsorted(srt, short, side="right"), len(srt) - 1)
    ub = srt[j] - short
    lb = np.where(j > 0, short - srt[np.maximum(j - 1, 0)], np.inf)
    inside = (short >= srt[0] - max_diff) & (short <= srt[-1] + max_diff)
    up = inside & (ub <= max_diff) & (ub < lb)
    down = inside & ~up & (lb <= max_diff) & (lb <= ub)
    i_s = np.flatnonzero(up | down).astype(np.int64)
    i_l = np.where(up, j, j - 1)[i_s].astype(np.int64)
    if order is not None:
        i_l = order[i_l].astype(np.int64)
    return (i_s, i_l) if ref_short else (i_l, i_s)


def rpe_pairs(poses, delta: float = 1, unit: str = "frames", all_pairs: bool = False,
              rel_tol: float = 0.1) -> np.ndarray:
    """(n, 2) index pairs as evo's ``id_pairs_from_delta`` picks them from ``poses`` (N, 3)."""
    poses = np.asarray(poses, dtype=float)
    n = len(poses)
    if unit == "frames":
        d = int(delta)
        if d < 1 or d != delta:
            raise ValueError(f"a frame delta must be a positive integer, got {delta!r}")
        if all_pairs:
            i = np.arange(max(n - d, 0))
            return np.column_stack([i, i + d]).astype(np.int64)
        ids = np.arange(0, n, d)
        return np.column_stack([ids[:-1], ids[1:]]).astype(np.int64)
    if unit != "m":
        raise ValueError(f"unit must be one of {RPE_UNITS}, got {unit!r}")
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T) if n > 1 else np.zeros(0)
    tol = delta * rel_tol  # all pairs by path: accept |path - delta| <= rel_tol x delta (evo's rel_delta_tol)
    if all_pairs:
        dist = np.concatenate([[0.0], np.cumsum(steps)])
        out = []
        for i in range(n - 1):
            rest = dist[i + 1:] - dist[i]
            c = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[c] - delta) <= tol:
                out.append((i, c + i + 1))
        return np.asarray(out, dtype=np.int64).reshape(-1, 2)
    ids, path = [0], 0.0
    for i in range(1, n):
        path += float(steps[i - 1])
        if path >= delta:
            ids.append(i)
            path = 0.0
    ids = np.asarray(ids, dtype=np.int64)
    return np.column_stack([ids[:-1], ids[1:]])


def rpe(true_poses, est_poses, delta: float = 1, unit: str = "frames", all_pairs: bool = False,
        pairs_from_reference: bool = False, rel_tol: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(translation errors (n,), rotation errors (n,) rad, pairs (n, 2))`` of the relative pose error."""
    q = np.asarray(true_poses, dtype=float)
    p = np.asarray(est_poses, dtype=float)
    pairs = rpe_pairs(q if pairs_from_reference else p, delta, unit, all_pairs, rel_tol)
    if len(pairs) == 0:
        return np.zeros(0), np.zeros(0), pairs
    q_rel = between(q[pairs[:, 0]], q[pairs[:, 1]])
    p_rel = between(p[pairs[:, 0]], p[pairs[:, 1]])
    e = between(q_rel, p_rel)
    return np.hypot(e[:, 0], e[:, 1]), np.abs(wrap_angle(e[:, 2])), pairs


def trajectory_metrics(true_poses, est_poses, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
                       rpe_delta: float = 1, rpe_unit: str = "frames", all_pairs: bool = False) -> dict:
    """ATE (raw, aligned), final errors, divergence by the error threshold, and ATE/RPE statistics of
    a trajectory ``est_poses`` (N, 3) against ``true_poses`` (N, 3) at the same instants."""
    q = np.asarray(true_poses, dtype=float)
    p = np.asarray(est_poses, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        err = np.hypot(*(p[:, :2] - q[:, :2]).T)
        theta, t = align_se2(p[:, :2], q[:, :2])
        err_al = np.hypot(*(apply_se2(theta, t, p[:, :2]) - q[:, :2]).T)
        tr, rot, pairs = rpe(q, p, rpe_delta, rpe_unit, all_pairs)
    finite = bool(np.all(np.isfinite(p)))
    max_err = float(np.max(err)) if finite and len(err) else float("inf")
    return {
        "ate_raw": rmse(err),
        "ate_aligned": rmse(err_al),
        "final_position_error": float(err[-1]),
        "final_heading_error": float(abs(wrap_angle(p[-1, 2] - q[-1, 2]))),
        "max_position_error": max_err,
        "diverged": (not finite) or max_err > divergence_threshold,
        "n_poses": int(len(p)),
        "stats": {"ate_raw": error_stats(err), "ate_aligned": error_stats(err_al), "rpe_trans": error_stats(tr),
                  "rpe_rot": error_stats(rot)},
        "rpe": {"delta": rpe_delta, "unit": rpe_unit, "all_pairs": all_pairs, "pairs": int(len(pairs))},
    }
