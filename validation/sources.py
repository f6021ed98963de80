"""Source kinds: where a sweep's logs come from, one registered entry per kind.

A sweep's ``[source]`` table names its kind (default ``simulated``). Each kind is a :class:`Source`
in :data:`SOURCES` and supplies everything the sweep needs to know about it:

* its ``[source]`` keys and their validation (:meth:`Source.parse` returns the resolved table);
* whether it takes ``[[regimes]]`` (only a simulated source: the regimes are its worlds) and the
  regime names its trials carry (:meth:`Source.regime_names`);
* its trials and their count (:meth:`Source.trials`, :meth:`Source.n_trials`; the count is what the
  size limits check, before anything is planned);
* its log job (:meth:`Source.log_job`: a frozen dataclass of plain values that pickles for process
  pools and dask) and how a log is made (the job's ``make(path)``);
* whether its logs have ground truth (``has_truth``; without it every metric is relative to the GTSAM
  smoother's estimate made with the log, :func:`reference_path`);
* its columns of the runs table (:meth:`Source.row`) and its part of the sweep's hash.

Adding a dataset kind is one new class registered here.

Trial indices (the seeding rule is :mod:`validation.sweep.plan`'s): a simulated trial of seed index s
and regime position r of block b on course c has index ``c * COURSE_STRIDE + b * REGIME_BLOCK_STRIDE +
s * n_b + r`` (``n_b`` regimes in block b), so adding seeds, appending a block of regimes or a course
moves no existing trial; further courses' regimes are named ``regime@course``. An MRCLAM trial is
(seed index, robot) with index ``s * n_robots + r``: every seed index of a robot uses that robot's one
log and the seeds vary only the estimators' streams; Victoria Park has one log and trial index s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from datasets.world import Regime

from .tomlfields import err, find_path, positive

#: trial-index offset of each further course of a ``courses`` axis (a course holds fewer trials)
COURSE_STRIDE = 1_000_000
#: regime blocks per course, and the trial-index offset of each block within a course
MAX_REGIME_BLOCKS = 100
REGIME_BLOCK_STRIDE = COURSE_STRIDE // MAX_REGIME_BLOCKS
MRCLAM_ROBOTS = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class SweepRegime:
    """A regime of a simulated sweep: the world's regime, resolved when the file is parsed (and shipped
    as is to the log job), and its block of the trial index space."""

    regime: Regime
    block: int = 0

    @property
    def name(self) -> str:
        return self.regime.name

    def hashed(self) -> dict:
        """For the sweep's hash: the regime's header, and the block only when set."""
        h = self.regime.header()
        return {**h, "block": self.block} if self.block else h


@dataclass(frozen=True)
class Trial:
    index: int
    trial_id: str
    regime: str
    seed_index: int
    log_id: str
    robot: int | None = None
    spec: SweepRegime | None = None
    course_index: int = 0


def rng_from(seed: dict):
    """The generator of a seed ``{"root": r, "spawn_key": [...]}`` (the seeding rule, :mod:`validation.sweep.plan`)."""
    import numpy as np

    return np.random.default_rng(np.random.SeedSequence(seed["root"], spawn_key=tuple(seed["spawn_key"])))


def log_seed(root_seed: int, trial_index: int) -> dict:
    """The seed of trial ``trial_index``'s log."""
    return {"root": int(root_seed), "spawn_key": [int(trial_index)]}


def reference_path(log_path) -> Path:
    """Where the reference estimate of a log without truth is kept (beside the log)."""
    p = Path(log_path)
    return p.with_name(p.stem + ".reference.npz")


