"""Sweep files: the schema, labels and grids, the seed policy, and bad input refused (exit 2, key named)."""

from __future__ import annotations

import numpy as np
import pytest
from sweeps import write_course

from datasets.errors import ConfigError
from validation.cli import main
from validation.profiles import list_profiles, load_profile
from validation.registry import config_hash
from validation.sweep import estimator_seed, load_sweep, log_seed, parse_sweep, plan, rng_from


def course_file(tmp_path, tools):
    return write_course(tmp_path / "small.json", tools.small_course())


BASE = """
name = "t"
course = "{course}"
seeds = 3
root_seed = 7
[[regimes]]
name = "nominal"
[[regimes]]
name = "motion_x2"
motion_scale = 2.0
inflation = 1.5
[[estimators]]
name = "deadreckoning"
q_scale = [1.0, 2.0]
[[estimators]]
name = "deadreckoning"
label = "dr_nom"
regimes = ["nominal"]
"""


def write(tmp_path, text, name="sweep.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def sweep_file(tmp_path, tools):
    return write(tmp_path, BASE.format(course=course_file(tmp_path, tools)))


def test_parse_resolves_grid_labels_and_defaults(sweep_file):
    cfg = load_sweep(sweep_file)
    assert cfg.name == "t" and cfg.loops == 1 and cfg.seeds == 3 and cfg.root_seed == 7
    assert cfg.divergence_threshold == 10.0 and cfg.keep_estimates == "first" and cfg.kind == "simulated"
    assert [e.label for e in cfg.estimators] == ["deadreckoning-q_scale1", "deadreckoning-q_scale2", "dr_nom"]
    assert cfg.estimators[1].config == {"q_scale": 2.0}
    reg = cfg.regimes[1].regime
    assert (reg.name, reg.motion_scale, reg.sensor_scale, reg.inflation) == ("motion_x2", 2.0, 1.0, 1.5)
    assert reg.name == "motion_x2" and reg.assumed.sigma_v == pytest.approx(1.5 * reg.true.sigma_v)
    trials, tasks = plan(cfg)
    assert len(trials) == 6 and len(tasks) == 6 * 2 + 3  # dr_nom only on the nominal trials
    assert trials[1].trial_id == "t0001-motion_x2-s0000" and trials[2].trial_id == "t0002-nominal-s0001"
    assert tasks[0].task_id == "t0000-nominal-s0000--deadreckoning-q_scale1"
    assert len({t.task_id for t in tasks}) == len(tasks)


def test_grid_label_with_particles_and_strings(tmp_path, tools, monkeypatch):
    import dataclasses

    import validation.registry as reg

    @dataclasses.dataclass(frozen=True)
    class Fake:
        n_particles: int = 100
        weighting: str = "marginal"
        resample_threshold: float = 0.75

    monkeypatch.setattr(reg, "estimator_class", lambda name: Fake)
    monkeypatch.setitem(reg.ESTIMATORS, "fake", "x:Fake")
    doc = {"regimes": [{"name": "nominal"}],
           "estimators": [{"name": "fake", "n_particles": [1, 100], "weighting": ["marginal", "ratio"]},
                          {"name": "fake", "n_particles": 10, "resample_threshold": [0.5], "label": "f"}]}
    cfg = parse_sweep(doc)
    assert [e.label for e in cfg.estimators] == ["fake-M1-marginal", "fake-M1-ratio", "fake-M100-marginal",
                                                 "fake-M100-ratio", "f-M10-resample_threshold0.5"]
    doc["estimators"].append({"name": "fake", "n_particles": 1, "weighting": ["marginal"]})
    with pytest.raises(ConfigError, match="already used"):
        parse_sweep(doc)


def test_seed_policy_is_independent_of_the_rest_of_the_sweep(sweep_file, tmp_path):
    cfg = load_sweep(sweep_file)
    trials, tasks = plan(cfg)
    # more seeds and fewer estimators: the common trials and tasks keep their indices and streams
    text = sweep_file.read_text().replace("seeds = 3", "seeds = 5")
    text = text[: text.index("[[estimators]]\nname = \"deadreckoning\"\nlabel")]
    cfg2 = load_sweep(write(tmp_path, text, "b.toml"))
    trials2, tasks2 = plan(cfg2)
    assert [t.trial_id for t in trials2[: len(trials)]] == [t.trial_id for t in trials]
    by_id = {k.task_id: k for k in tasks2}
    for k in tasks:
        if k.task_id in by_id:
            assert estimator_seed(7, k.trial.index, k.estimator) == estimator_seed(7, by_id[k.task_id].trial.index,
                                                                                 by_id[k.task_id].estimator)
    spec = tasks[0].estimator
    h = config_hash("deadreckoning", {"q_scale": 1.0})
    assert spec.config_hash == h
    seed = estimator_seed(7, 3, spec)
    assert seed == {"root": 7, "spawn_key": [3, int(h[:8], 16), int(h[8:16], 16)]}
    a = rng_from(seed).standard_normal(4)
    b = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3, int(h[:8], 16), int(h[8:16], 16))))
    np.testing.assert_array_equal(a, b.standard_normal(4))
    np.testing.assert_array_equal(rng_from(log_seed(7, 3)).standard_normal(3),
                                  np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3,))).standard_normal(3))
    assert cfg.sweep_hash != cfg2.sweep_hash


