"""A sweep over Victoria Park (no ground truth): judged against the smoother's estimate."""

from __future__ import annotations

import pandas as pd
import pytest
from sweeps import sweep_toml

from datasets.errors import ConfigError
from validation.sweep import load_sweep, plan, run_sweep

SOURCE = {"kind": "victoria", "duration": 120, "odometry_inflation": 2.0}


def sweep_text(source=SOURCE) -> str:
    return sweep_toml("vp_test", seeds=2, source=source, regimes=(),
                      estimators=[{"name": "ekf"}, {"name": "fastslam2", "n_particles": 5}, {"name": "smoother"}])


@pytest.mark.needs_data
def test_victoria_sweep_is_judged_against_the_smoother(tmp_path):
    pytest.importorskip("gtsam")
    p = tmp_path / "vp.toml"
    p.write_text(sweep_text())
    cfg = load_sweep(p)
    trials, tasks = plan(cfg)
    assert cfg.regime_names() == ["victoria"] and len(trials) == 2 and len(tasks) == 6
    assert {t.log_id for t in trials} == {"victoria"}
    s = run_sweep(cfg, tmp_path / "out", workers=1, progress=False)
    assert (s.done, s.failed) == (6, 0)
    assert (tmp_path / "out" / "logs" / "victoria.reference.npz").is_file()
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert set(runs["status"]) == {"ok"} and set(runs["source"]) == {"victoria"}
    sm = runs[runs["estimator"] == "smoother"]
    assert (sm["ate_raw"] == 0).all()  # the reference itself
    others = runs[runs["estimator"] != "smoother"]
    assert (others["ate_raw"] > 0).all() and (others["ate_raw"] < 5).all()
    assert others["mean_nis"].notna().all()
    # the report handles a sweep without truth and says so
    from validation.present.report import build_report

    build_report(tmp_path / "out", tmp_path / "rep")
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "no ground truth" in md and (tmp_path / "rep" / "trajectories_victoria.png").is_file()


@pytest.mark.parametrize("src,key", [({"duration": 1.5}, "source.duration"), ({"start": -1}, "source.start"),
                                     ({"observation_noise": "x"}, "source.observation_noise"),
                                     ({"observation_noise": "propagated"}, "source.observation_noise"),
                                     ({"noise": "calibrated", "observation_noise": "gtsam"},
                                      "source.observation_noise"),
                                     ({"noise": "loud"}, "source.noise"),
                                     ({"odometry_inflation": 0}, "source.odometry_inflation"),
                                     ({"robots": [1]}, "source.robots")])
def test_bad_victoria_source(tmp_path, src, key):
    p = tmp_path / "vp.toml"
    p.write_text(sweep_text({"kind": "victoria", **src}))
    with pytest.raises(ConfigError) as e:
        load_sweep(p)
    assert key in str(e.value)


def test_victoria_source_noise_reaches_the_log_job(tmp_path):
    """source.noise (and observation_noise with it, where it acts) reach the log job; without noise the
    configuration stays as before (no key recorded) and the loader's default applies."""
    p = tmp_path / "vp.toml"
    p.write_text(sweep_text({"kind": "victoria", "noise": "floor", "observation_noise": "propagated"}))
    cfg = load_sweep(p)
    trial = plan(cfg)[0][0]
    job = cfg.source_kind.log_job(cfg, trial)
    assert (job.noise, job.observation_noise) == ("floor", "propagated")
    p.write_text(sweep_text({"kind": "victoria"}))
    cfg = load_sweep(p)
    assert "noise" not in cfg.source
    job = cfg.source_kind.log_job(cfg, plan(cfg)[0][0])
    assert (job.noise, job.observation_noise) == (None, None)
