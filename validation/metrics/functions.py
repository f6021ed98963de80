"""The building blocks of a run's metrics: pure functions of one estimate and the log it was made from
(inputs never mutated). The registry of the scalar metrics is :mod:`validation.metrics.registry`.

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
* **association error rate**, split and merged landmarks, clutter rejected share (estimates with
  ``obs_assoc``; NaN for known association): drift-free, from the labels alone
  (:mod:`validation.metrics.association`): each estimated landmark stands for the true landmark
  most of its observations came from.
* **map-assignment error rate**: the share of observations whose association disagrees with the truth
  under the assignment above: an observation of true landmark t is right when it was associated with
  the estimated landmark paired with t; a false return (``obs_landmark = -1``) is right only when it was
  treated as clutter (``obs_assoc = -1``). It mixes association with map drift.
* An estimate with ``obs_assoc`` has internal landmark ids: its landmark errors, landmark NEES and the
  id-based map RMSE (raw and aligned) are computed over the pairs of the assignment instead of by id.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from datasets import Estimate, Log, wrap_angle
from datasets.errors import EstimateFormatError
from datasets.se2 import align_se2, apply_se2

from . import association

DEFAULT_DIVERGENCE_THRESHOLD = 10.0  # metres of position error
#: k of the relative divergence: a run's maximum position error above k times the GTSAM smoother's on
#: the same log (why 10: docs/measurements.md, "Divergence").
DEFAULT_RELATIVE_DIVERGENCE = 10.0
POSE_DOF = 3
LANDMARK_DOF = 2
_PD_RTOL = 1e-12
_ZERO_ERROR = 1e-9  # an error this small (m, rad) counts as zero for a zero covariance
DEFAULT_OSPA_CUTOFF = 5.0  # metres (c)
DEFAULT_OSPA_ORDER = 2  # p
DEFAULT_ASSIGNMENT_GATE = 5.0  # metres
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


def association_error_rate(log: Log, est: Estimate) -> float:
    """Share of observations associated against the truth, drift-free: each estimated landmark stands
    for the true landmark most of its observations came from (:mod:`validation.metrics.association`;
    NaN without ``obs_assoc`` or observations)."""
    return association_scores(log, est)["association_error_rate"]


def association_scores(log: Log, est: Estimate) -> dict:
    """The drift-free association metrics (:data:`validation.metrics.association.KEYS`) of one run."""
    if est.obs_assoc is None:
        return association.no_scores()
    return association.association_scores(log.obs_landmark, est.obs_assoc, len(est.landmark_ids))


def map_assignment_error_rate(log: Log, est: Estimate, gate: float = DEFAULT_ASSIGNMENT_GATE) -> float:
    """Share of observations associated against the truth under the map assignment: an estimated
    landmark stands for the true one paired with it by position within ``gate`` (mixes association
    with map drift; NaN without ``obs_assoc`` or observations)."""
    if est.obs_assoc is None or len(log.obs_step) == 0:
        return float("nan")
    ids = observed_landmarks(log)[0]
    ei, ti = map_assignment(log, est, gate)
    truth_of = np.full(len(est.landmark_ids), association.NO_TRUTH, dtype=np.int64)
    truth_of[ei] = ids[ti]
    return association.error_rate_given(log.obs_landmark, est.obs_assoc, truth_of)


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
