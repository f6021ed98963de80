"""Seeded statistical checks of the baselines: average pose NEES over N Monte Carlo runs against the
two-sided 95 % chi-square band chi2.ppf([0.025, 0.975], 3 N) / N at each epoch, median ATE, and a
negative control (an EKF told the sensor is 10x more precise than it is).

Default run: 30 seeds, the first minute (2400 steps) of two loops of the small test course. Slow
(nightly): 50 seeds, one full loop of the default course, with iSAM2 too.
"""

import numpy as np
import pytest
from scipy.stats import chi2

from baselines import EKFSLAM, ISAM2Smoother, Smoother
from datasets import default_course, get_regime, simulate, wrap_angle

ROOT_SEED = 20261213


def pose_nees(log, est):
    """Per-epoch pose NEES, epoch 0 (the known start, covariance ~0) left out."""
    e = est.pose_mean[1:] - log.true_poses[est.epochs[1:]]
    e[:, 2] = wrap_angle(e[:, 2])
    return np.einsum("ki,ki->k", e, np.linalg.solve(est.pose_cov[1:], e[..., None])[..., 0])


def ate(log, est):
    e = est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def monte_carlo(course, loops, n_steps, n_seeds, estimators):
    nees = {name: [] for name in estimators}
    ates = {name: [] for name in estimators}
    for i in range(n_seeds):
        rng = np.random.default_rng(np.random.SeedSequence(ROOT_SEED, spawn_key=(i,)))
        log = simulate(course, get_regime("nominal"), loops=loops, rng=rng, seed={"root": ROOT_SEED, "spawn_key": [i]})
        if n_steps is not None:
            log = log.head(n_steps)
        for name, est in estimators.items():
            out = est.run(log, None)
            nees[name].append(pose_nees(log, out))
            ates[name].append(ate(log, out))
    band = chi2.ppf([0.025, 0.975], 3 * n_seeds) / n_seeds
    summary = {}
    for name in estimators:
        anees = np.mean(nees[name], axis=0)
        summary[name] = {
            "anees": anees,
            "anees_mean": float(anees.mean()),
            "share_in_band": float(np.mean((anees >= band[0]) & (anees <= band[1]))),
            "median_ate": float(np.median(ates[name])),
        }
    return band, summary


def report(band, summary):
    lines = [f"95% band [{band[0]:.3f}, {band[1]:.3f}]"]
    for name, s in summary.items():
        lines.append(f"{name}: mean ANEES {s['anees_mean']:.3f}, share of epochs in band {s['share_in_band']:.3f}, "
                     f"median ATE {s['median_ate']:.4f} m")
    print("\n".join(lines))


@pytest.fixture(scope="module")
def first_minute(course_small):
    """30 seeds x the first minute of driving (2400 steps x 0.025 s) on the small course."""
    band, summary = monte_carlo(course_small, loops=2, n_steps=2400, n_seeds=30, estimators={
        "ekf": EKFSLAM(),
        "smoother": Smoother(),
        "ekf_sensor_told_10x_precise": EKFSLAM(sensor_noise_scale=0.1),
    })
    report(band, summary)
    return band, summary


def test_smoother_average_nees_in_band_on_most_epochs(first_minute):
    band, s = first_minute
    assert s["smoother"]["share_in_band"] >= 0.8, s["smoother"]["share_in_band"]


def test_ekf_average_nees_in_band_for_the_first_minute(first_minute):
    band, s = first_minute
    assert s["ekf"]["share_in_band"] >= 0.8, s["ekf"]["share_in_band"]


def test_smoother_median_ate_below_ekf(first_minute):
    _, s = first_minute
    assert s["smoother"]["median_ate"] < s["ekf"]["median_ate"]


def test_negative_control_overconfident_sensor_fails_the_band(first_minute):
    band, s = first_minute
    bad = s["ekf_sensor_told_10x_precise"]
    assert bad["share_in_band"] < 0.1
    assert bad["anees_mean"] > 3 * band[1]


@pytest.mark.slow
def test_full_loop_default_course_50_seeds():
    band, s = monte_carlo(default_course(), loops=1, n_steps=None, n_seeds=50, estimators={
        "ekf": EKFSLAM(),
        "smoother": Smoother(),
        "isam2": ISAM2Smoother(),
    })
    report(band, s)
    assert s["smoother"]["share_in_band"] >= 0.8
    assert s["smoother"]["median_ate"] < s["isam2"]["median_ate"]
    assert s["smoother"]["median_ate"] < s["ekf"]["median_ate"]
    first_minute_epochs = 2400 // 8
    ekf_first = s["ekf"]["anees"][:first_minute_epochs]
    assert np.mean((ekf_first >= band[0]) & (ekf_first <= band[1])) >= 0.8
