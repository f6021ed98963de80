"""Planning a sweep: its trials (seed index x regime, or robot), tasks (trial x estimator config), and
the seeding rule (see :mod:`validation.sweep`: ``SeedSequence(root_seed, spawn_key=(i,))`` for trial
i's log, ``(i, h1, h2)`` for an estimator config with config-hash words h1, h2).

Regime blocks: a regime's ``block = b`` (default 0) puts it in block b of the trial index space:
trial ``(s, r)`` of a block holding ``n_b`` regimes, r its position there, has index
``b * REGIME_BLOCK_STRIDE + s * n_b + r``. With every regime in block 0 that is the plain
``s * n_regimes + r``, so a sweep's trials, seeds and hash do not change; regimes appended in a new
block leave every existing trial's index, id and seeds where they were (their logs and estimator
streams are the same, so a committed gate reference still holds and the new rows are "new").

A ``courses = [...]`` grid axis appends its courses after the first one's trial index space: trial i of
course c > 0 has index ``c * COURSE_STRIDE + i`` and regime name ``regime@course``, so the first course's
trials (ids, seeds, regime names) are those of the one-course sweep, and adding a course moves no trial.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import MAX_REGIME_BLOCKS, REGIME_BLOCK_TRIALS, EstimatorSpec, RegimeSpec, SweepConfig

#: trial-index offset of each further course of a ``courses`` axis (a course holds fewer trials)
COURSE_STRIDE = 1_000_000
#: trial-index offset of each regime block within a course (a block holds fewer trials)
REGIME_BLOCK_STRIDE = COURSE_STRIDE // MAX_REGIME_BLOCKS
assert REGIME_BLOCK_STRIDE == REGIME_BLOCK_TRIALS


@dataclass(frozen=True)
class Trial:
    index: int
    trial_id: str
    regime: str
    seed_index: int
    log_id: str
    robot: int | None = None
    spec: RegimeSpec | None = None
    course_index: int = 0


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
    elif cfg.kind == "victoria":  # one log; the seeds vary the estimators' streams only
        for s in range(cfg.seeds):
            trials.append(Trial(s, f"t{s:04d}-victoria-s{s:04d}", "victoria", s, "victoria"))
    else:
        courses = cfg.courses()
        blocks: dict[int, list[RegimeSpec]] = {}
        for spec in cfg.regimes:  # the parser keeps blocks non-decreasing down the list
            blocks.setdefault(spec.block, []).append(spec)
        if len(courses) > 1 and cfg.seeds * len(cfg.regimes) > COURSE_STRIDE:
            raise ValueError(f"at most {COURSE_STRIDE} trials per course")
        if set(blocks) != {0} and max(len(b) for b in blocks.values()) * cfg.seeds > REGIME_BLOCK_STRIDE:
            raise ValueError(f"at most {REGIME_BLOCK_STRIDE} trials per regime block")
        for c, (_spec, info) in enumerate(courses):
            for b, specs in blocks.items():
                for s in range(cfg.seeds):
                    for r, spec in enumerate(specs):
                        i = c * COURSE_STRIDE + b * REGIME_BLOCK_STRIDE + s * len(specs) + r
                        reg = spec.name if c == 0 else f"{spec.name}@{info['name']}"
                        tid = f"t{i:04d}-{reg}-s{s:04d}"
                        trials.append(Trial(i, tid, reg, s, tid, spec=spec, course_index=c))
    tasks = [Task(f"{t.trial_id}--{e.label}", t, e) for t in trials for e in cfg.estimators
             if e.regimes is None or (t.spec.name if t.spec else t.regime) in e.regimes]
    return trials, tasks


def estimator_seed(root_seed: int, trial_index: int, spec: EstimatorSpec) -> dict:
    h1, h2 = spec.seed_words()
    return {"root": int(root_seed), "spawn_key": [int(trial_index), h1, h2]}


def log_seed(root_seed: int, trial_index: int) -> dict:
    return {"root": int(root_seed), "spawn_key": [int(trial_index)]}


def rng_from(seed: dict) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed["root"], spawn_key=tuple(seed["spawn_key"])))
