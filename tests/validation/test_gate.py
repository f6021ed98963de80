"""The regression gate: a sweep passes against its own reference; a deliberately degraded estimator
fails it and is named in the table; missing entries and improvements are reported, not failures."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from bench_synthetic import synthetic_tables

from validation.cli import main
from validation.cli.gate import run_gate
from validation.judge.gate import REGRESSED, compare, distributions, load_reference, make_reference
from validation.present.report import load_sweep_dir

LABEL = "fastslam2-M100-marginal"


def _write(dirpath, runs, series):
    dirpath.mkdir(parents=True, exist_ok=True)
    runs.to_parquet(dirpath / "runs.parquet", index=False)
    series.to_parquet(dirpath / "series.parquet", index=False)
    (dirpath / "manifest.json").write_text(json.dumps({"name": "synthetic"}))
    return dirpath


@pytest.fixture(scope="module")
def tables():
    return synthetic_tables(np.random.default_rng(21), n_seeds=10, n_epochs=12,
                            regimes=["nominal", "very_high_motion"])


@pytest.fixture()
def reference(tmp_path, tables):
    runs, series = tables
    sweep = _write(tmp_path / "ref_sweep", runs, series)
    ref = tmp_path / "ref.json"
    assert main(["gate", str(sweep), "--reference", str(ref), "--update"]) == 0
    return sweep, ref


def test_sweep_passes_against_its_own_reference(reference, capsys):
    sweep, ref = reference
    assert main(["gate", str(sweep), "--reference", str(ref)]) == 0
    out = capsys.readouterr().out
    assert "gate: PASS" in out
    doc = json.loads((sweep / "gate.json").read_text())
    assert doc["passed"] is True and doc["rows"]
    assert (sweep / "gate.md").read_text().startswith("# Regression gate")
    # paired on the same trials: every gated value identical (divergence and unpaired rows unchanged)
    assert all(r["status"] in ("unchanged", "bit-identical") for r in doc["rows"])
    assert sum(r["status"] == "bit-identical" for r in doc["rows"]) >= 24 * 3
    assert "gate: PASS (bit-identical)" in out


def test_reference_holds_distributions_per_regime_and_label(reference, tables):
    runs, _ = tables
    doc = load_reference(reference[1])
    keys = {(e["regime"], e["label"]) for e in doc["entries"]}
    assert keys == set(map(tuple, runs[["regime", "label"]].drop_duplicates().to_numpy()))
    e = next(e for e in doc["entries"] if e["label"] == LABEL and e["regime"] == "nominal")
    for m in ("ate", "map_rmse", "nees_in_band"):
        lo, hi = e[m]["ci"]
        assert lo <= e[m]["median"] <= hi and len(e[m]["values"]) == 10
    assert e["divergence"]["n"] == 10 and 0 <= e["divergence"]["ci"][0] <= e["divergence"]["ci"][1] <= 1


def test_degraded_accuracy_fails_and_is_named(tmp_path, reference, tables, capsys):
    runs, series = tables
    bad = runs.copy()
    sel = (bad.label == LABEL) & (bad.regime == "nominal")
    bad.loc[sel, ["ate_raw", "map_rmse_raw"]] *= 3.0
    sweep = _write(tmp_path / "bad", bad, series)
    assert main(["gate", str(sweep), "--reference", str(reference[1])]) == 1
    out = capsys.readouterr().out
    assert "gate: FAIL" in out and f"nominal/{LABEL} (ate)" in out
    table = [line for line in out.splitlines() if line.startswith("|") and REGRESSED in line]
    assert table and all(LABEL in line or "fastslam2 (pooled" in line for line in table), table
    assert any("| ate |" in line and "+" in line for line in table)  # how much it moved
    doc = json.loads((sweep / "gate.json").read_text())
    assert not doc["passed"]
    assert {(r["label"], r["metric"]) for r in doc["rows"] if r["status"] == REGRESSED and r["regime"] != "(all)"} \
        == {(LABEL, "ate"), (LABEL, "map_rmse")}


def test_degraded_divergence_and_consistency_fail(reference, tables):
    runs, _ = tables
    bad = runs.copy()
    sel = (bad.label == "ekf") & (bad.regime == "nominal")
    bad.loc[sel, "diverged"] = True
    bad.loc[sel, "nees_share_in_band"] = 0.05
    res = compare(load_reference(reference[1]), distributions(bad))
    moved = {(r.label, r.metric) for r in res.regressions if r.regime != "(all)"}
    assert moved == {("ekf", "divergence"), ("ekf", "nees_in_band")}


def test_small_noise_and_improvements_do_not_fail(reference, tables):
    runs, _ = tables
    nudged = runs.copy()  # symmetric noise on every run (what a change of the random draws does): passes
    nudged["ate_raw"] *= np.exp(np.random.default_rng(5).normal(0.0, 0.05, len(nudged)))
    res = compare(load_reference(reference[1]), distributions(nudged))
    assert res.passed
    shifted = runs.copy()  # a systematic x1.03 on every trial of every label: the pooled paired rows see it
    shifted["ate_raw"] *= 1.03
    res = compare(load_reference(reference[1]), distributions(shifted))
    assert not res.passed and all(r.regime == "(all)" and r.metric == "ate" for r in res.regressions)
    better = runs.copy()
    sel = better.label == LABEL
    better.loc[sel, "ate_raw"] /= 4.0
    res = compare(load_reference(reference[1]), distributions(better))
    assert res.passed and any(r.status == "improved" and r.label == LABEL for r in res.rows)


def test_missing_entries_fail_new_entries_are_reported(tmp_path, reference, tables, capsys):
    """Issue 14: a gate that compares fewer entries than the reference holds is vacuous in part and
    fails (exit 1) naming how many are missing; entries only in the sweep are reported as new."""
    runs, series = tables
    fewer = runs[runs.label != "ekf"].copy()
    extra = runs[runs.label == "smoother"].copy()
    extra["label"] = "smoother-new"
    sweep = _write(tmp_path / "fewer", pd.concat([fewer, extra]), series)
    assert main(["gate", str(sweep), "--reference", str(reference[1])]) == 1
    out = capsys.readouterr().out
    assert "missing" in out and "| ekf |" in out and "smoother-new" in out and "new" in out
    assert "gate: FAIL: only" in out and "missing from this sweep" in out
    only_new = _write(tmp_path / "new", extra, series)
    assert main(["gate", str(only_new), "--reference", str(reference[1])]) == 1
    assert "nothing compared" in capsys.readouterr().out
    with_new = _write(tmp_path / "all", pd.concat([runs, extra]), series)
    assert main(["gate", str(with_new), "--reference", str(reference[1])]) == 0


def test_gate_input_errors_exit_2(tmp_path, reference, capsys):
    sweep, _ = reference
    assert main(["gate", str(sweep), "--reference", str(tmp_path / "none.json")]) == 2
    (tmp_path / "bad.json").write_text('{"schema": "something else"}')
    assert main(["gate", str(sweep), "--reference", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "schema" in err[1]


def _small_course_json(path, course):
    path.write_text(json.dumps({"name": course.name, "landmarks": course.landmarks.tolist(),
                                "waypoints": course.waypoints.tolist(),
                                "landmark_ids": course.landmark_ids.tolist()}))
    return path


def _sweep_toml(path, course_path, ekf_params: str):
    path.write_text(f"""
