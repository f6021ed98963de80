"""Metrics: answers worked out by hand, SE(2) alignment invariance, agreement with evo, purity."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from datasets import Estimate, wrap_angle
from datasets.errors import EstimateFormatError
from datasets.se2 import align_se2, apply_se2, rotation
from validation import metrics as M
from validation.present.export import export_tum
from validation.runner import run_estimator
from validation.stats import chi2_band


def make_estimate(log, pose_mean, pose_cov=None, ids=None, lm_mean=None, lm_cov=None, nis=None):
    K = len(log.epochs)
    pose_mean = np.asarray(pose_mean, dtype=float)
    if pose_cov is None:
        pose_cov = np.tile(np.eye(3), (K, 1, 1))
    ids = np.zeros(0, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    L = len(ids)
    lm_mean = np.zeros((0, 2)) if lm_mean is None else np.asarray(lm_mean, dtype=float)
    lm_cov = np.tile(np.eye(2), (L, 1, 1)) if lm_cov is None else np.asarray(lm_cov, dtype=float)
    extra = {} if nis is None else {"nis_step": np.zeros(len(nis), dtype=np.int64), "nis_value": np.asarray(nis)}
    return Estimate("test", {}, log.sha256, log.epochs.copy(), pose_mean, np.asarray(pose_cov, dtype=float), ids,
                    lm_mean, lm_cov, np.ones(K), **extra)


@pytest.fixture(scope="module")
def tiny(log_small):
    """The first 16 steps of the small log: epochs 0, 8, 16."""
    return log_small.head(16)


def truth(log):
    return log.true_poses[log.epochs].copy()


def test_hand_worked_position_errors_ate_and_final(tiny):
    assert list(tiny.epochs) == [0, 8, 16]
    pm = truth(tiny)
    pm[1, :2] += [3.0, 0.0]  # error 3
    pm[2, :2] += [0.0, -4.0]  # error 4
    est = make_estimate(tiny, pm)
    np.testing.assert_allclose(M.position_errors(tiny, est), [0.0, 3.0, 4.0], atol=1e-12)
    s = M.compute_metrics(tiny, est).scalars
    assert s["ate_raw"] == pytest.approx(math.sqrt(25.0 / 3.0), abs=1e-12)
    assert s["final_position_error"] == pytest.approx(4.0, abs=1e-12)
    assert s["max_position_error"] == pytest.approx(4.0, abs=1e-12)
    assert s["final_heading_error"] == pytest.approx(0.0, abs=1e-12)
    assert not s["diverged"]
    assert s["n_epochs"] == 3


def test_constant_offset_is_removed_by_alignment(tiny):
    pm = truth(tiny)
    pm[:, :2] += [3.0, 4.0]
    s = M.compute_metrics(tiny, make_estimate(tiny, pm)).scalars
    assert s["ate_raw"] == pytest.approx(5.0, abs=1e-12)
    assert s["ate_aligned"] == pytest.approx(0.0, abs=1e-9)


def test_hand_worked_pose_nees_with_heading_wrap(tiny):
    pm = truth(tiny)
    cov = np.tile(np.diag([4.0, 1.0, 0.04]), (3, 1, 1))
    pm[1, 0] += 1.0  # e = (1, 0, 0): NEES = 1/4
    pm[2, 2] = wrap_angle(pm[2, 2] + 0.2 + 2 * np.pi)  # heading error 0.2 across the wrap: NEES = 0.04/0.04 = 1
    est = make_estimate(tiny, pm, cov)
    np.testing.assert_allclose(M.pose_nees(tiny, est), [0.0, 0.25, 1.0], atol=1e-9)
    assert M.pose_errors(tiny, est)[2, 2] == pytest.approx(0.2, abs=1e-12)
    # a correlated covariance: e = (1, 1, 0), P_xy = [[2, 1], [1, 2]] -> e^T P^-1 e = 2/3
    pm2 = truth(tiny)
    pm2[1, :2] += 1.0
    cov2 = np.tile(np.diag([1.0, 1.0, 1.0]), (3, 1, 1))
    cov2[1, :2, :2] = [[2.0, 1.0], [1.0, 2.0]]
    assert M.pose_nees(tiny, make_estimate(tiny, pm2, cov2))[1] == pytest.approx(2.0 / 3.0, abs=1e-12)


def test_heading_error_across_pi(tiny):
    pm = truth(tiny)
    tp = tiny.true_poses.copy()
    # a pose whose true heading is just below pi and an estimate just above -pi: error +0.2, not -2pi+0.2
    err = wrap_angle(np.pi - 0.1 + 0.2) - (np.pi - 0.1)
    assert wrap_angle(err) == pytest.approx(0.2, abs=1e-12)
    pm[-1, 2] = wrap_angle(tp[16, 2] - 0.3)
    s = M.compute_metrics(tiny, make_estimate(tiny, pm)).scalars
    assert s["final_heading_error"] == pytest.approx(0.3, abs=1e-12)


def test_singular_covariance_gives_undefined_nees(tiny):
    pm = truth(tiny)
    cov = np.tile(np.eye(3), (3, 1, 1))
    cov[0] = 0.0  # the known start
    est = make_estimate(tiny, pm, cov)
    n = M.pose_nees(tiny, est)
    assert np.isnan(n[0]) and np.all(np.isfinite(n[1:]))
    s = M.compute_metrics(tiny, est).scalars
    assert s["n_nees_undefined"] == 1 and s["n_nees_inf"] == 0
    assert s["mean_pose_nees"] == pytest.approx(0.0, abs=1e-12)


def test_claimed_certainty_with_an_error_is_infinitely_overconfident(tiny):
    """A zero covariance (one particle, a collapsed cloud) with a non-zero error: NEES = inf, above the band."""
    pm = truth(tiny)
    pm[1:, 0] += 0.5
    cov = np.zeros((3, 3, 3))
    cov[2] = np.diag([1.0, 1.0, 1.0])
    est = make_estimate(tiny, pm, cov)
    n = M.pose_nees(tiny, est)
    assert np.isnan(n[0]) and n[1] == np.inf and n[2] == pytest.approx(0.25)
    s = M.compute_metrics(tiny, est).scalars
    assert (s["n_nees_undefined"], s["n_nees_inf"]) == (1, 1)
    assert s["mean_pose_nees"] == np.inf and s["median_pose_nees"] == np.inf
    assert s["nees_share_above"] == pytest.approx(0.5) and s["nees_share_in_band"] == pytest.approx(0.5)
    lm_est = make_estimate(tiny, truth(tiny), ids=tiny.landmark_ids[:1], lm_mean=tiny.landmarks[:1] + 0.1,
                           lm_cov=np.zeros((1, 2, 2)))
    assert M.landmark_nees(tiny, lm_est)[0] == np.inf


def test_hand_worked_map_rmse_and_landmark_nees(tiny):
    ids = tiny.landmark_ids[:2]
    true_lm = tiny.landmarks[:2]
    lm = true_lm + np.array([[0.3, 0.4], [0.0, 1.2]])  # errors 0.5 and 1.2
    lm_cov = np.array([np.diag([0.25, 0.25]), np.diag([1.0, 0.36])])
    est = make_estimate(tiny, truth(tiny), ids=ids[::-1], lm_mean=lm[::-1], lm_cov=lm_cov[::-1])
    s = M.compute_metrics(tiny, est).scalars
    assert s["map_rmse_raw"] == pytest.approx(math.sqrt((0.25 + 1.44) / 2), abs=1e-12)
    assert s["map_rmse_aligned"] == pytest.approx(s["map_rmse_raw"], abs=1e-9)  # exact trajectory: identity
    # landmark NEES: 0.09/0.25 + 0.16/0.25 = 1.0 ; 1.44/0.36 = 4.0
    np.testing.assert_allclose(sorted(M.landmark_nees(tiny, est)), [1.0, 4.0], atol=1e-12)
    assert s["mean_landmark_nees"] == pytest.approx(2.5, abs=1e-12)
    assert s["n_landmarks_est"] == 2


def test_hand_worked_alignment_rotation(tiny):
    """Estimate = truth rotated by 30 deg about the origin and shifted: alignment finds -30 deg, ATE 0."""
    q = truth(tiny)[:, :2]
    th = math.radians(30.0)
    p = apply_se2(th, np.array([1.0, -2.0]), q)
    theta, t = align_se2(p, q)
    assert theta == pytest.approx(-th, abs=1e-12)
    np.testing.assert_allclose(apply_se2(theta, t, p), q, atol=1e-9)
    pm = truth(tiny)
    pm[:, :2] = p
    s = M.compute_metrics(tiny, make_estimate(tiny, pm)).scalars
    assert s["ate_aligned"] == pytest.approx(0.0, abs=1e-9)
    assert s["align_theta"] == pytest.approx(-th, abs=1e-12)
    assert s["ate_raw"] > 1.0


def test_mean_nis_and_missing_nis(tiny):
    est = make_estimate(tiny, truth(tiny), nis=[1.0, 3.0, np.nan])
    s = M.compute_metrics(tiny, est).scalars
    assert s["mean_nis"] == pytest.approx(2.0) and s["n_nis"] == 2
    assert np.isnan(M.compute_metrics(tiny, make_estimate(tiny, truth(tiny))).scalars["mean_nis"])


def test_divergence_rule(tiny):
    pm = truth(tiny)
    pm[1, 0] += 10.5
    assert M.compute_metrics(tiny, make_estimate(tiny, pm), divergence_threshold=10.0).scalars["diverged"]
    assert not M.compute_metrics(tiny, make_estimate(tiny, pm), divergence_threshold=11.0).scalars["diverged"]
    pm = truth(tiny)
    cov = np.tile(np.eye(3), (3, 1, 1))
    cov[2, 0, 0] = np.nan
    assert M.compute_metrics(tiny, make_estimate(tiny, pm, cov)).scalars["diverged"]
    pm[1, 1] = np.inf
    assert M.compute_metrics(tiny, make_estimate(tiny, pm)).scalars["diverged"]


def test_band_shares_single_run(tiny):
    pm = truth(tiny)
    cov = np.tile(np.eye(3), (3, 1, 1))
    pm[1, 0] += 5.0  # NEES 25: above chi2(3) 97.5 % = 9.35
    pm[2, 0] += 1.0  # NEES 1: inside [0.216, 9.35]; epoch 0 NEES 0: below
    s = M.compute_metrics(tiny, make_estimate(tiny, pm, cov)).scalars
    assert (s["nees_share_below"], s["nees_share_in_band"], s["nees_share_above"]) == pytest.approx((1 / 3,) * 3)
    lo, hi = chi2_band(1, 3, 0.05)
    assert (lo, hi) == pytest.approx((0.2158, 9.3484), abs=1e-4)


def test_refuses_estimate_of_another_log(tiny, log_small):
    est = make_estimate(tiny, truth(tiny)).replace(log_sha256=log_small.sha256)
    with pytest.raises(EstimateFormatError, match="log_sha256"):
        M.compute_metrics(tiny, est)
    bad = make_estimate(tiny, truth(tiny), ids=[99999], lm_mean=[[0.0, 0.0]])
    with pytest.raises(EstimateFormatError, match="landmark_ids"):
        M.compute_metrics(tiny, bad)


def random_se2_estimate(est, rng):
    th = rng.uniform(-np.pi, np.pi)
    t = rng.normal(0, 50, 2)
    R = rotation(th)
    pm = est.pose_mean.copy()
    pm[:, :2] = apply_se2(th, t, pm[:, :2])
    pm[:, 2] = wrap_angle(pm[:, 2] + th)
    J = np.eye(3)
    J[:2, :2] = R
    return est.replace(pose_mean=pm, pose_cov=J @ est.pose_cov @ J.T,
                       landmark_mean=apply_se2(th, t, est.landmark_mean),
                       landmark_cov=R @ est.landmark_cov @ R.T)


def test_alignment_invariance(log_small):
    """A random SE(2) transform of the estimate leaves aligned ATE and aligned map RMSE unchanged and
    changes the raw ones."""
    rng = np.random.default_rng(5)
    K = len(log_small.epochs)
    pm = truth(log_small) + np.column_stack([rng.normal(0, 0.5, (K, 2)), rng.normal(0, 0.02, K)])
    ids = log_small.landmark_ids
    lm = log_small.landmarks + rng.normal(0, 0.4, (len(ids), 2))
    est = make_estimate(log_small, pm, ids=ids, lm_mean=lm)
    base = M.compute_metrics(log_small, est).scalars
    for _ in range(5):
        moved = M.compute_metrics(log_small, random_se2_estimate(est, rng)).scalars
        assert moved["ate_aligned"] == pytest.approx(base["ate_aligned"], rel=1e-9, abs=1e-12)
        assert moved["map_rmse_aligned"] == pytest.approx(base["map_rmse_aligned"], rel=1e-9, abs=1e-12)
        assert moved["ate_raw"] > base["ate_raw"] + 1.0
        assert moved["map_rmse_raw"] > base["map_rmse_raw"] + 1.0


def test_metrics_do_not_mutate_inputs(log_small):
    est = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    before_log = {k: v.copy() for k, v in log_small.arrays().items() if k != "header"}
    before_est = {k: np.copy(v) for k, v in est.arrays().items() if k != "header"}
    header = json.dumps(log_small.header, sort_keys=True)
    M.compute_metrics(log_small, est)
    M.cli_metrics(log_small, est)
    for k, v in before_log.items():
        np.testing.assert_array_equal(getattr(log_small, k), v)
    for k, v in before_est.items():
        np.testing.assert_array_equal(getattr(est, k), v)
    assert json.dumps(log_small.header, sort_keys=True) == header


def test_ate_matches_evo_ape(tmp_path, log_small):
    """Our ATE (raw and SE(2)-aligned) equals evo's APE translation RMSE on the exported TUM files."""
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.tools import file_interface

    est = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    ours = M.compute_metrics(log_small, est).scalars
    assert ours["ate_raw"] > 0.5  # a realistic, non-trivial trajectory error
    true_path, est_path = export_tum(log_small, est, tmp_path)

    def evo_ate(align):
        ref = file_interface.read_tum_trajectory_file(str(true_path))
        traj = file_interface.read_tum_trajectory_file(str(est_path))
        ref, traj = sync.associate_trajectories(ref, traj)
        assert traj.num_poses == len(est.epochs)
        if align:
            traj.align(ref, correct_scale=False)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((ref, traj))
        return ape.get_statistic(evo_metrics.StatisticsType.rmse)

    assert evo_ate(False) == pytest.approx(ours["ate_raw"], abs=1e-6)
    assert evo_ate(True) == pytest.approx(ours["ate_aligned"], abs=1e-6)


def test_tum_export_format(tmp_path, tiny):
    pm = truth(tiny)
    pm[:, 2] = [0.0, np.pi / 2, -np.pi]
    est = make_estimate(tiny, pm)
    _, est_path = export_tum(tiny, est, tmp_path)
    rows = np.loadtxt(est_path)
    assert rows.shape == (3, 8)
    np.testing.assert_allclose(rows[:, 0], tiny.epochs * tiny.dt)
    np.testing.assert_array_equal(rows[:, 1:3], pm[:, :2])  # 17 significant digits: exact
    np.testing.assert_allclose(rows[:, 3:6], 0.0)
    np.testing.assert_allclose(rows[1, 6:], [np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(np.abs(rows[2, 6:]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 4:8], axis=1), 1.0)
