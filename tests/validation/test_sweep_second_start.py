"""A sweep that runs the default EKF-SLAM on a log gives its estimate to the smoother's "ekf" second
start (the EKF runs once per log); the smoother's rows equal those of the smoother running the EKF
itself, in-process and on a pool."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from sweeps import sweep_toml, write_course

from baselines import EKFSLAM, Smoother
from datasets import load_estimate, load_log
from validation.metrics import BITWISE_COLUMNS, compute_metrics
from validation.rundir.store import Store
from validation.runner import run_estimator
from validation.sweep import estimator_seed, load_sweep, plan, rng_from, run_sweep
from validation.sweep.run import second_start_chains
from validation.sweep.tasks import EstimatorJob

# restart_chi2 = 0: the second start is always made, so every smoother run uses the EKF's estimate
ESTIMATORS = [{"name": "ekf"}, {"name": "smoother", "restart_chi2": 0.0, "label": "sm"},
              {"name": "ekf", "motion_noise_scale": 2.0, "label": "ekf2"}]


@pytest.fixture(scope="module")
def swept(tmp_path_factory, tools):
    tmp = tmp_path_factory.mktemp("second_start")
    course = write_course(tmp / "small.json", tools.small_course())
    p = tmp / "sweep.toml"
    p.write_text(sweep_toml("second_start", course=course, loops=1, seeds=2, root_seed=7, keep_estimates="all",
                            estimators=ESTIMATORS))
    cfg = load_sweep(p)
    run_sweep(cfg, tmp / "serial", workers=1, progress=False)
    return cfg, tmp


def runs(root) -> pd.DataFrame:
    return pd.read_parquet(root / "runs.parquet").sort_values("task_id").reset_index(drop=True)


def test_smoother_takes_the_sweeps_ekf_estimate_and_equals_running_the_ekf_itself(swept):
    cfg, tmp = swept
    root = tmp / "serial"
    store = Store(root)
    table = runs(root).set_index("task_id")
    _, tasks = plan(cfg)
    sm = [k for k in tasks if k.estimator.label == "sm"]
    assert len(sm) == 4
    for k in sm:
        kept = load_estimate(store.estimate_path(k.task_id))
        assert kept.info["restart"] == "ekf" and kept.info["restart_ekf"] == "given"
        log = load_log(store.log_path(k.trial.log_id))
        seed = estimator_seed(cfg.root_seed, k.trial.index, k.estimator)
        own = run_estimator(k.estimator.name, k.estimator.params, log, rng_from(seed), seed=seed)
        assert own.info["restart_ekf"] == "run"
        np.testing.assert_array_equal(own.pose_mean, kept.pose_mean)
        np.testing.assert_array_equal(own.pose_cov, kept.pose_cov)
        np.testing.assert_array_equal(own.landmark_cov, kept.landmark_cov)
        assert own.info["final_error"] == kept.info["final_error"]
        s = compute_metrics(log, own, cfg.divergence_threshold).scalars
        for col in (c for c in BITWISE_COLUMNS if c in s):
            a, b = s[col], table.loc[k.task_id, col]
            assert (pd.isna(a) and pd.isna(b)) or a == b, col


def test_pool_gives_the_same_table(swept):
    cfg, tmp = swept
    run_sweep(cfg, tmp / "pool", workers=2, progress=False)
    a, b = runs(tmp / "serial"), runs(tmp / "pool")
    assert list(a["task_id"]) == list(b["task_id"])
    for col in BITWISE_COLUMNS + ("status", "log_sha256"):
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), col
        else:
            assert list(x) == list(y), col


def _job(task_id, log_id, estimator):
    return EstimatorJob(root="r", task_id=task_id, log_id=log_id, sweep_hash="h", estimator=estimator, seed={},
                        divergence_threshold=25.0, keep_estimate=False, row={})


def test_chains_only_behind_the_default_ekf_of_the_same_log():
    ekf_a, ekf2_a, ekf_b = _job("a-ekf", "a", EKFSLAM()), _job("a-ekf2", "a", EKFSLAM(motion_noise_scale=2.0)), \
        _job("b-ekf", "b", EKFSLAM())
    sm_a, sm2_a = _job("a-sm", "a", Smoother()), _job("a-sm2", "a", Smoother(robust="huber"))
    none_b, sm_c = _job("b-none", "b", Smoother(restart="none")), _job("c-sm", "c", Smoother())
    out = second_start_chains([ekf2_a, sm_a, ekf_a, sm2_a, none_b, ekf_b, sm_c])
    assert [j.task_id for j in out] == ["a-ekf2", "a-ekf", "b-none", "b-ekf", "c-sm"]
    assert [j.task_id for j in out[1].then] == ["a-sm", "a-sm2"]
    assert all(j.then == () for j in out if j.task_id != "a-ekf")
    assert out[1] == dataclasses.replace(ekf_a, then=(sm_a, sm2_a))


def test_isam2_is_never_chained():
    """iSAM2 has no second start: it stays a job of its own beside the EKF of its log (it had a copy of
    the smoother's ``second_start_estimator`` reading an attribute it lacks, and the nightly's first
    sweep with iSAM2 stopped on it)."""
    from baselines import ISAM2Smoother

    ekf, isam = _job("a-ekf", "a", EKFSLAM()), _job("a-isam2", "a", ISAM2Smoother())
    out = second_start_chains([ekf, isam])
    assert [j.task_id for j in out] == ["a-ekf", "a-isam2"] and out[0].then == ()

