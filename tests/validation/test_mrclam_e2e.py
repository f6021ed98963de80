"""End to end on real data: UTIAS MRCLAM Dataset 6, robot 1, the first 300 s.

Every estimator runs through ``validation.runner.run_estimator`` (the path of ``fastslam-bench run``
and of sweeps) on the log the loader makes; the GTSAM smoother's ATE is below EKF-SLAM's and both
FastSLAMs', and FastSLAM 2.0 with 100 particles beats dead reckoning. Skipped when the shared data
directory is absent.
"""

from __future__ import annotations

import numpy as np
import pytest

from datasets import Estimate, validate_estimate
from datasets.errors import ConfigError
from datasets.mrclam import DATASET6_NOISE, load_mrclam, noise_statistics
from validation.metrics import ate
from validation.runner import run_estimator

DURATION = 300.0
ESTIMATORS = {
    "fastslam1": {"n_particles": 100},
    "fastslam2": {"n_particles": 100},
    "ekf": {},
    "smoother": {},
    "isam2": {},
}
SEED = 20261213

pytestmark = pytest.mark.needs_data


@pytest.fixture(scope="module")
def log6(tools):
    if not tools.MRCLAM6.is_dir():
        pytest.skip(f"MRCLAM Dataset 6 not found at {tools.MRCLAM6}")
    return load_mrclam(tools.MRCLAM6, 1, start=0.0, duration=DURATION)


@pytest.fixture(scope="module")
def runs(log6):
    """name -> Estimate, or the exception the run raised (each estimator runs once per module)."""
    out = {}
    for i, (name, params) in enumerate(ESTIMATORS.items()):
        try:
            out[name] = run_estimator(name, params, log6, np.random.default_rng([SEED, i]), seed=SEED)
        except Exception as e:  # noqa: BLE001 - reported by the test of that estimator
            out[name] = e
    return out


def _estimate(runs, name) -> Estimate:
    r = runs[name]
    if isinstance(r, Exception):
        pytest.fail(f"{name} failed on MRCLAM Dataset 6 robot 1: {type(r).__name__}: {str(r).strip()[:300]}")
    return r


def dead_reckoning_ate(log) -> float:
    """ATE of dead reckoning: the registry's estimator, or the logged controls integrated here."""
    try:
        est = run_estimator("deadreckoning", {}, log, np.random.default_rng(0), seed=0)
        return ate(log, est)
    except ConfigError:
        model = log.motion_model
        poses = [log.start_pose]
        for u in log.controls:
            poses.append(model.step(poses[-1], u))
        poses = np.asarray(poses)[log.epochs]
        return float(np.sqrt(np.mean(np.sum((poses[:, :2] - log.true_poses[log.epochs, :2]) ** 2, axis=1))))


def test_the_log(log6):
    assert log6.header["course"] == "MRCLAM_Dataset6/Robot1"
    assert log6.n_steps == round(DURATION / log6.dt)
    m = log6.header["mrclam"]
    assert m["kept"] == len(log6.obs_step) > 300
    assert m["dropped_robot"] > 0
    # this log's own noise estimate is of the size of the dataset-wide default
    st = noise_statistics(log6)
    for key in ("sigma_v", "sigma_g", "sigma_r", "sigma_b"):
        assert 0.3 < st[key] / getattr(DATASET6_NOISE, key) < 3, key


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_every_estimator_runs(runs, log6, name):
    est = _estimate(runs, name)
    validate_estimate(est)
    np.testing.assert_array_equal(est.epochs, log6.epochs)
    assert est.log_sha256 == log6.sha256
    assert np.all(np.isfinite(est.pose_mean))
    assert len(est.landmark_ids) >= 8  # 13 landmarks are seen in these 300 s
    # a sane trajectory: within a metre and a half of Vicon on average
    assert ate(log6, est) < 1.5


def test_smoother_beats_ekf_and_fastslam(runs, log6):
    errs = {name: ate(log6, _estimate(runs, name)) for name in ("smoother", "ekf", "fastslam1", "fastslam2")}
    for other in ("ekf", "fastslam1", "fastslam2"):
        assert errs["smoother"] < errs[other], errs


def test_fastslam2_beats_dead_reckoning(runs, log6):
    fs2 = ate(log6, _estimate(runs, "fastslam2"))
    dr = dead_reckoning_ate(log6)
    assert fs2 < dr, (fs2, dr)


def test_the_mrclam_profile_and_a_short_sweep(tools, tmp_path):
    """The built-in profile parses (five robots, every estimator), and a short sweep of the same kind
    runs through the sweep engine, which calls load_mrclam with the source's start and duration."""
    from validation.cli import main as cli_main
    from validation.profiles import load_profile
    from validation.sweep import plan

    if not tools.MRCLAM6.is_dir():
        pytest.skip(f"MRCLAM Dataset 6 not found at {tools.MRCLAM6}")
    cfg = load_profile("mrclam", data=str(tools.MRCLAM6))
    assert cfg.source["robots"] == [1, 2, 3, 4, 5] and cfg.source["duration"] is None
    assert {e.name for e in cfg.estimators} >= set(ESTIMATORS)
    trials, tasks = plan(cfg)
    assert len(trials) == 5 * cfg.seeds and len(tasks) == len(trials) * len(cfg.estimators)

    toml = tmp_path / "mini.toml"
    toml.write_text(f'''name = "mrclam_mini"
seeds = 1
[source]
kind = "mrclam"
data = "{tools.MRCLAM6.resolve()}"
robots = [2, 5]
start = 30.0
duration = 20.0
[[estimators]]
name = "ekf"
[[estimators]]
name = "fastslam2"
n_particles = 10
''')
    out = tmp_path / "sweep"
    assert cli_main(["sweep", str(toml), "-o", str(out), "--workers", "1", "--no-progress"]) == 0
    import pandas as pd

    runs = pd.read_parquet(next(out.rglob("runs*.parquet")))
    assert len(runs) == 4
    assert set(runs["robot"]) == {2, 5}
    assert np.all(np.isfinite(runs["ate_raw"])) and np.all(runs["ate_raw"] < 1.0)
