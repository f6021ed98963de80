"""The claim map (issue 11, item 4) on synthetic sweep tables: cells, verdicts, map.json's keys, and
the heat maps in the report."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from bench_synthetic import synthetic_tables

from datasets.errors import ConfigError
from validation.judge import claim_map
from validation.judge.claim_map import A_BETTER, B_BETTER, EQUIVALENT, MAP_KEYS, VERDICTS, cells
from validation.present.report import build_report
from validation.rundir.results import prepare_runs


def _two_courses(rng, regimes=("nominal", "precise_sensor")):
    runs, series = synthetic_tables(rng, n_seeds=8, n_epochs=10, regimes=list(regimes))
    runs["course"] = "default"
    other = runs.copy()
    other["course"] = "bailey_webmap"
    other["regime"] = other["regime"] + "@bailey_webmap"
    other["trial"] = other["trial"] + 1_000_000
    # on the second course FS2 is no better than FS1: FS1's errors, trial by trial, times small noise
    key = ["trial", "n_particles"]
    fs1 = other[other.estimator == "fastslam1"].set_index(key)["ate_raw"]
    sel = other.estimator == "fastslam2"
    k = list(zip(other.loc[sel, "trial"], other.loc[sel, "n_particles"], strict=True))
    other.loc[sel, "ate_raw"] = fs1.reindex(k).to_numpy() * np.exp(0.01 * rng.standard_normal(sel.sum()))
    return pd.concat([runs, other], ignore_index=True), series


def test_map_cells_on_a_synthetic_sweep():
    runs, _ = _two_courses(np.random.default_rng(4))
    cs = cells(prepare_runs(runs), seed=1, n_boot=500)
    # 2 courses x 2 regimes x 4 particle counts, FS2 marginal against FS1
    assert len(cs) == 16
    assert {c.course for c in cs} == {"default", "bailey_webmap"}
    assert all(c.a.startswith("fastslam2") and c.a.endswith("marginal") and c.b.startswith("fastslam1") for c in cs)
    default = [c for c in cs if c.course == "default"]
    # the synthetic model: FS2 is far more accurate than FS1 at M = 1 and 10 on every regime
    assert all(c.verdict == A_BETTER and c.ci_high < 0 for c in default if c.n_particles <= 10)
    # and on the second course FS2 = FS1 x exp(0.01 noise) on every trial: equivalent within x1.1
    assert all(c.verdict == EQUIVALENT for c in cs if c.course == "bailey_webmap")
    assert all(0 <= c.q_value <= 0.05 for c in cs if c.verdict != "undecided")
    sens = {(c.regime, c.sensor_scale) for c in cs}
    assert ("precise_sensor", 0.2) in sens and ("nominal", 1.0) in sens
    # swapping a and b's data flips the cell: FS1 better
    sw = runs.copy()
    r1, r2 = sw.estimator == "fastslam1", sw.estimator == "fastslam2"
    sw.loc[r1, "estimator"], sw.loc[r2, "estimator"] = "fastslam2", "fastslam1"
    sw.loc[sw.estimator == "fastslam2", "weighting"] = "marginal"
    sw = sw[~((sw.estimator == "fastslam1") & (sw.weighting == "ratio"))]
    flipped = {(c.course, c.regime, c.n_particles): c.verdict for c in cells(prepare_runs(sw), seed=1, n_boot=500)}
    assert all(flipped[(c.course, c.regime, c.n_particles)] == B_BETTER for c in default if c.n_particles <= 10)
    # each cell's interval is its own stream: dropping a course moves no other cell's interval (its
    # q-value may move: BH judges the map as a whole)
    alone = cells(prepare_runs(runs[runs.course == "default"]), seed=1, n_boot=500)
    keys = ("statistic", "ci_low", "ci_high", "n_trials", "p_difference", "p_equivalence")
    assert [[c.as_dict()[k] for k in keys] for c in alone] == [[c.as_dict()[k] for k in keys] for c in default]


def test_report_writes_map_json_and_heat_maps(tmp_path):
    runs, series = _two_courses(np.random.default_rng(6), regimes=("nominal",))
    series = series[series.estimator.isin(["smoother"])]  # a small report: one NEES figure panel per regime
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    runs.to_parquet(sweep / "runs.parquet", index=False)
    series.to_parquet(sweep / "series.parquet", index=False)
    # as after --until-decided: the report judges at the per-look level it used (until_decided.json)
    (sweep / "until_decided.json").write_text(json.dumps({"look_level": 0.9875, "level": 0.95, "planned_looks": 4,
                                                          "seeds_run": 8}))
    index = build_report(sweep, tmp_path / "report")
    doc = json.loads((index.parent / "map.json").read_text())
    assert doc["n_cells"] == len(doc["cells"]) == 8  # 2 courses x 1 regime x 4 particle counts
    assert doc["level"] == 0.9875 and doc["until_decided"]["planned_looks"] == 4
    assert doc["fdr_alpha"] == pytest.approx(0.0125)
    n_decided = sum(c["verdict"] != "undecided" for c in doc["cells"])
    assert doc["expected_false_cells"] == pytest.approx(0.0125 * n_decided)
    for cell in doc["cells"]:
        assert tuple(cell) == MAP_KEYS
        assert cell["verdict"] in VERDICTS
        assert cell["ci_low"] <= cell["statistic"] <= cell["ci_high"]
        assert 0 <= cell["q_value"] <= 1
    for course in ("default", "bailey_webmap"):
        assert (index.parent / f"map_{course}.png").is_file()
    assert "Claim map" in index.read_text() and "expected number of false cells" in index.read_text()
    # a report of two courses says so (it said "on course default", the sweep file's first)
    assert "estimator configurations on courses bailey_webmap, default," in (index.parent / "summary.md").read_text()
    assert claim_map.until_decided_levels(tmp_path) is None  # no file: judged at 95 %


def test_an_association_regime_at_the_nominal_scales_keeps_its_own_cell_and_figure(tmp_path):
    """A regime whose FastSLAM runs with "ml" (cluttered, at sensor x1 / motion x1 as nominal) is its
    own cell, told apart in map.json by regime and association, and drawn in a figure of its own
    rather than over nominal's cell."""
    from validation.present.figures import claim_map as draw

    runs, _ = synthetic_tables(np.random.default_rng(4), n_seeds=8, n_epochs=10, regimes=["nominal"])
    runs["course"] = "default"
    ml = runs.copy()
    ml["regime"] = "cluttered"
    ml["trial"] = ml["trial"] + 1_000
    fs = ml.estimator.isin(["fastslam1", "fastslam2"])
    ml.loc[fs, "params"] = ml.loc[fs, "params"].map(lambda p: p[:-1] + ', "association": "ml"}')
    ml.loc[fs, "label"] = ml.loc[fs, "label"].str.replace("fastslam", "ml-fastslam")
    cs = cells(prepare_runs(pd.concat([runs, ml], ignore_index=True)), seed=1, n_boot=200)
    by = {(c.regime, c.n_particles): c for c in cs}
    assert {c.association for c in cs if c.regime == "cluttered"} == {"ml"}
    assert {c.association for c in cs if c.regime == "nominal"} == {"known"}
    assert len(by) == len(cs) == 8
    d = by[("cluttered", 100)].as_dict()
    assert (d["regime"], d["association"]) == ("cluttered", "ml")
    paths = draw(tmp_path, cs)
    assert sorted(p.name for p in paths) == ["map_default.png", "map_default_ml.png"]


