"""Time the baselines (EKF-SLAM, GTSAM smoother, iSAM2) on two loops of Bailey's webmap.

    python benchmarks/bench_baselines.py [--repeat 3] [--loops 2] [--seed 1] [--json out.json]

Reports, per estimator, the best wall time of ``--repeat`` runs (the machine is shared, so the best
is the fairest number), the process CPU time of that run, the final position error and ATE, and for
the smoother the split between optimisation (graph building + dogleg/LM, second start) and marginals.
Targets (2-core machine, two loops of webmap: ~19 000 control steps, ~2 600 observations, ~2 400
epochs): EKF <= 2 s, smoother (optimisation and marginals) <= 10 s, iSAM2 <= 10 s.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from baselines import EKFSLAM, ISAM2Smoother, Smoother
from datasets import get_regime, load_course, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import load_line, timing_parser  # noqa: E402  (the benchmarks' folder, just put on the path)

ROOT = Path(__file__).resolve().parents[1]
WEBMAP = ROOT / ".." / "shared" / "data" / "courses" / "bailey_webmap.json"
TARGETS = {"ekf": 2.0, "smoother": 10.0, "isam2": 10.0}


def measure(cfg, log, repeat):
    best = None
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        est = cfg.run(log, np.random.default_rng(0))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if best is None or wall < best[0]:
            best = (wall, cpu, est)
    return best


def main(argv=None) -> int:
    ap = timing_parser(__doc__, repeat=3)
    ap.add_argument("--loops", type=int, default=2, help="loops of webmap (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the simulated log (default %(default)s)")
    ap.add_argument("--json", help="also write the numbers to this JSON file")
    args = ap.parse_args(argv)
    if not WEBMAP.exists():
        print(f"webmap course not found at {WEBMAP}")
        return 2
    log = simulate(load_course(WEBMAP), get_regime("nominal"), loops=args.loops,
                   rng=np.random.default_rng(args.seed), seed=args.seed)
    print(f"webmap x{args.loops}, nominal noise, seed {args.seed}: {log.n_steps} control steps, "
          f"{len(log.obs_step)} observations, {len(log.epochs)} epochs; best of {args.repeat}")
    rows = []
    for name, cfg in (("ekf", EKFSLAM()), ("smoother", Smoother()), ("isam2", ISAM2Smoother())):
        wall, cpu, est = measure(cfg, log, args.repeat)
        e = est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]
        row = {"estimator": name, "wall_s": wall, "cpu_s": cpu, "target_s": TARGETS[name],
               "ok": wall <= TARGETS[name], "final_error_m": float(np.hypot(*e[-1])),
               "ate_m": float(np.sqrt(np.mean(np.sum(e * e, axis=1))))}
        if name == "smoother":
            row["optimise_s"] = est.info["optimise_s"]
            row["marginals_s"] = est.info["marginals_s"]
            row["lm_iterations"] = est.info["iterations"]
        if name == "isam2":
            row["factorization"] = est.info["factorization"]
        rows.append(row)
    print()
    print(load_line())
    print("| estimator | wall s (best) | CPU s | target s | within | final error m | ATE m | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        notes = ""
        if r["estimator"] == "smoother":
            notes = (f"{r['lm_iterations']} iterations: build+optimise {r['optimise_s']:.2f} s, "
                     f"marginals {r['marginals_s']:.2f} s")
        if r["estimator"] == "isam2":
            notes = f"{r['factorization']}, filtered pose + marginal at every epoch"
        print(f"| {r['estimator']} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} | {r['target_s']:.0f} | "
              f"{'yes' if r['ok'] else 'NO'} | {r['final_error_m']:.3f} | {r['ate_m']:.3f} | {notes} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"steps": log.n_steps, "observations": int(len(log.obs_step)),
                                               "epochs": int(len(log.epochs)), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
