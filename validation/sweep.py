"""Monte Carlo sweeps: a TOML file (or a named profile) -> trials x estimator configs -> the store.

Sweep file (every key optional unless marked; unknown keys are refused, named)::

    name = "ci"                 # default: the file's stem
    description = "..."         # free text, ignored
    course = "default"          # built-in course name or a .json/.mat file; CLI --course overrides
    loops = 1
    seeds = 10                  # seed indices 0..seeds-1
    root_seed = 20261213        # default 0
    divergence_threshold = 10.0 # metres: a run whose position error exceeds it at any epoch (or whose
                                # output is non-finite) is diverged
    keep_estimates = "first"    # "first" (seed index 0 of every regime) | "all" | "none"
    [source]                    # optional, default kind = "simulated"
    kind = "simulated"          # or "mrclam": data = DIR (CLI --data overrides), robots = [1, ..., 5],
                                # start = 0.0, duration = seconds (default: to the end)
    [[regimes]]                 # required for simulated sources, refused for mrclam
    name = "nominal"            # a built-in regime (optionally with inflation = F) ...
    [[regimes]]
    name = "motion_x2"          # ... or inline: motion_scale, sensor_scale, inflation (default 1 each)
    motion_scale = 2.0
    [[estimators]]              # required, at least one
    name = "fastslam2"          # a registry name
    n_particles = [1, 100]      # a list is a grid axis; a scalar is fixed; keys are config fields
    weighting = ["marginal", "ratio"]
    regimes = ["nominal"]       # optional: only these regimes (default all)
    label = "fs2"               # optional label prefix (default: the estimator name)

File paths (course, data) are taken relative to the working directory if they exist there, else
relative to the sweep file's directory.

Labels: the prefix, then ``M<n>`` for ``n_particles`` (grid or fixed), then one token per other grid
axis (the value for strings, ``<key><value>`` otherwise), joined by "-": ``fastslam2-M100-marginal``.
Labels must be unique in a sweep (give ``label`` to tell apart entries that would collide).

Trials and seeds (shared/DESIGN.md section 2). Trial index ``i = seed_index * n_regimes + r`` (r = the
regime's position), so adding seeds keeps every existing trial. Its log is simulated from
``np.random.default_rng(SeedSequence(root_seed, spawn_key=(i,)))``. An estimator config with
``h = config_hash(name, full config)`` draws from ``SeedSequence(root_seed, spawn_key=(i, h1, h2))``
where h1, h2 are the first two 32-bit words of h. Neither depends on what else the sweep holds.
For ``kind = "mrclam"`` the "regimes" are the robots (regime = "robot<N>"), every seed index of a
robot uses that robot's one log, and seeds vary only the estimators' streams.

A task = one estimator config on one trial. The sweep first makes the missing logs, then runs the
missing estimator tasks; each writes its result file atomically (see validation/store.py). Re-running
on the same directory resumes; a directory holding a different sweep (config hash) is refused.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datasets import REGIMES, get_regime, load_course, load_log, make_regime, save_estimate, save_log
from datasets.errors import BenchError, ConfigError
from datasets.logfile import canonical_json

from .metrics import DEFAULT_DIVERGENCE_THRESHOLD, compute_metrics
from .registry import ESTIMATORS, config_hash, estimator_config, make_estimator
from .store import Store, code_version, library_versions, package_version

TOP_KEYS = ("name", "description", "course", "loops", "seeds", "root_seed", "divergence_threshold",
            "keep_estimates", "source", "regimes", "estimators")
SOURCE_KEYS = {"simulated": ("kind",), "mrclam": ("kind", "data", "robots", "start", "duration")}
REGIME_KEYS = ("name", "motion_scale", "sensor_scale", "inflation")
ENTRY_KEYS = ("name", "regimes", "label")
KEEP = ("first", "all", "none")
_SAFE = re.compile(r"^[A-Za-z0-9_.+=-]+$")
MRCLAM_ROBOTS = (1, 2, 3, 4, 5)


# ------------------------------------------------------------------------------------ configuration


@dataclass(frozen=True)
class RegimeSpec:
    name: str
    motion_scale: float
    sensor_scale: float
    inflation: float

    def regime(self):
        if self.name in REGIMES and (self.motion_scale, self.sensor_scale) == REGIMES[self.name]:
            return replace(get_regime(self.name, self.inflation), name=self.name)
        return make_regime(self.motion_scale, self.sensor_scale, self.inflation, name=self.name)


@dataclass(frozen=True)
class EstimatorSpec:
    name: str
    label: str
    params: dict  # as given in the sweep file
    config: dict  # the full configuration (defaults filled in)
    config_hash: str
    regimes: tuple | None  # restriction, or None for all

    def seed_words(self) -> tuple[int, int]:
        return int(self.config_hash[:8], 16), int(self.config_hash[8:16], 16)


@dataclass(frozen=True)
class SweepConfig:
    name: str
    course: str
    loops: int
    seeds: int
    root_seed: int
    divergence_threshold: float
    keep_estimates: str
    source: dict
    regimes: tuple[RegimeSpec, ...]
    estimators: tuple[EstimatorSpec, ...]
    description: str = ""
    path: str | None = None
    text: str | None = None
    course_info: dict = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.source["kind"]

    def regime_names(self) -> list[str]:
        if self.kind == "mrclam":
            return [f"robot{r}" for r in self.source["robots"]]
        return [r.name for r in self.regimes]

    def resolved(self) -> dict:
        """The resolved configuration (JSON-able). ``hashed()`` is the part that identifies the sweep."""
        d = self.hashed()
        d["description"] = self.description
        d["path"] = self.path
        if self.kind == "simulated":
            d["course_path"] = self.course
        else:
            d["source"] = {**d["source"], "data": self.source.get("data")}
        return d

    def hashed(self) -> dict:
        src = {k: v for k, v in self.source.items() if k != "data"}
        d = {
            "name": self.name, "loops": self.loops, "seeds": self.seeds, "root_seed": self.root_seed,
            "divergence_threshold": self.divergence_threshold, "keep_estimates": self.keep_estimates,
            "source": src,
            "estimators": [{"name": e.name, "label": e.label, "config": e.config, "config_hash": e.config_hash,
                            "regimes": list(e.regimes) if e.regimes is not None else None}
                           for e in self.estimators],
        }
        if self.kind == "simulated":
            d["course"] = self.course_info
            d["regimes"] = [r.__dict__ for r in self.regimes]
        return d

    @property
    def sweep_hash(self) -> str:
        import hashlib

        return hashlib.sha256(canonical_json(self.hashed()).encode()).hexdigest()


def _err(msg, path, fld):
    return ConfigError(msg, path=path, field=fld)


def _check_keys(d: dict, allowed, path, prefix=""):
    for key in d:
        if key not in allowed:
            raise _err(f"unknown key {key!r} (known: {', '.join(allowed)})", path, f"{prefix}{key}")


def _int(d, key, path, prefix="", default=None, minimum=None):
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(f"must be an integer, got {v!r}", path, prefix + key)
    if minimum is not None and v < minimum:
        raise _err(f"must be >= {minimum}, got {v}", path, prefix + key)
    return v


def _pos_float(d, key, path, prefix="", default=None):
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
        raise _err(f"must be a positive finite number, got {v!r}", path, prefix + key)
    return float(v)


def _str(d, key, path, prefix="", default=None):
    v = d.get(key, default)
    if not isinstance(v, str) or not v:
        raise _err(f"must be a non-empty string, got {v!r}", path, prefix + key)
    return v


def _find_path(spec: str, base: Path | None) -> str:
    """A file path: as given if it exists (relative to the working directory), else beside the sweep file."""
    p = Path(spec).expanduser()
    if p.exists() or p.is_absolute() or base is None:
        return str(p.resolve()) if p.exists() else str(p)
    q = base / p
    return str(q.resolve()) if q.exists() else str(p)


def _course_info(spec: str, path) -> dict:
    from datasets import BUILTIN_COURSES

    course = load_course(spec)
    arr = {"landmarks": course.landmarks.tolist(), "waypoints": course.waypoints.tolist(),
           "landmark_ids": course.landmark_ids.tolist(), "start": list(course.start)}
    import hashlib

    digest = hashlib.sha256(canonical_json(arr).encode()).hexdigest()
    return {"name": course.name, "builtin": spec in BUILTIN_COURSES, "digest": digest}


def _label_token(key, value) -> str:
    if key == "n_particles":
        return f"M{value}"
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f"{key}{value:g}"
    return f"{key}{value}"


def _parse_regimes(doc, path) -> tuple[RegimeSpec, ...]:
    regs = doc.get("regimes")
    if not isinstance(regs, list) or not regs:
        raise _err("needs at least one [[regimes]] entry", path, "regimes")
    out, seen = [], set()
    for i, r in enumerate(regs):
        pre = f"regimes[{i}]."
        if not isinstance(r, dict):
            raise _err("must be a table", path, f"regimes[{i}]")
        _check_keys(r, REGIME_KEYS, path, pre)
        name = _str(r, "name", path, pre)
        if not _SAFE.match(name):
            raise _err(f"regime name {name!r} may only hold letters, digits and _ . + = -", path, pre + "name")
        if name in seen:
            raise _err(f"duplicate regime {name!r}", path, pre + "name")
        seen.add(name)
        inflation = _pos_float(r, "inflation", path, pre, 1.0)
        inline = "motion_scale" in r or "sensor_scale" in r
        if not inline:
            if name not in REGIMES:
                raise _err(f"unknown regime {name!r} (built-in: {', '.join(REGIMES)}; or give motion_scale / "
                           f"sensor_scale for an inline regime)", path, pre + "name")
            m, s = REGIMES[name]
        else:
            if name in REGIMES:
                raise _err(f"{name!r} is a built-in regime name; give the inline regime another name", path,
                           pre + "name")
            m = _pos_float(r, "motion_scale", path, pre, 1.0)
            s = _pos_float(r, "sensor_scale", path, pre, 1.0)
        out.append(RegimeSpec(name, float(m), float(s), inflation))
    return tuple(out)


def _parse_estimators(doc, path, regime_names) -> tuple[EstimatorSpec, ...]:
    ents = doc.get("estimators")
    if not isinstance(ents, list) or not ents:
        raise _err("needs at least one [[estimators]] entry", path, "estimators")
    out, labels = [], {}
    for i, e in enumerate(ents):
        pre = f"estimators[{i}]."
        if not isinstance(e, dict):
            raise _err("must be a table", path, f"estimators[{i}]")
        name = _str(e, "name", path, pre)
        if name not in ESTIMATORS:
            raise _err(f"unknown estimator {name!r} (known: {', '.join(ESTIMATORS)})", path, pre + "name")
        only = e.get("regimes")
        if only is not None:
            if not isinstance(only, list) or not only or not all(isinstance(x, str) for x in only):
                raise _err("must be a non-empty list of regime names", path, pre + "regimes")
            for x in only:
                if x not in regime_names:
                    raise _err(f"unknown regime {x!r} (this sweep's: {', '.join(regime_names)})", path,
                               pre + "regimes")
            only = tuple(x for x in regime_names if x in only)
        prefix = e.get("label", name)
        if not isinstance(prefix, str) or not prefix or not _SAFE.match(prefix):
            raise _err(f"label must be a non-empty string of letters, digits and _ . + = -, got {prefix!r}", path,
                       pre + "label")
        params = {k: v for k, v in e.items() if k not in ENTRY_KEYS}
        axes = [(k, v) for k, v in params.items() if isinstance(v, list)]
        for k, v in axes:
            if not v:
                raise _err("an empty grid axis", path, pre + k)
        fixed = {k: v for k, v in params.items() if not isinstance(v, list)}
        for combo in itertools.product(*[v for _, v in axes]) if axes else [()]:
            p = {**fixed, **{k: c for (k, _), c in zip(axes, combo, strict=True)}}
            try:
                est = make_estimator(name, p)
            except ConfigError as err:
                bad = err.field.split(".")[-1] if err.field and err.field.count(".") >= 2 else None
                raise _err(err.detail, path, pre + bad if bad else f"estimators[{i}]") from None
            cfg = estimator_config(est)
            tokens = [prefix]
            if "n_particles" in p:
                tokens.append(_label_token("n_particles", p["n_particles"]))
            tokens += [_label_token(k, p[k]) for k, _ in axes if k != "n_particles"]
            label = "-".join(str(t) for t in tokens)
            if not _SAFE.match(label):
                raise _err(f"label {label!r} would not be a safe file name; give a label", path, pre + "label")
            if label in labels:
                raise _err(f"label {label!r} is already used by estimators[{labels[label]}]; give a distinct label",
                           path, pre + "label")
            labels[label] = i
            out.append(EstimatorSpec(name, label, p, _plain_cfg(cfg), config_hash(name, _plain_cfg(cfg)), only))
    return tuple(out)


def _plain_cfg(cfg: dict) -> dict:
    return json.loads(json.dumps(cfg, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def parse_sweep(doc: dict, path=None, text: str | None = None, course: str | None = None,
                data: str | None = None) -> SweepConfig:
    """Validate a parsed sweep document and resolve it (CLI overrides ``course`` and ``data``)."""
    if not isinstance(doc, dict):
        raise _err("top level must be a table", path, None)
    _check_keys(doc, TOP_KEYS, path)
    base = Path(path).resolve().parent if path else None
    name = _str(doc, "name", path, default=Path(path).stem if path else "sweep")
    if not _SAFE.match(name):
        raise _err(f"sweep name {name!r} may only hold letters, digits and _ . + = -", path, "name")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise _err("must be a string", path, "description")
    loops = _int(doc, "loops", path, default=1, minimum=1)
    seeds = _int(doc, "seeds", path, default=1, minimum=1)
    root_seed = _int(doc, "root_seed", path, default=0, minimum=0)
    thr = _pos_float(doc, "divergence_threshold", path, default=DEFAULT_DIVERGENCE_THRESHOLD)
    keep = doc.get("keep_estimates", "first")
    if keep not in KEEP:
        raise _err(f"must be one of {', '.join(KEEP)}, got {keep!r}", path, "keep_estimates")

    src = doc.get("source", {"kind": "simulated"})
    if not isinstance(src, dict):
        raise _err("must be a table", path, "source")
    kind = src.get("kind", "simulated")
    if kind not in SOURCE_KEYS:
        raise _err(f"unknown source kind {kind!r} (known: {', '.join(SOURCE_KEYS)})", path, "source.kind")
    _check_keys(src, SOURCE_KEYS[kind], path, "source.")
    source = {"kind": kind}
    course_spec = course or doc.get("course", "default")
    if not isinstance(course_spec, str) or not course_spec:
        raise _err(f"must be a course name or file, got {course_spec!r}", path, "course")
    if not _is_builtin(course_spec):
        course_spec = _find_path(course_spec, None if course else base)
    course_info = {}
    if kind == "mrclam":
        if "regimes" in doc:
            raise _err("not used with source.kind = \"mrclam\" (the robots are the trials)", path, "regimes")
        if data is None:
            data = src.get("data")
        if data is None:
            raise _err("the MRCLAM data directory is needed (source.data or --data)", path, "source.data")
        if not isinstance(data, str):
            raise _err(f"must be a directory path, got {data!r}", path, "source.data")
        source["data"] = _find_path(data, base)
        robots = src.get("robots", list(MRCLAM_ROBOTS))
        if (not isinstance(robots, list) or not robots or len(set(robots)) != len(robots)
                or not all(isinstance(r, int) and not isinstance(r, bool) and r in MRCLAM_ROBOTS for r in robots)):
            raise _err(f"must be a list of distinct robot numbers 1..5, got {robots!r}", path, "source.robots")
        source["robots"] = list(robots)
        start = src.get("start", 0.0)
        if isinstance(start, bool) or not isinstance(start, int | float) or not math.isfinite(start) or start < 0:
            raise _err(f"must be a finite number >= 0, got {start!r}", path, "source.start")
        source["start"] = float(start)
        source["duration"] = None if src.get("duration") is None else _pos_float(src, "duration", path, "source.")
        regimes = ()
        regime_names = [f"robot{r}" for r in robots]
    else:
        try:
            course_info = _course_info(course_spec, path)
        except BenchError as e:
            raise _err(f"cannot load course: {e}", path, "course") from None
        regimes = _parse_regimes(doc, path)
        regime_names = [r.name for r in regimes]
    estimators = _parse_estimators(doc, path, regime_names)
    return SweepConfig(name, course_spec, loops, seeds, root_seed, thr, keep, source, regimes, estimators,
                       description, None if path is None else str(path), text, course_info)


def _is_builtin(spec: str) -> bool:
    from datasets import BUILTIN_COURSES

    return spec in BUILTIN_COURSES


def load_sweep(path, course: str | None = None, data: str | None = None) -> SweepConfig:
    """Read and validate a sweep TOML file (ConfigError names the file and the key)."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise _err("not a UTF-8 text file", path, None) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _err(f"not valid TOML: {e}", path, None) from None
    return parse_sweep(doc, path, text, course, data)