def test_a_courses_axis_keeps_the_first_course_trials_and_seeds(tmp_path):
    from validation.profiles import load_profile
    from validation.sources import COURSE_STRIDE
    from validation.sweep import parse_sweep, plan
    from validation.sweep.plan import estimator_seed, log_seed

    ci = load_profile("ci")
    # the ci sweep (40 seeds; at 10 seeds it was ce30be22...: the first 10 seeds' trials are the same;
    # d0af5221... before the smoother's default optimizer became dogleg with its LM check)
    assert ci.sweep_hash == "cedd238f5901985cc01cc69ba9bb5ad13f2ab8ca2fb67736a598fd70e15e40c0"
    doc = {"name": "c", "seeds": 3, "root_seed": 7,
           "regimes": [{"name": "nominal"}, {"name": "m2", "motion_scale": 2.0}],
           "estimators": [{"name": "deadreckoning"}]}
    one = parse_sweep({**doc, "course": "default"})
    axis1 = parse_sweep({**doc, "courses": ["default"]})
    more = parse_sweep({**doc, "courses": ["default", str(_course(tmp_path))]})
    assert axis1.sweep_hash == one.sweep_hash  # a one-course axis is the plain sweep
    t1, k1 = plan(one)
    t2, k2 = plan(more)
    first = [t for t in t2 if t.course_index == 0]
    assert [(t.index, t.trial_id, t.regime) for t in first] == [(t.index, t.trial_id, t.regime) for t in t1]
    assert [log_seed(7, t.index) for t in first] == [log_seed(7, t.index) for t in t1]
    assert [estimator_seed(7, k.trial.index, k.estimator) for k in k2[:len(k1)]] == \
        [estimator_seed(7, k.trial.index, k.estimator) for k in k1]
    rest = [t for t in t2 if t.course_index == 1]
    assert len(rest) == len(t1) and all(t.index >= COURSE_STRIDE and t.regime.endswith("@tiny") for t in rest)
    assert len({t.index for t in t2}) == len(t2)


