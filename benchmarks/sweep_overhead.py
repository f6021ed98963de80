"""Where a sweep's worker capacity went: estimators, the rest of each task, idle, and the other phases.

    fastslam-bench sweep --profile ci -o DIR --workers 2 --no-progress
    python benchmarks/sweep_overhead.py DIR [DIR ...]

From ``DIR/last_run.json`` (the run's phases: setup, calibration with the pool's start, logs, tasks,
tables) and ``DIR/runs.parquet``: capacity = wall x workers, split into the estimators' own wall time,
the rest of the tasks (reading the log, metrics, writing the result and kept estimates), idle workers
during the tasks phase (the tail, the pool's hand-offs), and the phases outside the tasks x workers.
Also the estimators' CPU seconds by label and the median per-task time outside the estimator.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd


def breakdown(root) -> dict:
    root = Path(root)
    last = json.loads((root / "last_run.json").read_text())
    runs = pd.read_parquet(root / "runs.parquet")
    ph = last.get("phases") or {}
    w = last["workers"]
    cap = last["wall_s"] * w
    est, task = last["est_time_s"], last["task_time_s"]
    parts = {"estimators": est, "rest of the tasks": task - est}
    if "tasks" in ph:
        parts["idle during the tasks phase"] = ph["tasks"] * w - task
        for k, v in ph.items():
            if k != "tasks":
                parts[f"{k} phase x workers"] = v * w
    return {"root": str(root), "wall_s": last["wall_s"], "workers": w, "capacity_s": cap, "parts": parts,
            "estimator_cpu_s": runs.groupby("label")["cpu_time_s"].sum().round(2).to_dict(),
            "task_rest_median_ms": float(((runs["task_time_s"] - runs["wall_time_s"]) * 1e3).median())}


def main(argv=None) -> int:
    dirs = (argv if argv is not None else sys.argv[1:]) or []
    if not dirs:
        print(__doc__)
        return 2
    for d in dirs:
        b = breakdown(d)
        print(f"{b['root']}: wall {b['wall_s']:.1f} s x {b['workers']} workers = {b['capacity_s']:.1f} s")
        for k, v in b["parts"].items():
            print(f"  {k}: {v:.1f} s ({100 * v / b['capacity_s']:.1f} %)")
        cpu = b["estimator_cpu_s"]
        print(f"  estimator CPU {sum(cpu.values()):.1f} s: {cpu}")
        print(f"  per task outside the estimator: median {b['task_rest_median_ms']:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