# ------------------------------------------------------------------------------------------ planning


@dataclass(frozen=True)
class Trial:
    index: int
    trial_id: str
    regime: str
    seed_index: int
    log_id: str
    robot: int | None = None
    spec: RegimeSpec | None = None


@dataclass(frozen=True)
class Task:
    task_id: str
    trial: Trial
    estimator: EstimatorSpec


def plan(cfg: SweepConfig) -> tuple[list[Trial], list[Task]]:
    """Every trial and every (trial, estimator config) task of the sweep, in a stable order."""
    trials = []
    if cfg.kind == "mrclam":
        robots = cfg.source["robots"]
        for s in range(cfg.seeds):
            for r, robot in enumerate(robots):
                i = s * len(robots) + r
                trials.append(Trial(i, f"t{i:04d}-robot{robot}-s{s:04d}", f"robot{robot}", s, f"robot{robot}",
                                    robot=robot))
    else:
        for s in range(cfg.seeds):
            for r, spec in enumerate(cfg.regimes):
                i = s * len(cfg.regimes) + r
                tid = f"t{i:04d}-{spec.name}-s{s:04d}"
                trials.append(Trial(i, tid, spec.name, s, tid, spec=spec))
    tasks = [Task(f"{t.trial_id}--{e.label}", t, e) for t in trials for e in cfg.estimators
             if e.regimes is None or t.regime in e.regimes]
    return trials, tasks


