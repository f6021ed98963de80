"""The baselines through the one code path of ``fastslam-bench run`` (registry -> runner -> estimate file)."""

import numpy as np
import pytest

from datasets import load_estimate, save_log
from validation.cli import main
from validation.runner import run_estimator


@pytest.fixture(scope="module")
def log_file(log_small, tmp_path_factory):
    path = tmp_path_factory.mktemp("bl") / "log.npz"
    save_log(log_small.head(400), path)
    return path


@pytest.mark.parametrize("name", ["ekf", "smoother", "isam2"])
def test_run_verb_writes_a_valid_estimate(log_file, tmp_path, capsys, name, log_small):
    out = tmp_path / f"{name}.npz"
    assert main(["run", name, str(log_file), "-o", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"{name}: final position error") and str(out) in line
    est = load_estimate(out)
    log = log_small.head(400)
    assert est.estimator == name and est.log_sha256 == log.sha256
    np.testing.assert_array_equal(est.epochs, log.epochs)
    assert est.pose_cov.shape == (len(log.epochs), 3, 3) and np.all(np.isfinite(est.pose_cov))
    assert est.wall_time_s > 0 and est.n_resamples == 0
    if name == "ekf":
        assert est.nis_value is not None and len(est.nis_value) > 0


def test_config_fields_are_settable_and_checked(log_file, tmp_path, capsys):
    out = tmp_path / "e.npz"
    assert main(["run", "ekf", str(log_file), "-o", str(out), "--set", "sensor_noise_scale=0.1"]) == 0
    assert load_estimate(out).config["sensor_noise_scale"] == 0.1
    assert main(["run", "smoother", str(log_file), "-o", str(out), "--set", "prior_sigma=-1"]) == 2
    assert "prior_sigma" in capsys.readouterr().err
    assert main(["run", "isam2", str(log_file), "-o", str(out), "--set", "no_such=1"]) == 2


def test_runner_is_deterministic(log_small):
    log = log_small.head(400)
    a = run_estimator("smoother", {}, log, np.random.default_rng(0), seed=0)
    b = run_estimator("smoother", {}, log, np.random.default_rng(99), seed=99)
    np.testing.assert_array_equal(a.pose_mean, b.pose_mean)
    np.testing.assert_array_equal(a.pose_cov, b.pose_cov)
