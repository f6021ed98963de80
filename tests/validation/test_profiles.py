"""The built-in sweep profiles hold what the issue asks of them, and the ci reference matches ci."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from validation.profiles import load_profile
from validation.sweep import plan

ROOT = Path(__file__).resolve().parents[2]
NAMED = {"nominal", "high_motion", "very_high_motion", "precise_sensor"}


def grid(name, **kw):
    cfg = load_profile(name, **kw)
    trials, tasks = plan(cfg)
    cells = {(t.trial.regime, t.estimator.name, t.estimator.config.get("n_particles"),
              t.estimator.config.get("weighting") if t.estimator.name == "fastslam2" else None) for t in tasks}
    scales = {r.name: (r.regime.motion_scale, r.regime.sensor_scale) for r in cfg.regimes}
    return cfg, trials, tasks, cells, scales


def test_ci_profile():
    cfg, trials, tasks, cells, _ = grid("ci")
    assert cfg.course == "default" or "default" in str(cfg.course)
    assert cfg.loops == 1 and cfg.seeds == 40  # the gate's measured power needs them (docs/gate.md)
    assert {r.name for r in cfg.regimes} == {"nominal", "very_high_motion"}
    for reg in ("nominal", "very_high_motion"):
        for m in (1, 100):
            assert (reg, "fastslam1", m, None) in cells and (reg, "fastslam2", m, "marginal") in cells
        assert (reg, "ekf", None, None) in cells and (reg, "smoother", None, None) in cells
    assert len(tasks) == 2 * cfg.seeds * 6


def test_nightly_profile():
    cfg, _, _, cells, scales = grid("nightly")
    assert NAMED <= set(scales)
    for reg in NAMED:
        for est in ("fastslam1", "fastslam2"):
            for m in (1, 10, 100, 1000):
                w = "marginal" if est == "fastslam2" else None
                assert (reg, est, m, w) in cells, (reg, est, m)
        for est in ("ekf", "smoother", "isam2"):
            assert (reg, est, None, None) in cells
    block0 = {r.name for r in cfg.regimes if r.block == 0}  # block 1: the association regimes (below)
    ladder = {s for s, (m, sens) in scales.items() if sens == 1.0 and s in block0}
    assert {scales[r][0] for r in ladder} >= {1.0, 2.0, 4.0, 8.0}
    for reg in ladder:
        assert (reg, "fastslam1", 100, None) in cells
        assert (reg, "fastslam2", 100, "marginal") in cells and (reg, "fastslam2", 100, "ratio") in cells


def test_full_profile_is_the_nightly_design_at_cluster_size():
    full, _, full_tasks, cells, scales = grid("full")
    nightly, _, nightly_tasks, ncells, _ = grid("nightly")
    assert full.loops == 2 and full.seeds >= 100
    assert max(m for m, s in scales.values() if s == 1.0) >= 16
    assert {(est, m, w) for _, est, m, w in ncells} <= {(est, m, w) for _, est, m, w in cells}
    assert len(full_tasks) > 5 * len(nightly_tasks)


def test_paper_profile(webmap_path):
    cfg, _, _, cells, _ = grid("paper", course=str(webmap_path))  # without a course it refuses (test_catalog)
    assert cfg.loops == 2
    assert {("nominal", "fastslam1", 100, None), ("nominal", "fastslam1", 1000, None),
            ("nominal", "fastslam2", 100, "marginal")} <= cells
    assert {("very_high_motion", "fastslam1", 100, None), ("very_high_motion", "fastslam2", 100, "marginal")} <= cells


def test_paper_profile_takes_a_bailey_course(webmap_path):
    cfg = load_profile("paper", course=str(webmap_path))
    assert "webmap" in json.dumps(cfg.resolved())


def test_demo_profile_is_small():
    cfg, trials, tasks, _, _ = grid("demo")
    assert cfg.loops == 1 and len(trials) <= 16 and len(tasks) <= 100


@pytest.mark.parametrize("name", ["ci", "nightly", "full", "paper", "demo"])
def test_profiles_keep_representative_estimates(name):
    kw = {"course": "default"} if name == "paper" else {}  # paper's own course is Bailey's webmap (external data)
    assert load_profile(name, **kw).keep_estimates == "first"


@pytest.mark.parametrize("name", ["ci", "nightly"])
def test_committed_reference_matches_its_profile(name):
    ref = ROOT / "validation" / "reference" / f"{name}.json"
    if not ref.exists():
        pytest.fail(f"validation/reference/{name}.json is missing (fastslam-bench gate DIR --reference ... --update)")
    doc = json.loads(ref.read_text())
    cfg, _, tasks, _, _ = grid(name)
    expected = {(t.trial.regime, t.estimator.label) for t in tasks}
    held = {(e["regime"], e["label"]) for e in doc["entries"]}
    # a regime block appended after the reference was written (nightly's block 1) moves no
    # trial of the others: its rows are "new" to the gate until the reference adopts them (--update)
    appended = {r.name for r in cfg.regimes if r.block > 0}
    assert held <= expected and {reg for reg, _ in expected - held} <= appended
    assert all(e["n"] == cfg.seeds for e in doc["entries"])


def test_association_profile_has_what_claim6_needs():
    cfg = load_profile("association")
    assert [r.name for r in cfg.regimes] == ["cluttered", "ambiguous"]
    assert cfg.regimes[0].regime.clutter == 2.0 and cfg.regimes[1].regime.course == "ambiguous"
    assoc = {e.label: e.config.get("association", "known") for e in cfg.estimators}
    assert assoc == {"fastslam1-ml-M10": "ml", "fastslam1-ml-M100": "ml", "fastslam2-ml-M10": "ml",
                     "fastslam2-ml-M100": "ml", "ekf-nn": "nn", "ekf-jcbb": "jcbb", "smoother": "known"}


def test_nightly_has_the_association_block():
    """The unknown-association block: cluttered and ambiguous with FS1/FS2-ml at 10 and 100 particles, the EKF with
    nn and jcbb and the smoother (the true association), in a regime block of their own."""
    cfg, trials, tasks, _, _ = grid("nightly")
    new = {"cluttered", "ambiguous"}
    assert {r.name for r in cfg.regimes if r.block == 1} == new
    labels = {t.estimator.label for t in tasks if t.trial.regime in new}
    assert labels == {"fastslam1-ml-M10", "fastslam1-ml-M100", "fastslam2-ml-M10", "fastslam2-ml-M100",
                      "ekf-nn", "ekf-jcbb", "smoother"}
    assert all(t.index >= 10_000 for t in trials if t.regime in new)
    assert all(t.index < 16 * 7 for t in trials if t.regime not in new)
