"""Running a sweep: make the missing logs, run the missing estimator tasks on an executor, collect the
tables. Re-running on the same directory resumes (finished tasks are skipped); a directory holding a
different sweep (config hash) is refused; a second concurrent run on one directory is refused."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field

from datasets.errors import ConfigError
from datasets.files import write_text_atomic
from datasets.logfile import canonical_json
from datasets.version import package_version
from validation.schema import failed_row

from .config import SweepConfig
from .plan import Task, estimator_seed, log_seed, plan
from .progress import Progress
from .store import Store, code_version, library_versions
from .tasks import EstimatorJob, LogJob, estimator_task, make_log_task


@dataclass
class Summary:
    name: str
    root: str
    total: int = 0
    done: int = 0
    skipped: int = 0
    failed: int = 0
    logs_made: int = 0
    wall_s: float = 0.0
    est_time_s: float = 0.0
    task_time_s: float = 0.0
    log_time_s: float = 0.0
    workers: int = 1
    executor: str = ""
    failures: list = field(default_factory=list)

    @property
    def overhead(self) -> float:
        """Share of the worker capacity (wall x workers) not spent inside the estimators."""
        cap = self.wall_s * self.workers
        return float("nan") if cap <= 0 or self.done == 0 else max(0.0, 1.0 - self.est_time_s / cap)

    def line(self) -> str:
        ov = "" if not self.done else f", estimators {self.est_time_s:.1f} s of {self.wall_s:.1f} s x " \
                                       f"{self.workers} workers (overhead {100 * self.overhead:.1f} %)"
        logs = f", {self.logs_made} logs made in {self.log_time_s:.1f} s" if self.logs_made else ""
        return (f"sweep {self.name}: {self.total} tasks: {self.done} done, {self.skipped} skipped, "
                f"{self.failed} failed in {self.wall_s:.1f} s{ov}{logs} -> {self.root}")


def _row_base(cfg: SweepConfig, task: Task, sweep_hash: str, code: str) -> dict:
    t, e = task.trial, task.estimator
    spec = t.spec
    nan = float("nan")
    return {
        "task_id": task.task_id, "trial": t.index, "trial_id": t.trial_id, "regime": t.regime,
        "motion_scale": spec.motion_scale if spec else nan, "sensor_scale": spec.sensor_scale if spec else nan,
        "inflation": spec.inflation if spec else nan, "seed_index": t.seed_index, "root_seed": cfg.root_seed,
        "robot": t.robot, "source": cfg.kind,
        "course": (spec.course or cfg.course_info.get("name")) if cfg.kind == "simulated" else cfg.kind,
        "loops": cfg.loops if cfg.kind == "simulated" else None,
        "estimator": e.name, "label": e.label, "params": canonical_json(e.config),
        "n_particles": e.config.get("n_particles"), "weighting": e.config.get("weighting"),
        "divergence_threshold": cfg.divergence_threshold,
        "estimator_seed": canonical_json(estimator_seed(cfg.root_seed, t.index, e)),
        "config_hash": e.config_hash, "sweep_name": cfg.name, "sweep_hash": sweep_hash,
        "package_version": package_version(), "library_versions": library_versions(), "code_version": code,
    }


@dataclass(frozen=True)
class RunOptions:
    """How to run a sweep (none of it changes a number): executor choice and reporting."""

    workers: int | None = None
    scheduler: str | None = None
    scheduler_file: str | None = None
    client: object = None
    retry_failed: bool = False
    progress: bool | None = None
    stream: object = None


def run_sweep(cfg: SweepConfig, out_dir, *, workers: int | None = None, scheduler: str | None = None,
              scheduler_file: str | None = None, client=None, retry_failed: bool = False,
              progress: bool | None = None, stream=None) -> Summary:
    """Run (or resume) ``cfg`` into ``out_dir``; build runs.parquet and series.parquet at the end."""
    store = Store(out_dir)
    if store.read_manifest() is None and store.root.is_dir() and any(
            not p.name.startswith(".") for p in store.root.iterdir()):
        raise ConfigError("output directory exists, is not empty and holds no sweep manifest", path=store.root)
    opts = RunOptions(workers, scheduler, scheduler_file, client, retry_failed, progress, stream)
    with store.lock():
        return _run_sweep(cfg, store, opts)


def _log_job(cfg: SweepConfig, store: Store, log_id: str, trial) -> LogJob:
    common = {"log_id": log_id, "log_path": str(store.log_path(log_id)), "kind": cfg.kind}
    if cfg.kind == "mrclam":
        return LogJob(**common, data=cfg.source["data"], robot=trial.robot, start=cfg.source["start"],
                      duration=cfg.source["duration"])
    if cfg.kind == "victoria":
        s = cfg.source
        return LogJob(**common, start=s.get("start"), duration=s.get("duration"),
                      observation_noise=s["observation_noise"], odometry_inflation=s["odometry_inflation"])
    own = trial.spec.course  # a regime that prescribes its (built-in) course
    return LogJob(**common, course=own or cfg.course, course_digest=None if own else cfg.course_info.get("digest"),
                  regime=trial.spec,
                  loops=cfg.loops, seed=log_seed(cfg.root_seed, trial.index))


def _manifest(cfg: SweepConfig, trials, tasks, code: str) -> dict:
    return {"name": cfg.name, "package_version": package_version(), "code_version": code,
            "library_versions": json.loads(library_versions()), "n_trials": len(trials), "n_tasks": len(tasks),
            "trials": [{"trial": t.index, "trial_id": t.trial_id, "regime": t.regime,
                        "seed_index": t.seed_index, "log_id": t.log_id} for t in trials],
            "tasks": [{"task_id": k.task_id, "trial_id": k.trial.trial_id, "label": k.estimator.label}
                      for k in tasks]}


def _run_sweep(cfg: SweepConfig, store: Store, opts: RunOptions) -> Summary:
    from .executors import make_executor

    t_start = time.perf_counter()
    stream = opts.stream or sys.stderr
    sweep_hash = cfg.sweep_hash
    trials, tasks = plan(cfg)
    code = code_version()
    store.open(sweep_hash, cfg.resolved(), _manifest(cfg, trials, tasks, code), cfg.text)

    finished = store.finished(sweep_hash)
    if opts.retry_failed:
        finished = {k: v for k, v in finished.items() if v.get("status") == "ok"}
    todo = [k for k in tasks if k.task_id not in finished]
    summary = Summary(cfg.name, str(store.root), total=len(tasks), skipped=len(tasks) - len(todo))

    executor = make_executor(opts.workers, opts.scheduler, opts.scheduler_file, opts.client)
    summary.workers, summary.executor = executor.workers, executor.describe()

    def record_failure(task_id, base, error):
        store.write_result(task_id, sweep_hash, failed_row(base, error), None)
        summary.failed += 1
        summary.failures.append((task_id, error))

    try:
        # phase 1: the logs the remaining tasks need
        need = {k.trial.log_id: k.trial for k in todo}
        jobs = [_log_job(cfg, store, log_id, t) for log_id, t in need.items() if not store.log_path(log_id).exists()]
        bad_logs = {}
        if jobs:
            prog = Progress(len(jobs), f"{cfg.name} logs", stream, enabled=opts.progress)
            for job, res, exc in executor.run(make_log_task, jobs):
                if exc is not None:
                    bad_logs[job.log_id] = f"{type(exc).__name__}: {exc}"
                else:
                    summary.log_time_s += res["time_s"]
                    summary.logs_made += not res["skipped"]
                prog.update(exc is not None)
            prog.close()
        # phase 2: the estimator tasks
        keep = cfg.keep_estimates
        ejobs = []
        for k in todo:
            base = _row_base(cfg, k, sweep_hash, code)
            if k.trial.log_id in bad_logs:
                summary.done += 1
                record_failure(k.task_id, base, f"making the log failed: {bad_logs[k.trial.log_id]}")
                continue
            ejobs.append(EstimatorJob(
                root=str(store.root), task_id=k.task_id, log_id=k.trial.log_id, sweep_hash=sweep_hash,
                params=k.estimator.params, seed=estimator_seed(cfg.root_seed, k.trial.index, k.estimator),
                divergence_threshold=cfg.divergence_threshold,
                keep_estimate=keep == "all" or (keep == "first" and k.trial.seed_index == 0), row=base))
        prog = Progress(len(ejobs), f"{cfg.name}", stream, enabled=opts.progress)
        for job, res, exc in executor.run(estimator_task, ejobs):
            summary.done += 1
            if exc is not None:  # the worker itself died (the task function catches estimator errors)
                record_failure(job.task_id, job.row, f"worker failed: {type(exc).__name__}: {exc}")
                prog.update(True)
                continue
            summary.est_time_s += res["est_time_s"]
            summary.task_time_s += res["task_time_s"]
            failed = res["status"] != "ok"
            if failed:
                summary.failed += 1
                doc = store.read_result(job.task_id, sweep_hash)
                summary.failures.append((job.task_id, doc["row"]["error"] if doc else "?"))
            prog.update(failed)
        prog.close()
    finally:
        executor.close()
    store.collect(sweep_hash)
    summary.wall_s = time.perf_counter() - t_start
    record = {k: v for k, v in summary.__dict__.items() if k != "failures"}
    record.update(overhead=summary.overhead, failures=[t for t, _ in summary.failures],
                  finished=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), code_version=code)
    write_text_atomic(store.root / "last_run.json", json.dumps(record, indent=1) + "\n")
    return summary


def load_config_for(store_dir) -> dict:
    """The resolved configuration stored in a sweep directory."""
    return json.loads(Store(store_dir).config_path.read_text())
