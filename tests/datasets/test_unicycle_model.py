"""The unicycle (odometry v, omega) motion model: Jacobians, integration, selection by the log header."""

from __future__ import annotations

import numpy as np
import pytest

from datasets import UnicycleModel, load_log, motion_model_from_header, save_log, wrap_angle
from datasets.errors import LogFormatError


def _diff(a, b):
    """Difference of two poses (..., 3) with the heading difference wrapped."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def _numerical_jacobians(model, pose, u, h=1e-6):
    F = np.empty((3, 3))
    G = np.empty((3, 2))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        F[:, j] = _diff(model.step(pose + e, u), model.step(pose - e, u)) / (2 * h)
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        G[:, j] = _diff(model.step(pose, u + e), model.step(pose, u - e)) / (2 * h)
    return F, G


# headings near +-pi (where wrapping happens) and ordinary ones; controls of MRCLAM's size and larger
POSES = [
    (1.0, -2.0, np.pi - 1e-4),
    (0.3, 0.7, -np.pi + 1e-4),
    (-4.0, 3.0, np.pi - 0.01),
    (0.0, 0.0, 0.0),
    (2.0, 1.0, 1.3),
    (-1.0, 5.0, -2.2),
]
CONTROLS = [(0.086, 0.4), (0.08, -0.57), (1.5, 2.0), (0.0, 0.3), (-0.5, -3.0)]


@pytest.mark.parametrize("dt", [0.02, 0.1])
@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("u", CONTROLS)
def test_jacobians_match_central_differences(pose, u, dt):
    model = UnicycleModel(dt=dt)
    pose, u = np.array(pose), np.array(u)
    F, G = model.jacobians(pose, u)
    Fn, Gn = _numerical_jacobians(model, pose, u)
    assert F.shape == (3, 3) and G.shape == (3, 2)
    np.testing.assert_allclose(F, Fn, atol=1e-8, rtol=1e-6)
    np.testing.assert_allclose(G, Gn, atol=1e-8, rtol=1e-6)


def test_jacobians_vectorised_over_leading_dims():
    model = UnicycleModel(dt=0.05)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.normal(size=(4, 5, 2)).reshape(-1, 2), rng.uniform(-np.pi, np.pi, 20)])
    poses = poses.reshape(4, 5, 3)
    u = np.column_stack([rng.uniform(0, 1, 20), rng.normal(size=20)]).reshape(4, 5, 2)
    F, G = model.jacobians(poses, u)
    assert F.shape == (4, 5, 3, 3) and G.shape == (4, 5, 3, 2)
    for i in range(4):
        for j in range(5):
            Fi, Gi = model.jacobians(poses[i, j], u[i, j])
            np.testing.assert_allclose(F[i, j], Fi)
            np.testing.assert_allclose(G[i, j], Gi)
    # one control broadcast over many poses (how the particle filters call it)
    F1, G1 = model.jacobians(poses, np.array([0.5, 0.2]))
    assert F1.shape == (4, 5, 3, 3) and G1.shape == (4, 5, 3, 2)
    out = model.step(poses, np.array([0.5, 0.2]))
    assert out.shape == (4, 5, 3)


def test_step_is_the_exact_arc_to_second_order():
    """Mid-step heading integration: a constant (v, omega) for time t along a circle of radius v/omega.
    Integrating it in n steps converges to the exact arc with error O(dt^2) per unit time."""
    v, w, t = 0.08, 0.5, 4.0
    exact = np.array([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t])
    errs = []
    for n in (20, 40, 80):
        model = UnicycleModel(dt=t / n)
        p = np.zeros(3)
        for _ in range(n):
            p = model.step(p, np.array([v, w]))
        errs.append(np.abs(_diff(p, exact)).max())
    assert errs[0] < 1e-4
    assert errs[1] < errs[0] / 3.5 and errs[2] < errs[1] / 3.5  # second order: /4 per halving
    # heading wrapped, straight-line step exact
    p = UnicycleModel(dt=1.0).step(np.array([0.0, 0.0, np.pi - 0.1]), np.array([1.0, 0.2]))
    assert -np.pi <= p[2] < np.pi
    np.testing.assert_allclose(UnicycleModel(dt=0.5).step(np.array([1.0, 2.0, 0.0]), np.array([2.0, 0.0])),
                               [2.0, 2.0, 0.0])


def test_header_selects_unicycle_and_log_roundtrips(tmp_path, log_small):
    """A log whose header says vehicle.model = "unicycle" saves, loads, and its motion model is a
    UnicycleModel with the header's dt (the bicycle-only fields may be null)."""
    vehicle = {"model": "unicycle", "dt": 0.02, "wheelbase": None, "speed": None, "max_steer": None,
               "steer_rate": None}
    log = log_small.replace(header={**log_small.header, "vehicle": vehicle})
    path = save_log(log, tmp_path / "uni.npz")
    back = load_log(path)
    assert back.sha256 == log.sha256
    assert back.header["vehicle"] == vehicle
    assert isinstance(back.motion_model, UnicycleModel)
    assert back.motion_model.dt == 0.02 and back.dt == 0.02
    assert isinstance(motion_model_from_header({"model": "unicycle", "dt": 0.1}), UnicycleModel)
    with pytest.raises(LogFormatError, match="unknown motion model"):
        motion_model_from_header({"model": "tricycle", "dt": 0.1})
