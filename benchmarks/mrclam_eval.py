"""Every estimator on each robot of a UTIAS MRCLAM dataset, full length: ATE and map RMSE.

    /tmp/venv/bin/python benchmarks/mrclam_eval.py [--data ../shared/data/mrclam/MRCLAM_Dataset6]
        [--robots 1 2 3 4 5] [--duration S] [--seeds 3] [--particles 100] [--workers 1]
        [--param smoother.floor_sigma=1e-6 ...] [--load sigma_r=0.2 ...] [-o results.json]

Each robot's log comes from ``datasets.mrclam.load_mrclam`` with its defaults (0.02 s control step,
a scan every 5 steps, noise assumed = the Dataset 6 estimates); each estimator runs through
``validation.runner.run_estimator``; the metrics are ``validation.metrics`` (ATE = RMSE of the
position error over the estimate's epochs, raw, in the Vicon frame; map RMSE over the estimated
landmarks, raw). The stochastic estimators (FastSLAM) run ``--seeds`` times; the table shows the
mean (and the standard deviation over seeds). A failed run is shown as its error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
ESTIMATORS = ("deadreckoning", "ekf", "fastslam1", "fastslam2", "smoother", "isam2")
STOCHASTIC = ("fastslam1", "fastslam2")


def _one(job):
    from datasets.mrclam import load_mrclam
    from validation.metrics import compute_metrics
    from validation.runner import run_estimator

    data, robot, duration, name, params, seed, load = job
    log = load_mrclam(data, robot, duration=duration, **load)
    t0 = time.perf_counter()
    try:
        est = run_estimator(name, params, log, np.random.default_rng([20261213, robot, seed]), seed=seed)
    except Exception as e:  # noqa: BLE001 - reported in the table
        msg = " ".join(str(e).split())[:100]
        return {"robot": robot, "estimator": name, "seed": seed, "error": f"{type(e).__name__}: {msg}"}
    m = compute_metrics(log, est).scalars
    return {"robot": robot, "estimator": name, "seed": seed, "wall_s": time.perf_counter() - t0,
            "ate": m["ate_raw"], "ate_aligned": m["ate_aligned"], "map_rmse": m["map_rmse_raw"],
            "mean_pose_nees": m["mean_pose_nees"], "n_landmarks": m["n_landmarks_est"],
            "n_steps": log.n_steps, "n_obs": int(len(log.obs_step))}


def _parse_params(items):
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        name, _, field = key.partition(".")
        if not field or not value:
            raise SystemExit(f"--param expects ESTIMATOR.FIELD=VALUE, got {item!r}")
        try:
            v = json.loads(value)
        except json.JSONDecodeError:
            v = value
        out.setdefault(name, {})[field] = v
    return out


def _cell(rows, key):
    ok = [r for r in rows if "error" not in r]
    if not ok:
        return "failed"
    vals = np.array([r[key] for r in ok], dtype=float)
    if not np.all(np.isfinite(vals)):
        return "—"
    fmt = ".3g" if np.abs(vals).max() >= 1e3 else ".3f"
    if len(vals) == 1:
        return f"{vals[0]:{fmt}}"
    return f"{vals.mean():{fmt}} ± {vals.std(ddof=1):{fmt}}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="MRCLAM dataset directory")
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--duration", type=float, default=None, help="seconds per robot (default: full length)")
    ap.add_argument("--seeds", type=int, default=3, help="runs of each stochastic estimator (default 3)")
    ap.add_argument("--particles", type=int, default=100, help="FastSLAM particles (default 100)")
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=ESTIMATORS)
    ap.add_argument("--param", action="append", default=[], metavar="EST.FIELD=VALUE",
                    help="an estimator config field, e.g. smoother.floor_sigma=1e-6")
    ap.add_argument("--load", action="append", default=[], metavar="KEY=VALUE",
                    help="a load_mrclam keyword, e.g. sigma_r=0.2, inflation=2, observe_every=1")
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    ap.add_argument("-o", "--output", help="write every run's numbers as JSON")
    args = ap.parse_args(argv)
    if not Path(args.data).is_dir():
        print(f"no dataset directory at {args.data}", file=sys.stderr)
        return 2
    extra = _parse_params(args.param)
    load = {}
    for item in args.load:
        key, _, value = item.partition("=")
        load[key] = json.loads(value)
    jobs = []
    for robot in args.robots:
        for name in args.estimators:
            params = {"n_particles": args.particles} if name in STOCHASTIC else {}
            params.update(extra.get(name, {}))
            for seed in range(args.seeds if name in STOCHASTIC else 1):
                jobs.append((args.data, robot, args.duration, name, params, seed, load))
    t0 = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            results = list(pool.map(_one, jobs))
    else:
        results = []
        for job in jobs:
            results.append(_one(job))
            r = results[-1]
            print(f"  robot {r['robot']} {r['estimator']:13s} seed {r['seed']}: "
                  + (r["error"] if "error" in r else f"ATE {r['ate']:.3f} m, map {r['map_rmse']:.3f} m, "
                                                      f"{r['wall_s']:.1f} s"), file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0

    def table(key, title):
        print(f"\n{title}\n")
        print("| estimator | " + " | ".join(f"robot {r}" for r in args.robots) + " | mean |")
        print("|---|" + "---|" * (len(args.robots) + 1))
        for name in args.estimators:
            cells, means = [], []
            for robot in args.robots:
                rows = [r for r in results if r["robot"] == robot and r["estimator"] == name]
                cells.append(_cell(rows, key))
                ok = [r[key] for r in rows if "error" not in r]
                means.append(np.mean(ok) if ok else np.nan)
            mu = np.nanmean(means) if np.any(np.isfinite(means)) else np.nan
            mean = "—" if not np.isfinite(mu) else f"{mu:.3g}" if abs(mu) >= 1e3 else f"{mu:.3f}"
            print(f"| {name} | " + " | ".join(cells) + f" | {mean} |")

    span = "full length" if args.duration is None else f"first {args.duration:g} s"
    print(f"MRCLAM {Path(args.data).resolve().name}, robots {args.robots}, {span}; FastSLAM "
          f"{args.particles} particles x {args.seeds} seeds (mean ± sd); {wall:.0f} s wall"
          + (f"; loader options {load}" if load else "") + (f"; estimator options {extra}" if extra else ""))
    table("ate", "ATE (m, raw, RMSE of position error over the epochs)")
    table("map_rmse", "Map RMSE (m, raw, estimated landmarks)")
    table("mean_pose_nees", "Mean pose NEES (3 dof: 3 when consistent)")
    errors = [r for r in results if "error" in r]
    if errors:
        print("\nfailed runs:")
        for r in errors:
            print(f"  robot {r['robot']} {r['estimator']} seed {r['seed']}: {r['error']}")
    if args.output:
        Path(args.output).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