def test_smoke_profile_loads():
    assert "smoke" in list_profiles()
    cfg = load_profile("smoke")
    assert cfg.name == "smoke" and cfg.estimators[0].name == "deadreckoning"
    with pytest.raises(ConfigError, match="unknown profile"):
        load_profile("no_such_profile")


def test_mrclam_source_schema(tmp_path):
    doc = {"source": {"kind": "mrclam", "data": str(tmp_path), "robots": [1, 3], "duration": 60.0},
           "seeds": 2, "estimators": [{"name": "deadreckoning"}]}
    cfg = parse_sweep(doc)
    trials, tasks = plan(cfg)
    assert [t.trial_id for t in trials] == ["t0000-robot1-s0000", "t0001-robot3-s0000", "t0002-robot1-s0001",
                                            "t0003-robot3-s0001"]
    assert trials[0].log_id == trials[2].log_id == "robot1"  # one log per robot, seeds vary the estimators
    assert cfg.source["start"] == 0.0 and cfg.source["duration"] == 60.0
    with pytest.raises(ConfigError, match="regimes"):
        parse_sweep({**doc, "regimes": [{"name": "nominal"}]})
    with pytest.raises(ConfigError, match="source.robots"):
        parse_sweep({**doc, "source": {"kind": "mrclam", "data": "x", "robots": [6]}})
    with pytest.raises(ConfigError, match="source.data"):
        parse_sweep({**doc, "source": {"kind": "mrclam"}})
    assert parse_sweep({**doc, "source": {"kind": "mrclam"}}, data=str(tmp_path)).source["data"] == str(tmp_path)



MRCLAM_BIG = """
seeds = 10000
[source]
kind = "mrclam"
data = "{data}"
[[estimators]]
name = "deadreckoning"
q_scale = [1.0, 2.0, 3.0, 4.0, 5.0]
"""


