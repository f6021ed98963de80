"""Claim 6 (unknown association: FastSLAM's per-particle association against the EKF's single
hypothesis) on synthetic run tables: holds, does not hold, not tested."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from validation.judge import claims as C
from validation.judge.claims.claim6 import tied_differences
from validation.stats import median_interval


def _runs(fs_excess, ekf_excess, fs_err, ekf_err, regime="cluttered", n=10, seed=0, jcbb_excess=None, both_inf=()):
    """Smoother, FS2-ml, EKF-nn, EKF-jcbb (by default 0.5-1.5 m worse than nn; ``jcbb_excess`` sets it) and
    a known-association EKF on ``n`` logs; on the logs ``both_inf`` FastSLAM and the EKFs have no
    defined error."""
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
                ("ekf", "ekf-jcbb", {"association": "jcbb"}, None,
                 smooth + (ekf_excess + 0.5 + rng.random() if jcbb_excess is None else jcbb_excess),
                 ekf_err + 0.01 * rng.random()),
                ("ekf", "ekf", {}, None, smooth + 0.1, np.nan)):
            if t in both_inf and est in ("fastslam2", "ekf") and label != "ekf":
                ate = np.nan  # both diverged to an undefined error on this log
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


def test_tied_differences_inf_against_inf_is_a_tie():
    d = tied_differences([1.0, np.inf, np.nan, np.inf, 2.0], [0.5, np.inf, np.inf, 1.0, np.nan])
    assert list(d) == [0.5, 0.0, 0.0, np.inf, -np.inf]


def test_claim6_exact_interval_with_ties_known_answer():
    """Ten logs, two on which both have no defined error (a tie, 0): the statistic is the median of the
    paired differences with its sign-test interval at 97.5 % (Bonferroni over the two EKF variants),
    [x_(2), x_(9)] of the ten differences; with the two ties it is not shown > 0 (the former bootstrap
    dropped the tied logs)."""
    runs = _runs(fs_excess=0.2, ekf_excess=2.0, fs_err=0.01, ekf_err=0.08, both_inf=(0, 1))
    (r,) = _claim6(runs)
    assert "97.5 %" in r.criterion and "ekf-nn" in r.criterion and "ekf-jcbb" in r.criterion
    sm = runs[runs.label == "smoother"].set_index("trial")["ate_raw"]
    ex = {lab: runs[runs.label == lab].set_index("trial")["ate_raw"] - sm for lab in ("ekf-nn", "fastslam2-ml-100")}
    d = tied_differences(ex["ekf-nn"].to_numpy(), ex["fastslam2-ml-100"].to_numpy())
    ref = median_interval(d, 1 - 0.05 / 2)
    assert "ekf-nn" in r.statistic and (r.estimate, r.ci[0], r.ci[1]) == pytest.approx((ref.estimate, ref.lo, ref.hi))
    assert ref.lo == 0.0 and r.verdict == C.INCONCLUSIVE


def test_claim6_judges_every_ekf_variant_not_the_best_looking():
    # FastSLAM clearly better than the nn EKF, clearly worse than the jcbb one: the claim does not hold
    (r,) = _claim6(_runs(fs_excess=0.2, ekf_excess=2.0, fs_err=0.01, ekf_err=0.08, jcbb_excess=0.0))
    assert r.verdict == C.FAILS and "ekf-jcbb" in r.statistic

