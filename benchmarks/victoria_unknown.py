"""Victoria Park with unknown data association: FS2-ml and EKF-jcbb, judged against the smoother.

    nice -n 10 .venv/bin/python benchmarks/victoria_unknown.py [--reference SMOOTHER.npz]
        [--duration STEPS] [--noise file|floor|turn|conditional|calibrated] [--odometry-inflation F] [--seeds 3]
        [--existence-miss 1.0|detection] [--obs-sigmas RANGE BEARING] [--json out.json]

The estimators get the log with its landmark ids hidden: every observation's id replaced by one drawn
at random from the log's ids (so the contract holds and nothing of the true labels is left); the
file's ids are used only for scoring. Per run: ATE relative to the smoother (raw and SE(2)-aligned,
the reference a saved known-association smoother estimate of the same steps: ``victoria_eval.py
--save``), the association scores of ``validation.metrics.association`` (drift-free: each
estimated landmark stands for the file's landmark most of its observations came from; the share of
observations labelled wrong, split true landmarks, merged estimated landmarks), the number of
mapped landmarks and the map's OSPA (cut-off 5 m, order 2) against the smoother's map. Seeds only
vary the particle filter's stream. It also prints the laser's detection probability measured against
the reference (poses and map; recorded in ``datasets.victoria.DETECTION_PROBABILITY``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from baselines import EKFSLAM
from datasets import load_estimate
from datasets.se2 import align_se2, apply_se2
from datasets.victoria import load_victoria
from fastslam import FastSLAM2
from validation.metrics import ospa


def hide_ids(log, rng):
    """The log with every observation's landmark id replaced by a random one of its ids."""
    ids = np.asarray(log.landmark_ids)
    return log.replace(obs_landmark=ids[rng.integers(0, ids.size, size=log.obs_landmark.size)])


def scores(log, est):
    from validation.metrics.association import association_scores

    return association_scores(log.obs_landmark, est.obs_assoc, len(est.landmark_ids))


def detection_probability(log, ref):
    """The share of (step, landmark) pairs with the landmark (the reference's map) within the sensor's
    range and field of view from the reference pose that have a sighting in the log."""
    from datasets import wrap_angle

    seen = set(zip(log.obs_step.tolist(), log.obs_landmark.tolist(), strict=True))
    r_max, fov = log.header["sensor"]["max_range"], log.header["sensor"]["fov"]
    n = k = 0
    for s, p in enumerate(ref.pose_mean):
        d = ref.landmark_mean - p[:2]
        bearing = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[2])
        inview = (np.hypot(d[:, 0], d[:, 1]) < r_max) & (np.abs(bearing) < fov / 2)
        n += int(inview.sum())
        k += sum((s, int(i)) in seen for i in ref.landmark_ids[inview])
    return k, n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", default=None, help="saved smoother estimate (default: run the smoother)")
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--noise", default="file", help="the loader's noise (default file: not the loader's default)")
    ap.add_argument("--odometry-inflation", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--only", nargs="*", default=["fs2-ml", "ekf-jcbb"])
    ap.add_argument("--existence-miss", default="1.0", help='FS2-ml existence_miss: a number or "detection"')
    ap.add_argument("--obs-sigmas", type=float, nargs=2, default=None, metavar=("RANGE", "BEARING"),
                    help="the observation noise the estimators are told (default: the loader's)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    log = load_victoria(duration=args.duration, noise=args.noise, odometry_inflation=args.odometry_inflation,
                        observation_sigmas=args.obs_sigmas)
    miss = args.existence_miss if args.existence_miss == "detection" else float(args.existence_miss)
    if args.reference:
        ref = load_estimate(args.reference)
    else:
        from baselines import Smoother

        ref = Smoother().run(log)
    if not np.array_equal(ref.epochs, log.epochs):
        raise SystemExit("the reference's epochs differ from this log's")
    k, n = detection_probability(log, ref)
    print(f"detection probability against the reference: {k} of {n} = {k / max(n, 1):.4f}", flush=True)
    hidden = hide_ids(log, np.random.default_rng(2323))
    runs = []
    if "fs2-ml" in args.only:
        runs += [(f"fs2-{args.particles}-ml", s, FastSLAM2(n_particles=args.particles, association="ml",
                                                                     existence_miss=miss))
                 for s in range(args.seeds)]
    if "ekf-jcbb" in args.only:
        runs.append(("ekf-jcbb", 0, EKFSLAM(association="jcbb")))
    rows = []
    for name, seed, est_cfg in runs:
        t0 = time.perf_counter()
        est = est_cfg.run(hidden, np.random.default_rng([23, seed]))
        wall = time.perf_counter() - t0
        d = est.pose_mean[:, :2] - ref.pose_mean[:, :2]
        theta, t = align_se2(est.pose_mean[:, :2], ref.pose_mean[:, :2])
        da = apply_se2(theta, t, est.pose_mean[:, :2]) - ref.pose_mean[:, :2]
        row = {"estimator": name, "seed": seed, "wall_s": wall,
               "ate_vs_smoother": float(np.sqrt(np.mean(np.sum(d**2, 1)))),
               "ate_aligned_vs_smoother": float(np.sqrt(np.mean(np.sum(da**2, 1)))),
               "n_landmarks": int(len(est.landmark_ids)), "n_reference_landmarks": int(len(ref.landmark_ids)),
               "map_ospa_vs_smoother": float(ospa(est.landmark_mean, ref.landmark_mean)),
               **scores(log, est)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": log.n_steps, "noise": args.noise, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
