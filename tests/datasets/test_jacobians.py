"""Every analytic Jacobian of datasets.models against central differences, and vectorised calls.

Angle outputs (heading, bearing) are differenced through ``wrap_angle`` so that points whose output
lies near +-pi (where a tiny step flips the wrapped value by 2 pi) are checked too. The assertion
message reports the maximum error of every block, so a failure says which derivative is wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from datasets import (
    BicycleModel,
    inverse_observe,
    inverse_observe_jacobians,
    observe,
    observe_jacobians,
    wrap_angle,
)

H = 1e-6
RTOL = 1e-6
ATOL = 1e-7
PI = np.pi


def numeric_jacobian(f, x, angle_out, h=H):
    """Central differences of f at x; outputs flagged in ``angle_out`` are differenced with wrap."""
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(f(x))
    J = np.empty((f0.size, x.size))
    for j in range(x.size):
        dx = np.zeros_like(x)
        dx[j] = h
        d = np.asarray(f(x + dx)) - np.asarray(f(x - dx))
        d = np.where(angle_out, wrap_angle(d), d)
        J[:, j] = d / (2 * h)
    return J


def check_blocks(blocks: dict):
    """blocks: name -> (analytic, numeric). Assert all close; message lists every block's max error."""
    report, ok = [], True
    for name, (ana, num) in blocks.items():
        err = np.abs(np.asarray(ana) - num)
        tol = ATOL + RTOL * np.abs(num)
        good = bool(np.all(err <= tol))
        ok &= good
        report.append(f"{name}: max abs error {err.max():.3e}{'' if good else '  <-- FAIL'}")
    assert ok, "Jacobian mismatch per block:\n" + "\n".join(report) + "\n" + "\n".join(
        f"{n} analytic=\n{np.asarray(a)}\nnumeric=\n{m}" for n, (a, m) in blocks.items())


# Poses (x, y, phi) with headings near +-pi and ordinary ones; controls (V, G) with V of either sign.
POSES = [
    (1.5, -2.0, 0.3),
    (-40.0, 12.5, PI - 1e-7),
    (3.0, 4.0, -PI + 1e-8),
    (0.0, 0.0, -PI),
    (10.0, -7.0, 2.9),
    (-5.0, -5.0, -1.9),
]
CONTROLS = [(3.0, 0.2), (2.7, -0.5235), (0.5, 0.0), (-1.0, 0.4), (3.3, PI / 6)]


@pytest.mark.parametrize("model", [BicycleModel(), BicycleModel(wheelbase=0.105, dt=0.1)],
                         ids=["bailey", "small_robot"])
@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("u", CONTROLS)
def test_bicycle_jacobians_match_central_differences(model, pose, u):
    pose, u = np.array(pose), np.array(u)
    F, Gu = model.jacobians(pose, u)
    assert F.shape == (3, 3) and Gu.shape == (3, 2)
    angle = np.array([False, False, True])
    check_blocks({
        "F = d step / d pose": (F, numeric_jacobian(lambda p: model.step(p, u), pose, angle)),
        "G_u = d step / d control": (Gu, numeric_jacobian(lambda c: model.step(pose, c), u, angle)),
    })


def test_bicycle_step_wraps_heading():
    m = BicycleModel()
    out = m.step(np.array([0.0, 0.0, PI - 1e-4]), np.array([3.0, 0.5]))
    assert -PI <= out[2] < PI and out[2] < 0  # crossed +pi, came out near -pi


# (pose, landmark) pairs: ordinary, landmark behind the vehicle (bearing near +-pi), heading near
# +-pi, close landmark, far landmark.
def check_pose_and_point_jacobians(f, jacobians, pose, x, angle, names):
    """``jacobians(pose, x)`` of a 2-vector ``f(pose, x)`` (``angle``: which output is an angle) match
    central differences in the pose (2 x 3) and in the 2-vector ``x`` (2 x 2); ``names`` name the blocks."""
    pose, x = np.array(pose), np.array(x)
    J_pose, J_x = jacobians(pose, x)
    assert J_pose.shape == (2, 3) and J_x.shape == (2, 2)
    check_blocks({
        names[0]: (J_pose, numeric_jacobian(lambda p: f(p, x), pose, angle)),
        names[1]: (J_x, numeric_jacobian(lambda m: f(pose, m), x, angle)),
    })


OBS_CASES = [
    ((1.0, 2.0, 0.4), (12.0, 7.0)),
    ((0.0, 0.0, 0.0), (-10.0, 1e-7)),  # bearing just below +pi
    ((0.0, 0.0, 0.0), (-10.0, -1e-7)),  # bearing just above -pi
    ((5.0, -3.0, PI - 1e-7), (-5.0, -2.0)),  # heading near pi, landmark ahead
    ((5.0, -3.0, -PI + 1e-8), (15.0, -3.5)),  # heading near -pi, landmark behind: bearing near pi
    ((-20.0, 40.0, -2.2), (-20.5, 39.2)),  # under a metre away
    ((100.0, -50.0, 1.3), (80.0, -28.0)),
]


@pytest.mark.parametrize("pose,lm", OBS_CASES)
def test_observe_jacobians_match_central_differences(pose, lm):
    check_pose_and_point_jacobians(observe, observe_jacobians, pose, lm, np.array([False, True]),
                                   ("H_v = d observe / d pose", "H_l = d observe / d landmark"))


