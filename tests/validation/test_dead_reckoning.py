"""The dead-reckoning baseline: exact without noise, consistent (ANEES ~ 3) under nominal noise."""

from __future__ import annotations

import numpy as np
import pytest

from datasets import get_regime, simulate
from validation.judge.consistency import consistency
from validation.metrics import compute_metrics, pose_nees
from validation.runner import run_estimator


def test_noise_free_log_is_followed_exactly(log_small_noise_free):
    log = log_small_noise_free.replace(controls=log_small_noise_free.true_controls)
    est = run_estimator("deadreckoning", {}, log, np.random.default_rng(0), seed=0)
    np.testing.assert_allclose(est.pose_mean, log.true_poses[log.epochs], atol=1e-9)
    assert est.landmark_ids.size == 0 and np.all(est.ess == 1.0)
    np.testing.assert_array_equal(est.pose_cov[0], 0.0)  # the known start
    assert np.all(np.diff(est.pose_cov[:, 2, 2]) >= 0.0)  # the heading variance only grows


def test_deterministic_and_q_scale(log_small):
    a = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    b = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(1), seed=1)
    np.testing.assert_array_equal(a.pose_mean, b.pose_mean)
    c = run_estimator("deadreckoning", {"q_scale": 4.0}, log_small, np.random.default_rng(0), seed=0)
    np.testing.assert_allclose(c.pose_cov, 4.0 * a.pose_cov, rtol=1e-9, atol=1e-15)
    with pytest.raises(Exception, match="q_scale"):
        run_estimator("deadreckoning", {"q_scale": -1.0}, log_small, np.random.default_rng(0))


def test_consistent_under_nominal_noise(tools):
    """Over 20 independent logs the average pose NEES stays near 3 (the propagated covariance is right)."""
    nees = []
    for s in range(20):
        log = simulate(tools.small_course(), get_regime("nominal"), 1,
                       np.random.default_rng(np.random.SeedSequence(5, spawn_key=(s,))))
        est = run_estimator("deadreckoning", {}, log, np.random.default_rng(0))
        nees.append(pose_nees(log, est))
        assert compute_metrics(log, est).scalars["ate_raw"] > 0.0
    c = consistency(np.array(nees), dof=3)
    assert c.share_inside > 0.9
    assert 2.5 < c.mean_anees < 3.5
