"""Planar rigid motions (SE(2)): the one home of the suite's pose geometry.

A pose is ``(x, y, phi)``; every function is vectorised over leading dimensions and headings come out
wrapped to [-pi, pi) (:func:`datasets.angles.wrap_angle`).

* **Composition** ``p (+) q``: the pose ``q``, given in the frame of ``p``, in the world frame::

      p (+) q = (x_p + c q_x - s q_y,  y_p + s q_x + c q_y,  phi_p + phi_q),  c, s = cos, sin(phi_p)

  with Jacobians ``d/dp = [[1, 0, -(s q_x + c q_y)], [0, 1, c q_x - s q_y], [0, 0, 1]]`` and
  ``d/dq = J(phi_p)``, where ``J(phi) = blockdiag(R(phi), 1)`` is the rotation block
  (:func:`rot_block`). ``between(p, q) = p^-1 (+) q`` is the pose of ``q`` in the frame of ``p``.
* **Frames of a covariance.** A covariance of a perturbation expressed in a pose's body frame (GTSAM's
  ``Pose2`` tangent space: ``p.retract(xi) = p * Exp(xi)`` moves the world position by ``R(phi) xi[:2]``
  and the heading by ``xi[2]`` to first order) is ``Sigma_world = J Sigma_body J^T`` in world-frame
  ``(x, y, phi)`` coordinates (:func:`body_to_world`), and back (:func:`world_to_body`).
* **Equivariance.** A motion model commutes with rigid motions when ``step(p (+) q, u) = p (+) step(q, u)``
  and its Jacobians satisfy ``F(p (+) q, u) J = J F(q, u)``, ``G(p (+) q, u) = J G(q, u)``
  (:func:`is_equivariant` checks all three numerically). The bicycle and unicycle models do (their
  increments are defined in the body frame). For such a model the motion over a segment of controls can
  be integrated once from the identity pose and composed onto any start pose
  (:func:`integrate_segments`): for a start pose ``p`` with covariance ``P0`` the end pose is
  ``p (+) delta`` with covariance ``J (Phi J^-1 P0 J^-T Phi^T + Sigma) J^T``.
* **Segment integration** (first order, one control step at a time)::

      x_{j+1} = f(x_j, u_j);  F_j, G_j = jacobians(x_j, u_j)
      Sigma_{j+1} = F_j Sigma_j F_j^T + G_j Q G_j^T;  Phi_{j+1} = F_j Phi_j

  (:func:`integrate` from a given pose; :func:`integrate_segments` for many segments at once from the
  identity).
* **Alignment.** The closed-form least-squares SE(2) alignment (2-D Kabsch/Umeyama without scale):
  the rotation ``R(theta)`` and translation ``t`` minimising ``sum_i ||R p_i + t - q_i||^2``; with
  centroids ``pbar, qbar`` and centred ``a_i = p_i - pbar``, ``b_i = q_i - qbar``,
  ``theta = atan2(sum a_i x b_i, sum a_i . b_i)``, ``t = qbar - R pbar`` (:func:`align_se2`).
"""

from __future__ import annotations

import numpy as np

from .angles import wrap_angle

# ------------------------------------------------------------------------------------ composition


def compose(p, q) -> np.ndarray:
    """``p (+) q``: the pose ``q``, given relative to pose ``p``, in the world frame (..., 3)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = p[..., 0] + c * q[..., 0] - s * q[..., 1]
    out[..., 1] = p[..., 1] + s * q[..., 0] + c * q[..., 1]
    out[..., 2] = wrap_angle(p[..., 2] + q[..., 2])
    return out


def compose_jacobians(p, q) -> tuple[np.ndarray, np.ndarray]:
    """``(d(p (+) q)/dp, d(p (+) q)/dq)``, each (..., 3, 3)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    shape = np.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    Jp = np.zeros(shape + (3, 3))
    Jp[..., 0, 0] = Jp[..., 1, 1] = Jp[..., 2, 2] = 1.0
    Jp[..., 0, 2] = -(s * q[..., 0] + c * q[..., 1])
    Jp[..., 1, 2] = c * q[..., 0] - s * q[..., 1]
    Jq = np.broadcast_to(rot_block(p[..., 2]), shape + (3, 3)).copy()
    return Jp, Jq


