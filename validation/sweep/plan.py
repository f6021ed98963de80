"""Planning a sweep: its trials (seed index x regime, or robot), tasks (trial x estimator config), and
the seeding rule (see :mod:`validation.sweep`: ``SeedSequence(root_seed, spawn_key=(i,))`` for trial
i's log, ``(i, h1, h2)`` for an estimator config with config-hash words h1, h2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import EstimatorSpec, RegimeSpec, SweepConfig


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
    elif cfg.kind == "victoria":  # one log; the seeds vary the estimators' streams only
        for s in range(cfg.seeds):
            trials.append(Trial(s, f"t{s:04d}-victoria-s{s:04d}", "victoria", s, "victoria"))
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