def test_an_appended_regime_block_keeps_every_trial_and_seed():
    """Regimes appended with ``block = 1`` (issue 13's nightly) leave the existing trials' indices,
    ids, log seeds and estimator seeds unchanged; a sweep without blocks keeps its hash."""
    from validation.sources import REGIME_BLOCK_STRIDE
    from validation.sweep import parse_sweep, plan
    from validation.sweep.plan import estimator_seed, log_seed

    doc = {"name": "c", "seeds": 3, "root_seed": 7, "course": "default",
           "regimes": [{"name": "nominal"}, {"name": "m2", "motion_scale": 2.0}],
           "estimators": [{"name": "deadreckoning"}, {"name": "ekf", "regimes": ["nominal", "m2"]}]}
    one = parse_sweep(doc)
    explicit = parse_sweep({**doc, "regimes": [{**r, "block": 0} for r in doc["regimes"]]})
    assert explicit.sweep_hash == one.sweep_hash  # block 0 is the default: not hashed
    more = parse_sweep({**doc, "regimes": [*doc["regimes"], {"name": "cluttered", "block": 1},
                                           {"name": "c3", "clutter": 3.0, "block": 1},
                                           {"name": "m4", "motion_scale": 4.0, "block": 2}]})
    t1, k1 = plan(one)
    t2, k2 = plan(more)
    key = [(t.index, t.trial_id, t.regime, log_seed(7, t.index)["spawn_key"]) for t in t1]
    assert [(t.index, t.trial_id, t.regime, log_seed(7, t.index)["spawn_key"]) for t in t2[:len(t1)]] == key
    old = {k.task_id: estimator_seed(7, k.trial.index, k.estimator) for k in k1}
    assert {k.task_id: estimator_seed(7, k.trial.index, k.estimator) for k in k2 if k.task_id in old} == old
    assert set(old) <= {k.task_id for k in k2}
    blk1 = [t for t in t2 if t.spec.block == 1]
    assert [t.index for t in blk1] == [REGIME_BLOCK_STRIDE + i for i in range(6)]
    assert [t.regime for t in blk1[:2]] == ["cluttered", "c3"]
    assert [t.index for t in t2 if t.spec.block == 2] == [2 * REGIME_BLOCK_STRIDE + i for i in range(3)]
    assert len({t.index for t in t2}) == len(t2)
    # appending a further regime to block 1 moves nothing in blocks 0 and 2
    more2 = parse_sweep({**doc, "regimes": [*doc["regimes"], {"name": "cluttered", "block": 1},
                                            {"name": "c3", "clutter": 3.0, "block": 1},
                                            {"name": "m4", "motion_scale": 4.0, "block": 2},
                                            {"name": "m8", "motion_scale": 8.0, "block": 2}]})
    t3, _ = plan(more2)
    assert [t.index for t in t3 if t.regime in ("nominal", "m2")] == [t.index for t in t1]
    assert [t.index for t in t3 if t.regime == "m4"] == [2 * REGIME_BLOCK_STRIDE + 2 * s for s in range(3)]


