"""Claim 6 (unknown association: FastSLAM's per-particle association against the EKF's single
hypothesis) on synthetic run tables: holds, does not hold, not tested."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from validation.judge import claims as C


def _runs(fs_excess, ekf_excess, fs_err, ekf_err, regime="cluttered", n=10, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(n):
        smooth = 1.0 + 0.1 * rng.random()
        for est, label, params, m, ate, err in (
                ("smoother", "smoother", {}, None, smooth, np.nan),
                ("fastslam2", "fastslam2-ml-100", {"association": "ml", "n_particles": 100}, 100,
                 smooth + fs_excess + 0.05 * rng.random(), fs_err + 0.01 * rng.random()),
                ("ekf", "ekf-nn", {"association": "nn"}, None, smooth + ekf_excess + 0.05 * rng.random(),
                 ekf_err + 0.01 * rng.random()),
                ("ekf", "ekf-jcbb", {"association": "jcbb"}, None, smooth + ekf_excess + 0.5 + rng.random(),
                 ekf_err + 0.01 * rng.random()),
                ("ekf", "ekf", {}, None, smooth + 0.1, np.nan)):
            rows.append({"trial": t, "regime": regime, "estimator": est, "label": label,
                         "params": json.dumps(params), "n_particles": m, "ate_raw": ate,
                         "association_error_rate": err, "status": "ok", "diverged": False,
                         "motion_scale": 1.0, "sensor_scale": 1.0, "inflation": 1.0})
    return pd.DataFrame(rows)


def _claim6(runs):
    return [r for r in C.evaluate(runs, None, seed=3) if r.id == "6"]


def test_claim6_holds_when_the_ekf_degrades_more():
    (r,) = _claim6(_runs(fs_excess=0.2, ekf_excess=2.0, fs_err=0.01, ekf_err=0.08))
    assert r.verdict == C.HOLDS
    assert r.ci[0] > 0 and "ekf-nn" in r.statistic and "fastslam2-ml-100" in r.statistic


def test_claim6_does_not_hold_when_fastslam_degrades_more():
    (r,) = _claim6(_runs(fs_excess=2.0, ekf_excess=0.2, fs_err=0.08, ekf_err=0.01))
    assert r.verdict == C.FAILS


def test_claim6_not_tested_without_unknown_association():
    runs = _runs(0.2, 2.0, 0.01, 0.08)
    runs["association_error_rate"] = np.nan
    (r,) = _claim6(runs)
    assert r.verdict == C.NOT_TESTED
