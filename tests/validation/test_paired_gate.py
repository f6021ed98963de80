"""The paired gate: the exact signed-rank null by brute force and against scipy, the stratified null by
brute force, Holm by hand, the size of the pooled test under a symmetric null (seeded, tolerance from
the binomial standard error), bit-identical sweeps, the fallback to the unpaired comparison without
shared trials (a different log, or a reference without trial lists), and bad trial lists refused."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from bench_synthetic import synthetic_tables
from scipy import stats

from datasets.errors import ConfigError
from validation.judge import paired as P
from validation.judge.gate import compare, distributions, load_reference


def brute_p_up(d) -> float:
    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    r = stats.rankdata(np.abs(d))
    w = r[d > 0].sum()
    sums = [sum(r[i] for i in range(len(r)) if s[i]) for s in itertools.product([0, 1], repeat=len(r))]
    return float(np.mean(np.asarray(sums) >= w - 1e-9))


@pytest.mark.parametrize("seed", range(6))
def test_signed_rank_exact_against_brute_force_and_scipy(seed):
    rng = np.random.default_rng(seed)
    d = np.round(rng.normal(0.3, 1.0, 9), 1 if seed % 2 else 6)  # odd seeds: ties (midranks) and zeros
    t = P.signed_rank(d)
    assert t.p_up == pytest.approx(brute_p_up(d), abs=1e-12)
    assert t.p_down == pytest.approx(brute_p_up(-d), abs=1e-12)
    if seed % 2 == 0:  # no ties: scipy's exact one-sided test
        assert t.p_up == pytest.approx(stats.wilcoxon(d, alternative="greater", method="exact").pvalue, abs=1e-12)
    assert P.null_distribution(np.array([2, 4, 6])).sum() == pytest.approx(1.0)


def test_stratified_null_is_the_convolution():
    a, b = np.array([0.5, -1.0, 2.0, 0.1]), np.array([-0.3, 0.7, 0.2])
    t = P.stratified([P.signed_rank(a), P.signed_rank(b)])
    ra, rb = stats.rankdata(np.abs(a)), stats.rankdata(np.abs(b))
    w = ra[a > 0].sum() + rb[b > 0].sum()
    tot = [sum(ra[i] for i in range(4) if s[i]) + sum(rb[j] for j in range(3) if s[4 + j])
           for s in itertools.product([0, 1], repeat=7)]
    assert t.p_up == pytest.approx(np.mean(np.asarray(tot) >= w - 1e-9), abs=1e-12)


def test_holm_by_hand():
    assert P.holm([0.01, 0.04, 0.03, 0.5]).tolist() == pytest.approx([0.04, 0.09, 0.09, 0.5])
    from validation.judge.multiplicity import adjusted

    assert adjusted([0.01, 0.04, 0.03, 0.5], "bh").tolist() == pytest.approx([0.04, 0.16 / 3, 0.16 / 3, 0.5])
    with pytest.raises(ValueError):
        adjusted([0.1], "bonferroni")
    assert P.min_pairs(0.01) == 7 and P.min_pairs(0.5) == 1 and P.min_pairs(0.0078125) == 7


def test_pooled_test_holds_its_level_under_a_symmetric_null():
    rng = np.random.default_rng(7)
    n_sim, alpha = 2000, 0.05
    hits = 0
    for _ in range(n_sim):
        scales = [0.1, 0.3, 1.0, 2.0]  # strata of very different noise (M = 100 against M = 1)
        tests = [P.signed_rank(rng.standard_t(3, 10) * s) for s in scales]
        hits += P.stratified(tests).p_up < alpha
    se = np.sqrt(alpha * (1 - alpha) / n_sim)
    assert hits / n_sim <= alpha + 3 * se  # exact test: at most alpha (discreteness makes it smaller)
    assert hits / n_sim >= alpha - 4 * se


@pytest.fixture(scope="module")
def tables():
    return synthetic_tables(np.random.default_rng(21), n_seeds=10, n_epochs=12, regimes=["nominal", "very_high_motion"])


def _with_logs(runs):
    runs = runs.copy()
    runs["log_sha256"] = [f"{int(t):016x}" + "0" * 48 for t in runs["trial"]]
    return runs


def test_identical_sweep_is_bit_identical_and_a_shared_shift_fails_the_pooled_row(tables):
    runs = _with_logs(tables[0])
    ref = {"entries": list(distributions(runs).values())}
    res = compare(ref, distributions(runs))
    assert res.passed and any(n.startswith("bit-identical") for n in res.notes)
    assert all(r.status in ("bit-identical", "unchanged") for r in res.rows)
    worse = runs.copy()
    fs = worse["estimator"] == "fastslam2"
    # x1.2 with noise: no single label is worse than x1.1 on every trial, the pooled row sees it
    worse.loc[fs, "ate_raw"] *= 1.2 * np.exp(np.random.default_rng(2).normal(0, 0.3, int(fs.sum())))
    res = compare(ref, distributions(worse))
    assert not res.passed
    assert ("fastslam2 (pooled, 10 entries)", "ate") in {(r.label, r.metric) for r in res.regressions}
    assert all(r.label.startswith("fastslam2") and r.metric == "ate" for r in res.regressions)


def test_other_logs_or_no_trial_lists_fall_back_to_the_unpaired_comparison(tables):
    runs = _with_logs(tables[0])
    ref = {"entries": list(distributions(runs).values())}
    other = runs.copy()
    other["log_sha256"] = [f"{int(t) + 1:016x}" + "1" * 48 for t in other["trial"]]  # other logs: nothing shared
    res = compare(ref, distributions(other))
    assert all(r.detail.startswith("unpaired") for r in res.rows if r.metric in ("ate", "map_rmse"))
    assert any("0 rows paired" in n for n in res.notes)
    old = json.loads(json.dumps(ref))
    for e in old["entries"]:  # a reference written before the trial lists
        for k in ("trials", "logs"):
            e.pop(k, None)
        for m in P.PAIRED_METRICS:
            if m in e:
                e[m].pop("trials", None)
    res = compare(old, distributions(runs))
    assert res.passed and all(r.detail.startswith("unpaired") for r in res.rows if r.metric == "ate")


def test_bad_trial_lists_are_refused(tmp_path, tables):
    runs = _with_logs(tables[0])
    doc = {"schema": "fastslam-bench.gate-reference", "version": 1, "entries": list(distributions(runs).values())}
    doc["entries"][0]["ate"]["trials"] = doc["entries"][0]["ate"]["trials"][:-1]
    path = tmp_path / "ref.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="ate.trials"):
        load_reference(path)
    doc["entries"][0]["ate"]["trials"] = ["x"] * len(doc["entries"][0]["ate"]["values"])
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="ate.trials"):
        load_reference(path)


def test_committed_ci_reference_without_trial_lists_is_compared_unpaired():
    from pathlib import Path

    ref = load_reference(Path(__file__).resolve().parents[2] / "validation" / "reference" / "ci.json")
    cur = {f"{e['regime']}|{e['label']}": e for e in ref["entries"]}
    res = compare(ref, cur)
    assert res.passed