def inverse(p) -> np.ndarray:
    """``p^-1``: the pose with ``p (+) p^-1 = identity`` (..., 3)."""
    p = np.asarray(p, dtype=float)
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    out = np.empty(p.shape)
    out[..., 0] = -(c * p[..., 0] + s * p[..., 1])
    out[..., 1] = s * p[..., 0] - c * p[..., 1]
    out[..., 2] = wrap_angle(-p[..., 2])
    return out


def between(p, q) -> np.ndarray:
    """``p^-1 (+) q``: the pose ``q`` expressed in the frame of ``p`` (..., 3)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    dx = q[..., 0] - p[..., 0]
    dy = q[..., 1] - p[..., 1]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(q[..., 2] - p[..., 2])
    return out


# ---------------------------------------------------------------------------- rotation blocks


def rotation(theta) -> np.ndarray:
    """The 2-D rotation matrix R(theta), (..., 2, 2)."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    R = np.empty(theta.shape + (2, 2))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    return R


def rot_block(phi) -> np.ndarray:
    """J = blockdiag(R(phi), 1), shape (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    J = np.zeros(phi.shape + (3, 3))
    J[..., :2, :2] = rotation(phi)
    J[..., 2, 2] = 1.0
    return J


def body_to_world(P, phi) -> np.ndarray:
    """``J P J^T`` with ``J = blockdiag(R(phi), 1)``: a body-frame pose covariance (..., 3, 3) in the
    world-frame (x, y, phi) coordinates of a pose with heading ``phi`` (...,). Written out entry by
    entry (no 3x3 matrix products; it runs once per particle per segment in FastSLAM 2.0)."""
    P = np.asarray(P, dtype=float)
    phi = np.asarray(phi, dtype=float)
    c = np.cos(phi)
    s = np.sin(phi)
    p00, p01, p02 = P[..., 0, 0], P[..., 0, 1], P[..., 0, 2]
    p11, p12, p22 = P[..., 1, 1], P[..., 1, 2], P[..., 2, 2]
    cc, ss, cs = c * c, s * s, c * s
    out = np.empty(np.broadcast_shapes(P.shape, phi.shape + (3, 3)))
    out[..., 0, 0] = cc * p00 - 2.0 * cs * p01 + ss * p11
    out[..., 1, 1] = ss * p00 + 2.0 * cs * p01 + cc * p11
    out[..., 0, 1] = out[..., 1, 0] = cs * (p00 - p11) + (cc - ss) * p01
    out[..., 0, 2] = out[..., 2, 0] = c * p02 - s * p12
    out[..., 1, 2] = out[..., 2, 1] = s * p02 + c * p12
    out[..., 2, 2] = p22
    return out


def world_to_body(P, phi) -> np.ndarray:
    """``J^T P J``: the inverse of :func:`body_to_world` (a world-frame covariance in the body frame)."""
    return body_to_world(P, -np.asarray(phi, dtype=float))


# ------------------------------------------------------------------------------------ equivariance

_TEST_POSES = np.array([[3.0, -2.0, 0.7], [-40.0, 15.0, -2.9], [0.5, 100.0, 3.1]])
_TEST_RELATIVE = np.array([[0.1, 0.2, 0.3], [1.0, -0.5, 2.0], [-2.0, 0.0, -1.0]])


def is_equivariant(model, controls, tol: float = 1e-9) -> bool:
    """Whether ``model`` commutes with rigid motions of the plane, checked numerically: values
    ``step(p (+) q, u) = p (+) step(q, u)`` and Jacobians ``F(p (+) q, u) J = J F(q, u)``,
    ``G(p (+) q, u) = J G(q, u)`` with ``J = blockdiag(R(phi_p), 1)``, for a few fixed poses and a few
    controls (two fixed ones and some taken from ``controls``).

    True for the bicycle, unicycle and se2_increment models. It lets an estimator integrate a segment of controls once
    from the identity pose and compose the result onto any start pose; callers fall back to
    integrating from the actual pose when it is False."""
    dim = int(getattr(model, "control_dim", 2))
    controls = np.asarray(controls, dtype=float).reshape(-1, dim)
    us = [np.array([1.5, 0.2, -0.3][:dim]), np.array([0.3, -0.4, 2.5][:dim])]
    if controls.shape[0]:
        us += [controls[i] for i in np.linspace(0, controls.shape[0] - 1, min(5, controls.shape[0])).astype(int)]
    p, q = _TEST_POSES, _TEST_RELATIVE
    J = rot_block(p[:, 2])
    pq = compose(p, q)
    for u in us:
        uu = np.broadcast_to(u, (len(p), dim))
        a = model.step(pq, uu)
        b = compose(p, model.step(q, uu))
        d = a - b
        d[:, 2] = wrap_angle(d[:, 2])
        if not np.all(np.abs(d) <= tol * (1.0 + np.abs(b))):
            return False
        Fw, Gw = model.jacobians(pq, uu)
        Fr, Gr = model.jacobians(q, uu)
        if not (np.allclose(Fw @ J, J @ Fr, rtol=tol, atol=tol) and np.allclose(Gw, J @ Gr, rtol=tol, atol=tol)):
            return False
    return True


# ---------------------------------------------------------------------------- segment integration


def step_covariances(Q, n: int, offset=0) -> np.ndarray:
    """The control covariance of each of ``n`` steps: ``Q`` is one (c, c) matrix for every step, or
    per step (T, c, c) (a log's ``control_cov``), then rows ``offset .. offset + n - 1``."""
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 2:
        return np.broadcast_to(Q, (n,) + Q.shape)
    return Q[offset:offset + n]


def integrate(model, pose, controls, Q):
    """Integrate ``controls`` (n, c) from ``pose`` (3,) one step at a time with the motion model.

    Returns ``(pose_end (3,), Phi (3, 3), Sigma (3, 3))``: the dead-reckoned end pose, the Jacobian of
    the end pose with respect to the start pose (product of the per-step F), and the covariance the
    control noise adds, propagated from zero at the start (world frame). ``Q`` is the control
    covariance (c, c) of every step, or one per step (n, c, c) aligned with ``controls``. The
    linearisation points are the dead-reckoned poses, as in the sequential EKF prediction, so
    ``Phi P Phi^T + Sigma`` equals n sequential EKF predictions of a pose covariance ``P``.
    """
    dim = int(getattr(model, "control_dim", 2))
    controls = np.asarray(controls, dtype=float).reshape(-1, dim)
    n = controls.shape[0]
    poses = np.empty((n + 1, 3))
    poses[0] = pose
    for j in range(n):
        poses[j + 1] = model.step(poses[j], controls[j])
    Phi = np.eye(3)
    Sigma = np.zeros((3, 3))
    if n:
        F, G = model.jacobians(poses[:-1], controls)
        Q = np.asarray(Q, dtype=float)
        GQG = G @ (Q if Q.ndim == 2 else Q[:n]) @ np.swapaxes(G, -1, -2)
        for j in range(n):
            Fj = F[j]
            Sigma = Fj @ Sigma @ Fj.T + GQG[j]
            Phi = Fj @ Phi
    return poses[-1], Phi, Sigma


def integrate_segments(model, controls, bounds, Q, with_phi: bool = False):
    """Relative motion of every segment ``controls[a:b]`` for ``(a, b)`` in ``bounds``, all at once.

    Each segment is integrated from the identity pose, so the result is the end pose expressed in the
    frame of the segment's start pose, and its covariance (propagated from zero) is in that frame's
    (x, y, phi) coordinates. Valid for motion models that commute with rigid motions
    (:func:`is_equivariant`), which is what a relative-pose (between) factor presumes. Vectorised over
    segments: one model call per step index.

    ``Q`` is the control covariance (c, c) of every step, or one per step (T, c, c) indexed like
    ``controls`` (the se2_increment model's ``control_cov``): segment ``(a, b)`` then uses
    ``Q[a:b]``. With one step per segment the result is the increment itself, ``delta = u_a`` and
    ``Sigma = Q[a]`` (from the identity pose G = I).

    Returns ``(delta (S, 3), Sigma (S, 3, 3))``, or with ``with_phi`` ``(delta, Phi, Sigma)`` where
    ``Phi`` (S, 3, 3) is the product of the per-step state Jacobians (d end / d start, body frame).
    """
    bounds = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)
    S = bounds.shape[0]
    lengths = bounds[:, 1] - bounds[:, 0]
    if np.any(lengths < 0):
        raise ValueError("segment bounds must satisfy a <= b")
    controls = np.asarray(controls, dtype=float)
    Q = np.asarray(Q, dtype=float)
    per_step = Q.ndim == 3
    pose = np.zeros((S, 3))
    cov = np.zeros((S, 3, 3))
    Phi = np.broadcast_to(np.eye(3), (S, 3, 3)).copy() if with_phi else None
    n_max = int(lengths.max()) if S else 0
    uniform = bool(S) and bool(np.all(lengths == n_max))
    for j in range(n_max):
        if uniform:  # every segment active: plain slices, no gather/scatter
            u = controls[bounds[:, 0] + j]
            F, G = model.jacobians(pose, u)
            Qj = Q[bounds[:, 0] + j] if per_step else Q
            cov = F @ cov @ np.swapaxes(F, -1, -2) + (G @ Qj) @ np.swapaxes(G, -1, -2)
            pose = model.step(pose, u)
            if with_phi:
                Phi = F @ Phi
            continue
        idx = np.flatnonzero(lengths > j)
        u = controls[bounds[idx, 0] + j]
        p = pose[idx]
        F, G = model.jacobians(p, u)
        Qj = Q[bounds[idx, 0] + j] if per_step else Q
        cov[idx] = F @ cov[idx] @ np.swapaxes(F, -1, -2) + (G @ Qj) @ np.swapaxes(G, -1, -2)
        pose[idx] = model.step(p, u)
        if with_phi:
            Phi[idx] = F @ Phi[idx]
    return (pose, Phi, cov) if with_phi else (pose, cov)