def estimator_seed(root_seed: int, trial_index: int, spec: EstimatorSpec) -> dict:
    h1, h2 = spec.seed_words()
    return {"root": int(root_seed), "spawn_key": [int(trial_index), h1, h2]}


def log_seed(root_seed: int, trial_index: int) -> dict:
    return {"root": int(root_seed), "spawn_key": [int(trial_index)]}


def rng_from(seed: dict) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed["root"], spawn_key=tuple(seed["spawn_key"])))


# ------------------------------------------------------------------------------- the task functions
# Top-level functions of plain dicts, so that they pickle for process pools and dask.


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


def make_log_task(job: dict) -> dict:
    """Simulate (or load, for real data) one trial's log and write it atomically."""
    t0 = time.perf_counter()
    path = Path(job["log_path"])
    if path.exists():
        return {"log_id": job["log_id"], "time_s": 0.0, "skipped": True}
    if job["kind"] == "mrclam":
        from datasets.mrclam import load_mrclam

        log = load_mrclam(job["data"], job["robot"], start=job["start"], duration=job["duration"])
    else:
        from datasets import simulate

        course, trajectory = _course_and_drive(job["course"], job.get("course_digest"), job["loops"])
        spec = RegimeSpec(**job["regime"])
        seed = job["seed"]
        log = simulate(course, spec.regime(), loops=job["loops"], rng=rng_from(seed), seed=seed,
                       trajectory=trajectory)
    save_log(log, path)
    return {"log_id": job["log_id"], "time_s": time.perf_counter() - t0, "skipped": False}


