"""Consistency over N runs: the chi-square band, a linear-Gaussian positive case, negative controls."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from datasets import Estimate, wrap_angle
from validation import metrics as M
from validation.judge.consistency import chi2_band, consistency


def test_chi2_band_values():
    lo, hi = chi2_band(1, 3, 0.05)
    assert (lo, hi) == pytest.approx((0.2158, 9.3484), abs=1e-4)
    lo, hi = chi2_band(50, 2, 0.05)  # N dof = 100: chi2.ppf([.025, .975], 100) / 50
    assert (lo, hi) == pytest.approx((74.222 / 50, 129.561 / 50), abs=1e-3)
    lo, hi = chi2_band(np.array([1, 50]), 3)
    assert lo.shape == (2,) and lo[0] < lo[1] < 3 < hi[1] < hi[0]


def random_covs(rng, n, d):
    A = rng.normal(size=(n, d, d))
    return A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d)


def estimates_from_covariances(log, rng, n_runs, cov_factor):
    """Runs whose errors are drawn from P (the truth about their own error), reporting cov_factor x P."""
    K = len(log.epochs)
    truth = log.true_poses[log.epochs]
    P = random_covs(rng, K, 3) * np.array([1.0, 1.0, 0.01])[:, None] * np.array([1.0, 1.0, 0.01])[None, :]
    L = np.linalg.cholesky(P)
    out = []
    for _ in range(n_runs):
        e = np.einsum("kij,kj->ki", L, rng.standard_normal((K, 3)))
        pm = truth + e
        pm[:, 2] = wrap_angle(pm[:, 2])
        out.append(Estimate("lg", {}, log.sha256, log.epochs.copy(), pm, cov_factor * P, np.zeros(0, np.int64),
                            np.zeros((0, 2)), np.zeros((0, 2, 2)), np.ones(K)))
    return out


def test_linear_gaussian_runs_stay_inside_at_the_nominal_rate(log_small):
    """Errors sampled from the stated covariance: the share of epochs inside the 95 % band is 0.95 within
    a binomial tolerance (4 standard errors), and the misses split evenly below and above."""
    rng = np.random.default_rng(2026)
    runs = estimates_from_covariances(log_small, rng, n_runs=20, cov_factor=1.0)
    nees = np.array([M.pose_nees(log_small, e) for e in runs])
    c = consistency(nees, dof=3, alpha=0.05)
    K = nees.shape[1]
    se = np.sqrt(0.95 * 0.05 / K)
    assert K > 200
    assert abs(c.share_inside - 0.95) < 4 * se
    se_tail = np.sqrt(0.025 * 0.975 / K)
    assert abs(c.share_below - 0.025) < 4 * se_tail + 1 / K
    assert abs(c.share_above - 0.025) < 4 * se_tail + 1 / K
    assert c.mean_anees == pytest.approx(3.0, abs=4 * np.sqrt(2 * 3 / (20 * K)))


def test_overconfident_covariance_falls_outside(log_small):
    """Negative control: the same runs reporting 0.1 x their covariance are far above the band."""
    rng = np.random.default_rng(2026)
    runs = estimates_from_covariances(log_small, rng, n_runs=20, cov_factor=0.1)
    nees = np.array([M.pose_nees(log_small, e) for e in runs])
    c = consistency(nees, dof=3)
    assert c.share_above > 0.99 and c.share_inside < 0.01
    assert c.mean_anees == pytest.approx(30.0, rel=0.05)


def test_overcautious_covariance_falls_below(log_small):
    rng = np.random.default_rng(7)
    runs = estimates_from_covariances(log_small, rng, n_runs=20, cov_factor=10.0)
    nees = np.array([M.pose_nees(log_small, e) for e in runs])
    c = consistency(nees, dof=3)
    assert c.share_below > 0.99


def test_undefined_epochs_are_left_out():
    rng = np.random.default_rng(1)
    x = stats.chi2.rvs(2, size=(10, 400), random_state=rng)
    x[:, 0] = np.nan  # no run defined at epoch 0
    x[:5, 1] = np.nan  # half the runs at epoch 1
    c = consistency(x, dof=2)
    assert np.isnan(c.anees[0]) and c.n_runs[0] == 0 and c.n_runs[1] == 5
    assert c.anees[1] == pytest.approx(np.mean(x[5:, 1]))
    lo5, _ = chi2_band(5, 2)
    assert c.lower[1] == pytest.approx(lo5)
    assert c.share_inside + c.share_below + c.share_above == pytest.approx(1.0)


def test_single_run_and_landmark_dof(log_small):
    x = stats.chi2.rvs(2, size=2000, random_state=np.random.default_rng(3))
    c = consistency(x, dof=2)  # a 1-D array is one run
    assert abs(c.share_inside - 0.95) < 4 * np.sqrt(0.95 * 0.05 / 2000)


def test_infinite_nees_counts_above_the_band():
    x = np.full((4, 3), 3.0)
    x[0, 1] = np.inf  # one run claims certainty at epoch 1 while wrong
    x[:, 2] = np.nan
    c = consistency(x, dof=3)
    assert c.anees[1] == np.inf and c.n_runs[1] == 4 and np.isnan(c.anees[2])
    assert (c.share_inside, c.share_above, c.share_below) == pytest.approx((0.5, 0.5, 0.0))