class Source:
    """One source kind. Subclasses set the class attributes and override what differs."""

    kind: ClassVar[str]
    keys: ClassVar[tuple[str, ...]]
    has_truth: ClassVar[bool] = True
    #: why ``[[regimes]]`` is refused, or None if the source takes them
    no_regimes: ClassVar[str | None] = None

    def parse(self, src: dict, path, base: Path | None, data: str | None) -> dict:
        """The resolved ``[source]`` table (``src``'s keys already checked against ``keys``)."""
        return {"kind": self.kind}

    def regime_names(self, source: dict, regimes: tuple) -> list[str]:
        raise NotImplementedError

    def n_trials(self, cfg) -> int:
        raise NotImplementedError

    def trials(self, cfg) -> list[Trial]:
        raise NotImplementedError

    def log_job(self, cfg, trial: Trial):
        raise NotImplementedError

    def row(self, cfg, trial: Trial) -> dict:
        """This source's columns of a run's row."""
        nan = float("nan")
        return {"motion_scale": nan, "sensor_scale": nan, "inflation": nan, "robot": trial.robot,
                "course": self.kind, "loops": None}

    def hashed(self, cfg) -> dict:
        """What the source adds to the sweep's hashed configuration (beyond the table without data)."""
        return {}

    def resolved(self, cfg) -> dict:
        """What the source adds to the resolved configuration (beyond :meth:`hashed`)."""
        return {"source": {**{k: v for k, v in cfg.source.items() if k != "data"}, "data": cfg.source.get("data")}}

    def check_size(self, cfg, fail) -> None:
        """Source-specific size limits (``fail(message, field)`` raises)."""


_DRIVES: dict = {}  # per process: the noise-free drive of the course last simulated (same for every trial)


def _course_and_drive(spec: str, digest: str | None, loops: int):
    from datasets import Vehicle, load_course
    from datasets.simulator import drive

    key = (spec, digest, loops)
    if key not in _DRIVES:
        _DRIVES.clear()
        course = load_course(spec)
        _DRIVES[key] = (course, drive(course, loops, Vehicle()))
    course, (tc, tp) = _DRIVES[key]
    return course, (tc.copy(), tp.copy())


@dataclass(frozen=True)
class SimulatedLog:
    """Simulate one trial: ``regime`` on ``course`` for ``loops`` loops, from the trial's seed."""

    course: str
    course_digest: str | None
    regime: Regime
    loops: int
    seed: dict

    def make(self, path):
        from datasets import simulate

        course, trajectory = _course_and_drive(self.course, self.course_digest, self.loops)
        return simulate(course, self.regime, loops=self.loops, rng=rng_from(self.seed), seed=self.seed,
                        trajectory=trajectory)


class Simulated(Source):
    kind = "simulated"
    keys = ("kind",)

    def regime_names(self, source, regimes):
        return [r.name for r in regimes]

    def n_trials(self, cfg) -> int:
        return cfg.seeds * max(1, len(cfg.regimes)) * len(cfg.courses())

    def trials(self, cfg) -> list[Trial]:
        courses = cfg.courses()
        blocks: dict[int, list[SweepRegime]] = {}
        for spec in cfg.regimes:  # the parser keeps blocks non-decreasing down the list
            blocks.setdefault(spec.block, []).append(spec)
        if len(courses) > 1 and cfg.seeds * len(cfg.regimes) > COURSE_STRIDE:
            raise ValueError(f"at most {COURSE_STRIDE} trials per course")
        if set(blocks) != {0} and max(len(b) for b in blocks.values()) * cfg.seeds > REGIME_BLOCK_STRIDE:
            raise ValueError(f"at most {REGIME_BLOCK_STRIDE} trials per regime block")
        out = []
        for c, (_spec, info) in enumerate(courses):
            for b, specs in blocks.items():
                for s in range(cfg.seeds):
                    for r, spec in enumerate(specs):
                        i = c * COURSE_STRIDE + b * REGIME_BLOCK_STRIDE + s * len(specs) + r
                        reg = spec.name if c == 0 else f"{spec.name}@{info['name']}"
                        tid = f"t{i:04d}-{reg}-s{s:04d}"
                        out.append(Trial(i, tid, reg, s, tid, spec=spec, course_index=c))
        return out

    def log_job(self, cfg, trial):
        own = trial.spec.regime.course  # a regime that prescribes its (built-in) course
        spec, info = cfg.courses()[trial.course_index]
        return SimulatedLog(own or spec, None if own else info.get("digest"), trial.spec.regime, cfg.loops,
                            log_seed(cfg.root_seed, trial.index))

    def row(self, cfg, trial):
        reg = trial.spec.regime
        return {"motion_scale": reg.motion_scale, "sensor_scale": reg.sensor_scale, "inflation": reg.inflation,
                "robot": trial.robot, "course": reg.course or cfg.courses()[trial.course_index][1].get("name"),
                "loops": cfg.loops}

    def hashed(self, cfg):
        d = {"course": cfg.course_info, "regimes": [r.hashed() for r in cfg.regimes]}
        if cfg.extra_courses:  # absent for one course: the existing sweeps keep their hash
            d["extra_courses"] = [info for _, info in cfg.extra_courses]
        return d

    def resolved(self, cfg):
        d = {"course_path": cfg.course}
        if cfg.extra_courses:
            d["extra_course_paths"] = [spec for spec, _ in cfg.extra_courses]
        return d

    def check_size(self, cfg, fail):
        from datasets import Vehicle, load_course
        from datasets.limits import MAX_STEPS

        v = Vehicle()
        per_loop = max(load_course(spec).loop_length() for spec, _ in cfg.courses()) / (v.speed * v.dt)
        if per_loop * cfg.loops > MAX_STEPS:
            fail(f"{cfg.loops} loops (about {per_loop:.0f} control steps each) would be about "
                 f"{per_loop * cfg.loops:.3g} steps per trial, above the limit of {MAX_STEPS}", "loops")