# ------------------------------------------------------------------------------------ alignment


def align_se2(est_xy, true_xy) -> tuple[float, np.ndarray]:
    """Closed-form least-squares SE(2) alignment: (theta, t) minimising sum ||R(theta) p + t - q||^2.

    Points with a non-finite coordinate are left out; with no usable point, the identity.
    """
    theta, t, _ = _align(est_xy, true_xy, with_scale=False)
    return theta, t


def align_sim2(est_xy, true_xy) -> tuple[float, np.ndarray, float]:
    """Closed-form least-squares Sim(2) alignment (Umeyama 1991 in the plane): (theta, t, s) minimising
    sum ||s R(theta) p + t - q||^2, with s = |sum of the centred cross terms| / sum ||p - pbar||^2 and the
    rotation of :func:`align_se2`. Points with a non-finite coordinate are left out; with no usable
    point (or all points at one place), the identity."""
    return _align(est_xy, true_xy, with_scale=True)


def _align(est_xy, true_xy, with_scale: bool) -> tuple[float, np.ndarray, float]:
    p = np.asarray(est_xy, dtype=float)
    q = np.asarray(true_xy, dtype=float)
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
    p, q = p[ok], q[ok]
    if len(p) == 0:
        return 0.0, np.zeros(2), 1.0
    pbar, qbar = p.mean(axis=0), q.mean(axis=0)
    a, b = p - pbar, q - qbar
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    theta = float(np.arctan2(cross, dot)) if (cross or dot) else 0.0
    spread = float(np.sum(a * a))
    s = float(np.hypot(cross, dot) / spread) if with_scale and spread > 0 else 1.0
    return theta, qbar - s * (rotation(theta) @ pbar), s


def apply_se2(theta: float, t, xy) -> np.ndarray:
    """R(theta) xy + t for points (N, 2)."""
    return np.asarray(xy, dtype=float) @ rotation(theta).T + np.asarray(t)