def test_regime_blocks_are_checked():
    from validation.sweep import parse_sweep

    doc = {"name": "c", "seeds": 3, "course": "default", "estimators": [{"name": "deadreckoning"}]}
    for regs, field in (([{"name": "nominal", "block": -1}], "regimes[0].block"),
                        ([{"name": "nominal", "block": 1.5}], "regimes[0].block"),
                        ([{"name": "nominal", "block": 100}], "regimes[0].block"),
                        ([{"name": "nominal", "block": 1}, {"name": "cluttered"}], "regimes[1].block")):
        with pytest.raises(ConfigError) as e:
            parse_sweep({**doc, "regimes": regs})
        assert field in str(e.value)
    with pytest.raises(ConfigError, match="regime block"):
        parse_sweep({**doc, "seeds": 6000, "regimes": [{"name": "nominal"}, {"name": "cluttered", "block": 1},
                                                       {"name": "ambiguous", "block": 1}]})


def _course(tmp_path):
    p = tmp_path / "tiny.json"
    p.write_text(json.dumps({"name": "tiny", "landmarks": [[5.0, 5.0], [10.0, -3.0], [0.0, 8.0]],
                             "waypoints": [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]}))
    return p


def test_the_gate_fails_an_old_reference_without_nees_above_unless_allow_new():
    from validation.judge.gate import NEW, compare, distributions

    runs, _ = synthetic_tables(np.random.default_rng(2), n_seeds=6, n_epochs=10, regimes=["nominal"])
    cur = distributions(runs)
    old = {"entries": [{k: v for k, v in e.items() if k != "nees_above"} for e in cur.values()]}
    res = compare(old, cur)
    assert not res.passed and any("nees_above" in v for v in res.vacuous)
    rows = [r for r in res.rows if r.metric == "nees_above"]
    assert rows and all(r.status == NEW for r in rows)
    assert compare(old, cur, allow_new=True).passed


def test_sign_p_values_known_answers():
    from validation.judge.claim_map import MARGIN, sign_p_values

    p_diff, p_eq = sign_p_values(np.full(8, 0.5))  # 8 of 8 positive, far outside the margin
    assert p_diff == pytest.approx(2 / 256) and p_eq == pytest.approx(1.0)
    p_diff, p_eq = sign_p_values(np.linspace(-0.01, 0.01, 8))  # inside +-ln 1.1 on every trial
    assert p_eq == pytest.approx(1 / 256) and p_diff == pytest.approx(1.0)
    assert sign_p_values(np.zeros(5)) == (1.0, pytest.approx(1 / 32))  # ties: no difference, equivalent
    assert MARGIN == pytest.approx(np.log(1.1))


def _map_of(d_rows, alpha=0.05):
    from validation.judge.claim_map import decide_rows

    return decide_rows(d_rows, alpha)