@dataclass(frozen=True)
class MrclamLog:
    """Load one robot's log of an MRCLAM data set."""

    data: str
    robot: int
    start: float = 0.0
    duration: float | None = None

    def make(self, path):
        from datasets.mrclam import load_mrclam

        return load_mrclam(self.data, self.robot, start=self.start, duration=self.duration)


class Mrclam(Source):
    kind = "mrclam"
    keys = ("kind", "data", "robots", "start", "duration")
    no_regimes = "not used with source.kind = \"mrclam\" (the robots are the trials)"

    def parse(self, src, path, base, data):
        if data is None:
            data = src.get("data")
        if data is None:
            raise err("the MRCLAM data directory is needed (source.data or --data)", path, "source.data")
        if not isinstance(data, str):
            raise err(f"must be a directory path, got {data!r}", path, "source.data")
        robots = src.get("robots", list(MRCLAM_ROBOTS))
        if (not isinstance(robots, list) or not robots or len(set(robots)) != len(robots)
                or not all(isinstance(r, int) and not isinstance(r, bool) and r in MRCLAM_ROBOTS for r in robots)):
            raise err(f"must be a list of distinct robot numbers 1..5, got {robots!r}", path, "source.robots")
        start = src.get("start", 0.0)
        if isinstance(start, bool) or not isinstance(start, int | float) or not math.isfinite(start) or start < 0:
            raise err(f"must be a finite number >= 0, got {start!r}", path, "source.start")
        duration = None if src.get("duration") is None else positive(src, "duration", path, "source.")
        return {"kind": self.kind, "data": find_path(data, base), "robots": list(robots), "start": float(start),
                "duration": duration}

    def regime_names(self, source, regimes):
        return [f"robot{r}" for r in source["robots"]]

    def n_trials(self, cfg) -> int:
        return cfg.seeds * len(cfg.source["robots"])

    def trials(self, cfg) -> list[Trial]:
        robots = cfg.source["robots"]
        return [Trial(s * len(robots) + r, f"t{s * len(robots) + r:04d}-robot{robot}-s{s:04d}", f"robot{robot}", s,
                      f"robot{robot}", robot=robot)
                for s in range(cfg.seeds) for r, robot in enumerate(robots)]

    def log_job(self, cfg, trial):
        s = cfg.source
        return MrclamLog(s["data"], trial.robot, s["start"], s["duration"])


