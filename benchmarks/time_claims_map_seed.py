"""Time one (or a few) seeds of the ``claims-map`` profile: the sweep's wall time and where it went.

    python benchmarks/time_claims_map_seed.py [--seeds 1] [--workers 2] [--shared DIR] [-o DIR] [--json out.json]

Writes a copy of ``validation/profiles/claims-map.toml`` with ``seeds`` replaced and the course files
resolved against ``--shared`` (default: the ``shared`` directory next to the checkout or next to its
parent), runs ``fastslam-bench sweep`` on it with ``--workers`` local workers, and prints the sweep's
wall time, the load average before and after, and per estimator configuration the number of runs and
the sum and median of the runs' estimator wall time (``wall_time_s``) and task time (``task_time_s``:
the estimator plus the worker's own work on the run: log, metrics, result). The full profile's time
is about (its seeds) x (the per-seed wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "validation" / "profiles" / "claims-map.toml"


def default_shared() -> Path:
    for p in (ROOT / ".." / "shared", ROOT / ".." / ".." / "shared"):
        if (p / "data" / "courses").is_dir():
            return p.resolve()
    return (ROOT / ".." / "shared").resolve()


def sweep_file(seeds: int, shared: Path) -> str:
    text = PROFILE.read_text()
    text = re.sub(r"(?m)^seeds = \d+", f"seeds = {int(seeds)}", text)
    return text.replace('"../shared/', f'"{shared.as_posix()}/')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shared", type=Path, default=None, help="the directory holding data/courses/")
    ap.add_argument("-o", "--output", type=Path, default=None, help="sweep directory (default: a temporary one)")
    ap.add_argument("--json", help="also write the summary to this JSON file")
    args = ap.parse_args(argv)
    shared = args.shared or default_shared()
    work = Path(tempfile.mkdtemp(prefix="claims-map-seed-"))
    toml = work / "claims-map-seed.toml"
    toml.write_text(sweep_file(args.seeds, shared))
    out = args.output or work / "sweep"
    exe = Path(sys.executable).with_name("fastslam-bench")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    subprocess.run([str(exe), "sweep", str(toml), "-o", str(out), "--workers", str(args.workers), "--no-progress"],
                   check=True)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    runs = pd.read_parquet(out / "runs.parquet")
    by = runs.groupby("label").agg(runs=("wall_time_s", "size"), est_sum_s=("wall_time_s", "sum"),
                                   est_median_s=("wall_time_s", "median"), task_sum_s=("task_time_s", "sum"))
    print(f"{args.seeds} seed(s), {len(runs)} runs, {args.workers} workers: sweep wall {wall:.1f} s; "
          f"estimator time {runs.wall_time_s.sum():.1f} s, task time {runs.task_time_s.sum():.1f} s (summed)")
    print("load average before: " + ", ".join(f"{x:.2f}" for x in load0) + "; after: "
          + ", ".join(f"{x:.2f}" for x in load1))
    print(by.round(3).to_string())
    if args.json:
        Path(args.json).write_text(json.dumps({"seeds": args.seeds, "workers": args.workers, "wall_s": wall,
                                               "load_before": load0, "load_after": load1, "runs": len(runs),
                                               "by_label": by.reset_index().to_dict("records")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
