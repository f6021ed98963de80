"""FS2-ml on the five robots of a MRCLAM dataset without barcodes: ATE and drift-free association scores.

    nice -n 10 .venv/bin/python benchmarks/mrclam_unknown.py [--data DIR] [--miss detection 1.0 0.1]

Per existence penalty (``existence_miss``: "detection" = the rule derived from the log's detection
probability, or a number) and robot, full length, FS2 with 100 particles, stream
``[20261213, robot, 0]`` (benchmarks/mrclam_eval.py's seed 0): ATE against the Vicon truth, the number
of mapped landmarks and ``validation.metrics.association.association_scores``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from datasets.mrclam import load_mrclam, robots_in
from fastslam import FastSLAM2

DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--miss", nargs="+", default=["detection", "1.0"])
    ap.add_argument("--particles", type=int, default=100)
    args = ap.parse_args(argv)
    from validation.metrics.association import association_scores

    for miss in args.miss:
        value = miss if miss == "detection" else float(miss)
        for r in robots_in(args.data):
            log = load_mrclam(args.data, r)
            t0 = time.perf_counter()
            est = FastSLAM2(n_particles=args.particles, association="ml", existence_miss=value).run(
                log, np.random.default_rng([20261213, r, 0]))
            d = est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]
            row = {"existence_miss": miss, "robot": r, "detection_probability": log.detection_probability,
                   "ate": float(np.sqrt(np.mean(np.sum(d**2, 1)))), "n_landmarks": int(len(est.landmark_ids)),
                   "wall_s": time.perf_counter() - t0}
            row.update(association_scores(log.obs_landmark, est.obs_assoc, len(est.landmark_ids)))
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
