"""The verdicts: paired statistics by hand, the smoother-relative criteria, threshold curves,
collapse-robust NEES shares, and the swapped-labels test for the paired versions of claims 1 and 2."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from bench_synthetic import synthetic_tables
from scipy import stats
from sweeps import swap_fs

from validation.judge.claims import FAILS, HOLDS, THRESHOLD_DEPENDENT, evaluate, robust_verdict
from validation.judge.consistency import epoch_shares
from validation.rundir.results import excess_error, prepare_runs, relative_diverged, trial_table, with_max_error
from validation.stats import (
    exceedance,
    log_ratios,
    mcnemar,
    median_log_ratio,
    threshold_grid,
)


def test_median_log_ratio_by_hand():
    a, b = np.array([2.0, 4.0, 1.0]), np.array([1.0, 1.0, 1.0])
    ci = median_log_ratio(a, b, np.random.default_rng(0), n_boot=200, method="bootstrap")
    assert ci.estimate == pytest.approx(np.log(2.0))
    assert np.log(1.0) <= ci.lo <= ci.estimate <= ci.hi <= np.log(4.0)
    # the default, exact sign-test interval: three logs cannot exclude anything at 95 %
    assert median_log_ratio(a, b).lo == -np.inf
    # ten logs with log ratios 1..10 (b's errors e times smaller than a's on the i-th log, i = 1..10):
    # median 5.5; P(Binomial(10, 1/2) <= 1) = 11/1024 <= 0.025 < P(<= 2), so the interval is [x_(2), x_(9)]
    b = np.exp(-np.arange(1.0, 11.0)) * 3.0
    ci = median_log_ratio(3.0 * np.ones(10), b)
    assert (ci.estimate, ci.lo, ci.hi) == pytest.approx((5.5, 2.0, 9.0))
    # an undefined error counts as the cap: diverged against finite is a large positive ratio
    assert log_ratios([np.nan], [1.0])[0] == pytest.approx(np.log(1e3))
    # the pairing matters: the same values unpaired would give a ratio of medians of 2, paired it is 1
    x = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    assert median_log_ratio(x, x, np.random.default_rng(1), n_boot=100).estimate == 0.0


def test_mcnemar_by_hand():
    a = np.array([1, 1, 1, 0, 1, 0, 0], bool)
    b = np.array([0, 0, 0, 0, 1, 0, 0], bool)
    m = mcnemar(a, b)
    assert (m.only_a, m.only_b, m.both, m.n) == (3, 0, 1, 7)
    assert m.p_value == pytest.approx(0.25)  # 2 * 0.5**3
    assert m.direction(0.05) == ""  # three discordant logs cannot decide at 5 %
    big = mcnemar(np.r_[np.ones(10, bool), np.zeros(2, bool)], np.r_[np.zeros(10, bool), np.ones(2, bool)])
    ref = stats.binomtest(10, 12, 0.5)
    assert big.p_value == pytest.approx(ref.pvalue)
    ci = ref.proportion_ci(method="exact")
    assert (big.share.lo, big.share.hi) == pytest.approx((ci.low, ci.high))
    assert big.direction(0.05) == "a"
    assert mcnemar(np.zeros(4, bool), np.zeros(4, bool)).p_value == 1.0


def test_planted_effect_found_and_planted_null_not_at_the_stated_rate():
    rng = np.random.default_rng(11)
    reps, n = 200, 20
    false, found = 0, 0
    for _ in range(reps):
        b = np.exp(rng.standard_normal(n))  # the log's difficulty, shared by both estimators
        null = b * np.exp(0.3 * rng.standard_normal(n))
        eff = b * np.exp(0.5 + 0.3 * rng.standard_normal(n))
        c0 = median_log_ratio(null, b, rng, n_boot=400)
        c1 = median_log_ratio(eff, b, rng, n_boot=400)
        false += not (c0.lo <= 0.0 <= c0.hi)
        found += c1.lo > 0.0
    # 95 % intervals: false positives at most 5 % + 3 binomial standard errors (200 reps), power > 90 %
    assert false / reps <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / reps)
    assert found / reps >= 0.9


def _small_table():
    rows = []
    for trial, (f, s, fmax, smax, div) in enumerate([(2.0, 1.0, 5.0, 1.0, False), (30.0, 1.0, 60.0, 2.0, True),
                                                     (1.0, 1.0, 3.0, 1.0, False), (np.nan, 2.0, np.nan, 4.0, True)]):
        for lab, est, ate, mx, d in (("fs", "fastslam2", f, fmax, div), ("sm", "smoother", s, smax, False)):
            rows.append({"regime": "nominal", "label": lab, "estimator": est, "trial": trial, "ate_raw": ate,
                         "max_position_error": mx, "diverged": d, "status": "ok" if np.isfinite(ate) else "failed",
                         "n_particles": 1 if est == "fastslam2" else None, "weighting": None,
                         "divergence_threshold": 25.0})
    return with_max_error(prepare_runs(pd.DataFrame(rows)), 25.0)


def test_excess_error_and_relative_divergence_by_hand():
    runs = _small_table()
    trials, a, b = excess_error(runs, "nominal", "fs", "sm")
    assert list(trials) == [0, 1, 2, 3]
    np.testing.assert_allclose(a[:3] / b[:3], [2.0, 30.0, 1.0])
    assert np.isinf(a[3])  # the failed run: undefined error counts as +inf
    _, flags = relative_diverged(runs, "nominal", "fs", "sm", 3.0)
    assert list(flags) == [True, True, False, True]  # 5 > 3x1, 60 > 3x2, 3 = 3x1 is not above, failed
    _, flags = relative_diverged(runs, "nominal", "fs", "sm", 10.0)
    assert list(flags) == [False, True, False, True]
    # "diverged at t" is max_error > t and equals the stored flag at the sweep's threshold
    t = trial_table(runs, "nominal", ["fs"], "max_error")["fs"].to_numpy()
    assert list(t > 25.0) == list(runs[runs.label == "fs"].sort_values("trial")["diverged"])


def test_threshold_curve_on_a_known_table():
    x = np.array([1.0, 2.0, 3.0, np.inf])
    np.testing.assert_allclose(exceedance(x, [0.0, 1.5, 2.5, 10.0]), [1.0, 0.75, 0.5, 0.25])
    g = threshold_grid(10.0)
    assert g[0] == pytest.approx(5.0) and g[-1] == pytest.approx(20.0) and g[len(g) // 2] == 10.0
    r = robust_verdict(lambda t: HOLDS if t >= 12.0 else FAILS, 10.0)
    assert r.verdict == THRESHOLD_DEPENDENT
    assert r.holds == (pytest.approx(g[g >= 12.0][0]), pytest.approx(20.0))
    assert robust_verdict(lambda t: HOLDS, 10.0).verdict == HOLDS


def test_claim3_threshold_dependent_when_the_errors_sit_inside_the_range():
    # 16 logs: with none diverged the exact upper bound is 1 - 0.025^(1/16) = 0.206 <= 0.25 (at 12 logs it
    # is 0.265, so claim 3 cannot hold on 12 logs)
    runs, series = synthetic_tables(np.random.default_rng(3), n_seeds=16, n_epochs=12, regimes=["nominal"])
    sel = (runs.label == "fastslam2-M1-marginal")
    mx = np.where(np.arange(sel.sum()) % 2 == 0, 7.0, 1.0)  # half the logs peak at 7 m: diverged below 7 m only
    runs.loc[sel, "max_position_error"] = mx
    runs.loc[sel, "diverged"] = False
    c = {c.id: c for c in evaluate(runs, series, seed=0, divergence_threshold=10.0)}["3"]
    assert c.criteria["absolute"] == THRESHOLD_DEPENDENT
    text = " ".join(c.details)
    g = threshold_grid(10.0)
    assert f"[{g[g >= 7.0][0]:.3g}, 20]" in text, text


def test_epoch_shares_survive_collapse():
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3)
    m = np.array([[1.0, 2.0, np.nan], [3.0, np.inf, 1.0], [1e8, 2.5, 0.01]])
    s = epoch_shares(m, 3, 0.05)
    np.testing.assert_allclose(s.median, [3.0, 2.5, np.median([1.0, 0.01])])
    np.testing.assert_allclose(s.above, [1 / 3, 1 / 3, 0.0])
    np.testing.assert_allclose(s.below, [0.0, 0.0, 0.5 if 0.01 < lo else 0.0])
    np.testing.assert_allclose(s.inside + s.below + s.above, 1.0)
    assert list(s.n_runs) == [3, 3, 2]
    assert (s.lower, s.upper) == pytest.approx((lo, hi))
    assert s.share_above == pytest.approx(2 / 8)


def test_swapped_labels_flip_the_paired_verdicts():
    runs, series = synthetic_tables(np.random.default_rng(7), n_seeds=12, n_epochs=12,
                                    regimes=["nominal", "very_high_motion", "motion_x2"])
    runs = runs[(runs.estimator != "fastslam2") | (runs.weighting == "marginal")]
    before = {c.id: c for c in evaluate(runs, series, seed=3)}
    swapped = swap_fs(runs, ["ate_raw", "max_position_error", "diverged"], ("marginal",))
    after = {c.id: c for c in evaluate(swapped, series, seed=3)}
    assert before["1"].verdict == HOLDS and after["1"].verdict == FAILS
    assert before["2"].verdict == HOLDS and after["2"].verdict == FAILS
    # claim 2's statistic is a slope of paired log ratios FS1/FS2: swapping negates it exactly
    assert after["2"].estimate == pytest.approx(-before["2"].estimate)
    assert before["2"].criteria["relative"] == HOLDS and after["2"].criteria["relative"] == FAILS


def test_claim2_ladder_leaves_out_regimes_where_fastslam_runs_only_with_ml():
    """The association regimes (FastSLAM with "ml" only, e.g. cluttered at motion x1) are not rungs of
    claim 2's motion ladder: adding one, whatever its errors, changes neither the conditions nor the
    slope; the same regime with known-association FastSLAM is a rung."""
    runs, series = synthetic_tables(np.random.default_rng(7), n_seeds=12, n_epochs=12,
                                    regimes=["nominal", "very_high_motion", "motion_x2"])
    runs = runs[(runs.estimator != "fastslam2") | (runs.weighting == "marginal")]
    base = {c.id: c for c in evaluate(runs, series, seed=3)}["2"]
    extra = runs[runs.regime == "nominal"].copy()
    extra["regime"] = "cluttered"
    extra["trial"] = extra["trial"] + 10_000
    fs = extra.estimator.isin(["fastslam1", "fastslam2"])
    # FS1 far worse than FS2 there: as a rung at motion x1 it would pull the slope down
    extra.loc[extra.estimator == "fastslam1", "ate_raw"] *= 50.0
    ml = extra.copy()
    ml.loc[fs, "label"] = ml.loc[fs, "label"].str.replace("fastslam1-", "fastslam1-ml-").str.replace(
        "fastslam2-", "fastslam2-ml-")
    ml.loc[fs, "params"] = ml.loc[fs, "params"].map(lambda p: p[:-1] + ', "association": "ml"}')
    with_ml = {c.id: c for c in evaluate(pd.concat([runs, ml], ignore_index=True), series, seed=3)}["2"]
    assert "cluttered" not in with_ml.conditions["regimes"]
    assert with_ml.estimate == pytest.approx(base.estimate)
    with_known = {c.id: c for c in evaluate(pd.concat([runs, extra], ignore_index=True), series, seed=3)}["2"]
    assert "cluttered" in with_known.conditions["regimes"]
    assert with_known.estimate != pytest.approx(base.estimate)
