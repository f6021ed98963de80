"""What a worker runs: making one trial's log, and one estimator config on one trial's log.

A log without ground truth (``source.kind = "victoria"``) is judged against a reference: making the
log also runs the GTSAM smoother (default config) on it and writes its estimate beside the log
(``<log>.reference.npz``); every estimator's metrics are then :func:`validation.judge.metrics
.reference_view`'s (the same keys, relative to the smoother; see that module).

Jobs are frozen dataclasses of plain values, so they pickle for process pools and dask; the task
functions are top-level and write their own files into the sweep directory (atomically), returning a
small summary to the orchestrator.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from datasets import load_course, load_estimate, load_log, save_estimate, save_log
from datasets.files import is_environment_fault, write_text_atomic
from validation.judge.metrics import compute_metrics, reference_view
from validation.schema import failed_row

from .config import RegimeSpec
from .plan import rng_from
from .store import Store


@dataclass(frozen=True)
class LogJob:
    """Make (simulate, or load from real data) the log of one trial and write it to ``log_path``."""

    log_id: str
    log_path: str
    kind: str  # "simulated" | "mrclam" | "victoria"
    # simulated
    seed: dict | None = None
    course: str | None = None
    course_digest: str | None = None
    regime: RegimeSpec | None = None
    loops: int = 1
    # mrclam
    data: str | None = None
    robot: int | None = None
    start: float | None = 0.0
    duration: float | None = None
    # victoria (start and duration in steps)
    observation_noise: str = "gtsam"
    odometry_inflation: float = 1.0


@dataclass(frozen=True)
class EstimatorJob:
    """Run one estimator config on one trial's log, score it, write the result file (and estimate)."""

    root: str
    task_id: str
    log_id: str
    sweep_hash: str
    params: dict
    seed: dict
    divergence_threshold: float
    keep_estimate: bool
    row: dict  # the task's identification columns (see validation.sweep.run)
    keep_diverged: bool = False  # also keep the estimate of a run that diverged (keep_estimates != "none")


_DRIVES: dict = {}  # per process: the noise-free drive of the course last simulated (same for every trial)


def _course_and_drive(spec: str, digest: str | None, loops: int):
    from datasets import Vehicle
    from datasets.simulator import drive

    key = (spec, digest, loops)
    if key not in _DRIVES:
        _DRIVES.clear()
        course = load_course(spec)
        _DRIVES[key] = (course, drive(course, loops, Vehicle()))
    course, (tc, tp) = _DRIVES[key]
    return course, (tc.copy(), tp.copy())


def make_log_task(job: LogJob) -> dict:
    """Simulate (or load, for real data) one trial's log and write it atomically."""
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
    if job.kind == "mrclam":
        from datasets.mrclam import load_mrclam

        log = load_mrclam(job.data, job.robot, start=job.start, duration=job.duration)
    elif job.kind == "victoria":
        from baselines import Smoother
        from datasets.victoria import load_victoria

        log = load_victoria(start=job.start, duration=job.duration, observation_noise=job.observation_noise,
                            odometry_inflation=job.odometry_inflation)
        save_estimate(Smoother().run(log), reference_path(path))
    else:
        from datasets import simulate

        course, trajectory = _course_and_drive(job.course, job.course_digest, job.loops)
        log = simulate(course, job.regime.regime(), loops=job.loops, rng=rng_from(job.seed), seed=job.seed,
                       trajectory=trajectory)
    save_log(log, path)
    write_text_atomic(digest_path, log.sha256 + "\n")
    return {"log_id": job.log_id, "time_s": time.perf_counter() - t0, "skipped": False, "remade": remade}


def reference_path(log_path) -> Path:
    """Where the reference estimate of a log without truth is kept."""
    p = Path(log_path)
    return p.with_name(p.stem + ".reference.npz")


def estimator_task(job: EstimatorJob) -> dict:
    """Run one estimator config on one trial's log; write its result file (and estimate) atomically."""
    from validation.runner import run_estimator

    t0 = time.perf_counter()
    store = Store(job.root)
    row = dict(job.row)
    series = None
    est_time = 0.0
    t1 = None
    try:
        log = load_log(store.log_path(job.log_id))
        row["log_sha256"] = log.sha256
        t1 = time.perf_counter()
        est = run_estimator(row["estimator"], job.params, log, rng_from(job.seed), seed=job.seed)
        est_time = time.perf_counter() - t1
        t1 = None
        if log.has_truth:
            m = compute_metrics(log, est, job.divergence_threshold)
        else:  # judged against the reference estimate made with the log
            view, est_c = reference_view(log, est, load_estimate(reference_path(store.log_path(job.log_id))))
            m = compute_metrics(view, est_c, job.divergence_threshold, check=False)
        row.update(m.scalars)
        row.update(status="ok", error=None, wall_time_s=float(est.wall_time_s), n_resamples=int(est.n_resamples))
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
                         log_sha256=row.get("log_sha256"))
        series = None
    row["task_time_s"] = time.perf_counter() - t0
    store.write_result(job.task_id, job.sweep_hash, row, series)
    return {"task_id": job.task_id, "status": row["status"], "est_time_s": est_time,
            "task_time_s": row["task_time_s"]}