def _failed_metrics() -> dict:
    nan = float("nan")
    keys = ("ate_raw", "ate_aligned", "map_rmse_raw", "map_rmse_aligned", "final_position_error",
            "final_heading_error", "max_position_error", "mean_pose_nees", "median_pose_nees",
            "mean_landmark_nees", "mean_nis",
            "nees_share_in_band", "nees_share_below", "nees_share_above", "align_theta")
    return {**{k: nan for k in keys}, "n_nees_undefined": None, "n_nees_inf": None, "n_epochs": 0,
            "n_landmarks_est": None, "n_nis": None, "diverged": False}


def estimator_task(job: dict) -> dict:
    """Run one estimator config on one trial's log; write its result file (and estimate) atomically."""
    from .runner import run_estimator

    t0 = time.perf_counter()
    store = Store(job["root"])
    row = dict(job["row"])
    series = None
    est_time = 0.0
    t1 = None
    try:
        log = load_log(store.log_path(job["log_id"]))
        row["log_sha256"] = log.sha256
        t1 = time.perf_counter()
        est = run_estimator(row["estimator"], job["params"], log, rng_from(job["seed"]), seed=job["seed"])
        est_time = time.perf_counter() - t1
        t1 = None
        m = compute_metrics(log, est, job["divergence_threshold"])
        row.update(m.scalars)
        row.update(status="ok", error=None, wall_time_s=float(est.wall_time_s), n_resamples=int(est.n_resamples))
        series = m.series
        if job["keep_estimate"]:
            save_estimate(est, store.estimate_path(job["task_id"]))
    except Exception as e:  # noqa: BLE001 - a failing estimator is recorded, the sweep goes on
        if t1 is not None:  # the estimator itself raised: its time is still estimator time
            est_time = time.perf_counter() - t1
        tb = traceback.format_exception(type(e), e, e.__traceback__)
        row.update(_failed_metrics())
        row.update(status="failed", error=f"{type(e).__name__}: {e}\n{''.join(tb[-6:])}".strip(),
                   wall_time_s=float("nan"), n_resamples=0)
        row.setdefault("log_sha256", None)
        series = None
    row["task_time_s"] = time.perf_counter() - t0
    store.write_result(job["task_id"], job["sweep_hash"], row, series)
    return {"task_id": job["task_id"], "status": row["status"], "est_time_s": est_time,
            "task_time_s": row["task_time_s"]}


