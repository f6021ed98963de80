"""The drift-free association error rate beside the map-assignment one (docs/measurements.md): the
association profile's seed-0 cluttered and ambiguous logs, every estimator that associates itself, on
the streams the sweep gives it. ``python benchmarks/association_rates.py``"""

import tempfile
import time
from pathlib import Path

from datasets import load_log
from validation.metrics import compute_metrics
from validation.profiles import load_profile
from validation.runner import run_estimator
from validation.sweep import plan
from validation.sweep.plan import estimator_seed, rng_from
from validation.sweep.tasks import LogJob, make_log_task

KEYS = ("association_error_rate", "map_assignment_error_rate", "n_split_landmarks", "n_merged_landmarks",
        "clutter_rejected_share")


def main() -> None:
    cfg = load_profile("association")
    trials, tasks = plan(cfg)
    tmp = Path(tempfile.mkdtemp())
    print("| regime | estimator | " + " | ".join(KEYS) + " | s |")
    for reg in ("cluttered", "ambiguous"):
        t = next(t for t in trials if t.regime == reg and t.seed_index == 0)
        p = tmp / f"{t.log_id}.npz"
        make_log_task(LogJob(t.log_id, str(p), cfg.source_kind.log_job(cfg, t)))  # the sweep's own log job
        log = load_log(p)
        for k in tasks:
            if k.trial.index != t.index or k.estimator.label == "smoother":
                continue
            t0 = time.time()
            seed = estimator_seed(cfg.root_seed, t.index, k.estimator)
            est = run_estimator(k.estimator.name, k.estimator.params, log, rng_from(seed), seed=seed)
            m = compute_metrics(log, est, cfg.divergence_threshold).scalars
            print(f"| {reg} | {k.estimator.label} | " + " | ".join(f"{m[c]:.4g}" for c in KEYS)
                  + f" | {time.time() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