def test_mrclam_size_limit_counts_seeds_times_robots(tmp_path, capsys):
    """10,000 seeds x 5 robots x 5 configurations = 250,000 tasks: refused before any work (exit 2,
    nothing written), allowed with --allow-large."""
    (tmp_path / "data").mkdir()
    p = write(tmp_path, MRCLAM_BIG.format(data=tmp_path / "data"))
    out = tmp_path / "out"
    assert main(["sweep", str(p), "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "250000 tasks" in err and "--allow-large" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    cfg = load_sweep(p, allow_large=True)
    assert cfg.source_kind.n_trials(cfg) * len(cfg.estimators) == 250_000


@pytest.mark.parametrize("source", [{"kind": "simulated"}, {"kind": "mrclam", "data": "x", "robots": [2, 4, 5]},
                                    {"kind": "victoria"}])
def test_trial_count_is_the_number_of_planned_trials(source):
    """The size limit counts what the plan makes, for every source kind."""
    doc = {"source": source, "seeds": 3, "estimators": [{"name": "deadreckoning"}]}
    if source["kind"] == "simulated":
        doc["regimes"] = [{"name": "nominal"}, {"name": "high_motion"}]
        doc["courses"] = ["default", "ambiguous"]
    cfg = parse_sweep(doc)
    trials, tasks = plan(cfg)
    assert cfg.source_kind.n_trials(cfg) == len(trials) == len(tasks) >= 3


def test_workers_get_the_parsed_objects(sweep_file):
    """The log job carries the regime and the estimator job the estimator instance that were hashed."""
    from validation.rundir.store import Store
    from validation.sweep.run import _log_job

    cfg = load_sweep(sweep_file)
    trials, tasks = plan(cfg)
    job = _log_job(cfg, Store("unused"), trials[1].log_id, trials[1])
    assert job.source.regime is cfg.regimes[1].regime
    spec = cfg.estimators[1]
    assert spec.estimator.q_scale == 2.0 and spec.config == {"q_scale": 2.0}


BAD = [
    ("name = \"x\"\n[[regimes]\n", "not valid TOML"),
    ("colour = 3\n", "'colour'"),
    ("[[regimes]]\nname = \"nominal\"\nspeed = 2\n[[estimators]]\nname = \"deadreckoning\"\n", "'regimes[0].speed'"),
    ("[[regimes]]\nname = \"windy\"\n[[estimators]]\nname = \"deadreckoning\"\n", "unknown regime 'windy'"),
    ("[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"kalmanix\"\n", "unknown estimator 'kalmanix'"),
    ("[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\nparticles = 3\n",
     "'estimators[0].particles'"),
    ("[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\nregimes = [\"windy\"]\n",
     "unknown regime 'windy'"),
    ("seeds = 0\n[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\n", "'seeds'"),
    ("keep_estimates = \"some\"\n[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\n",
     "'keep_estimates'"),
    ("[source]\nkind = \"lidar\"\n[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\n",
     "'source.kind'"),
    ("[source]\nkind = \"simulated\"\ndata = \"x\"\n", "'source.data'"),
    ("[[regimes]]\nname = \"nominal\"\n", "'estimators'"),
    ("[[regimes]]\nname = \"nominal\"\n[[estimators]]\nname = \"deadreckoning\"\nq_scale = -1.0\n",
     "estimators[0]"),
]


@pytest.mark.parametrize(("text", "named"), BAD)
def test_bad_sweep_files_exit_2_naming_the_key(tmp_path, capsys, text, named):
    p = write(tmp_path, text)
    status = main(["sweep", str(p), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2
    assert named in err and str(p) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_sweep_needs_exactly_one_of_file_and_profile(tmp_path, capsys):
    assert main(["sweep", "-o", str(tmp_path / "o")]) == 2
    assert main(["sweep", "x.toml", "--profile", "smoke", "-o", str(tmp_path / "o")]) == 2
    assert main(["sweep", "--profile", "nope", "-o", str(tmp_path / "o")]) == 2
    assert "unknown profile 'nope'" in capsys.readouterr().err


ASSOC = """
name = "t13"
seeds = 1
[[regimes]]
name = "cl"
clutter = 1.5
detection_probability = 0.95
[[regimes]]
name = "ambiguous"
[[regimes]]
name = "nominal"
[[estimators]]
name = "ekf"
association = ["known", "nn", "jcbb"]
"""


def test_association_regimes_and_estimators(tmp_path):
    p = tmp_path / "a.toml"
    p.write_text(ASSOC)
    cfg = load_sweep(p)
    cl, amb, nom = (r.regime for r in cfg.regimes)
    assert (cl.clutter, cl.detection_probability, cl.course) == (1.5, 0.95, None)
    assert amb.course == "ambiguous"
    assert cfg.regimes[2].hashed() == {"name": "nominal", "motion_scale": 1.0, "sensor_scale": 1.0, "inflation": 1.0}
    assert [e.label for e in cfg.estimators] == ["ekf-known", "ekf-nn", "ekf-jcbb"]
    known = cfg.estimators[0]
    assert "association" not in known.config  # a known configuration keeps the hash it had
    assert known.config_hash == config_hash("ekf", {"sensor_noise_scale": 1.0, "motion_noise_scale": 1.0,
                                                    "composed_prediction": True})


@pytest.mark.parametrize("old, new, named", [
    ("clutter = 1.5", "clutter = -1.0", "regimes[0].clutter"),
    ("detection_probability = 0.95", "detection_probability = 0.0", "regimes[0].detection_probability"),
    ('"known", "nn", "jcbb"', '"known", "ml"', "association"),
])
def test_bad_association_input_exits_2_naming_the_option(tmp_path, capsys, old, new, named):
    p = tmp_path / "a.toml"
    p.write_text(ASSOC.replace(old, new))
    assert main(["sweep", str(p), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert named in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args, named", [(["--clutter", "-0.5"], "--clutter"),
                                         (["--detection-probability", "1.5"], "--detection-probability")])
def test_simulate_bad_clutter_exits_2(tmp_path, capsys, args, named):
    assert main(["simulate", *args, "-o", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert named in err and len(err.strip().splitlines()) == 1