@dataclass(frozen=True)
class VictoriaLog:
    """Load gtsam's Victoria Park file as a log (steps ``start .. start + duration``) and make its
    reference: the GTSAM smoother's estimate (default config), written beside the log."""

    start: int | None = None
    duration: int | None = None
    observation_noise: str | None = None
    odometry_inflation: float = 1.0
    noise: str | None = None

    def make(self, path):
        from baselines import Smoother
        from datasets import save_estimate
        from datasets.victoria import load_victoria

        log = load_victoria(start=self.start, duration=self.duration, observation_noise=self.observation_noise,
                            odometry_inflation=self.odometry_inflation,
                            **({} if self.noise is None else {"noise": self.noise}))
        save_estimate(Smoother().run(log), reference_path(path))
        return log


class Victoria(Source):
    kind = "victoria"
    keys = ("kind", "start", "duration", "noise", "observation_noise", "odometry_inflation")
    has_truth = False
    no_regimes = "not used with source.kind = \"victoria\" (the data set is the trial)"

    def parse(self, src, path, base, data):
        from datasets.errors import ConfigError
        from datasets.victoria import DEFAULT_NOISE, check_noise

        out = {"kind": self.kind}
        for key in ("start", "duration"):
            v = src.get(key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < (0 if key == "start" else 1)):
                raise err(f"must be an integer number of steps ({'>= 0' if key == 'start' else '>= 1'}), got "
                          f"{v!r}", path, f"source.{key}")
            out[key] = v
        # the noise the estimators are told (the loader's default when not given: recorded only when
        # given, so a sweep file without it keeps its configuration hash); observation_noise only where
        # it takes effect (datasets.victoria.check_noise)
        try:
            check_noise(src.get("noise", DEFAULT_NOISE), src.get("observation_noise"))
        except ConfigError as e:
            raise err(e.detail, path, f"source.{e.field}") from None
        if src.get("noise") is not None:
            out["noise"] = src["noise"]
        out["observation_noise"] = src.get("observation_noise", "gtsam")
        out["odometry_inflation"] = (1.0 if src.get("odometry_inflation") is None
                                     else positive(src, "odometry_inflation", path, "source."))
        if out.get("start") is not None or out.get("duration") is not None:  # a window past the end
            from datasets.victoria import _window, read_victoria  # would fail every task: refused here

            try:
                _window(out.get("start"), out.get("duration"), len(read_victoria().odometry))
            except ConfigError as e:
                raise err(e.detail, path, f"source.{e.field}") from None
        return out

    def regime_names(self, source, regimes):
        return ["victoria"]

    def n_trials(self, cfg) -> int:
        return cfg.seeds

    def trials(self, cfg) -> list[Trial]:  # one log; the seeds vary the estimators' streams only
        return [Trial(s, f"t{s:04d}-victoria-s{s:04d}", "victoria", s, "victoria") for s in range(cfg.seeds)]

    def log_job(self, cfg, trial):
        s = cfg.source
        from datasets.victoria import OBSERVATION_NOISE_KINDS

        noise = s.get("noise")  # observation_noise "gtsam" is the loader's default, passed only where it acts
        obs = s["observation_noise"] if noise in OBSERVATION_NOISE_KINDS else None
        return VictoriaLog(s.get("start"), s.get("duration"), obs, s["odometry_inflation"], noise)


SOURCES: dict[str, Source] = {s.kind: s for s in (Simulated(), Mrclam(), Victoria())}


def has_truth(kind: str) -> bool:
    """Whether the logs of source kind ``kind`` have ground truth (an unknown kind: assumed so)."""
    s = SOURCES.get(kind)
    return True if s is None else s.has_truth


__all__ = ["COURSE_STRIDE", "MAX_REGIME_BLOCKS", "MRCLAM_ROBOTS", "REGIME_BLOCK_STRIDE", "SOURCES", "MrclamLog",
           "SimulatedLog", "Source", "SweepRegime", "Trial", "VictoriaLog", "has_truth", "log_seed", "reference_path",
           "rng_from"]