name = "gate-test"
course = "{course_path}"
loops = 1
seeds = 8
root_seed = 7
keep_estimates = "none"
[[regimes]]
name = "nominal"
[[estimators]]
name = "ekf"
label = "ekf"
{ekf_params}
""")
    return path


def test_real_sweep_gate_catches_an_ekf_with_mis_stated_sensor_noise(tmp_path, tools):
    from validation.sweep import load_sweep, run_sweep

    course = _small_course_json(tmp_path / "small.json", tools.small_course())
    honest = load_sweep(_sweep_toml(tmp_path / "honest.toml", course, ""))
    liar = load_sweep(_sweep_toml(tmp_path / "liar.toml", course, "sensor_noise_scale = 0.2"))
    run_sweep(honest, tmp_path / "honest", workers=1, progress=False)
    run_sweep(liar, tmp_path / "liar", workers=1, progress=False)
    ref = tmp_path / "ref.json"
    assert run_gate(tmp_path / "honest", ref, update=True) == 0
    assert run_gate(tmp_path / "honest", ref) == 0
    assert run_gate(tmp_path / "liar", ref) == 1
    doc = json.loads((tmp_path / "liar" / "gate.json").read_text())
    regressed = {(r["regime"], r["label"], r["metric"]) for r in doc["rows"] if r["status"] == REGRESSED}
    assert ("nominal", "ekf", "nees_in_band") in regressed
    assert "ekf" in (tmp_path / "liar" / "gate.md").read_text()


def test_make_reference_round_trip(reference):
    sweep, ref = reference
    doc = make_reference(load_sweep_dir(sweep))
    assert doc["entries"] == load_reference(ref)["entries"]


def test_a_gated_metric_missing_from_the_reference_fails_unless_allow_new(tmp_path, reference, capsys):
    """A reference written before a gated metric existed (here: without nees_above) would leave it ungated:
    the gate fails naming the metric (exit 1); --allow-new passes and lists it."""
    sweep, ref = reference
    doc = json.loads(ref.read_text())
    for e in doc["entries"]:
        e.pop("nees_above", None)
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["gate", str(sweep), "--reference", str(old)]) == 1
    out = capsys.readouterr().out
    n = len(doc["entries"])
    assert f"gate: FAIL: gated metric(s) missing from the reference: nees_above ({n} entries)" in out
    assert main(["gate", str(sweep), "--reference", str(old), "--allow-new"]) == 0
    out = capsys.readouterr().out
    assert "gate: PASS" in out and "not gated (--allow-new): nees_above" in out
    # a divergence count missing from one entry is named too
    doc = json.loads(ref.read_text())
    doc["entries"][0].pop("divergence")
    old.write_text(json.dumps(doc))
    assert main(["gate", str(sweep), "--reference", str(old)]) == 1
    assert "missing from the reference: divergence (1 entry)" in capsys.readouterr().out

