"""Vehicle motion models and the range-bearing sensor model, with their Jacobians.

All functions are vectorised over any leading dimensions: a pose is ``(..., 3)`` = (x, y, phi), a
control ``(..., 2)``, a landmark ``(..., 2)``, a measurement ``(..., 2)`` = (range, bearing). The
Jacobians have shapes ``(..., rows, cols)``. Headings and bearings come out wrapped to [-pi, pi).

Motion models (selected by the log header's ``vehicle.model``):

* ``bicycle`` (Bailey's simulator), controls (V, G) = (speed, steering angle), wheelbase B::

      x'   = x + V dt cos(phi + G)
      y'   = y + V dt sin(phi + G)
      phi' = phi + V dt sin(G) / B

* ``unicycle`` (odometry v, omega), integrated with the mid-step heading::

      a    = phi + omega dt / 2
      x'   = x + v dt cos(a)
      y'   = y + v dt sin(a)
      phi' = phi + omega dt

* ``se2_increment`` (odometry given as relative poses, e.g. a graph-SLAM data set such as Victoria
  Park), controls u = (dx, dy, dphi), the increment in the body frame of the pose before the step::

      pose' = pose (+) u      (SE(2) composition, :func:`datasets.se2.compose`)

  with Jacobians F = d/dpose = [[1, 0, -(s dx + c dy)], [0, 1, c dx - s dy], [0, 0, 1]] and
  G = d/du = blockdiag(R(phi), 1) (c, s = cos, sin(phi)). Its noise is not a pair of sigmas but a
  3x3 covariance per step (the log's ``control_cov`` array, :mod:`datasets.logfile`): the true
  increment is u + w, w ~ N(0, Sigma_k), additive on the increment's (dx, dy, dphi) components. (A
  covariance given in GTSAM's ``Pose2`` tangent space at the increment, xi with
  u_true = u * Exp(xi), is Sigma_k = J(dphi) Sigma_xi J(dphi)^T to first order,
  :func:`datasets.se2.body_to_world`.) ``dt`` is nominal (the step is the time unit).

Every model has ``control_dim`` (2 for bicycle and unicycle, 3 for se2_increment).

Sensor: range r = |m - p|, bearing b = atan2(m_y - y, m_x - x) - phi (relative to the heading).
The inverse model gives the landmark from a pose and a measurement: m = p + r (cos(phi+b), sin(phi+b)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .angles import wrap_angle
from .errors import LogFormatError
from .se2 import compose, compose_jacobians


class MotionModel(Protocol):
    """What every motion model offers the estimators."""

    name: str
    dt: float
    control_dim: int

    def step(self, pose: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def jacobians(self, pose: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def header(self) -> dict: ...


def _advance(pose, u, dist, course, heading):
    """The pose after moving ``dist`` along the world angle ``course`` and turning to ``heading``."""
    out = np.empty(np.broadcast_shapes(pose.shape, u.shape[:-1] + (3,)))
    out[..., 0] = pose[..., 0] + dist * np.cos(course)
    out[..., 1] = pose[..., 1] + dist * np.sin(course)
    out[..., 2] = wrap_angle(heading)
    return out


def _pose_jacobian(pose, u, dist, c, s):
    """(batch shape, d step / d pose) of a model that moves ``dist`` along a course whose cos/sin are c, s."""
    shape = np.broadcast_shapes(pose.shape[:-1], u.shape[:-1])
    F = np.zeros(shape + (3, 3))
    F[..., 0, 0] = 1.0
    F[..., 1, 1] = 1.0
    F[..., 2, 2] = 1.0
    F[..., 0, 2] = -dist * s
    F[..., 1, 2] = dist * c
    return shape, F


@dataclass(frozen=True)
class BicycleModel:
    """Bailey's car-like vehicle: speed V along the front wheel, steering angle G, wheelbase B."""

    wheelbase: float = 4.0
    dt: float = 0.025
    name: str = "bicycle"
    control_dim = 2

    def step(self, pose, u):
        pose = np.asarray(pose, dtype=float)
        u = np.asarray(u, dtype=float)
        v, g = u[..., 0], u[..., 1]
        phi = pose[..., 2]
        return _advance(pose, u, v * self.dt, phi + g, phi + v * self.dt * np.sin(g) / self.wheelbase)

    def jacobians(self, pose, u):
        """Return (F, G_u): d step / d pose (..., 3, 3) and d step / d control (..., 3, 2)."""
        pose = np.asarray(pose, dtype=float)
        u = np.asarray(u, dtype=float)
        v, g = u[..., 0], u[..., 1]
        a = pose[..., 2] + g
        dt, b = self.dt, self.wheelbase
        c, s = np.cos(a), np.sin(a)
        shape, F = _pose_jacobian(pose, u, v * dt, c, s)
        Gu = np.empty(shape + (3, 2))
        Gu[..., 0, 0] = dt * c
        Gu[..., 0, 1] = -v * dt * s
        Gu[..., 1, 0] = dt * s
        Gu[..., 1, 1] = v * dt * c
        Gu[..., 2, 0] = dt * np.sin(g) / b
        Gu[..., 2, 1] = v * dt * np.cos(g) / b
        return F, Gu

    def header(self) -> dict:
        return {"model": self.name, "wheelbase": self.wheelbase, "dt": self.dt}


