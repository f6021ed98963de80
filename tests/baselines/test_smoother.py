"""GTSAM smoother and iSAM2: exactness on noise-free data, the odometry factor's covariance against a Monte
Carlo of the integrated controls, frame-conversion invariance, landmarks left out, filtered iSAM2 poses."""

import math

import gtsam
import numpy as np
import pytest

from baselines import EKFSLAM, ISAM2Smoother, Smoother
from baselines.odometry import epoch_bounds, floor_covariance
from baselines.smoother import L, X
from datasets import (
    NOMINAL,
    BicycleModel,
    ConfigError,
    Noise,
    Regime,
    UnicycleModel,
    simulate,
    validate_estimate,
    wrap_angle,
)
from datasets.se2 import body_to_world, integrate, integrate_segments, rot_block, world_to_body


def pose_errors(log, est):
    e = est.pose_mean - log.true_poses[est.epochs]
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def pose_nees(log, est, first=1):
    """e^T P^-1 e per epoch (epoch 0 skipped: the start is known, its covariance ~0)."""
    e = pose_errors(log, est)[first:]
    return np.einsum("ki,ki->k", e, np.linalg.solve(est.pose_cov[first:], e[..., None])[..., 0])


def landmark_nees(log, est):
    order = np.searchsorted(log.landmark_ids, est.landmark_ids)
    e = est.landmark_mean - log.landmarks[order]
    return np.einsum("ki,ki->k", e, np.linalg.solve(est.landmark_cov, e[..., None])[..., 0])


@pytest.fixture(scope="module")
def log_exact(tools):
    """Zero true noise (controls and measurements exact), nominal noise assumed by the estimators."""
    regime = Regime("exact", true=Noise(0.0, 0.0, 0.0, 0.0), assumed=NOMINAL)
    return simulate(tools.small_course(), regime, loops=1, rng=np.random.default_rng(1), seed=1)


@pytest.fixture(scope="module")
def log_short(log_small):
    return log_small.head(800)


# ----------------------------------------------------------------------------------- exactness


@pytest.mark.parametrize("cls", [Smoother, ISAM2Smoother])
def test_noise_free_log_solution_equals_truth(log_exact, cls):
    log = log_exact
    est = validate_estimate(cls().run(log, np.random.default_rng(0)))
    e = pose_errors(log, est)
    assert np.max(np.abs(e)) < 1e-6
    order = np.searchsorted(log.landmark_ids, est.landmark_ids)
    assert len(est.landmark_ids) == 12
    assert np.max(np.abs(est.landmark_mean - log.landmarks[order])) < 1e-6
    assert np.all(np.linalg.eigvalsh(est.pose_cov[1:]) > 0)


def test_lm_reaches_truth_from_perturbed_initial_values(log_exact):
    """Not just 'starts at the truth': LM from a visibly wrong start converges to the exact solution."""
    log = log_exact.head(800)
    sm = Smoother()
    prob, graph, values = sm.graph(log)
    rng = np.random.default_rng(4)
    bad = gtsam.Values()
    for i in range(len(prob.epochs)):
        p = values.atPose2(X(i))
        bad.insert(X(i), p.retract(rng.normal(0, [0.3, 0.3, 0.03]) if i else np.zeros(3)))
    for j in np.flatnonzero(prob.used):
        bad.insert(L(j), values.atPoint2(L(j)) + rng.normal(0, 0.5, 2))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    assert graph.error(bad) > 1e3
    res = gtsam.LevenbergMarquardtOptimizer(graph, bad, params).optimize()
    for i, k in enumerate(prob.epochs):
        p = res.atPose2(X(i))
        tp = log.true_poses[k]
        assert abs(p.x() - tp[0]) < 1e-6 and abs(p.y() - tp[1]) < 1e-6 and abs(wrap_angle(p.theta() - tp[2])) < 1e-6


