"""What a worker runs: making one trial's log, and one estimator config on one trial's log.

A log without ground truth (a source kind whose ``has_truth`` is false, :mod:`validation.sources`) is
judged against a reference: making the log also runs the GTSAM smoother (default config) on it and
writes its estimate beside the log (:func:`validation.sources.reference_path`); every estimator's
metrics are then :func:`validation.metrics.reference_view`'s (the same keys, relative to the
smoother; see that module).

Jobs are frozen dataclasses of plain values and the configured objects the sweep file resolved to (the
regime in the source's log job, the estimator instance whose configuration was hashed), so they pickle
for process pools and dask and the worker looks nothing up again; the task functions are top-level and
write their own files into the sweep directory (atomically), returning a small summary to the
orchestrator.

**One estimate as another's second start.** An estimator that offers ``second_start_estimator()``
(the GTSAM smoother: the default EKF-SLAM, whose estimate seeds its "ekf" second start) is given that
estimate when the sweep runs the same estimator on the same trial: the planner puts the smoother's job
in the EKF job's ``then``, the worker runs the EKF job as usual (its own result file) and then each
job of ``then`` with the EKF's estimate as ``second_start``, so the EKF runs once per log. The
smoother's estimate is the same as when it runs the EKF itself (the EKF is deterministic).

**Logs read once per worker.** A worker keeps the last ``LOG_CACHE`` logs it read (keyed by path,
inode, size and modification time, so a log made again is read again), their arrays made read-only:
a trial's tasks share one validated log and its cached digest, and an estimator that wrote into a
log's arrays would fail instead of changing the next task's input.
"""

from __future__ import annotations

import os
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from datasets import load_estimate, load_log, save_estimate, save_log
from datasets.files import is_environment_fault, write_text_atomic
from validation.metrics import compute_metrics, failed_row, reference_view
from validation.rundir.store import Store
from validation.sources import reference_path, rng_from

#: logs a worker keeps in memory (a trial's tasks are submitted one after the other)
LOG_CACHE = 2
_logs: OrderedDict = OrderedDict()


def cached_log(path):
    """The log at ``path``, read (and validated) once per worker while the file stays the same."""
    st = os.stat(path)
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    log = _logs.get(key)
    if log is None:
        log = load_log(path)
        for a in log.arrays().values():
            a.setflags(write=False)
        _logs[key] = log
        while len(_logs) > LOG_CACHE:
            _logs.popitem(last=False)
    else:
        _logs.move_to_end(key)
    return log


@dataclass(frozen=True)
class LogJob:
    """Make one trial's log (``source``: the source kind's log job, ``make(path) -> Log``) and write it
    to ``log_path`` with its digest."""

    log_id: str
    log_path: str
    source: object


@dataclass(frozen=True)
class EstimatorJob:
    """Run one estimator config on one trial's log, score it, write the result file (and estimate)."""

    root: str
    task_id: str
    log_id: str
    sweep_hash: str
    estimator: object  # the configured instance (validation.sweep.config.EstimatorSpec.estimator)
    seed: dict
    divergence_threshold: float
    keep_estimate: bool
    row: dict  # the task's identification columns (see validation.sweep.run)
    keep_diverged: bool = False  # also keep the estimate of a run that diverged (keep_estimates != "none")
    #: jobs of the same trial run next in the same worker, given this job's estimate as ``second_start``
    then: tuple = ()


def make_log_task(job: LogJob) -> dict:
    """Make one trial's log (simulate it, or load it from real data) and write it atomically."""
    t0 = time.perf_counter()
    path = Path(job.log_path)
    digest_path = path.with_suffix(".sha256")
    remade = False
    if path.exists():  # kept only if its content matches the digest written with it
        try:
            if load_log(path).sha256 == digest_path.read_text().strip():
                return {"log_id": job.log_id, "time_s": 0.0, "skipped": True}
        except (OSError, ValueError):  # LogFormatError is a ValueError
            pass
        remade = True
    log = job.source.make(path)
    save_log(log, path)
    write_text_atomic(digest_path, log.sha256 + "\n")
    return {"log_id": job.log_id, "time_s": time.perf_counter() - t0, "skipped": False, "remade": remade}


def estimator_task(job: EstimatorJob) -> dict:
    """Run one estimator config on one trial's log; write its result file (and estimate) atomically.
    Then the jobs of ``job.then``, each given this job's estimate as ``second_start`` (none if it
    failed); their summaries are the returned summary's ``then``."""
    summary, est = _run_job(job)
    if job.then:
        summary["then"] = [_run_job(j, est)[0] for j in job.then]
    return summary


def _run_job(job: EstimatorJob, second_start=None) -> tuple[dict, object]:
    """(summary, estimate or None if the run failed) of one estimator job."""
    from validation.runner import run_configured

    t0 = time.perf_counter()
    store = Store(job.root)
    row = dict(job.row)
    series = None
    est_time = 0.0
    t1 = None
    est = None
    try:
        log = cached_log(store.log_path(job.log_id))
        row["log_sha256"] = log.sha256
        t1 = time.perf_counter()
        est = run_configured(row["estimator"], job.estimator, log, rng_from(job.seed), seed=job.seed,
                             second_start=second_start)
        est_time = time.perf_counter() - t1
        t1 = None
        if log.has_truth:
            m = compute_metrics(log, est, job.divergence_threshold)
        else:  # judged against the reference estimate made with the log
            view, est_c = reference_view(log, est, load_estimate(reference_path(store.log_path(job.log_id))))
            m = compute_metrics(view, est_c, job.divergence_threshold, check=False)
        row.update(m.scalars)
        res = est.info["resources"]
        row.update(status="ok", error=None, wall_time_s=float(est.wall_time_s), cpu_time_s=res["cpu_time_s"],
                   peak_rss_mb=res["peak_rss_mb"], n_resamples=int(est.n_resamples))
        series = m.series
        if job.keep_estimate or (job.keep_diverged and m.scalars["diverged"]):  # the report draws diverged runs
            save_estimate(est, store.estimate_path(job.task_id))
    except Exception as e:  # noqa: BLE001 - a failing estimator is recorded, the sweep goes on
        if is_environment_fault(e):  # a full disk is no result of the estimator: the sweep stops
            raise
        if t1 is not None:  # the estimator itself raised: its time is still estimator time
            est_time = time.perf_counter() - t1
        tb = traceback.format_exception(type(e), e, e.__traceback__)
        row = failed_row(row, f"{type(e).__name__}: {e}\n{''.join(tb[-6:])}".strip(),
                         log_sha256=row.get("log_sha256"), **getattr(e, "resources", {}))
        series = None
        est = None
    row["task_time_s"] = time.perf_counter() - t0
    store.write_result(job.task_id, job.sweep_hash, row, series)
    return {"task_id": job.task_id, "status": row["status"], "est_time_s": est_time,
            "task_time_s": row["task_time_s"]}, est