@dataclass(frozen=True)
class UnicycleModel:
    """Differential-drive odometry: forward speed v, turn rate omega, mid-step heading integration."""

    dt: float = 0.02
    name: str = "unicycle"
    control_dim = 2

    def step(self, pose, u):
        pose = np.asarray(pose, dtype=float)
        u = np.asarray(u, dtype=float)
        v, w = u[..., 0], u[..., 1]
        return _advance(pose, u, v * self.dt, pose[..., 2] + 0.5 * w * self.dt, pose[..., 2] + w * self.dt)

    def jacobians(self, pose, u):
        """Return (F, G_u): d step / d pose (..., 3, 3) and d step / d control (..., 3, 2)."""
        pose = np.asarray(pose, dtype=float)
        u = np.asarray(u, dtype=float)
        v, w = u[..., 0], u[..., 1]
        dt = self.dt
        a = pose[..., 2] + 0.5 * w * dt
        c, s = np.cos(a), np.sin(a)
        shape, F = _pose_jacobian(pose, u, v * dt, c, s)
        Gu = np.zeros(shape + (3, 2))
        Gu[..., 0, 0] = dt * c
        Gu[..., 0, 1] = -0.5 * v * dt * dt * s
        Gu[..., 1, 0] = dt * s
        Gu[..., 1, 1] = 0.5 * v * dt * dt * c
        Gu[..., 2, 1] = dt
        return F, Gu

    def header(self) -> dict:
        return {"model": self.name, "dt": self.dt}


@dataclass(frozen=True)
class SE2IncrementModel:
    """Odometry as body-frame SE(2) increments: pose' = pose (+) (dx, dy, dphi)."""

    dt: float = 1.0
    name: str = "se2_increment"
    control_dim = 3

    def step(self, pose, u):
        return compose(pose, u)

    def jacobians(self, pose, u):
        """Return (F, G_u): d step / d pose (..., 3, 3) and d step / d increment (..., 3, 3)."""
        return compose_jacobians(pose, u)

    def header(self) -> dict:
        return {"model": self.name, "dt": self.dt}


MOTION_MODELS = ("bicycle", "unicycle", "se2_increment")


def motion_model_from_header(vehicle: dict, path=None) -> MotionModel:
    """Build the motion model a log header's ``vehicle`` entry names."""
    model = vehicle.get("model")
    if model == "bicycle":
        return BicycleModel(wheelbase=float(vehicle["wheelbase"]), dt=float(vehicle["dt"]))
    if model == "unicycle":
        return UnicycleModel(dt=float(vehicle["dt"]))
    if model == "se2_increment":
        return SE2IncrementModel(dt=float(vehicle["dt"]))
    raise LogFormatError(
        f"unknown motion model {model!r} (known: {', '.join(MOTION_MODELS)})",
        path=path,
        field="header.vehicle.model",
    )


# --------------------------------------------------------------------------- range-bearing sensor


def observe(pose, landmark):
    """Range and bearing (..., 2) of landmark(s) seen from pose(s); bearing relative to the heading."""
    pose = np.asarray(pose, dtype=float)
    landmark = np.asarray(landmark, dtype=float)
    dx = landmark[..., 0] - pose[..., 0]
    dy = landmark[..., 1] - pose[..., 1]
    out = np.empty(np.broadcast_shapes(pose.shape[:-1], landmark.shape[:-1]) + (2,))
    out[..., 0] = np.hypot(dx, dy)
    out[..., 1] = wrap_angle(np.arctan2(dy, dx) - pose[..., 2])
    return out


def observe_jacobians(pose, landmark):
    """Return (H_v, H_l): d observe / d pose (..., 2, 3) and d observe / d landmark (..., 2, 2)."""
    pose = np.asarray(pose, dtype=float)
    landmark = np.asarray(landmark, dtype=float)
    dx = landmark[..., 0] - pose[..., 0]
    dy = landmark[..., 1] - pose[..., 1]
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    shape = np.broadcast_shapes(pose.shape[:-1], landmark.shape[:-1])
    Hl = np.empty(shape + (2, 2))
    Hl[..., 0, 0] = dx / d
    Hl[..., 0, 1] = dy / d
    Hl[..., 1, 0] = -dy / d2
    Hl[..., 1, 1] = dx / d2
    Hv = np.empty(shape + (2, 3))
    Hv[..., :, :2] = -Hl
    Hv[..., 0, 2] = 0.0
    Hv[..., 1, 2] = -1.0
    return Hv, Hl


def inverse_observe(pose, z):
    """Landmark position(s) (..., 2) from pose(s) and range-bearing measurement(s)."""
    pose = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    a = pose[..., 2] + z[..., 1]
    out = np.empty(np.broadcast_shapes(pose.shape[:-1], z.shape[:-1]) + (2,))
    out[..., 0] = pose[..., 0] + z[..., 0] * np.cos(a)
    out[..., 1] = pose[..., 1] + z[..., 0] * np.sin(a)
    return out


def inverse_observe_jacobians(pose, z):
    """Return (G_v, G_z): d inverse / d pose (..., 2, 3) and d inverse / d measurement (..., 2, 2)."""
    pose = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    r = z[..., 0]
    a = pose[..., 2] + z[..., 1]
    c, s = np.cos(a), np.sin(a)
    shape = np.broadcast_shapes(pose.shape[:-1], z.shape[:-1])
    Gv = np.zeros(shape + (2, 3))
    Gv[..., 0, 0] = 1.0
    Gv[..., 1, 1] = 1.0
    Gv[..., 0, 2] = -r * s
    Gv[..., 1, 2] = r * c
    Gz = np.empty(shape + (2, 2))
    Gz[..., 0, 0] = c
    Gz[..., 0, 1] = -r * s
    Gz[..., 1, 0] = s
    Gz[..., 1, 1] = r * c
    return Gv, Gz
