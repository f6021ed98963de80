"""Integrating the logged controls between epochs, with the propagated covariance.

Shared by the EKF (prediction over the control steps between two scans) and the GTSAM smoothers
(the relative-pose odometry factor between consecutive epochs).

Everything goes through the log's motion model (``model.step`` and ``model.jacobians``), so the
bicycle and unicycle logs run unchanged. First-order propagation, one control step at a time::

    x_{j+1} = f(x_j, u_j)
    F_j, G_j = jacobians(x_j, u_j)
    Sigma_{j+1} = F_j Sigma_j F_j^T + G_j Q G_j^T
    Phi_{j+1} = F_j Phi_j                        (d x_end / d x_start)

Frames. A pose covariance in this suite is in world-frame coordinates (x, y, phi). GTSAM's Pose2
tangent space is (x, y, theta) in the *body* frame of the pose (``p.retract(xi) = p * Exp(xi)``), so
a perturbation ``xi`` at pose ``p`` moves the world position by ``R(theta) xi[:2]`` and the heading
by ``xi[2]`` (to first order). Hence ``Sigma_world = J Sigma_body J^T`` with
``J = blockdiag(R(theta), 1)`` (:func:`body_to_world`) and the inverse (:func:`world_to_body`).
"""

from __future__ import annotations

import numpy as np

from datasets import wrap_angle


def rot_block(phi) -> np.ndarray:
    """J = blockdiag(R(phi), 1), shape (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    J = np.zeros(phi.shape + (3, 3))
    J[..., 0, 0] = c
    J[..., 0, 1] = -s
    J[..., 1, 0] = s
    J[..., 1, 1] = c
    J[..., 2, 2] = 1.0
    return J


def body_to_world(cov_body, phi) -> np.ndarray:
    """World-frame (x, y, phi) covariance from a body-frame (GTSAM Pose2 tangent) covariance."""
    J = rot_block(phi)
    return J @ np.asarray(cov_body, dtype=float) @ np.swapaxes(J, -1, -2)


def world_to_body(cov_world, phi) -> np.ndarray:
    """Body-frame (GTSAM Pose2 tangent) covariance from a world-frame (x, y, phi) covariance."""
    J = rot_block(phi)
    return np.swapaxes(J, -1, -2) @ np.asarray(cov_world, dtype=float) @ J


def integrate(model, pose, controls, Q):
    """Integrate ``controls`` (n, 2) from ``pose`` (3,) one step at a time with the motion model.

    Returns ``(pose_end (3,), Phi (3, 3), Sigma (3, 3))``: the dead-reckoned end pose, the Jacobian of
    the end pose with respect to the start pose (product of the per-step F), and the covariance the
    control noise ``Q`` (2, 2, per step) adds, propagated from zero at the start (world frame). The
    linearisation points are the dead-reckoned poses, as in the sequential EKF prediction, so
    ``Phi P Phi^T + Sigma`` equals n sequential EKF predictions of a pose covariance ``P``.
    """
    controls = np.asarray(controls, dtype=float).reshape(-1, 2)
    n = controls.shape[0]
    poses = np.empty((n + 1, 3))
    poses[0] = pose
    for j in range(n):
        poses[j + 1] = model.step(poses[j], controls[j])
    Phi = np.eye(3)
    Sigma = np.zeros((3, 3))
    if n:
        F, G = model.jacobians(poses[:-1], controls)
        GQG = G @ Q @ np.swapaxes(G, -1, -2)
        for j in range(n):
            Fj = F[j]
            Sigma = Fj @ Sigma @ Fj.T + GQG[j]
            Phi = Fj @ Phi
    return poses[-1], Phi, Sigma


def integrate_segments(model, controls, bounds, Q):
    """Relative motion of every segment ``controls[a:b]`` for ``(a, b)`` in ``bounds``, all at once.

    Each segment is integrated from the identity pose (0, 0, 0), so the result is the end pose
    expressed in the frame of the segment's start pose, and its covariance (propagated from zero)
    is in that frame's (x, y, phi) coordinates. Valid for any motion model that commutes with rigid
    motions of the plane (both of ours do: ``step(T p, u) = T step(p, u)``), which is what a relative
    pose (between) factor presumes. Vectorised over segments: one model call per step index.

    Returns ``(delta (S, 3), cov (S, 3, 3))``.
    """
    bounds = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)
    S = bounds.shape[0]
    lengths = bounds[:, 1] - bounds[:, 0]
    if np.any(lengths < 0):
        raise ValueError("segment bounds must satisfy a <= b")
    controls = np.asarray(controls, dtype=float)
    pose = np.zeros((S, 3))
    cov = np.zeros((S, 3, 3))
    n_max = int(lengths.max()) if S else 0
    for j in range(n_max):
        active = lengths > j
        idx = np.flatnonzero(active)
        u = controls[bounds[idx, 0] + j]
        p = pose[idx]
        F, G = model.jacobians(p, u)
        cov[idx] = F @ cov[idx] @ np.swapaxes(F, -1, -2) + G @ Q @ np.swapaxes(G, -1, -2)
        pose[idx] = model.step(p, u)
    pose[:, 2] = wrap_angle(pose[:, 2])
    return pose, cov


def compose(pose, delta) -> np.ndarray:
    """``pose (+) delta``: the pose reached by the relative motion ``delta`` (in pose's frame), (..., 3)."""
    pose = np.asarray(pose, dtype=float)
    delta = np.asarray(delta, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    out = np.empty(np.broadcast_shapes(pose.shape, delta.shape))
    out[..., 0] = pose[..., 0] + c * delta[..., 0] - s * delta[..., 1]
    out[..., 1] = pose[..., 1] + s * delta[..., 0] + c * delta[..., 1]
    out[..., 2] = wrap_angle(pose[..., 2] + delta[..., 2])
    return out


def compose_jacobian(pose, delta) -> np.ndarray:
    """d (pose (+) delta) / d pose, (3, 3)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx = c * delta[0] - s * delta[1]
    dy = s * delta[0] + c * delta[1]
    return np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])


def is_equivariant(model, controls, tol: float = 1e-9) -> bool:
    """Check numerically that ``model`` commutes with rigid motions: step(T p, u) = T step(p, u).

    Tried on a few of the given controls from a few fixed poses. Both of the suite's models pass; a
    model that did not would make relative-pose composition wrong, so callers fall back to
    integrating from the actual start pose.
    """
    controls = np.asarray(controls, dtype=float).reshape(-1, 2)
    if len(controls) == 0:
        return True
    u = controls[np.linspace(0, len(controls) - 1, min(5, len(controls))).astype(int)]
    base = np.array([[0.3, -0.2, 0.4], [-1.0, 2.0, -2.9], [5.0, 1.0, 3.1]])
    T = np.array([[40.0, -25.0, 2.2], [-7.0, 13.0, -1.3]])
    for p in base:
        for t in T:
            a = model.step(compose(t, p)[None, :].repeat(len(u), 0), u)
            b = compose(t, model.step(np.repeat(p[None, :], len(u), 0), u))
            d = a - b
            d[:, 2] = wrap_angle(d[:, 2])
            if not np.all(np.abs(d) <= tol * (1.0 + np.abs(b))):
                return False
    return True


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
