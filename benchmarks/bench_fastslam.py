"""Time FastSLAM 1.0 / 2.0 on two loops of Bailey's webmap and one loop of the default course.

    python benchmarks/bench_fastslam.py [--max-particles 10000] [--repeat 3] [--json out.json]

For each course, algorithm and particle count M in 1, 10, 100, 1000, 10000 (capped by
``--max-particles``) it reports the best wall time of ``--repeat`` runs (one run when a run takes
longer than 20 s), the process CPU time of that run, the cost per particle per control step and per
particle-observation (wall time / (M T) and / (M O)), and the peak traced memory of one extra run
under :mod:`tracemalloc` (numpy reports its buffers to tracemalloc). The machine is shared, so
the best of several runs is the fairest number. Targets (2-core machine): webmap two loops,
FastSLAM 1.0 M=100 <= 1 s, FastSLAM 2.0 M=100 <= 2 s, FastSLAM 1.0 M=1000 <= 5 s.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc
from pathlib import Path

import numpy as np

from datasets import default_course, get_regime, load_course, simulate
from fastslam import FastSLAM1, FastSLAM2

ROOT = Path(__file__).resolve().parents[1]
WEBMAP = ROOT / ".." / "shared" / "data" / "courses" / "bailey_webmap.json"
PARTICLES = (1, 10, 100, 1000, 10000)
TARGETS = {("webmap x2", "fastslam1", 100): 1.0, ("webmap x2", "fastslam2", 100): 2.0,
           ("webmap x2", "fastslam1", 1000): 5.0}


def logs(which="all"):
    out = []
    if which in ("all", "webmap") and WEBMAP.exists():
        out.append(("webmap x2", simulate(load_course(WEBMAP), get_regime("nominal"), loops=2,
                                          rng=np.random.default_rng(1), seed=1)))
    elif which in ("all", "webmap"):
        print(f"(webmap course not found at {WEBMAP}; skipped)")
    if which in ("all", "default"):
        out.append(("default x1", simulate(default_course(), get_regime("nominal"), loops=1,
                                           rng=np.random.default_rng(2), seed=2)))
    return out


def measure(cfg, log, repeat):
    best = None
    for r in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        est = cfg.run(log, np.random.default_rng(r))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if best is None or wall < best[0]:
            best = (wall, cpu, est)
        if wall > 20.0:
            break
    tracemalloc.start()
    cfg.run(log, np.random.default_rng(0))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return best[0], best[1], peak, best[2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-particles", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--course", choices=["all", "webmap", "default"], default="all")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    header = (f"| {'course':<10} | {'algorithm':<9} | {'M':>5} | {'wall s':>7} | {'cpu s':>7} | "
              f"{'us/(particle step)':>18} | {'us/(particle obs)':>17} | {'peak MB':>7} | target |")
    print(header)
    print("|" + "|".join("-" * (len(c)) for c in header.split("|")[1:-1]) + "|")
    for course, log in logs(args.course):
        T, O = log.n_steps, int(log.obs_step.size)
        _ = log.sha256  # computed once, outside the timings
        for algo, cls in (("fastslam1", FastSLAM1), ("fastslam2", FastSLAM2)):
            for M in PARTICLES:
                if M > args.max_particles:
                    continue
                wall, cpu, peak, est = measure(cls(n_particles=M), log, args.repeat)
                target = TARGETS.get((course, algo, M))
                verdict = "" if target is None else (f"<= {target:g} s {'met' if wall <= target else 'MISSED'}")
                err = float(np.median(np.hypot(*(est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]).T)))
                rows.append({"course": course, "algorithm": algo, "M": M, "T": T, "observations": O,
                             "wall_s": wall, "cpu_s": cpu, "us_per_particle_step": 1e6 * wall / (M * T),
                             "us_per_particle_obs": 1e6 * wall / (M * O), "peak_mb": peak / 2**20,
                             "median_position_error_m": err, "target_s": target})
                r = rows[-1]
                print(f"| {course:<10} | {algo:<9} | {M:>5} | {wall:7.3f} | {cpu:7.3f} | "
                      f"{r['us_per_particle_step']:18.4f} | {r['us_per_particle_obs']:17.3f} | "
                      f"{r['peak_mb']:7.1f} | {verdict} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