# ------------------------------------------------------------------------------------------ running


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


class Progress:
    """tqdm bar on a terminal; otherwise a plain line at most every ``every`` seconds (and at the end)."""

    def __init__(self, total: int, desc: str, stream=None, every: float = 10.0, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.total, self.desc, self.every = total, desc, every
        self.n = self.failed = 0
        self.t0 = self.last = time.monotonic()
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.enabled = enabled if enabled is not None else True
        self.bar = None
        if self.enabled and tty and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, file=self.stream, unit="task", dynamic_ncols=True)

    def update(self, failed: bool = False):
        self.n += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.update(1)
            if failed:
                self.bar.set_postfix(failed=self.failed)
            return
        now = time.monotonic()
        if self.enabled and (now - self.last >= self.every or self.n == self.total):
            self.last = now
            el = now - self.t0
            eta = el / self.n * (self.total - self.n) if self.n else float("nan")
            print(f"{self.desc}: {self.n}/{self.total} ({100 * self.n / max(self.total, 1):.0f} %), "
                  f"{self.failed} failed, {el:.0f} s elapsed, ETA {eta:.0f} s", file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _row_base(cfg: SweepConfig, task: Task, sweep_hash: str, code: str) -> dict:
    t, e = task.trial, task.estimator
    spec = t.spec
    nan = float("nan")
    return {
        "task_id": task.task_id, "trial": t.index, "trial_id": t.trial_id, "regime": t.regime,
        "motion_scale": spec.motion_scale if spec else nan, "sensor_scale": spec.sensor_scale if spec else nan,
        "inflation": spec.inflation if spec else nan, "seed_index": t.seed_index, "root_seed": cfg.root_seed,
        "robot": t.robot, "source": cfg.kind,
        "course": cfg.course_info.get("name") if cfg.kind == "simulated" else "mrclam",
        "loops": cfg.loops if cfg.kind == "simulated" else None,
        "estimator": e.name, "label": e.label, "params": canonical_json(e.config),
        "n_particles": e.config.get("n_particles"), "weighting": e.config.get("weighting"),
        "divergence_threshold": cfg.divergence_threshold,
        "estimator_seed": canonical_json(estimator_seed(cfg.root_seed, t.index, e)),
        "config_hash": e.config_hash, "sweep_name": cfg.name, "sweep_hash": sweep_hash,
        "package_version": package_version(), "library_versions": library_versions(), "code_version": code,
    }


def run_sweep(cfg: SweepConfig, out_dir, *, workers: int | None = None, scheduler: str | None = None,
              scheduler_file: str | None = None, client=None, retry_failed: bool = False,
              progress: bool | None = None, stream=None) -> Summary:
    """Run (or resume) ``cfg`` into ``out_dir``; build runs.parquet and series.parquet at the end."""
    store = Store(out_dir)
    if store.read_manifest() is None and store.root.is_dir() and any(
            not p.name.startswith(".") for p in store.root.iterdir()):
        raise ConfigError("output directory exists, is not empty and holds no sweep manifest", path=store.root)
    with store.lock():
        return _run_sweep(cfg, store, workers, scheduler, scheduler_file, client, retry_failed, progress, stream)


def _run_sweep(cfg, store, workers, scheduler, scheduler_file, client, retry_failed, progress, stream) -> Summary:
    from .executors import make_executor

    t_start = time.perf_counter()
    stream = stream or sys.stderr
    sweep_hash = cfg.sweep_hash
    trials, tasks = plan(cfg)
    code = code_version()
    manifest = {"name": cfg.name, "package_version": package_version(), "code_version": code,
                "library_versions": json.loads(library_versions()), "n_trials": len(trials), "n_tasks": len(tasks),
                "trials": [{"trial": t.index, "trial_id": t.trial_id, "regime": t.regime,
                            "seed_index": t.seed_index, "log_id": t.log_id} for t in trials],
                "tasks": [{"task_id": k.task_id, "trial_id": k.trial.trial_id, "label": k.estimator.label}
                          for k in tasks]}
    store.open(sweep_hash, cfg.resolved(), manifest, cfg.text)

    finished = store.finished(sweep_hash)
    if retry_failed:
        finished = {k: v for k, v in finished.items() if v.get("status") == "ok"}
    todo = [k for k in tasks if k.task_id not in finished]
    summary = Summary(cfg.name, str(store.root), total=len(tasks), skipped=len(tasks) - len(todo))

    executor = make_executor(workers, scheduler, scheduler_file, client)
    summary.workers, summary.executor = executor.workers, executor.describe()
    try:
        # phase 1: the logs the remaining tasks need
        need = {k.trial.log_id: k.trial for k in todo}
        jobs = []
        for log_id, t in need.items():
            if store.log_path(log_id).exists():
                continue
            job = {"log_id": log_id, "log_path": str(store.log_path(log_id)), "kind": cfg.kind}
            if cfg.kind == "mrclam":
                job.update(data=cfg.source["data"], robot=t.robot, start=cfg.source["start"],
                           duration=cfg.source["duration"])
            else:
                job.update(course=cfg.course, course_digest=cfg.course_info.get("digest"), regime=t.spec.__dict__,
                           loops=cfg.loops,
                           seed=log_seed(cfg.root_seed, t.index))
            jobs.append(job)
        bad_logs = {}
        if jobs:
            prog = Progress(len(jobs), f"{cfg.name} logs", stream, enabled=progress)
            for job, res, exc in executor.run(make_log_task, jobs):
                if exc is not None:
                    bad_logs[job["log_id"]] = f"{type(exc).__name__}: {exc}"
                else:
                    summary.log_time_s += res["time_s"]
                    summary.logs_made += not res["skipped"]
                prog.update(exc is not None)
            prog.close()
        # phase 2: the estimator tasks
        keep = cfg.keep_estimates
        ejobs = []
        for k in todo:
            job = {"root": str(store.root), "task_id": k.task_id, "log_id": k.trial.log_id,
                   "sweep_hash": sweep_hash, "params": k.estimator.params,
                   "seed": estimator_seed(cfg.root_seed, k.trial.index, k.estimator),
                   "divergence_threshold": cfg.divergence_threshold,
                   "keep_estimate": keep == "all" or (keep == "first" and k.trial.seed_index == 0),
                   "row": _row_base(cfg, k, sweep_hash, code)}
            if k.trial.log_id in bad_logs:
                row = {**job["row"], **_failed_metrics(), "status": "failed", "wall_time_s": float("nan"),
                       "n_resamples": 0, "task_time_s": 0.0, "log_sha256": None,
                       "error": f"making the log failed: {bad_logs[k.trial.log_id]}"}
                store.write_result(k.task_id, sweep_hash, row, None)
                summary.done += 1
                summary.failed += 1
                summary.failures.append((k.task_id, row["error"]))
                continue
            ejobs.append(job)
        prog = Progress(len(ejobs), f"{cfg.name}", stream, enabled=progress)
        for job, res, exc in executor.run(estimator_task, ejobs):
            summary.done += 1
            if exc is not None:  # the worker itself died (the task function catches estimator errors)
                row = {**job["row"], **_failed_metrics(), "status": "failed", "wall_time_s": float("nan"),
                       "n_resamples": 0, "task_time_s": 0.0, "log_sha256": None,
                       "error": f"worker failed: {type(exc).__name__}: {exc}"}
                store.write_result(job["task_id"], sweep_hash, row, None)
                failed = True
            else:
                summary.est_time_s += res["est_time_s"]
                summary.task_time_s += res["task_time_s"]
                failed = res["status"] != "ok"
            if failed:
                summary.failed += 1
                doc = store.read_result(job["task_id"], sweep_hash)
                summary.failures.append((job["task_id"], doc["row"]["error"] if doc else "?"))
            prog.update(failed)
        prog.close()
    finally:
        executor.close()
    store.collect(sweep_hash)
    summary.wall_s = time.perf_counter() - t_start
    from datasets.files import write_text_atomic

    record = {k: v for k, v in summary.__dict__.items() if k != "failures"}
    record.update(overhead=summary.overhead, failures=[t for t, _ in summary.failures],
                  finished=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), code_version=code)
    write_text_atomic(store.root / "last_run.json", json.dumps(record, indent=1) + "\n")
    return summary


def load_config_for(store_dir) -> dict:
    """The resolved configuration stored in a sweep directory."""
    return json.loads(Store(store_dir).config_path.read_text())


__all__ = ["EstimatorSpec", "RegimeSpec", "Summary", "SweepConfig", "Task", "Trial", "estimator_seed",
           "estimator_task", "load_sweep", "log_seed", "make_log_task", "parse_sweep", "plan",
           "rng_from", "run_sweep"]
