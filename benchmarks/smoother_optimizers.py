"""GTSAM's optimizers on the smoother's graph from dead reckoning: iterations, final error, CPU seconds.

    python benchmarks/smoother_optimizers.py 'DIR/logs/*very_high_motion*.npz' \
        [--optimizers lm200,lm_nodamp,lm_nielsen,dogleg,gn] [--cap 1000] [--json out.jsonl]

Builds ``baselines.Smoother().graph(log)`` (dead-reckoning initial values) and runs each optimizer
once from it, with the smoother's tolerances (relative and absolute error decrease 1e-10): no second
start, no marginals. Optimizers: ``lm200`` Levenberg-Marquardt as the smoother had it (diagonal
damping, lambda 1e-5, upper bound 1e5, 200 iterations); ``lm`` the same to ``--cap``;
``lm_nodamp`` without diagonal damping; ``lm_nielsen`` diagonal damping with GTSAM's non-fixed
(Nielsen) lambda factor; ``dogleg`` Powell's dogleg (GTSAM's defaults); ``gn`` Gauss-Newton. Per log
the excess of each final error over the lowest any of them reached; at the end, per optimizer, the
median iterations and CPU seconds and on how many logs it reached the lowest error (1e-6 relative).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import time
from pathlib import Path

import gtsam

from baselines import Smoother
from datasets import load_log


def _lm(damp=True, nielsen=False):
    p = gtsam.LevenbergMarquardtParams()
    p.setlambdaInitial(1e-5)
    p.setlambdaUpperBound(1e5)
    p.setDiagonalDamping(damp)
    p.setUseFixedLambdaFactor(not nielsen)
    return p


OPTIMIZERS = {
    "lm200": (gtsam.LevenbergMarquardtOptimizer, _lm, 200),
    "lm": (gtsam.LevenbergMarquardtOptimizer, _lm, None),
    "lm_nodamp": (gtsam.LevenbergMarquardtOptimizer, lambda: _lm(damp=False), None),
    "lm_nielsen": (gtsam.LevenbergMarquardtOptimizer, lambda: _lm(nielsen=True), None),
    "dogleg": (gtsam.DoglegOptimizer, gtsam.DoglegParams, None),
    "gn": (gtsam.GaussNewtonOptimizer, gtsam.GaussNewtonParams, None),
}


def run(name, graph, values, cap):
    make, params, fixed_cap = OPTIMIZERS[name]
    p = params()
    p.setMaxIterations(fixed_cap or cap)
    p.setRelativeErrorTol(1e-10)
    p.setAbsoluteErrorTol(1e-10)
    c0 = time.process_time()
    try:
        opt = make(graph, values, p)
        err = graph.error(opt.optimize())
        it = int(opt.iterations())
    except RuntimeError as e:  # an indeterminate Gauss-Newton system
        return {"iterations": None, "error": float("inf"), "cpu_s": time.process_time() - c0,
                "failed": str(e).strip().splitlines()[0][:100]}
    return {"iterations": it, "error": err, "cpu_s": time.process_time() - c0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs")
    ap.add_argument("--optimizers", default="lm200,lm_nodamp,lm_nielsen,dogleg")
    ap.add_argument("--cap", type=int, default=1000, help="iteration cap of all but lm200")
    ap.add_argument("--json", help="append one JSON line per log")
    args = ap.parse_args(argv)
    names = args.optimizers.split(",")
    unknown = [n for n in names if n not in OPTIMIZERS]
    paths = sorted(glob.glob(args.logs))
    if unknown or not paths:
        print(f"unknown optimizers {unknown}" if unknown else f"no logs match {args.logs}")
        return 2
    print(f"{len(paths)} logs; load average {os.getloadavg()[0]:.2f} at {time.strftime('%H:%M:%S', time.gmtime())} UTC")
    rows = []
    for path in paths:
        _, graph, values = Smoother().graph(load_log(path))
        row = {"log": Path(path).name, **{n: run(n, graph, values, args.cap) for n in names}}
        best = min(row[n]["error"] for n in names)
        for n in names:
            row[n]["excess"] = row[n]["error"] - best
        rows.append(row)
        cells = [f"{n} {row[n]['iterations']} it +{row[n]['excess']:.3g} {row[n]['cpu_s']:.2f} s" for n in names]
        print(f"{row['log']}: lowest {best:.4f}; " + "; ".join(cells), flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")
    print(f"load average {os.getloadavg()[0]:.2f} at {time.strftime('%H:%M:%S', time.gmtime())} UTC")
    for n in names:
        its = [r[n]["iterations"] for r in rows if r[n]["iterations"] is not None]
        stats = {"median iterations": f"{statistics.median(its):.0f}" if its else "-",
                 "median CPU s": f"{statistics.median(r[n]['cpu_s'] for r in rows):.2f}",
                 "at the lowest error (1e-6 rel.) on": sum(r[n]["excess"] <= 1e-6 * (r[n]["error"] - r[n]["excess"])
                                                          for r in rows),
                 "failed on": sum("failed" in r[n] for r in rows), "logs": len(rows)}
        print(f"{n}: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
