"""FastSLAM 1.0 / 2.0 (100 particles) on Victoria Park over several seeds, and where the NIS tail lies.

    nice -n 10 .venv/bin/python benchmarks/victoria_seeds.py --reference DIR [--seeds 8] [--start STEP]
        [--duration STEPS] [--noise conditional|floor|turn|file] [--turn SIGMA] [--obs-sigmas RANGE BEARING]
        [--breakdown] [--filters fs1-100 fs2-100 fs2-10 fs2-1] [--outliers header|none] [--odometry-scale F]
        [--coalescence header|none] [--resample-threshold T] [--outlier-share EPS]

``DIR``: the output of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR --json DIR/rows.json``
on the same noise and window (its smoother is the reference, its EKF the denominator of "x EKF"; a
reference of a longer run is cut to the window, windows sharing the frame, and then there is no EKF
ratio or NEES). ``--outlier-share EPS`` puts the share of gross sightings into the log's header (the
loader records none; FastSLAM's outlier model then acts). With the window's own reference, the median
over epochs of the pose NEES (3 dof) against the smoother, the EKF's and per seed the filter's
(``validation.metrics.functions.pose_nees``: the smoother's poses as the truth, the estimator's own
covariance; epoch 0, of zero covariance, left out).
Per filter: ATE relative to the smoother
(mean, sd and standard error over seeds 0..N-1, per seed), mean NIS (2 dof) per seed, the share of NIS
values beyond chi-square(2)'s 99.9 % point (13.8), the share of epochs with ESS < 2; with the outlier
model (``--outliers header``, the filters' default) the share of the scored observations the particles
called clutter (their weight, averaged) and its expectation under the model (the estimate's info).
``--coalescence none`` turns off the restoration of the path lost to resampling (the filters' default
restores it where the log header says so: Victoria Park's default noise); ``--resample-threshold T``
replaces the filters' resampling threshold (0.75). ``--odometry-scale F`` multiplies the odometry
covariances told to the filters by F (a mis-tuned filter, a negative control; the reference is not
re-made).
``--obs-sigmas`` replaces the observation noise (the loader's ``observation_sigmas``; the reference is
the one given, made with the same option if it is to match).
``--breakdown`` (seed 1) splits the NIS values by the step's turn and length, the steps since the
landmark was last seen, its sightings so far, and by stretch of the run (tail share and median).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from datasets import load_estimate
from datasets.victoria import load_victoria
from fastslam import FastSLAM1, FastSLAM2
from validation.metrics.functions import pose_nees

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import victoria_parser  # noqa: E402  (the benchmarks' folder, just put on the path)

TAIL = 13.8155  # chi-square(2) 99.9 % point


def nis_features(log):
    """Per observation of a landmark seen at an earlier step (the ones a filter scores, in log order):
    its step, the turn and length of the step leading to it, steps since last seen, sightings so far."""
    u = log.controls
    first, last, count = {}, {}, {}
    rows = []
    for k, lm in zip(log.obs_step.tolist(), log.obs_landmark.tolist(), strict=True):
        if lm in first and first[lm] < k:
            j = max(k - 1, 0)
            rows.append((k, abs(u[j, 2]), float(np.hypot(u[j, 0], u[j, 1])), k - last[lm], count[lm]))
        first.setdefault(lm, k)
        last[lm] = k
        count[lm] = count.get(lm, 0) + 1
    return np.asarray(rows, float).reshape(-1, 5)


def breakdown(nis, feat, n_steps):
    names = {"turn (rad)": (1, [0, .01, .03, .06, .09, 1]), "step (m)": (2, [0, .3, .6, .8, 2]),
             "steps since seen": (3, [0, 2, 10, 100, 1000, 1e9]), "sightings so far": (4, [1, 2, 5, 10, 1e9]),
             "stretch (step)": (0, list(np.linspace(0, n_steps + 1, 8).round()))}
    for label, (col, edges) in names.items():
        parts = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            m = (feat[:, col] >= a) & (feat[:, col] < b)
            if m.any():
                parts.append(f"[{a:g}, {b:g}) n={m.sum()} tail {np.mean(nis[m] > TAIL):.3f} "
                             f"median {np.median(nis[m]):.2f}")
        print(f"   {label}: " + " | ".join(parts))


def main(argv=None):
    ap = victoria_parser(__doc__)
    ap.add_argument("--turn", type=float, default=None, help="odometry_turn_sigma (default: the loader's)")
    ap.add_argument("--obs-sigmas", type=float, nargs=2, default=None, metavar=("RANGE", "BEARING"))
    ap.add_argument("--breakdown", action="store_true")
    ap.add_argument("--filters", nargs="*", default=["fs1-100", "fs2-100"])
    ap.add_argument("--outliers", default="header")
    ap.add_argument("--odometry-scale", type=float, default=1.0)
    ap.add_argument("--coalescence", default="header")
    ap.add_argument("--resample-threshold", type=float, default=0.75)
    ap.add_argument("--outlier-share", type=float, default=None, metavar="EPS",
                    help="put outlier_share = EPS into the log's header (the loader writes none; e.g. "
                         "datasets.victoria.OUTLIER_SHARE, 0.0183)")
    args = ap.parse_args(argv)
    kw = {} if args.noise is None else {"noise": args.noise}
    log = load_victoria(start=args.start, duration=args.duration, **kw, odometry_turn_sigma=args.turn,
                        observation_sigmas=None if args.obs_sigmas is None else tuple(args.obs_sigmas))
    if args.odometry_scale != 1.0:
        log = log.replace(control_cov=log.control_cov * args.odometry_scale)
    if args.outlier_share is not None:
        log = log.replace(header={**log.header, "outlier_share": args.outlier_share})
    smoother = load_estimate(Path(args.reference) / "smoother.npz")
    own = smoother.pose_mean.shape[0] == log.n_steps + 1  # the window's own smoother (else a longer run's, cut)
    a = 0 if own else log.header["victoria"]["start"]
    ref = smoother.pose_mean[a:a + log.n_steps + 1]
    rows = json.loads((Path(args.reference) / "rows.json").read_text())["rows"]
    ekf = next((r["ate_vs_smoother"] for r in rows if r["estimator"] == "ekf"), float("nan")) if own else float("nan")
    view = log.replace(true_poses=smoother.pose_mean) if own else None  # the smoother's poses as the truth
    nees_ekf = math.nan
    if own:
        nees_ekf = float(np.nanmedian(pose_nees(view, load_estimate(Path(args.reference) / "ekf.npz"))))
    print(f"{log.n_steps} steps, noise {log.header['noise_calibration']['sigmas']}, told {log.assumed_noise}; "
          f"EKF {ekf:.2f} m, median pose NEES against the smoother {nees_ekf:.2f}", flush=True)
    feat = nis_features(log)
    t0 = time.process_time()
    classes = {"fs1": FastSLAM1, "fs2": FastSLAM2}
    for name in args.filters:
        kind, _, m = name.partition("-")
        cls, m = classes[kind], int(m)
        ate, nis_mean, tail, ess2, rej, rexp, nees = [], [], [], [], [], [], []
        for s in range(args.seeds):
            est = cls(n_particles=m, outliers=args.outliers, coalescence=args.coalescence,
                      resample_threshold=args.resample_threshold).run(log, np.random.default_rng(s))
            ate.append(float(np.sqrt(np.mean(np.sum((est.pose_mean[:, :2] - ref[:, :2]) ** 2, 1)))))
            nis = np.asarray(est.nis_value)
            nis_mean.append(float(nis.mean()))
            tail.append(float(np.mean(nis > TAIL)))
            ess2.append(float(np.mean(est.ess < 2.0)))
            rej.append(est.info.get("nis_rejected_share", 0.0))
            rexp.append(est.info.get("nis_rejected_expected", 0.0))
            nees.append(float(np.nanmedian(pose_nees(view, est))) if own else math.nan)
            if args.breakdown and s == 1 and nis.size == feat.shape[0]:
                print(f" {cls.__name__} seed 1 NIS by:")
                breakdown(nis, feat, log.n_steps)
        a = np.asarray(ate)
        se = a.std(ddof=1) / np.sqrt(a.size)
        print(f"{cls.__name__}-{m}: ATE {a.mean():.2f} m (sd {a.std(ddof=1):.2f}, se {se:.2f};"
              f" {a.mean() / ekf:.2f}x EKF) per seed {' '.join(f'{x:.1f}' for x in a)};"
              f" mean NIS {np.mean(nis_mean):.2f}"
              f" per seed {' '.join(f'{x:.2f}' for x in nis_mean)}; beyond 13.8 {np.mean(tail):.4f};"
              f" ESS < 2 {np.mean(ess2):.5f}; rejected {np.mean(rej):.4f} (expected {np.mean(rexp):.4f})"
              f" per seed {' '.join(f'{x:.3f}' for x in rej)}; median pose NEES against the smoother per seed"
              f" {' '.join(f'{x:.1f}' for x in nees)}", flush=True)
    print(f"cpu {time.process_time() - t0:.0f} s")


if __name__ == "__main__":
    main()
