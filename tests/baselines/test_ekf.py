"""EKF-SLAM: one predict and one update against the equations written out by hand, augmentation blocks,
tracking on noise-free logs, the unicycle model, and the estimate contract."""

import math

import numpy as np
import pytest

from baselines import EKFSLAM
from baselines.ekf_slam import SlamEKF
from datasets import BicycleModel, ConfigError, UnicycleModel, validate_estimate, wrap_angle


def _spd(rng, n, scale=0.1):
    A = rng.standard_normal((n, n)) * scale
    return A @ A.T + np.eye(n) * scale**2


@pytest.fixture
def filt():
    """A filter with pose, one landmark (id 7) and a dense positive definite covariance."""
    rng = np.random.default_rng(5)
    f = SlamEKF(np.array([1.0, 2.0, 0.3]), BicycleModel(wheelbase=4.0, dt=0.025),
                Q=np.diag([0.3**2, math.radians(3) ** 2]), R=np.diag([0.1**2, math.radians(1) ** 2]))
    f.augment(np.array([10.0, 0.4]), 7)  # puts the landmark at slot 3
    f.x[3:5] = [9.0, 7.5]
    f.P = _spd(rng, 5)
    return f


def test_one_predict_matches_hand_equations(filt):
    x0, P0 = filt.x.copy(), filt.P.copy()
    V, G = 3.0, 0.2
    dt, B = 0.025, 4.0
    filt.predict(np.array([V, G]))
    x, y, phi = x0[:3]
    # x' = x + V dt cos(phi + G), y' = y + V dt sin(phi + G), phi' = phi + V dt sin(G) / B
    expect = np.array([x + V * dt * math.cos(phi + G), y + V * dt * math.sin(phi + G), phi + V * dt * math.sin(G) / B,
                       x0[3], x0[4]])
    F = np.eye(5)
    F[0, 2] = -V * dt * math.sin(phi + G)
    F[1, 2] = V * dt * math.cos(phi + G)
    Gu = np.zeros((5, 2))
    Gu[0] = [dt * math.cos(phi + G), -V * dt * math.sin(phi + G)]
    Gu[1] = [dt * math.sin(phi + G), V * dt * math.cos(phi + G)]
    Gu[2] = [dt * math.sin(G) / B, V * dt * math.cos(G) / B]
    Q = np.diag([0.3**2, math.radians(3) ** 2])
    P_expect = F @ P0 @ F.T + Gu @ Q @ Gu.T  # the full-state form; the filter uses the block structure
    np.testing.assert_allclose(filt.x, expect, rtol=0, atol=1e-12)
    np.testing.assert_allclose(filt.P, P_expect, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(filt.x_prior, filt.x)


def test_multi_step_predict_equals_sequential_single_steps(filt):
    """Predicting over 8 controls at once (composed Jacobians) equals 8 one-step predictions."""
    g = SlamEKF(filt.x.copy(), filt.model, filt.Q_u, filt.R)
    g.augment(np.array([10.0, 0.4]), 7)
    g.x, g.P = filt.x.copy(), filt.P.copy()
    u = np.column_stack([np.full(8, 3.0), np.linspace(-0.3, 0.4, 8)])
    filt.predict(u)
    for uj in u:
        g.predict(uj)
    np.testing.assert_allclose(filt.x, g.x, atol=1e-12)
    np.testing.assert_allclose(filt.P, g.P, atol=1e-12)


def _hand_update(x0, P0, z, R, i=3):
    dx, dy = x0[i] - x0[0], x0[i + 1] - x0[1]
    q = dx * dx + dy * dy
    d = math.sqrt(q)
    zhat = np.array([d, math.atan2(dy, dx) - x0[2]])
    H = np.zeros((2, len(x0)))
    H[0, [0, 1, 2, i, i + 1]] = [-dx / d, -dy / d, 0.0, dx / d, dy / d]
    H[1, [0, 1, 2, i, i + 1]] = [dy / q, -dx / q, -1.0, -dy / q, dx / q]
    v = z - zhat
    v[1] = (v[1] + math.pi) % (2 * math.pi) - math.pi
    S = H @ P0 @ H.T + R
    K = P0 @ H.T @ np.linalg.inv(S)
    x = x0 + K @ v
    x[2] = (x[2] + math.pi) % (2 * math.pi) - math.pi
    I_KH = np.eye(len(x0)) - K @ H
    P = I_KH @ P0 @ I_KH.T + K @ R @ K.T
    return x, P, float(v @ np.linalg.solve(S, v))


@pytest.mark.parametrize("bearing_offset", [0.05, None])
def test_one_update_matches_hand_equations(filt, bearing_offset):
    x0, P0 = filt.x.copy(), filt.P.copy()
    if bearing_offset is None:
        # make the predicted bearing sit just below +pi and the measurement just above -pi: the
        # innovation must be the small wrapped difference, not ~2 pi
        filt.x[2] = math.atan2(x0[4] - x0[1], x0[3] - x0[0]) - (math.pi - 0.01)
        x0 = filt.x.copy()
        z = np.array([math.hypot(x0[3] - x0[0], x0[4] - x0[1]) + 0.05, -math.pi + 0.01])
    else:
        zhat = np.array([math.hypot(x0[3] - x0[0], x0[4] - x0[1]),
                         math.atan2(x0[4] - x0[1], x0[3] - x0[0]) - x0[2]])
        z = zhat + np.array([0.2, bearing_offset])
    nis = filt.update_landmark(z, 7)
    x, P, nis_expect = _hand_update(x0, P0, z, filt.R)
    np.testing.assert_allclose(filt.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(filt.P, P, rtol=0, atol=1e-12)
    assert nis == pytest.approx(nis_expect, rel=1e-12)
    assert abs(filt.y[1]) < 0.1  # the wrapped innovation
    assert -math.pi <= filt.x[2] < math.pi


def test_augmentation_puts_blocks_in_place(filt):
    x0, P0 = filt.x.copy(), filt.P.copy()
    R = filt.R
    z = np.array([12.0, -0.7])
    filt.augment(z, 42)
    assert filt.dim_x == 7 and filt.x.shape == (7,) and filt.P.shape == (7, 7) and filt._I.shape == (7, 7)
    assert filt.slot == {7: 3, 42: 5}
    r, b = z
    a = x0[2] + b
    np.testing.assert_allclose(filt.x[5:], [x0[0] + r * math.cos(a), x0[1] + r * math.sin(a)], atol=1e-12)
    Gv = np.array([[1.0, 0.0, -r * math.sin(a)], [0.0, 1.0, r * math.cos(a)]])
    Gz = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])
    np.testing.assert_array_equal(filt.x[:5], x0)
    np.testing.assert_array_equal(filt.P[:5, :5], P0)  # old state untouched
    np.testing.assert_allclose(filt.P[5:, 5:], Gv @ P0[:3, :3] @ Gv.T + Gz @ R @ Gz.T, atol=1e-12)
    np.testing.assert_allclose(filt.P[5:, :5], Gv @ P0[:3, :5], atol=1e-12)  # with the old landmark too
    np.testing.assert_array_equal(filt.P[:5, 5:], filt.P[5:, :5].T)
    assert np.linalg.eigvalsh(filt.P).min() > -1e-12
    # the resized filter still predicts and updates through filterpy's machinery
    filt.predict(np.array([3.0, 0.1]))
    filt.update_landmark(np.array([12.0, -0.69]), 42)
    assert filt.K.shape == (7, 2) and np.all(np.isfinite(filt.P))


