"""Running a sweep: make the missing logs, run the missing estimator tasks on an executor, collect the
tables. Re-running on the same directory resumes (finished tasks are skipped); a directory holding a
different sweep (config hash) is refused; a second concurrent run on one directory is refused."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field

from datasets.errors import ConfigError
from datasets.files import environment_fault, is_environment_fault, is_fault_text, write_text_atomic
from datasets.logfile import canonical_json
from datasets.version import package_version
from validation.metrics import failed_row
from validation.rundir.calibration import append_calibration
from validation.rundir.store import Store, code_version, library_versions

from .calibration import calibrate
from .config import SweepConfig
from .plan import Task, estimator_seed, plan
from .progress import Progress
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
    #: failed results kept from earlier runs (not run again without retry_failed): (task_id, error)
    stored_failures: list = field(default_factory=list)
    #: result files found unreadable on resume (moved aside and recomputed): (path, why)
    unreadable: list = field(default_factory=list)
    logs_remade: int = 0
    #: wall seconds of the run's phases: setup (plan, open, scan), calibration (with the pool's start), logs,
    #: tasks, tables (runs.parquet and series.parquet)
    phases: dict = field(default_factory=dict)

    @property
    def overhead(self) -> float:
        """Share of the worker capacity (wall x workers) not spent inside the estimators."""
        cap = self.wall_s * self.workers
        return float("nan") if cap <= 0 or self.done == 0 else max(0.0, 1.0 - self.est_time_s / cap)

    def line(self) -> str:
        ov = "" if not self.done else f", estimators {self.est_time_s:.1f} s of {self.wall_s:.1f} s x " \
                                       f"{self.workers} workers (overhead {100 * self.overhead:.1f} %)"
        logs = f", {self.logs_made} logs made in {self.log_time_s:.1f} s" if self.logs_made else ""
        if self.logs_remade:
            logs += f" ({self.logs_remade} made again: digest mismatch)"
        stored = (f" (+{len(self.stored_failures)} failed in earlier runs, kept; --retry-failed runs them again)"
                  if self.stored_failures else "")
        bad = f", {len(self.unreadable)} unreadable result files recomputed" if self.unreadable else ""
        ph = ""
        if self.done and self.phases:
            ph = " [" + ", ".join(f"{k} {v:.1f} s" for k, v in self.phases.items()) + "]"
        return (f"sweep {self.name}: {self.total} tasks: {self.done} done, {self.skipped} skipped, "
                f"{self.failed} failed{stored}{bad} in {self.wall_s:.1f} s{ov}{logs}{ph} -> {self.root}")


def _row_base(cfg: SweepConfig, task: Task, sweep_hash: str, code: str) -> dict:
    t, e = task.trial, task.estimator
    src = cfg.source_kind.row(cfg, t)
    return {
        "task_id": task.task_id, "trial": t.index, "trial_id": t.trial_id, "regime": t.regime,
        "motion_scale": src["motion_scale"], "sensor_scale": src["sensor_scale"], "inflation": src["inflation"],
        "seed_index": t.seed_index, "root_seed": cfg.root_seed, "robot": src["robot"], "source": cfg.kind,
        "course": src["course"], "loops": src["loops"],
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
    #: run only the tasks of seed indices below this (``--until-decided``'s looks); None: all
    seed_limit: int | None = None
    calibration_repeat: int | None = None  # None: $FASTSLAM_BENCH_CALIBRATION_REPEAT or the default; 0: off


def run_sweep(cfg: SweepConfig, out_dir, *, workers: int | None = None, scheduler: str | None = None,
              scheduler_file: str | None = None, client=None, retry_failed: bool = False,
              progress: bool | None = None, stream=None, seed_limit: int | None = None,
              calibration_repeat: int | None = None) -> Summary:
    """Run (or resume) ``cfg`` into ``out_dir``; build runs.parquet and series.parquet at the end.
    ``seed_limit``: run only the seed indices below it (the tables then hold those).

    When there are tasks to run, every worker first times the calibration workload
    (:mod:`validation.sweep.calibration`, appended to ``DIR/calibration.json``)."""
    store = Store(out_dir)
    if store.read_manifest() is None and store.root.is_dir() and not store.empty_or_opened():
        raise ConfigError("output directory exists, is not empty and holds no sweep manifest", path=store.root)
    opts = RunOptions(workers, scheduler, scheduler_file, client, retry_failed, progress, stream, seed_limit,
                      calibration_repeat)
    try:
        with store.lock():
            return _run_sweep(cfg, store, opts)
    except OSError as e:
        if is_environment_fault(e):
            raise environment_fault(e, f"sweep {cfg.name}") from None
        raise


def second_start_chains(jobs: list[EstimatorJob]) -> list[EstimatorJob]:
    """``jobs`` with each job whose estimator asks for another estimator's estimate as its second start
    (``second_start_estimator()``, the smoother's EKF-SLAM) moved into the ``then`` of the job running
    an equal estimator on the same log, when there is one (:mod:`validation.sweep.tasks`)."""
    by_log: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        by_log.setdefault(job.log_id, []).append(i)
    out: list = list(jobs)
    for i, job in enumerate(jobs):
        want = getattr(job.estimator, "second_start_estimator", None)
        want = want() if callable(want) else None
        if want is None:
            continue
        for h in by_log[job.log_id]:
            head = out[h]
            if head is not None and h != i and type(head.estimator) is type(want) and head.estimator == want:
                out[h] = dataclasses.replace(head, then=(*head.then, job))
                out[i] = None
                break
    return [j for j in out if j is not None]


def _log_job(cfg: SweepConfig, store: Store, log_id: str, trial) -> LogJob:
    return LogJob(log_id, str(store.log_path(log_id)), cfg.source_kind.log_job(cfg, trial))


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

    finished, unreadable = store.scan(sweep_hash)
    # a failure an older version stored for a full disk is no result: computed again
    finished = {k: v for k, v in finished.items() if not (v.get("status") != "ok" and is_fault_text(v.get("error")))}
    for path, _ in unreadable:  # named, moved aside (dot names are ignored) and recomputed
        with contextlib.suppress(OSError):
            path.rename(path.with_name(f".unreadable.{path.name}"))
    if opts.retry_failed:
        finished = {k: v for k, v in finished.items() if v.get("status") == "ok"}
    if opts.seed_limit is not None:
        tasks = [k for k in tasks if k.trial.seed_index < opts.seed_limit]
    todo = [k for k in tasks if k.task_id not in finished]
    summary = Summary(cfg.name, str(store.root), total=len(tasks), skipped=len(tasks) - len(todo))
    summary.unreadable = unreadable
    planned = {k.task_id for k in tasks}
    summary.stored_failures = [(t, str(row.get("error") or "?")) for t, row in sorted(finished.items())
                               if t in planned and row.get("status") != "ok"]

    executor = make_executor(opts.workers, opts.scheduler, opts.scheduler_file, opts.client)
    summary.workers, summary.executor = executor.workers, executor.describe()
    mark = [t_start]

    def phase(name):
        now = time.perf_counter()
        summary.phases[name] = summary.phases.get(name, 0.0) + now - mark[0]
        mark[0] = now

    phase("setup")

    def record_failure(task_id, base, error):
        store.write_result(task_id, sweep_hash, failed_row(base, error), None)
        summary.failed += 1
        summary.failures.append((task_id, error))

    try:
        # phase 0: the calibration workload on every worker (the unit of the gate's normalised wall time)
        if todo:
            cal = calibrate(executor, opts.calibration_repeat)
            if cal is not None:
                append_calibration(store.root, cal)
            phase("calibration")
        # phase 1: the logs the remaining tasks need
        need = {k.trial.log_id: k.trial for k in todo}
        jobs = [_log_job(cfg, store, log_id, t) for log_id, t in need.items()]  # an existing log is checked
        bad_logs = {}
        if jobs:
            prog = Progress(len(jobs), f"{cfg.name} logs", stream, enabled=opts.progress)
            for job, res, exc in executor.run(make_log_task, jobs):
                if exc is not None and is_environment_fault(exc):
                    raise environment_fault(exc, f"sweep {cfg.name} while making log {job.log_id}") from None
                if exc is not None:
                    bad_logs[job.log_id] = f"{type(exc).__name__}: {exc}"
                else:
                    summary.log_time_s += res["time_s"]
                    summary.logs_made += not res["skipped"]
                    summary.logs_remade += bool(res.get("remade"))
                prog.update(exc is not None)
            prog.close()
            phase("logs")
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
                estimator=k.estimator.estimator, seed=estimator_seed(cfg.root_seed, k.trial.index, k.estimator),
                divergence_threshold=cfg.divergence_threshold,
                keep_estimate=keep == "all" or (keep == "first" and k.trial.seed_index == 0), row=base,
                keep_diverged=keep != "none"))
        prog = Progress(len(ejobs), f"{cfg.name}", stream, enabled=opts.progress)
        for head, res, exc in executor.run(estimator_task, second_start_chains(ejobs)):
            if exc is not None and is_environment_fault(exc):
                raise environment_fault(exc, f"sweep {cfg.name} at task {head.task_id}") from None
            outs = [(head, res)] + list(zip(head.then, (res or {}).get("then", [None] * len(head.then)), strict=True))
            for job, out in outs:
                summary.done += 1
                if exc is not None:  # the worker itself died (the task function catches estimator errors)
                    record_failure(job.task_id, job.row, f"worker failed: {type(exc).__name__}: {exc}")
                    prog.update(True)
                    continue
                summary.est_time_s += out["est_time_s"]
                summary.task_time_s += out["task_time_s"]
                failed = out["status"] != "ok"
                if failed:
                    summary.failed += 1
                    doc = store.read_result(job.task_id, sweep_hash)
                    summary.failures.append((job.task_id, doc["row"]["error"] if doc else "?"))
                prog.update(failed)
        prog.close()
        phase("tasks")
    finally:
        executor.close()
    store.collect(sweep_hash)
    phase("tables")
    summary.wall_s = time.perf_counter() - t_start
    record = {k: v for k, v in summary.__dict__.items() if k not in ("failures", "stored_failures", "unreadable")}
    record.update(overhead=summary.overhead, failures=[t for t, _ in summary.failures],
                  stored_failures=[t for t, _ in summary.stored_failures],
                  unreadable=[f"{p}: {why}" for p, why in summary.unreadable],
                  finished=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), code_version=code)
    write_text_atomic(store.root / "last_run.json", json.dumps(record, indent=1) + "\n")
    return summary


def load_config_for(store_dir) -> dict:
    """The resolved configuration stored in a sweep directory."""
    return json.loads(Store(store_dir).config_path.read_text())


# ---------------------------------------------------------------------------------------------------
# Seeds until decided


@dataclass
class Look:
    seeds: int
    level: float
    undecided: list
    decided: list


@dataclass
class UntilDecided:
    """What ``sweep --until-decided`` did: the looks, the seeds it stopped at, what stayed undecided."""

    name: str
    root: str
    max_seeds: int
    level: float  # the overall level; each look uses ``look_level``
    look_level: float
    looks: list = field(default_factory=list)
    summaries: list = field(default_factory=list)
    planned_looks: int = 0

    @property
    def seeds(self) -> int:
        return self.looks[-1].seeds if self.looks else 0

    @property
    def undecided(self) -> list:
        return self.looks[-1].undecided if self.looks else []

    def line(self) -> str:
        last = self.looks[-1] if self.looks else None
        if last is None:
            return f"sweep {self.name}: nothing run"
        head = (f"sweep {self.name} --until-decided: {self.seeds} seeds ({len(self.looks)} look(s), each at "
                f"level {self.look_level:.4g}: Bonferroni over {self.planned_looks} planned looks for {self.level:g} "
                "overall)")
        if not last.undecided:
            return f"{head}: every named claim and map cell decided ({len(last.decided)})"
        return f"{head}: undecided at --max-seeds {self.max_seeds}: {', '.join(last.undecided)}"


def look_sizes(start: int, max_seeds: int, batch: int) -> list[int]:
    """The seed counts of the planned looks: ``start``, ``start + batch``, ..., ``max_seeds``."""
    start = max(1, min(int(start), int(max_seeds)))
    sizes = list(range(start, int(max_seeds), max(1, int(batch)))) or [start]
    if sizes[-1] != int(max_seeds):
        sizes.append(int(max_seeds))
    return sizes


def judge_state(root, claims=None, level: float = 0.95, seed: int | None = None,
                seeds: int | None = None) -> tuple[list, list]:
    """(decided, undecided) names of a sweep directory's claims and map cells at ``level``, judged on
    the runs of the first ``seeds`` seed indices (None: every run in the directory; a resumed
    directory may hold more seeds than the look being judged).

    ``claims``: claim ids to decide (variants such as "2-ratio" follow their id); None: every claim
    that is tested; []: none (map cells only). A claim is decided when it holds or does not hold; a
    map cell when one side is better or the two are equivalent within x1.1 (BH over the map at
    ``1 - level``). A named claim that is not tested stays undecided."""
    from validation.judge import claim_map
    from validation.judge.claims import FAILS, HOLDS, NOT_TESTED, evaluate
    from validation.rundir.results import load_sweep_dir, prepare_runs
    from validation.stats import DEFAULT_SEED, report_streams

    judge_claims = claims is None or bool(claims)
    data = load_sweep_dir(root, series=judge_claims)  # the map cells need only the runs
    if seeds is not None and "seed_index" in data.runs:
        data = dataclasses.replace(data, runs=data.runs[data.runs["seed_index"] < int(seeds)].reset_index(drop=True))
        if len(data.series) and "seed_index" in data.series:
            data = dataclasses.replace(data, series=data.series[data.series["seed_index"] < int(seeds)]
                                       .reset_index(drop=True))
    seed = DEFAULT_SEED if seed is None else seed
    r_claims = report_streams(seed)[0]
    decided, undecided = [], []
    if judge_claims:
        res = evaluate(data.runs, data.series, seed=r_claims, divergence_threshold=data.divergence_threshold,
                       relative_divergence=data.relative_divergence, level=level)
        for c in res:
            named = c.id.split("-")[0] in set(claims) if claims is not None else c.verdict != NOT_TESTED
            if not named:
                continue
            (decided if c.verdict in (HOLDS, FAILS) else undecided).append(f"claim {c.id} ({c.verdict})")
    for c in claim_map.cells(prepare_runs(data.runs), seed=r_claims, level=level):
        name = f"map {c.course or '-'}/{c.regime}/M{c.n_particles}"
        (undecided if c.verdict == claim_map.UNDECIDED else decided).append(name)
    return decided, undecided


def run_until_decided(cfg: SweepConfig, out_dir, *, max_seeds: int | None = None, batch: int | None = None,
                      claims=None, level: float = 0.95, seed: int | None = None, stream=None,
                      **run_kwargs) -> UntilDecided:
    """Run ``cfg`` with ``cfg.seeds`` seeds, then ``batch`` more at a time (the next seed indices), until
    every named claim and map cell is decided or ``max_seeds`` is reached.

    The directory holds the sweep planned at ``max_seeds`` (its hash) of which only the first seeds ran;
    a seed's logs and estimator seeds depend only on its trial index, so the rows equal those of the
    fixed-seed sweep of the size it stopped at, bit for bit. The intervals it stops on keep their
    coverage under the repeated looks by the Bonferroni split: each of the L planned looks uses level
    ``1 - (1 - level) / L`` (:func:`validation.stats.look_level`)."""
    from validation.stats import look_level

    max_seeds = int(max_seeds or 4 * cfg.seeds)
    batch = int(batch or cfg.seeds)
    if max_seeds < 1 or batch < 1:
        raise ConfigError("--max-seeds and --batch must be >= 1", field="--max-seeds")
    sizes = look_sizes(cfg.seeds, max_seeds, batch)
    per = look_level(level, len(sizes))
    full = dataclasses.replace(cfg, seeds=max_seeds)
    out = UntilDecided(cfg.name, str(out_dir), max_seeds, level, per, planned_looks=len(sizes))
    stream = stream or sys.stderr
    for n in sizes:
        summary = run_sweep(full, out_dir, seed_limit=n, stream=stream, **run_kwargs)
        out.summaries.append(summary)
        decided, undecided = judge_state(out_dir, claims, per, seed, seeds=n)
        out.looks.append(Look(n, per, undecided, decided))
        print(f"look at {n} seeds: {len(decided)} decided, {len(undecided)} undecided", file=stream)
        if not undecided:
            break
    write_text_atomic(Store(out_dir).root / "until_decided.json", json.dumps({
        "seeds_run": out.seeds, "max_seeds": max_seeds, "batch": batch, "level": level, "look_level": per,
        "planned_looks": len(sizes), "rule": "Bonferroni: alpha split evenly over the planned looks",
        "looks": [lk.__dict__ for lk in out.looks]}, indent=1) + "\n")
    return out
