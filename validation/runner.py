"""Run one estimator on one log: the single code path shared by ``fastslam-bench run`` and sweeps.

Every run is measured the same way, built-in or not (the estimate's ``info["resources"]``):

* ``wall_time_s``: the estimator's own measurement if it makes one, else the wall time of ``run``;
* ``cpu_time_s``: CPU time (user + system) of this process during ``run`` plus that of the child
  processes it waited for (an external program and its descendants);
* ``peak_rss_mb``: the peak resident memory of this process during ``run`` (Linux: the high-water
  mark is reset before the run, ``/proc/self/clear_refs``; elsewhere the process's lifetime peak, an
  upper bound), or, for an estimator that reports ``info["process_tree"]["peak_rss_mb"]`` (the
  external one), the peak summed resident memory of its program's process tree (sampled: NaN for a
  program that ends before the first sample; the rusage of an exec'd child would count the parent's
  image before the exec).
"""

from __future__ import annotations

import resource
import time

import numpy as np

from datasets import Estimate, Log, validate_estimate

from .registry import estimator_config, make_estimator


def run_estimator(name: str, params: dict | None, log: Log, rng: np.random.Generator, seed=None) -> Estimate:
    """Instantiate ``name`` with ``params`` and :func:`run_configured` it."""
    return run_configured(name, make_estimator(name, params), log, rng, seed)


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_mb(reset: bool) -> float:
    if reset:
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1]) / 1024.0
        except (OSError, ValueError, IndexError):
            pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_configured(name: str, est, log: Log, rng: np.random.Generator, seed=None, second_start=None) -> Estimate:
    """Run the configured estimator ``est`` (registered as ``name``) on ``log``; its validated estimate.

    ``second_start``: the estimate of ``est.second_start_estimator()`` on the same log, passed on to
    ``est.run`` (an estimator that offers it, the smoother, then does not run that estimator itself).

    The estimate's ``seed`` is set to ``seed`` (how ``rng`` was made), its ``wall_time_s`` to the
    measured wall time if the estimator did not measure its own, and ``info["resources"]`` to the
    run's wall time, CPU time and peak resident memory.
    """
    reset = _reset_peak()
    c0, t0 = _cpu(), time.perf_counter()
    out = est.run(log, rng) if second_start is None else est.run(log, rng, second_start=second_start)
    wall = time.perf_counter() - t0
    cpu = _cpu() - c0
    peak = _peak_mb(reset)
    tree = (out.info or {}).get("process_tree", {})
    changes = {"seed": seed}
    if not out.wall_time_s:
        changes["wall_time_s"] = wall
    if out.estimator != name:
        changes["estimator"] = name
    if not out.config:
        changes["config"] = estimator_config(est)
    wall_s = float(changes.get("wall_time_s", out.wall_time_s))
    changes["info"] = {**(out.info or {}), "resources": {
        "wall_time_s": wall_s, "cpu_time_s": float(cpu), "peak_rss_mb": float(tree.get("peak_rss_mb", peak))}}
    out = out.replace(**changes)
    return validate_estimate(out)


def final_position_error(log: Log, est: Estimate) -> float:
    k = int(est.epochs[-1])
    return float(np.hypot(*(est.pose_mean[-1, :2] - log.true_poses[k, :2])))