@pytest.mark.parametrize("cls", [Smoother, ISAM2Smoother])
def test_tiny_noise_log_is_not_singular(log_small_noise_free, cls):
    log = log_small_noise_free
    est = validate_estimate(cls().run(log, None))
    assert np.all(np.isfinite(est.pose_mean)) and np.all(np.isfinite(est.pose_cov))
    e = pose_errors(log, est)
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 1e-3
    nees = pose_nees(log, est)
    assert np.all(np.isfinite(nees)) and np.mean(nees) < 30


# ---------------------------------------------------------------------------- odometry factor


@pytest.mark.parametrize(
    "model, noise, u",
    [
        (BicycleModel(4.0, 0.025), NOMINAL, np.column_stack([np.full(8, 3.0), np.linspace(-0.2, 0.4, 8)])),
        (BicycleModel(4.0, 0.025), NOMINAL.scaled(3.0, 1.0), np.column_stack([np.full(8, 3.0), np.full(8, 0.3)])),
        (BicycleModel(4.0, 0.025), NOMINAL, np.column_stack([np.full(40, 3.0), np.full(40, 0.3)])),
        (UnicycleModel(0.02), Noise(0.05, 0.05, 0.1, 0.01), np.column_stack([np.full(25, 1.0), np.full(25, 0.8)])),
    ],
    ids=["bicycle-8-nominal", "bicycle-8-high", "bicycle-40-nominal", "unicycle-25"],
)
def test_odometry_covariance_matches_monte_carlo(model, noise, u):
    """First-order propagation against 20 000 noisy integrations, each covariance entry within 5 standard
    errors (an epoch's segment is 8 steps; at x3 noise over 40 steps the first-order covariance is ~5 %
    off, a linearisation error rather than a bug, so that case is not used)."""
    n = len(u)
    delta, cov_frame = integrate_segments(model, u, [(0, n)], noise.Q)
    delta, cov_frame = delta[0], cov_frame[0]
    cov_body = world_to_body(cov_frame, delta[2])
    # Monte Carlo: integrate the controls with independent N(0, Q) noise per step, from the identity
    N = 20000
    rng = np.random.default_rng(77)
    poses = np.zeros((N, 3))
    sd = np.sqrt(np.diag(noise.Q))
    for j in range(n):
        poses = model.step(poses, u[j] + rng.standard_normal((N, 2)) * sd)
    measured = gtsam.Pose2(*delta)
    xi = np.array([measured.localCoordinates(gtsam.Pose2(*p)) for p in poses])  # GTSAM's between error
    d = poses - delta
    d[:, 2] = wrap_angle(d[:, 2])
    for sample, cov in ((d, cov_frame), (xi, cov_body)):
        C = np.cov(sample, rowvar=False)
        se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / N)  # SE of a Gaussian sample covariance
        assert np.all(np.abs(C - cov) < 5 * se), (C, cov, se)
        # the mean carries the second-order bias first-order propagation ignores (e.g. E cos(G + w) =
        # cos(G) exp(-s^2 / 2) shortens the bicycle's step): small against the spread, not zero
        assert np.all(np.abs(sample.mean(axis=0)) < 0.3 * np.sqrt(np.diag(cov)))
    # the from-identity segment integration equals integrating from any start pose, rotated
    start = np.array([5.0, -3.0, 2.5])
    end, Phi, Sigma = integrate(model, start, u, noise.Q)
    J = rot_block(start[2])
    np.testing.assert_allclose(end[:2], start[:2] + J[:2, :2] @ delta[:2], atol=1e-10)
    assert wrap_angle(end[2] - start[2] - delta[2]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(Sigma, J @ cov_frame @ J.T, atol=1e-14)


def test_graph_uses_the_propagated_odometry_covariance(log_short):
    prob, graph, _ = Smoother(odometry_max_condition=0).graph(log_short)
    delta, cov = integrate_segments(log_short.motion_model, log_short.controls, epoch_bounds(log_short),
                                    log_short.assumed_noise.Q)
    for i in (0, 5, len(delta) - 1):
        f = graph.at(1 + i)
        assert isinstance(f, gtsam.BetweenFactorPose2)
        np.testing.assert_allclose(f.noiseModel().covariance(), world_to_body(cov[i], delta[i, 2]), rtol=1e-8,
                                   atol=1e-16)


def test_body_to_world_is_gtsam_retract_jacobian():
    """Numerical derivative: p.retract(eps e_k) moves the world (x, y, phi) by eps J[:, k]."""
    p = gtsam.Pose2(3.0, -1.0, 2.2)
    J = rot_block(p.theta())
    eps = 1e-7
    for k in range(3):
        q = p.retract(eps * np.eye(3)[k])
        dw = np.array([q.x() - p.x(), q.y() - p.y(), wrap_angle(q.theta() - p.theta())]) / eps
        np.testing.assert_allclose(dw, J[:, k], atol=1e-6)
    C = np.array([[0.5, 0.1, 0.02], [0.1, 0.2, -0.01], [0.02, -0.01, 0.03]])
    np.testing.assert_allclose(world_to_body(body_to_world(C, 2.2), 2.2), C, atol=1e-15)


def test_floor_covariance_guards_singular_and_leaves_good_ones():
    good = np.diag([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(floor_covariance(good, 1e-9), good)
    sing = np.diag([1.0, 0.0, 0.0])
    out = floor_covariance(sing, 1e-3)
    assert np.linalg.eigvalsh(out).min() == pytest.approx(1e-6)
    out = floor_covariance(np.diag([1.0, 1e-12, 0.5]), 1e-9, max_condition=1e3)
    np.testing.assert_allclose(np.diag(out), [1.0, 1e-3, 0.5])


# ------------------------------------------------------------------------- frame invariance


def transformed(log, alpha, t):
    """The same scenario rotated by alpha and translated by t: controls and measurements unchanged."""
    c, s = math.cos(alpha), math.sin(alpha)
    R = np.array([[c, -s], [s, c]])
    poses = log.true_poses.copy()
    poses[:, :2] = poses[:, :2] @ R.T + t
    poses[:, 2] = wrap_angle(poses[:, 2] + alpha)
    return log.replace(true_poses=poses, landmarks=log.landmarks @ R.T + t)


@pytest.mark.parametrize("make, rtol", [
    (Smoother, 1e-5),
    (EKFSLAM, 1e-5),
    # relinearising every variable at every update: iSAM2's steps are then frame-covariant
    (lambda: ISAM2Smoother(relinearize_threshold=1e-12, relinearize_skip=1), 1e-5),
    # GTSAM's default partial relinearisation compares each coordinate of a landmark's (world-frame)
    # update with the threshold, which is not rotation invariant: the same to a fraction of a percent
    (ISAM2Smoother, 2e-2),
], ids=["smoother", "ekf", "isam2-relin-all", "isam2-default"])
def test_rigid_transform_of_the_scenario_leaves_every_nees_unchanged(log_short, make, rtol):
    log2 = transformed(log_short, 2.3, np.array([150.0, -70.0]))
    a = make().run(log_short, None)
    b = make().run(log2, None)
    n_a, n_b = pose_nees(log_short, a), pose_nees(log2, b)
    assert np.mean(n_a) > 0.1  # a real test: errors are not zero
    np.testing.assert_allclose(n_b, n_a, rtol=rtol, atol=1e-8)
    np.testing.assert_allclose(landmark_nees(log2, b), landmark_nees(log_short, a), rtol=rtol, atol=1e-8)
    # and the covariances really are world-frame: they rotate with the scenario
    J = rot_block(2.3)
    np.testing.assert_allclose(b.pose_cov[-1], J @ a.pose_cov[-1] @ J.T, rtol=rtol, atol=1e-12)


# ----------------------------------------------------------------------- landmarks left out


def test_landmark_seen_once_is_left_out_and_counted(log_short):
    log = log_short
    ids, counts = np.unique(log.obs_landmark, return_counts=True)
    once, never = ids[counts >= 3][0], ids[counts >= 3][1]
    first_of_once = np.flatnonzero(log.obs_landmark == once)[0]
    keep = ((log.obs_landmark != once) | (np.arange(len(log.obs_landmark)) == first_of_once)) & (
        log.obs_landmark != never)
    cut = log.replace(obs_step=log.obs_step[keep], obs_landmark=log.obs_landmark[keep],
                      obs_range=log.obs_range[keep], obs_bearing=log.obs_bearing[keep])
    for cls in (Smoother, ISAM2Smoother):
        est = validate_estimate(cls().run(cut, None))
        assert once not in est.landmark_ids and never not in est.landmark_ids
        assert est.info["landmarks_left_out"] == [int(once)]
        assert est.info["n_landmarks_left_out"] == 1
        assert est.info["n_landmarks_never_seen"] == 12 - len(ids) + 1
        # one range-bearing sighting carries no pose information: poses as with min_sightings=1
        keep_all = cls(min_sightings=1).run(cut, None)
        assert once in keep_all.landmark_ids
        # (exactly for the batch smoother; iSAM2's partial relinearisation makes it approximate)
        sd = np.sqrt(np.diagonal(est.pose_cov[1:], axis1=1, axis2=2))
        tol = 1e-6 if cls is Smoother else 0.02
        assert np.all(np.abs(keep_all.pose_mean[1:] - est.pose_mean[1:]) < tol * np.maximum(sd, 1.0))


# -------------------------------------------------------------------------------------- iSAM2


def test_isam2_reports_filtered_poses(log_small):
    full = log_small.head(1200)
    part = log_small.head(600)
    a = ISAM2Smoother().run(full, None)
    b = ISAM2Smoother().run(part, None)
    k = len(b.epochs)
    np.testing.assert_array_equal(a.epochs[:k], b.epochs)
    np.testing.assert_allclose(a.pose_mean[:k], b.pose_mean, atol=1e-9)  # no future data used
    np.testing.assert_allclose(a.pose_cov[:k], b.pose_cov, atol=1e-12)
    s = Smoother().run(full, None)
    assert np.max(np.abs(s.pose_mean[:k] - a.pose_mean[:k])) > 1e-3  # the smoother does use it
    # at the last epoch filtering and smoothing agree
    d = s.pose_mean[-1] - a.pose_mean[-1]
    d[2] = wrap_angle(d[2])
    assert d @ np.linalg.solve(s.pose_cov[-1], d) < 0.05


@pytest.mark.parametrize("cls, field, bad", [
    (Smoother, "prior_sigma", 0.0), (Smoother, "min_sightings", 0), (Smoother, "max_iterations", 0),
    (ISAM2Smoother, "relinearize_skip", 0), (ISAM2Smoother, "odometry_max_condition", 0.5),
])
def test_bad_config_is_refused(cls, field, bad):
    with pytest.raises(ConfigError, match=field):
        cls(**{field: bad})


@pytest.mark.parametrize("cls", [Smoother, ISAM2Smoother])
def test_unicycle_log_runs_unchanged(log_unicycle, cls):
    log = log_unicycle
    est = validate_estimate(cls().run(log, None))
    assert est.info["motion_model"] == "unicycle"
    e = pose_errors(log, est)
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 1e-3 and np.max(np.abs(e[:, 2])) < 1e-4


@pytest.mark.parametrize("kw", [dict(optimizer="lm"), dict(optimizer="lm", diagonal_damping=False)])
def test_optimizer_variants_reach_the_same_minimum(log_short, kw):
    a = Smoother().run(log_short, None)
    b = Smoother(**kw).run(log_short, None)
    assert b.info["final_error"] == pytest.approx(a.info["final_error"], rel=1e-6)
    np.testing.assert_allclose(b.pose_mean, a.pose_mean, atol=1e-5)
    assert 0.5 < a.info["chi2_per_dof"] < 1.5 and a.info["converged"]