def test_bh_controls_false_cells_on_a_null_map_and_a_mixed_one():
    """A null map (108 cells, no effect, noise too large to show equivalence at 30 trials): the share of
    maps with any false "better" cell stays within alpha (BH under the complete null controls the
    family-wise rate), where judging each cell alone at 95 % gives nearly every map one; a map with an
    effect in half its cells keeps the false share among the decided cells within alpha."""
    rng = np.random.default_rng(11)
    reps, n_cells, n = 100, 108, 30
    any_false = any_false_alone = 0
    for _ in range(reps):
        d = rng.standard_normal((n_cells, n))
        cs = _map_of(d)
        any_false += any(c.verdict in (A_BETTER, B_BETTER) for c in cs)
        any_false_alone += any(c.p_difference <= 0.05 for c in cs)
    se = np.sqrt(0.05 * 0.95 / reps)
    assert any_false / reps <= 0.05 + 3 * se
    assert any_false_alone / reps > 0.9
    fdp = []
    for _ in range(reps // 3):
        effect = np.r_[np.full(n_cells // 2, -0.8), np.zeros(n_cells - n_cells // 2)]
        d = effect[:, None] + rng.standard_normal((n_cells, n))
        cs = _map_of(d)
        dec = [i for i, c in enumerate(cs) if c.verdict in (A_BETTER, B_BETTER)]
        false = [i for i in dec if effect[i] == 0 or cs[i].verdict == B_BETTER]
        fdp.append(len(false) / max(len(dec), 1))
        assert len(dec) >= n_cells // 4  # the effect is found
    assert np.mean(fdp) <= 0.05 + 3 * np.std(fdp) / np.sqrt(len(fdp)) + 1e-12


def test_equivalent_cells_stop_until_decided_judging():
    from validation.judge.claim_map import UNDECIDED, undecided

    rng = np.random.default_rng(3)
    cs = _map_of([0.01 * rng.standard_normal(12) for _ in range(4)])  # FS2 = FS1 within 1 %: equivalent
    assert all(c.verdict == EQUIVALENT for c in cs) and not undecided(cs)
    cs = _map_of([rng.standard_normal(6) for _ in range(4)])  # too few trials for anything
    assert all(c.verdict == UNDECIDED for c in cs) and len(undecided(cs)) == 4


def test_a_tight_null_map_says_equivalent_and_keeps_false_cells_rare():
    """FS2 = FS1 up to noise of sd 0.1 on 108 cells at 30 trials: nearly every cell is equivalent; the
    many equivalence discoveries let BH admit a few "better" cells (that is its false-discovery rate,
    bounded by alpha x decided), fewer than with the difference judged first (1.8 per map measured)."""
    rng = np.random.default_rng(12)
    false, decided = [], []
    for _ in range(20):
        cs = _map_of(0.1 * rng.standard_normal((108, 30)))
        assert sum(c.verdict == EQUIVALENT for c in cs) >= 95
        false.append(sum(c.verdict in (A_BETTER, B_BETTER) for c in cs))
        decided.append(sum(c.verdict != "undecided" for c in cs))
    assert np.mean(np.asarray(false) / np.asarray(decided)) <= 0.05
    assert np.mean(false) < 1.0


def test_conditions_give_the_landmarks_reobserved_per_course():
    """One pooled median of landmarks re-observed per epoch hides a dense course: with several
    courses the conditions give each course's median too, and the text names them."""
    from validation.judge.claims.verdicts import conditions, conditions_text

    runs = pd.DataFrame({"regime": ["r"] * 6, "label": ["x"] * 6, "course": ["default"] * 3 + ["densemap"] * 3,
                         "n_particles": [100] * 6, "n_epochs": [10] * 6, "n_nis": [11, 12, 13, 50, 51, 52]})
    c = conditions(runs, ["r"], ["x"], 3)
    assert c["landmarks_reobserved_per_epoch_by_course"] == {"default": 1.2, "densemap": 5.1}
    assert "landmarks re-observed per epoch default 1.2, densemap 5.1" in conditions_text(c)
    one = conditions(runs[runs.course == "default"], ["r"], ["x"], 3)
    assert "landmarks_reobserved_per_epoch_by_course" not in one and one["landmarks_reobserved_per_epoch"] == 1.2
