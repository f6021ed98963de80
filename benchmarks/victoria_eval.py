"""Every estimator on the Victoria Park run (gtsam's example file), judged against the smoother.

    python benchmarks/victoria_eval.py [--start STEP] [--duration STEPS] [--noise file|floor|calibrated]
        [--odometry-inflation F] [--only EST ...] [--param EST.FIELD=VALUE] [--save DIR]
        [--reference EST.npz] [--json out.json] [--obs-sigmas RANGE BEARING] [--odometry-sigmas X Y PHI]

The noise defaults to the loader's (``conditional``: the floor, the turn component and the observation
noise estimated given them; docs/realdata.md).

Victoria Park has no ground truth: the reference is the GTSAM batch smoother's estimate on the same
log (the information limit). Per estimator, run once: wall time, ATE relative to the smoother (RMSE
of the position difference over all epochs, raw and after a closed-form SE(2) alignment), final
position difference, mean NIS (2 dof; 2 for a consistent filter), the share of NIS values inside
the two-sided 95 % chi-square(2) interval and (particle filters) the share of epochs with ESS < 2.
Seeds: 1 for the particle filters.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy import stats

from baselines import EKFSLAM, ISAM2Smoother, Smoother
from datasets.se2 import align_se2, apply_se2
from datasets.victoria import load_victoria
from fastslam import FastSLAM1, FastSLAM2

ESTIMATORS = {"smoother": Smoother, "ekf": EKFSLAM, "fs1-100": (FastSLAM1, {"n_particles": 100}),
              "fs2-100": (FastSLAM2, {"n_particles": 100}), "fs2-10": (FastSLAM2, {"n_particles": 10}),
              "fs2-1": (FastSLAM2, {"n_particles": 1}), "isam2": ISAM2Smoother}


def _make(name, params):
    spec = ESTIMATORS[name]
    cls, base = spec if isinstance(spec, tuple) else (spec, {})
    return cls(**{**base, **params.get(name, {})})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=int, default=None)
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--odometry-inflation", type=float, default=1.0)
    ap.add_argument("--noise", default=None,
                    help="file | floor | turn | conditional | calibrated (default: the loader's, conditional)")
    ap.add_argument("--obs-sigmas", type=float, nargs=2, default=None, metavar=("RANGE", "BEARING"),
                    help="the observation noise (range m, bearing rad) instead of the loader's")
    ap.add_argument("--odometry-sigmas", type=float, nargs=3, default=None, metavar=("X", "Y", "PHI"),
                    help="every step's odometry sigmas (m, m, rad; tangent space) instead of the loader's")
    ap.add_argument("--param", action="append", default=[], metavar="EST.FIELD=VALUE",
                    help="an estimator parameter, e.g. fs2-100.n_particles=10 (JSON value)")
    ap.add_argument("--only", nargs="*", default=None, help="estimators to run (the smoother always runs)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--save", default=None, metavar="DIR", help="write every estimate to DIR/<name>.npz")
    ap.add_argument("--reference", default=None, metavar="EST",
                    help="a saved smoother estimate of the file's own log (same steps) instead of running it")
    args = ap.parse_args(argv)
    params: dict = {}
    for item in args.param:
        key, _, value = item.partition("=")
        name, _, fld = key.partition(".")
        params.setdefault(name, {})[fld] = json.loads(value)
    kw = {} if args.noise is None else {"noise": args.noise}
    if args.obs_sigmas:
        kw["observation_sigmas"] = tuple(args.obs_sigmas)
    if args.odometry_sigmas:
        kw["odometry_sigmas"] = tuple(args.odometry_sigmas)
    log = load_victoria(start=args.start, duration=args.duration, odometry_inflation=args.odometry_inflation, **kw)
    print(f"victoria_park: {log.n_steps} steps, {log.obs_step.size} observations, {log.landmark_ids.size} landmarks",
          flush=True)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2)
    rows, ref = [], None
    if args.reference:
        from datasets import load_estimate

        ref = load_estimate(args.reference)  # may come from the uninflated log: compared by epoch
        if not np.array_equal(ref.epochs, log.epochs):
            raise SystemExit("the reference's epochs differ from this log's")
    for name in ESTIMATORS:
        if args.only is not None and name not in args.only and (ref is not None or name != "smoother"):
            continue
        t0 = time.perf_counter()
        est = _make(name, params).run(log, np.random.default_rng(1))
        wall = time.perf_counter() - t0
        if args.save:
            from pathlib import Path

            from datasets import save_estimate

            save_estimate(est, Path(args.save) / f"{name}.npz")
        if ref is None:
            ref = est
        d = est.pose_mean[:, :2] - ref.pose_mean[:, :2]
        theta, t = align_se2(est.pose_mean[:, :2], ref.pose_mean[:, :2])
        da = apply_se2(theta, t, est.pose_mean[:, :2]) - ref.pose_mean[:, :2]
        nis = est.nis_value if est.nis_value is not None else np.zeros(0)
        row = {"estimator": name, "wall_s": wall, "ate_vs_smoother": float(np.sqrt(np.mean(np.sum(d**2, 1)))),
               "ate_aligned_vs_smoother": float(np.sqrt(np.mean(np.sum(da**2, 1)))),
               "final_vs_smoother": float(np.hypot(*d[-1])),
               "mean_nis": float(nis.mean()) if nis.size else None,
               "nis_in_95": float(np.mean((nis > lo) & (nis < hi))) if nis.size else None,
               "ess_below_2": float(np.mean(est.ess < 2.0)) if name.startswith("fs") else None,
               "info": {k: est.info.get(k) for k in ("chi2_per_dof", "start", "n_resamples", "min_ess")
                        if k in est.info}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": log.n_steps, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
