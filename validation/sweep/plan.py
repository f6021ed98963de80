"""Planning a sweep: its trials (from the source kind, :mod:`validation.sources`, which also gives the
trial index rule of regime blocks and course axes), its tasks (trial x estimator config), and the
seeding rule (see :mod:`validation.sweep`): ``SeedSequence(root_seed, spawn_key=(i,))`` for trial i's
log (:func:`validation.sources.log_seed`), ``(i, h1, h2)`` for an estimator config with config-hash
words h1, h2 (:func:`estimator_seed`). A trial's index depends only on its place in the source's index
space, so adding seeds, a block of regimes or a course keeps every existing trial's logs and estimator
streams (a committed gate reference still holds and the new rows are "new").
"""

from __future__ import annotations

from dataclasses import dataclass

from validation.sources import Trial, log_seed, rng_from

from .config import EstimatorSpec, SweepConfig

__all__ = ["Task", "Trial", "estimator_seed", "log_seed", "plan", "rng_from"]


@dataclass(frozen=True)
class Task:
    task_id: str
    trial: Trial
    estimator: EstimatorSpec


def plan(cfg: SweepConfig) -> tuple[list[Trial], list[Task]]:
    """Every trial (the source kind's, :mod:`validation.sources`) and every (trial, estimator config)
    task of the sweep, in a stable order."""
    trials = cfg.source_kind.trials(cfg)
    tasks = [Task(f"{t.trial_id}--{e.label}", t, e) for t in trials for e in cfg.estimators
             if e.regimes is None or (t.spec.name if t.spec else t.regime) in e.regimes]
    return trials, tasks


def estimator_seed(root_seed: int, trial_index: int, spec: EstimatorSpec) -> dict:
    h1, h2 = spec.seed_words()
    return {"root": int(root_seed), "spawn_key": [int(trial_index), h1, h2]}