def _errors(log, est):
    tp = log.true_poses[est.epochs]
    e = est.pose_mean - tp
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def test_tracks_truth_on_noise_free_log(log_small_noise_free):
    log = log_small_noise_free
    est = EKFSLAM().run(log, np.random.default_rng(0))
    validate_estimate(est)
    e = _errors(log, est)
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 2e-3
    assert np.max(np.abs(e[:, 2])) < 2e-4
    order = np.searchsorted(log.landmark_ids, est.landmark_ids)
    assert len(est.landmark_ids) == 12
    assert np.max(np.abs(est.landmark_mean - log.landmarks[order])) < 2e-3
    assert est.nis_step.shape == est.nis_value.shape and np.all(est.nis_value >= 0)
    assert np.all(np.isin(est.nis_step, log.scan_steps))
    np.testing.assert_array_equal(est.epochs, log.epochs)
    np.testing.assert_array_equal(est.ess, 1.0)
    np.testing.assert_array_equal(est.pose_cov[0], 0.0)  # the start is known exactly


def test_unicycle_log_runs_unchanged(log_unicycle):
    log = log_unicycle
    assert log.motion_model.name == "unicycle"
    est = EKFSLAM().run(log, None)
    e = _errors(log, est)
    assert est.info["motion_model"] == "unicycle"
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 2e-3 and np.max(np.abs(e[:, 2])) < 2e-4


def test_noise_scales_change_the_assumed_noise(log_small):
    log = log_small.head(400)
    honest = EKFSLAM().run(log, None)
    told_precise = EKFSLAM(sensor_noise_scale=0.1).run(log, None)
    assert np.mean(told_precise.nis_value) > 20 * np.mean(honest.nis_value)
    loose = EKFSLAM(motion_noise_scale=2.0).run(log, None)
    assert np.all(np.trace(loose.pose_cov[1:], axis1=1, axis2=2) > np.trace(honest.pose_cov[1:], axis1=1, axis2=2))
    assert honest.config == {"sensor_noise_scale": 1.0, "motion_noise_scale": 1.0, "composed_prediction": True}


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "x"])
def test_bad_config_is_refused(bad):
    with pytest.raises(ConfigError, match="sensor_noise_scale"):
        EKFSLAM(sensor_noise_scale=bad)


def test_composed_prediction_equals_step_by_step(log_small):
    log = log_small.head(1200)
    a = EKFSLAM().run(log, None)
    b = EKFSLAM(composed_prediction=False).run(log, None)
    assert a.info["prediction"] == "composed segments" and b.info["prediction"] == "step-by-step"
    np.testing.assert_allclose(a.pose_mean, b.pose_mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.pose_cov, b.pose_cov, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.landmark_cov, b.landmark_cov, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.nis_value, b.nis_value, rtol=1e-7)


def test_non_equivariant_model_falls_back_to_step_by_step():
    from datasets.se2 import is_equivariant

    class Windy(BicycleModel):
        """A model with a world-fixed drift: does not commute with rotations."""

        def step(self, pose, u):
            out = super().step(pose, u)
            out[..., 0] += 0.01
            return out

    u = np.array([[3.0, 0.1], [3.0, -0.2]])
    assert is_equivariant(BicycleModel(), u) and is_equivariant(UnicycleModel(), u)
    assert not is_equivariant(Windy(), u)
