"""Running sweeps: executors agree bit for bit, SIGKILL + resume loses and duplicates nothing, half-written
files are never read, failures are recorded, the table rows equal a direct run of the same seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sweeps import sweep_toml, write_course

from datasets import load_estimate, load_log
from datasets.errors import ConfigError
from validation.metrics import BITWISE_COLUMNS as METRIC_COLUMNS
from validation.metrics import compute_metrics
from validation.rundir.store import Store
from validation.runner import run_estimator
from validation.sweep import estimator_seed, load_sweep, log_seed, plan, rng_from, run_sweep

ROOT = Path(__file__).resolve().parents[2]

def sweep_text(course, loops=1, seeds=2) -> str:
    return sweep_toml("run_test", course=course, loops=loops, seeds=seeds, root_seed=99, keep_estimates="first",
                      estimators=[{"name": "deadreckoning", "q_scale": [1.0, 4.0]}])


def make_sweep(tmp_path, tools, loops=1, seeds=2, name="sweep.toml", extra=""):
    course = write_course(tmp_path / "small.json", tools.small_course())
    p = tmp_path / name
    p.write_text(sweep_text(course, loops, seeds) + extra)
    return p


def metric_frame(root) -> pd.DataFrame:
    runs = pd.read_parquet(Path(root) / "runs.parquet").sort_values("task_id").reset_index(drop=True)
    return runs


def assert_same_metrics(a: pd.DataFrame, b: pd.DataFrame):
    assert list(a["task_id"]) == list(b["task_id"])
    for col in METRIC_COLUMNS + ("log_sha256", "estimator_seed", "config_hash", "status"):
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), col  # bit for bit, NaN included
        else:
            assert list(x) == list(y), col


@pytest.fixture(scope="module")
def reference(tmp_path_factory, tools):
    """An uninterrupted in-process run of the 2 x 2 x 2 sweep."""
    tmp = tmp_path_factory.mktemp("ref")
    cfg = load_sweep(make_sweep(tmp, tools))
    summary = run_sweep(cfg, tmp / "out", workers=1, progress=False)
    return cfg, tmp / "out", summary


def test_sweep_store_layout_and_rows(reference):
    cfg, root, summary = reference
    trials, tasks = plan(cfg)
    assert (summary.total, summary.done, summary.skipped, summary.failed) == (8, 8, 0, 0)
    for name in ("config.json", "manifest.json", "sweep.toml", "runs.parquet", "series.parquet", "last_run.json"):
        assert (root / name).is_file(), name
    last = json.loads((root / "last_run.json").read_text())
    assert (last["done"], last["failed"], last["total"]) == (8, 0, 8) and 0.0 <= last["overhead"] <= 1.0
    assert list(last["phases"]) == ["setup", "calibration", "logs", "tasks", "tables"]
    assert 0.0 < sum(last["phases"].values()) <= last["wall_s"] and summary.phases == last["phases"]
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["sweep_hash"] == cfg.sweep_hash and manifest["n_tasks"] == 8
    assert sorted(p.stem for p in (root / "logs").glob("*.npz")) == sorted(t.log_id for t in trials)
    runs = metric_frame(root)
    diverged = set(runs.loc[runs["diverged"].astype(bool), "task_id"])  # keep_estimates "first" + diverged runs
    assert sorted(p.stem for p in (root / "estimates").glob("*.npz")) == sorted(
        {k.task_id for k in tasks if k.trial.seed_index == 0} | diverged)
    assert len(runs) == 8 and runs["task_id"].is_unique
    assert set(runs["regime"]) == {"nominal", "shaky"} and set(runs["status"]) == {"ok"}
    assert runs.loc[runs.regime == "shaky", "motion_scale"].eq(3.0).all()
    assert runs["n_particles"].isna().all() and runs["code_version"].str.len().gt(0).all()
    assert runs["params"].map(json.loads).map(lambda d: d["q_scale"]).isin([1.0, 4.0]).all()
    series = pd.read_parquet(root / "series.parquet")
    assert len(series) == runs["n_epochs"].sum()
    assert set(series.columns) >= {"trial", "regime", "seed_index", "estimator", "label", "config_hash", "epoch",
                                   "time_s", "pose_nees", "position_error", "heading_error", "position_sigma"}
    # the larger assumed noise (q_scale 4) is more cautious: smaller NEES on the same logs
    g = runs.groupby("label")["mean_pose_nees"].mean()
    assert g["deadreckoning-q_scale4"] < g["deadreckoning-q_scale1"]


def test_rows_equal_a_direct_run_with_the_same_seed(reference):
    cfg, root, _ = reference
    trials, tasks = plan(cfg)
    runs = metric_frame(root).set_index("task_id")
    k = tasks[5]
    log = load_log(Store(root).log_path(k.trial.log_id))
    from datasets import load_course, simulate

    again = simulate(load_course(cfg.course), k.trial.spec.regime, cfg.loops,
                     rng_from(log_seed(cfg.root_seed, k.trial.index)), seed=log_seed(cfg.root_seed, k.trial.index))
    assert again.sha256 == log.sha256 == runs.loc[k.task_id, "log_sha256"]
    seed = estimator_seed(cfg.root_seed, k.trial.index, k.estimator)
    est = run_estimator(k.estimator.name, k.estimator.params, log, rng_from(seed), seed=seed)
    s = compute_metrics(log, est, cfg.divergence_threshold).scalars
    for key in ("ate_raw", "ate_aligned", "mean_pose_nees", "final_position_error", "nees_share_in_band"):
        assert s[key] == runs.loc[k.task_id, key]
    kept = load_estimate(Store(root).estimate_path(tasks[0].task_id))
    assert kept.seed == estimator_seed(cfg.root_seed, 0, tasks[0].estimator)


def test_resume_skips_and_different_config_is_refused(reference, tmp_path, tools):
    cfg, root, _ = reference
    before = {p.name: p.stat().st_mtime_ns for p in (root / "results").iterdir()}
    s = run_sweep(cfg, root, workers=1, progress=False)
    assert (s.done, s.skipped, s.failed) == (0, 8, 0)
    assert {p.name: p.stat().st_mtime_ns for p in (root / "results").iterdir()} == before
    other = load_sweep(make_sweep(tmp_path, tools, seeds=3))
    with pytest.raises(ConfigError, match="different sweep"):
        run_sweep(other, root, workers=1, progress=False)


def test_local_pool_and_dask_give_identical_tables(reference, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    cfg, root, _ = reference
    s = run_sweep(cfg, tmp_path / "pool", workers=2, progress=False)
    assert (s.done, s.failed) == (8, 0) and s.executor.startswith("local pool")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        # no executor arguments: DASK_SCHEDULER_ADDRESS from the environment selects the cluster
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
        s = run_sweep(cfg, tmp_path / "dask", progress=False)
    assert (s.done, s.failed) == (8, 0) and s.executor.startswith("dask") and s.workers == 2
    ref = metric_frame(root)
    assert_same_metrics(ref, metric_frame(tmp_path / "pool"))
    assert_same_metrics(ref, metric_frame(tmp_path / "dask"))
    sa = pd.read_parquet(root / "series.parquet").sort_values(["task_id", "epoch"]).reset_index(drop=True)
    sb = pd.read_parquet(tmp_path / "dask" / "series.parquet").sort_values(["task_id", "epoch"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(sa, sb, check_exact=True)


def _start_and_kill(path, out, total):
    """Run the sweep CLI in its own process group and SIGKILL the group once 3 results exist.

    Returns the number of results then, or None if the sweep ended first (a very fast machine)."""
    cmd = [sys.executable, "-m", "validation", "sweep", str(path), "-o", str(out), "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    results = out / "results"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        n = len([p for p in results.glob("*.json") if not p.name.startswith(".")]) if results.is_dir() else 0
        if n >= 3:
            break
        time.sleep(0.002)
    if proc.poll() is not None:
        out_, err = proc.communicate()
        assert proc.returncode == 0, err.decode()
        return None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = len([p for p in results.glob("*.json") if not p.name.startswith(".")])
    if done == total:  # everything had finished, the kill hit the final collection
        return None
    assert not (out / "runs.parquet").exists()
    return done


def test_sigkill_then_resume_runs_every_task_exactly_once(tmp_path, tools):
    path = make_sweep(tmp_path, tools, loops=2, seeds=6)
    cfg = load_sweep(path)
    total = len(plan(cfg)[1])
    assert total == 24
    for attempt in range(3):
        out = tmp_path / f"killed{attempt}"
        done_before = _start_and_kill(path, out, total)
        if done_before is not None:
            break
    else:
        pytest.fail("the sweep always finished before it could be killed")
    assert 3 <= done_before < total

    s = run_sweep(cfg, out, workers=2, progress=False)
    assert s.total == total and s.skipped == done_before and s.done == total - done_before and s.failed == 0
    resumed = metric_frame(out)
    assert resumed["task_id"].is_unique and len(resumed) == total
    assert sorted(resumed["task_id"]) == sorted(k.task_id for k in plan(cfg)[1])
    clean = run_sweep(cfg, tmp_path / "clean", workers=1, progress=False)
    assert clean.done == total
    assert_same_metrics(metric_frame(tmp_path / "clean"), resumed)


def test_half_written_and_temporary_files_are_never_read(reference, tmp_path):
    cfg, root, _ = reference
    import shutil

    work = tmp_path / "copy"
    shutil.copytree(root, work)
    store = Store(work)
    _, tasks = plan(cfg)
    victim = tasks[2].task_id
    full = store.result_path(victim).read_text()
    store.result_path(victim).write_text(full[: len(full) // 2])  # a torn write
    doc = json.loads(full)
    doc["row"]["ate_raw"] = -1.0  # a complete-looking document under a temporary name: must be ignored
    (work / "results" / f".{tasks[3].task_id}.json.x1y2.tmp").write_text(json.dumps(doc))
    (work / "results" / ".orphan.json").write_text(json.dumps({**doc, "task_id": "orphan"}))
    doc2 = json.loads(store.result_path(tasks[4].task_id).read_text())
    store.result_path(tasks[4].task_id).write_text(json.dumps({**doc2, "complete": False}))
    finished = store.finished(cfg.sweep_hash)
    assert victim not in finished and tasks[4].task_id not in finished and "orphan" not in finished
    assert len(finished) == 6
    # issue 14: collect names the unreadable files and builds no table from an untrustworthy store
    from datasets.errors import ConfigError

    with pytest.raises(ConfigError, match=f"2 unreadable result file.*{victim}|2 unreadable result file.*"
                                          f"{tasks[4].task_id}"):
        store.collect(cfg.sweep_hash)
    s = run_sweep(cfg, work, workers=1, progress=False)
    assert (s.done, s.skipped) == (2, 6)
    assert sorted(p.stem for p, _ in s.unreadable) == sorted([victim, tasks[4].task_id])
    assert_same_metrics(metric_frame(root), metric_frame(work))


FAILING = '''
from dataclasses import dataclass


@dataclass(frozen=True)
class Failing:
    when: str = "always"

    def run(self, log, rng):
        raise RuntimeError("boom: estimator exploded")
'''


def test_failed_task_is_recorded_and_does_not_stop_the_sweep(tmp_path, tools, monkeypatch, capsys):
    import validation.registry as reg
    from validation.cli import main

    (tmp_path / "bench_failing_est.py").write_text(FAILING)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(reg.ESTIMATORS, "failing", "bench_failing_est:Failing")
    path = make_sweep(tmp_path, tools, seeds=1, extra='[[estimators]]\nname = "failing"\n')
    status = main(["sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "1", "--no-progress"])
    cap = capsys.readouterr()
    assert status == 1  # a failed task fails the sweep (issue 16)
    assert "6 tasks: 6 done, 0 skipped, 2 failed" in cap.out
    assert "boom: estimator exploded" in cap.err
    assert "sweep: 2 of 6 tasks failed (exit 1; --allow-failures to accept)" in cap.err
    # resuming without retrying still has the failures; --allow-failures keeps the old exit status
    assert main(["sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "1", "--no-progress"]) == 1
    assert main(["sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "1", "--no-progress",
                 "--allow-failures"]) == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path / "out"), "-o", str(tmp_path / "report")]) == 0
    assert capsys.readouterr().out.startswith("report: 2 of 6 runs FAILED")
    assert "**2 of 6 runs FAILED" in (tmp_path / "report" / "summary.md").read_text()
    runs = metric_frame(tmp_path / "out")
    bad = runs[runs.estimator == "failing"]
    assert len(bad) == 2 and (bad.status == "failed").all()
    assert bad.error.str.contains("RuntimeError: boom").all() and bad.ate_raw.isna().all()
    good = runs[runs.estimator == "deadreckoning"]
    assert (good.status == "ok").all() and good.error.isna().all() and good.ate_raw.notna().all()
    # resume skips failures unless asked to retry them
    s = run_sweep(load_sweep(path), tmp_path / "out", workers=1, progress=False)
    assert (s.done, s.skipped) == (0, 6)
    s = run_sweep(load_sweep(path), tmp_path / "out", workers=1, progress=False, retry_failed=True)
    assert (s.done, s.skipped, s.failed) == (2, 4, 2)


def test_sweep_exit_status_zero_without_failures(tmp_path, tools, capsys):
    from validation.cli import main

    path = make_sweep(tmp_path, tools, seeds=1)
    assert main(["sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "1", "--no-progress"]) == 0
    assert "4 tasks: 4 done, 0 skipped, 0 failed" in capsys.readouterr().out


def test_calibration_is_timed_on_every_worker(tmp_path, tools, monkeypatch):
    from validation.rundir.calibration import calibration_seconds, read_calibration

    monkeypatch.setenv("FASTSLAM_BENCH_CALIBRATION_REPEAT", "1")
    path = make_sweep(tmp_path, tools, seeds=1)
    run_sweep(load_sweep(path), tmp_path / "out", workers=2, progress=False)
    doc = read_calibration(tmp_path / "out")
    (run,) = doc["runs"]
    assert run["workers"] == 2 and run["repeat"] == 1 and len(run["jobs"]) == 2 and run["failed"] == 0
    assert all(j["time_s"] > 0 and j["host"] and j["pid"] != os.getpid() for j in run["jobs"])
    assert calibration_seconds(tmp_path / "out", repeat=1) > 0
    # a resume with nothing to do does not calibrate again; no calibration when switched off
    run_sweep(load_sweep(path), tmp_path / "out", workers=2, progress=False)
    assert len(read_calibration(tmp_path / "out")["runs"]) == 1
    run_sweep(load_sweep(path), tmp_path / "off", workers=1, progress=False, calibration_repeat=0)
    assert read_calibration(tmp_path / "off") is None


def test_collect_verb_rebuilds_tables(reference, tmp_path, capsys):
    import shutil

    from validation.cli import main

    _, root, _ = reference
    work = tmp_path / "c"
    shutil.copytree(root, work)
    (work / "runs.parquet").unlink()
    assert main(["collect", str(work)]) == 0
    assert "8 of 8 tasks finished (0 failed)" in capsys.readouterr().out
    assert_same_metrics(metric_frame(root), metric_frame(work))
    assert main(["collect", str(tmp_path)]) == 2
    capsys.readouterr()
    assert main(["collect", str(work), "--csv"]) == 0
    assert "runs.csv" in capsys.readouterr().out
    csv = pd.read_csv(work / "runs.csv").sort_values("task_id").reset_index(drop=True)
    par = metric_frame(work)
    assert list(csv.columns) == list(par.columns) and len(csv) == len(par)
    for col in METRIC_COLUMNS:
        if par[col].dtype.kind == "f":
            np.testing.assert_allclose(csv[col].to_numpy(float), par[col].to_numpy(float), rtol=1e-15)


def test_metrics_and_export_verbs(reference, tmp_path, capsys):
    from validation.cli import main

    cfg, root, _ = reference
    _, tasks = plan(cfg)
    k = tasks[0]
    log = Store(root).log_path(k.trial.log_id)
    est = Store(root).estimate_path(k.task_id)
    assert main(["metrics", str(log), str(est), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"ate_raw", "ate_aligned", "map_rmse_raw", "map_rmse_aligned", "final_position_error",
                        "mean_pose_nees", "mean_landmark_nees", "mean_nis", "diverged", "map_ospa",
                        "n_missed_landmarks", "n_spurious_landmarks", "association_error_rate"}
    assert out["association_error_rate"] is None  # known association
    row = metric_frame(root).set_index("task_id").loc[k.task_id]
    assert out["ate_raw"] == row["ate_raw"] and out["map_rmse_raw"] is None and out["mean_nis"] is None
    assert main(["metrics", str(log), str(est)]) == 0
    assert "ate_aligned" in capsys.readouterr().out
    assert main(["export", str(log), str(est), "-o", str(tmp_path / "tum"), "--format", "tum"]) == 0
    assert (tmp_path / "tum" / "true.tum").is_file() and (tmp_path / "tum" / "estimate.tum").is_file()
    other_log = Store(root).log_path(tasks[-1].trial.log_id)
    capsys.readouterr()
    assert main(["metrics", str(other_log), str(est)]) == 2
    assert "log_sha256" in capsys.readouterr().err


def test_plain_progress_lines_off_a_terminal():
    import io

    from validation.sweep import Progress

    buf = io.StringIO()
    p = Progress(3, "demo", stream=buf, every=0.0)
    assert p.bar is None  # not a terminal: no tqdm bar
    p.update()
    p.update(failed=True)
    p.update()
    p.close()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("demo: 3/3 (100 %), 1 failed")
    quiet = io.StringIO()
    q = Progress(2, "demo", stream=quiet, every=3600.0)
    q.update()
    q.update()
    assert quiet.getvalue().count("\n") == 1  # only the final line within the period


def test_adding_estimators_and_particle_counts_changes_no_other_number(tmp_path, tools):
    """A stochastic estimator's rows are the same whether or not the sweep holds other configs."""
    pytest.importorskip("fastslam")
    from validation.registry import estimator_class

    try:
        estimator_class("fastslam1")
    except ConfigError:
        pytest.skip("fastslam1 not available in this build")
    course = write_course(tmp_path / "small.json", tools.small_course())
    head = f'name = "s"\ncourse = "{course}"\nseeds = 2\nroot_seed = 5\n[[regimes]]\nname = "high_motion"\n'
    small = head + '[[estimators]]\nname = "fastslam1"\nn_particles = [5]\n'
    big = head + ('[[estimators]]\nname = "deadreckoning"\n'
                  '[[estimators]]\nname = "fastslam1"\nn_particles = [3, 5]\n')
    (tmp_path / "a.toml").write_text(small)
    (tmp_path / "b.toml").write_text(big)
    run_sweep(load_sweep(tmp_path / "a.toml"), tmp_path / "a", workers=1, progress=False)
    run_sweep(load_sweep(tmp_path / "b.toml"), tmp_path / "b", workers=1, progress=False)
    a = metric_frame(tmp_path / "a")
    b = metric_frame(tmp_path / "b")
    b5 = b[b.label == "fastslam1-M5"].reset_index(drop=True)
    assert len(a) == len(b5) == 2
    assert_same_metrics(a, b5)
    # and the two seeds really differ (the estimator is stochastic, the logs differ)
    assert a.ate_raw.nunique() == 2


def test_a_second_sweep_on_the_same_directory_is_refused(reference, tmp_path):
    cfg, _, _ = reference
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen(  # another process holds the directory's lock, as a running sweep does
        [sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a+'); "
         "fcntl.lockf(f.fileno(), fcntl.LOCK_EX); print('locked', flush=True); time.sleep(120)", str(out / ".lock")],
        stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == b"locked"
        with pytest.raises(ConfigError, match="another sweep is running"):
            run_sweep(cfg, out, workers=1, progress=False)
    finally:
        holder.kill()
        holder.wait()
    assert not (out / "manifest.json").exists()
    s = run_sweep(cfg, out, workers=1, progress=False)  # the lock is free again
    assert s.done == 8
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty"):
        run_sweep(cfg, tmp_path / "junk", workers=1, progress=False)
    assert sorted(p.name for p in (tmp_path / "junk").iterdir()) == ["notes.txt"]
