"""The se2_increment motion model: Jacobians by central differences, equivariance, segment
integration with per-step covariances, and the sampling moments FastSLAM 1.0 draws."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from datasets import Log, motion_model_from_header, wrap_angle
from datasets.models import SE2IncrementModel
from datasets.se2 import compose, integrate, integrate_segments, is_equivariant
from datasets.simulator import as_se2_increment_log

PI = np.pi
POSES = [(1.5, -2.0, 0.3), (-40.0, 12.5, PI - 1e-7), (3.0, 4.0, -PI + 1e-8), (0.0, 0.0, 0.0), (7.0, -1.0, -2.0)]
INCREMENTS = [(0.1, 0.0, 0.002), (1.2, -0.3, 0.5), (-0.4, 0.2, -3.0), (0.0, 0.0, 0.0), (2.0, 1.0, PI - 1e-3)]


def numeric_jacobian(f, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    J = np.empty((3, x.size))
    for j in range(x.size):
        dx = np.zeros_like(x)
        dx[j] = h
        d = f(x + dx) - f(x - dx)
        d[2] = wrap_angle(d[2])
        J[:, j] = d / (2 * h)
    return J


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("u", INCREMENTS)
def test_jacobians_central_differences(pose, u):
    m = SE2IncrementModel()
    F, G = m.jacobians(np.array(pose), np.array(u))
    Fn = numeric_jacobian(lambda p: m.step(p, np.array(u)), pose)
    Gn = numeric_jacobian(lambda q: m.step(np.array(pose), q), u)
    np.testing.assert_allclose(F, Fn, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(G, Gn, rtol=1e-6, atol=1e-7)


def test_step_is_composition_and_vectorised():
    m = SE2IncrementModel()
    p = np.array(POSES)
    u = np.array(INCREMENTS)
    np.testing.assert_array_equal(m.step(p, u), compose(p, u))
    F, G = m.jacobians(p, u)
    assert F.shape == (5, 3, 3) and G.shape == (5, 3, 3)
    for i in range(5):
        Fi, Gi = m.jacobians(p[i], u[i])
        np.testing.assert_allclose(F[i], Fi)
        np.testing.assert_allclose(G[i], Gi)
    assert m.control_dim == 3
    assert motion_model_from_header({"model": "se2_increment", "dt": 0.5}) == SE2IncrementModel(dt=0.5)


def test_equivariant():
    assert is_equivariant(SE2IncrementModel(), np.array(INCREMENTS))


def test_segments_with_per_step_covariance_match_sequential_integration():
    rng = np.random.default_rng(3)
    T = 40
    u = rng.normal(0, [0.5, 0.1, 0.1], (T, 3))
    A = rng.normal(0, 0.05, (T, 3, 3))
    Q = A @ A.swapaxes(1, 2) + 1e-4 * np.eye(3)
    m = SE2IncrementModel()
    bounds = np.array([[0, 1], [0, 7], [7, 20], [20, 40], [5, 5]])
    delta, cov = integrate_segments(m, u, bounds, Q)
    for s, (a, b) in enumerate(bounds):
        end, _, Sig = integrate(m, np.zeros(3), u[a:b], Q[a:b])
        np.testing.assert_allclose(delta[s], end, atol=1e-12)
        np.testing.assert_allclose(cov[s], Sig, atol=1e-15)
    # one step: the increment itself and its own covariance (G = I at the identity)
    np.testing.assert_allclose(delta[0], u[0], atol=1e-15)
    np.testing.assert_allclose(cov[0], Q[0], atol=1e-18)
    # composing the increments with gtsam.Pose2 gives the same relative pose
    gtsam = pytest.importorskip("gtsam")
    p = gtsam.Pose2()
    for k in range(7, 20):
        p = p.compose(gtsam.Pose2(*u[k]))
    np.testing.assert_allclose([p.x(), p.y(), p.theta()], delta[2], atol=1e-10)


def _no_obs_log(T=12, seed=5):
    """A short se2_increment log with no observations (only the motion matters)."""
    rng = np.random.default_rng(seed)
    u = np.column_stack([np.full(T, 0.8), rng.normal(0, 0.05, T), rng.normal(0.05, 0.05, T)])
    sig = np.array([0.05, 0.02, 0.01])
    base = np.diag(sig**2)
    cov = np.stack([base * (1 + 0.1 * k) for k in range(T)])
    cov[:, 0, 2] = cov[:, 2, 0] = 0.3 * np.sqrt(cov[:, 0, 0] * cov[:, 2, 2])
    header = {"schema": "fastslam-bench.log", "version": 2, "course": "none",
              "vehicle": {"model": "se2_increment", "dt": 1.0},
              "sensor": {"max_range": 30.0, "fov": PI, "observe_every": 100},  # no scan after step 0
              "regime": {"name": "test"}, "true_noise": {"sigma_r": 0.1, "sigma_b": 0.01},
              "assumed_noise": {"sigma_r": 0.1, "sigma_b": 0.01}, "seed": seed, "generator": {},
              "start_pose": [1.0, -2.0, 0.4]}
    e = np.zeros(0, dtype=np.int64)
    return Log(header=header, controls=u, control_cov=cov, obs_step=e, obs_landmark=e, obs_range=np.zeros(0),
               obs_bearing=np.zeros(0), landmark_ids=np.arange(3))


def test_fastslam1_samples_each_increment_from_its_covariance():
    """FS1's particle cloud after T steps has the mean and covariance the propagation predicts
    (dead reckoning's F P F^T + G Sigma_k G^T), within sampling error (first-order terms only: the
    covariances are small)."""
    from baselines.dead_reckoning import DeadReckoning
    from fastslam import FastSLAM1

    log = _no_obs_log()
    M = 40000
    est = FastSLAM1(n_particles=M).run(log, np.random.default_rng(9))
    dr = DeadReckoning().run(log)
    mean, cov = est.pose_mean[-1], est.pose_cov[-1]
    mu, P = dr.pose_mean[-1], dr.pose_cov[-1]
    d = mean - mu
    d[2] = wrap_angle(d[2])
    # the mean: Mahalanobis distance of the sample mean, chi2(3) with covariance P / M (plus a tiny
    # second-order bias from the heading spread, far below the sampling error here)
    q = float(d @ np.linalg.solve(P / M, d))
    assert q < stats.chi2.ppf(1 - 1e-4, 3), q
    # the covariance: each entry within 5 standard errors (Wishart: var(S_ij) = (P_ij^2 + P_ii P_jj) / M)
    se = np.sqrt((P**2 + np.outer(np.diag(P), np.diag(P))) / M)
    assert np.all(np.abs(cov - P) < 5 * se + 1e-12), (cov, P)
    assert est.info["motion"] == "se2-segments"
    # negative control: a covariance off by 30 % in one direction is detected
    P2 = P.copy()
    P2[0, 0] *= 1.3
    assert not np.all(np.abs(cov - P2) < 5 * se + 1e-12)


def test_fastslam2_and_ekf_propagate_the_per_step_covariance():
    from baselines.dead_reckoning import DeadReckoning
    from baselines.ekf_slam import EKFSLAM
    from fastslam import FastSLAM2

    log = _no_obs_log()
    dr = DeadReckoning().run(log)
    fs2 = FastSLAM2(n_particles=3).run(log, np.random.default_rng(1))
    ekf = EKFSLAM().run(log)
    ekf_step = EKFSLAM(composed_prediction=False).run(log)
    for est in (fs2, ekf, ekf_step):
        np.testing.assert_allclose(est.pose_mean[-1], dr.pose_mean[-1], atol=1e-12)
        np.testing.assert_allclose(est.pose_cov[-1], dr.pose_cov[-1], rtol=1e-9, atol=1e-15)


@pytest.fixture(scope="module")
def se2_log(log_small):
    cov = np.diag([0.02, 0.01, 0.002]) ** 2
    return as_se2_increment_log(log_small.head(800), cov, np.random.default_rng(4))


def test_converted_log_keeps_the_truth(se2_log, log_small):
    assert se2_log.motion_model.name == "se2_increment" and se2_log.controls.shape == (800, 3)
    assert se2_log.has_truth and se2_log.control_cov.shape == (800, 3, 3)
    m = se2_log.motion_model
    p = se2_log.true_poses[0]
    for k in range(800):
        p = m.step(p, se2_log.true_controls[k])
    np.testing.assert_allclose(p[:2], se2_log.true_poses[-1, :2], atol=1e-8)


@pytest.mark.parametrize("name", ["fastslam1", "fastslam2", "ekf", "smoother", "isam2"])
def test_every_estimator_runs_on_se2_increments(se2_log, name):
    """Each estimator honours the increments: errors well below dead reckoning's, NIS where given."""
    from baselines.dead_reckoning import DeadReckoning
    from baselines.ekf_slam import EKFSLAM
    from baselines.smoother import ISAM2Smoother, Smoother
    from fastslam import FastSLAM1, FastSLAM2

    make = {"fastslam1": lambda: FastSLAM1(n_particles=30), "fastslam2": lambda: FastSLAM2(n_particles=10),
            "ekf": EKFSLAM, "smoother": Smoother, "isam2": ISAM2Smoother}[name]
    est = make().run(se2_log, np.random.default_rng(2))
    truth = se2_log.true_poses[est.epochs]
    err = np.sqrt(np.mean(np.sum((est.pose_mean[:, :2] - truth[:, :2]) ** 2, axis=1)))
    dr = DeadReckoning().run(se2_log)
    dr_err = np.sqrt(np.mean(np.sum((dr.pose_mean[:, :2] - truth[:, :2]) ** 2, axis=1)))
    assert np.all(np.isfinite(est.pose_cov))
    # measured: 0.50-0.67 m against dead reckoning's 1.09 m (the smoother 0.50 m, pose NEES ~3)
    assert err < 0.7 * dr_err, (err, dr_err)
    if name in ("fastslam1", "fastslam2", "ekf"):
        assert est.nis_value.size > 100
        assert 1.0 < float(np.mean(est.nis_value)) < 4.0
