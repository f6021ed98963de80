"""Run one estimator on one log: the single code path shared by ``fastslam-bench run`` and sweeps."""

from __future__ import annotations

import time

import numpy as np

from datasets import Estimate, Log, validate_estimate

from .registry import estimator_config, make_estimator


def run_estimator(name: str, params: dict | None, log: Log, rng: np.random.Generator, seed=None) -> Estimate:
    """Instantiate ``name`` with ``params`` and :func:`run_configured` it."""
    return run_configured(name, make_estimator(name, params), log, rng, seed)


def run_configured(name: str, est, log: Log, rng: np.random.Generator, seed=None) -> Estimate:
    """Run the configured estimator ``est`` (registered as ``name``) on ``log``; its validated estimate.

    The estimate's ``seed`` is set to ``seed`` (how ``rng`` was made), its ``wall_time_s`` to the
    measured wall time if the estimator did not measure its own.
    """
    t0 = time.perf_counter()
    out = est.run(log, rng)
    wall = time.perf_counter() - t0
    changes = {"seed": seed}
    if not out.wall_time_s:
        changes["wall_time_s"] = wall
    if out.estimator != name:
        changes["estimator"] = name
    if not out.config:
        changes["config"] = estimator_config(est)
    out = out.replace(**changes)
    return validate_estimate(out)


def final_position_error(log: Log, est: Estimate) -> float:
    k = int(est.epochs[-1])
    return float(np.hypot(*(est.pose_mean[-1, :2] - log.true_poses[k, :2])))
