"""The smoother's stopping and restart rule, log by log: graph error, iterations, time, NEES shares.

    python benchmarks/smoother_rules.py 'DIR/logs/*.npz' --config lm='{"optimizer": "lm"}' \
        --config dogleg='{}' [--json out.jsonl] [--ekf-once] [--old-code PKGDIR]

``--old-code``: a copy of an older commit's ``baselines`` package under another name, whose
``Smoother`` a configuration written ``old:JSON`` runs (to compare with the code before a change):

    git archive 06407b7 baselines | tar -x -C /tmp/old && mv /tmp/old/baselines /tmp/old/oldbaselines
    python benchmarks/smoother_rules.py 'DIR/logs/*.npz' --old-code /tmp/old/oldbaselines \
        --config old='old:{}' --config new='{}'

Runs ``baselines.Smoother(**config)`` on every log matching the glob, one configuration after the
other on the same log (interleaved, so the machine's load is shared fairly), and prints per log and
configuration: the final graph error and its excess over the lowest any configuration reached on
that log, the iterations (first start + second start), whether the chosen solution converged, which
start won, wall and CPU seconds of the whole run (graph, optimisation, second start with its EKF run,
marginals), and, for a log with ground truth, the pose NEES share in the 95 % band (the ci metric
``nees_share_in_band``). At the end the medians per regime (the log file's name holds the regime of a
sweep's logs) and over all logs, and the load average. ``--ekf-once`` runs EKF-SLAM once per log and passes its
estimate as ``second_start`` (what a sweep does), so its time is left out of the smoother's.
"""

from __future__ import annotations

import argparse
import glob
import importlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from baselines import EKFSLAM, Smoother
from datasets import load_log
from validation.metrics import compute_metrics


def regime_of(path: str) -> str:
    """The regime of a sweep's log file name ``tNNNN-REGIME-sNNNN`` (else "-")."""
    parts = Path(path).stem.split("-")
    return "-".join(parts[1:-1]) if len(parts) >= 3 else "-"


def run_one(cfg: Smoother, log, ekf):
    c0, t0 = time.process_time(), time.perf_counter()
    est = cfg.run(log, np.random.default_rng(0), second_start=ekf)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    info = est.info
    row = {"final_error": info["final_error"], "iterations": info["iterations"],
           "restart_iterations": info.get("restart_iterations"), "restart_final_error": info.get("restart_final_error"),
           "converged": info["converged"],
           "start": info["start"], "chi2_per_dof": info["chi2_per_dof"], "wall_s": wall, "cpu_s": cpu,
           "optimise_s": info["optimise_s"], "marginals_s": info["marginals_s"]}
    if log.has_truth:
        m = compute_metrics(log, est)
        row["nees_share_in_band"] = m.scalars["nees_share_in_band"]
        row["ate_aligned"] = m.scalars["ate_aligned"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", help="glob of log files")
    ap.add_argument("--config", action="append", required=True, metavar="NAME=JSON",
                    help="a Smoother configuration (keyword arguments as JSON); repeat")
    ap.add_argument("--json", help="append one JSON line per log to this file")
    ap.add_argument("--ekf-once", action="store_true", help="run EKF-SLAM once per log, pass it as second_start")
    ap.add_argument("--old-code", help="a renamed copy of an older baselines package (configs 'old:JSON')")
    args = ap.parse_args(argv)
    old = None
    if args.old_code:
        pkg = Path(args.old_code).resolve()
        sys.path.insert(0, str(pkg.parent))
        old = importlib.import_module(pkg.name)
    cfgs = {}
    for c in args.config:
        name, _, js = c.partition("=")
        cls = Smoother
        if js.startswith("old:"):
            if old is None:
                print("a config 'old:...' needs --old-code")
                return 2
            cls, js = old.Smoother, js[4:]
        cfgs[name] = cls(**json.loads(js or "{}"))
    paths = sorted(glob.glob(args.logs))
    if not paths:
        print(f"no logs match {args.logs}")
        return 2
    print(f"{len(paths)} logs; load average {os.getloadavg()[0]:.2f} at {time.strftime('%H:%M:%S', time.gmtime())} UTC")
    rows = []
    for path in paths:
        log = load_log(path)
        ekf = EKFSLAM().run(log) if args.ekf_once else None
        row = {"log": Path(path).name, "regime": regime_of(path), "load": os.getloadavg()[0]}
        for name, cfg in cfgs.items():
            row[name] = run_one(cfg, log, ekf)
        best = min(row[n]["final_error"] for n in cfgs)
        cells = []
        for n in cfgs:
            r = row[n]
            r["excess"] = r["final_error"] - best
            cells.append(f"{n}: {r['final_error']:.4f} (+{r['excess']:.3g}) it {r['iterations']}"
                         f"{'' if r['converged'] else ' (cap)'} {r['start']} {r['wall_s']:.2f}/{r['cpu_s']:.2f} s"
                         f" in-band {r.get('nees_share_in_band', float('nan')):.3f}")
        print(f"{row['log']}: " + " | ".join(cells), flush=True)
        rows.append(row)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")
    print(f"load average {os.getloadavg()[0]:.2f} at {time.strftime('%H:%M:%S', time.gmtime())} UTC")
    groups = {regime: [r for r in rows if r["regime"] == regime] for regime in sorted({r["regime"] for r in rows})}
    if len(groups) > 1:
        groups["all"] = rows
    for regime, sub in groups.items():
        for n in cfgs:
            med = {k: statistics.median(r[n][k] for r in sub) for k in ("wall_s", "cpu_s", "iterations")}
            worse = sum(r[n]["excess"] > 1e-8 * r[n]["final_error"] for r in sub)
            print(f"{regime} {n}: {len(sub)} logs, median wall {med['wall_s']:.2f} s, CPU {med['cpu_s']:.2f} s, "
                  f"iterations {med['iterations']:.0f}; above the lowest error by > 1e-8 relative on {worse}; "
                  f"not converged on {sum(not r[n]['converged'] for r in sub)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
