"""What the baselines add to the SE(2) geometry of :mod:`datasets.se2`: factor-ready covariances.

The segment integration itself (the logged controls between epochs with the propagated covariance,
shared by the EKF's prediction and the GTSAM smoothers' between factors) and the body/world frame
conversions live in :mod:`datasets.se2`.
"""

from __future__ import annotations

import numpy as np


def floor_covariance(cov, floor_sigma: float, max_condition: float | None = None) -> np.ndarray:
    """Symmetrise and clamp the eigenvalues of covariance(s) from below.

    The floor of each matrix is ``max(floor_sigma**2, lambda_max / max_condition)``. A covariance of a
    single-step odometry segment, or of a log whose assumed noise is zero, can be singular, and GTSAM's
    Gaussian noise model needs it positive definite; a nearly singular one (an 8-step segment has
    eigenvalues spanning ~5 decades: the lateral offset is nearly fixed by the heading change) makes
    iSAM2's incremental Cholesky fail ("indeterminate linear system"). Eigenvalues above the floor are
    left exactly as they are; a matrix needing no clamping is returned unchanged (symmetrised).
    """
    cov = np.asarray(cov, dtype=float)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    w, V = np.linalg.eigh(cov)
    f = np.full(w.shape[:-1], float(floor_sigma) ** 2)
    if max_condition is not None:
        f = np.maximum(f, w[..., -1] / float(max_condition))
    low = np.any(w < f[..., None], axis=-1)
    if not np.any(low):
        return cov
    w = np.maximum(w, f[..., None])
    out = cov.copy()
    out[low] = ((V * w[..., None, :]) @ np.swapaxes(V, -1, -2))[low]
    return out


def epoch_bounds(log) -> np.ndarray:
    """(K-1, 2) control ranges ``[e_i, e_{i+1})`` between consecutive epochs of the log."""
    e = np.asarray(log.epochs, dtype=np.int64)
    return np.stack([e[:-1], e[1:]], axis=1)
