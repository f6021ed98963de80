"""The claims' statistics: claim 5's per-log growth with the sign-test interval (null simulation with a
per-log trend shared by the filters), claim 6's exact paired interval (inf against inf a tie, every EKF
variant at the Bonferroni level), claim 3's Clopper-Pearson bound (exact type-I error), claim 1's
divergence condition (McNemar), and crashed runs (does not hold, with the reason)."""

from __future__ import annotations

import numpy as np
import pytest
from bench_synthetic import synthetic_tables
from scipy import stats

from validation.judge import claims as C
from validation.judge.claims.claim5 import per_log_growth
from validation.stats import binomial, median_interval

HI = stats.chi2.ppf(0.975, 3)


# ---------------------------------------------------------------------------------------------- claim 5


def test_claim5_per_log_growth_by_hand():
    above, inside = 2 * HI, 1.0
    # two filters, three logs (trials 0, 1, 2; the second filter lacks trial 2), six epochs (thirds of 2)
    m1 = np.array([[inside, inside, inside, inside, above, above],   # 0 -> 1: +1
                   [above, inside, inside, inside, inside, inside],  # 1/2 -> 0: -0.5
                   [inside] * 6])
    m2 = np.array([[inside, np.nan, inside, inside, above, inside],  # 0 of 1 -> 1 of 2: +0.5
                   [inside] * 6])
    common, per, pooled = per_log_growth({"a": (np.array([0, 1, 2]), m1), "b": (np.array([0, 1]), m2)})
    assert list(common) == [0, 1]
    np.testing.assert_allclose(per["a"], [1.0, -0.5])
    np.testing.assert_allclose(per["b"], [0.5, 0.0])
    np.testing.assert_allclose(pooled, [0.75, -0.25])


def _null_mats(rng, n, k=60, filters=3, trend_sd=1.0, drift=0.0):
    """NEES of ``filters`` filters on n logs: chi2(3) draws scaled by exp(b_j (t - 1/2) + c), the log's
    trend b_j ~ N(drift, trend_sd) shared by every filter (a hard log is hard for all), c per filter and
    log. With drift 0 the trends are symmetric about 0: no growth in the population of logs."""
    b = rng.normal(drift, trend_sd, n)
    t = np.arange(k) / (k - 1) - 0.5
    trials = np.arange(n)
    return {f"f{i}": (trials, np.exp(b[:, None] * t + rng.normal(0, 0.3, n)[:, None]) * rng.chisquare(3, (n, k)))
            for i in range(filters)}


@pytest.mark.parametrize("n", [10, 16, 30])
def test_claim5_null_simulation_decides_falsely_at_most_at_the_nominal_rate(n):
    """400 null sweeps with a per-log trend shared by the three filters: the 95 % interval excludes the
    true growth 0 in at most 5 % (+ 3 binomial standard errors) of them, and "holds" (lower bound > 0)
    comes in at most 2.5 % (+ 3 SE). (The former resampling of thirds and filters apart: about 25 %.)"""
    rng = np.random.default_rng(100 + n)
    reps, miss, holds = 400, 0, 0
    for _ in range(reps):
        _, _, pooled = per_log_growth(_null_mats(rng, n))
        ci = median_interval(pooled, 0.95)
        miss += ci.lo > 0 or ci.hi < 0
        holds += ci.lo > 0
    se = lambda p: 3 * np.sqrt(p * (1 - p) / reps)  # noqa: E731
    assert miss / reps <= 0.05 + se(0.05)
    assert holds / reps <= 0.025 + se(0.025)


def test_claim5_planted_growth_is_found():
    rng = np.random.default_rng(7)
    found = sum(median_interval(per_log_growth(_null_mats(rng, 16, drift=1.5, trend_sd=0.5))[2], 0.95).lo > 0
                for _ in range(100))
    assert found >= 90


# claim 6: tests/validation/test_claim6.py


# ---------------------------------------------------------------------------------------------- claim 3


def test_claim3_clopper_pearson_known_answer_and_exact_type_one_error():
    iv = binomial(0, 12, method="exact")
    assert iv.hi == pytest.approx(1 - 0.025 ** (1 / 12))  # 0.265 > 0.25: 12 logs cannot show "holds"
    assert binomial(0, 16, method="exact").hi == pytest.approx(1 - 0.025 ** (1 / 16))  # 0.206
    # "holds" (upper bound <= 0.25) when the true rate is 0.25: at most 2.5 % at every n (exact sum)
    for n in range(5, 41):
        k = np.arange(n + 1)
        ok = np.array([binomial(int(i), n, method="exact").hi <= 0.25 for i in k])
        assert stats.binom.pmf(k[ok], n, 0.25).sum() <= 0.025 + 1e-12, n
    # the Wilson bound it replaces exceeds the rate at n = 12 (0 of 12 "holds" with probability 0.75^12)
    assert binomial(0, 12, method="wilson").hi <= 0.25 and 0.75 ** 12 > 0.025


def test_claim3_uses_the_exact_interval():
    runs, series = synthetic_tables(np.random.default_rng(3), n_seeds=12, n_epochs=12, regimes=["nominal"])
    c3 = {c.id: c for c in C.evaluate(runs, series, seed=0, divergence_threshold=10.0)}["3"]
    assert "Clopper-Pearson" in " ".join(c3.details) and "Wilson" not in " ".join(c3.details)


# ---------------------------------------------------------------------------------------------- claim 1


def test_claim1_does_not_hold_when_divergence_favours_fs1_1000():
    runs, series = synthetic_tables(np.random.default_rng(7), n_seeds=12, n_epochs=12, regimes=["nominal"])
    runs = runs[(runs.estimator != "fastslam2") | (runs.weighting == "marginal")].copy()
    assert {c.id: c for c in C.evaluate(runs, series, seed=3)}["1"].verdict == C.HOLDS
    fs2 = (runs.estimator == "fastslam2") & (runs.n_particles == 100)
    fs1 = (runs.estimator == "fastslam1") & (runs.n_particles == 1000)
    trials = sorted(runs.loc[fs2, "trial"])[:10]  # FS2-100 diverges on 10 of 12 logs, FS1-1000 on none
    runs.loc[fs2 & runs.trial.isin(trials), ["diverged", "max_position_error"]] = [True, 50.0]
    runs.loc[fs1, ["diverged", "max_position_error"]] = [False, 1.0]
    c1 = {c.id: c for c in C.evaluate(runs, series, seed=3)}["1"]
    assert c1.verdict == C.FAILS and "McNemar" in c1.criterion
    assert any("favours" in d for d in c1.details)


# ---------------------------------------------------------------------------------------------- crashed


def test_claims_whose_runs_all_crashed_do_not_hold_with_the_reason():
    runs, series = synthetic_tables(np.random.default_rng(9), n_seeds=6, n_epochs=12, regimes=["nominal"])
    dead = runs.copy()
    fs2 = (dead.estimator == "fastslam2") & (dead.n_particles == 100)
    dead.loc[fs2, ["status", "error"]] = ["failed", "ValueError: planted crash"]
    c = {r.id: r for r in C.evaluate(dead, series, seed=0)}
    assert c["1"].verdict == C.FAILS and "crashed" in c["1"].reason and "planted crash" in c["1"].reason
    every = runs.assign(status="failed", error="MemoryError")
    out = C.evaluate(every, series, seed=0)
    assert [r.id for r in out] == list(C.CLAIMS)
    assert all(r.verdict == C.FAILS and "every run of the sweep crashed" in r.reason for r in out)