INV_CASES = [
    ((1.0, 2.0, 0.4), (12.0, 0.3)),
    ((0.0, 0.0, 0.0), (10.0, PI - 1e-7)),
    ((0.0, 0.0, 0.0), (10.0, -PI + 1e-7)),
    ((5.0, -3.0, PI - 1e-7), (25.0, 0.8)),
    ((5.0, -3.0, -PI + 1e-8), (3.0, -1.4)),
    ((-20.0, 40.0, -2.2), (0.7, 1.5)),
]


@pytest.mark.parametrize("pose,z", INV_CASES)
def test_inverse_observe_jacobians_match_central_differences(pose, z):
    check_pose_and_point_jacobians(inverse_observe, inverse_observe_jacobians, pose, z, np.array([False, False]),
                                   ("G_v = d inverse / d pose", "G_z = d inverse / d measurement"))


@pytest.mark.parametrize("pose,z", INV_CASES)
def test_inverse_observe_inverts_observe(pose, z):
    pose, z = np.array(pose), np.array(z)
    back = observe(pose, inverse_observe(pose, z))
    assert back[0] == pytest.approx(z[0], rel=1e-12, abs=1e-12)
    assert abs(wrap_angle(back[1] - z[1])) < 1e-12


def test_check_blocks_catches_a_wrong_jacobian():
    """Negative control: a Jacobian with one wrong entry fails, and the message names its block."""
    model = BicycleModel()
    pose, u = np.array([1.0, 2.0, 0.5]), np.array([3.0, 0.2])
    F, Gu = model.jacobians(pose, u)
    Gu = Gu.copy()
    Gu[2, 1] *= 1.01
    angle = np.array([False, False, True])
    with pytest.raises(AssertionError, match=r"G_u = d step / d control: max abs error .*FAIL"):
        check_blocks({
            "F": (F, numeric_jacobian(lambda p: model.step(p, u), pose, angle)),
            "G_u = d step / d control": (Gu, numeric_jacobian(lambda c: model.step(pose, c), u, angle)),
        })


# ------------------------------------------------------------------------------ vectorised calls


@pytest.fixture(scope="module")
def batch():
    rng = np.random.default_rng(5)
    shape = (4, 5)
    pose = np.concatenate([rng.uniform(-50, 50, shape + (2,)), rng.uniform(-PI, PI, shape + (1,))], axis=-1)
    pose[0, 0, 2] = PI - 1e-9
    u = np.stack([rng.uniform(0.5, 4.0, shape), rng.uniform(-0.5, 0.5, shape)], axis=-1)
    lm = rng.uniform(-80, 80, shape + (2,))
    z = np.stack([rng.uniform(0.5, 30.0, shape), rng.uniform(-PI, PI, shape)], axis=-1)
    return pose, u, lm, z


def _per_element(fn, *args):
    """Call fn on every element of the leading (4, 5) grid; stack each output the same way."""
    outs = [[fn(*(a[i, j] for a in args)) for j in range(5)] for i in range(4)]
    first = outs[0][0]
    if isinstance(first, tuple):
        return tuple(np.array([[o[k] for o in row] for row in outs]) for k in range(len(first)))
    return np.array(outs)


def _assert_same(vec, per):
    vec = vec if isinstance(vec, tuple) else (vec,)
    per = per if isinstance(per, tuple) else (per,)
    assert len(vec) == len(per)
    for a, b in zip(vec, per, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)


def test_vectorised_motion_equals_per_element(batch):
    pose, u, _, _ = batch
    m = BicycleModel()
    _assert_same(m.step(pose, u), _per_element(m.step, pose, u))
    _assert_same(m.jacobians(pose, u), _per_element(m.jacobians, pose, u))


def test_vectorised_sensor_equals_per_element(batch):
    pose, _, lm, z = batch
    _assert_same(observe(pose, lm), _per_element(observe, pose, lm))
    _assert_same(observe_jacobians(pose, lm), _per_element(observe_jacobians, pose, lm))
    _assert_same(inverse_observe(pose, z), _per_element(inverse_observe, pose, z))
    _assert_same(inverse_observe_jacobians(pose, z), _per_element(inverse_observe_jacobians, pose, z))


def test_broadcasting_one_pose_many_landmarks(batch):
    """One pose against an (N, 2) set of landmarks (how the simulator and the filters call it)."""
    pose, u, lm, z = batch
    p = pose[1, 2]
    lms = lm.reshape(-1, 2)
    _assert_same(observe(p, lms), np.array([observe(p, m) for m in lms]))
    Hv, Hl = observe_jacobians(p, lms)
    assert Hv.shape == (20, 2, 3) and Hl.shape == (20, 2, 2)
    m = BicycleModel()
    F, Gu = m.jacobians(pose.reshape(-1, 3), u[0, 0])  # many poses (particles), one control
    assert F.shape == (20, 3, 3) and Gu.shape == (20, 3, 2)
    _assert_same(m.step(pose.reshape(-1, 3), u[0, 0]), np.array([m.step(q, u[0, 0]) for q in pose.reshape(-1, 3)]))
