"""FastSLAM's restoration of the path lost to resampling (``coalescence``) where the answer is known:
simulated logs (true noise = told noise, so a consistent filter's mean NIS is 2 for 2 dof), with and
without the header entry that turns it on.

    nice -n 10 .venv/bin/python benchmarks/coalescence_simulated.py [--course default] [--loops 3] [--seeds 6]

Per filter (FS1-100, FS2-100) and variant: mean NIS per seed, ATE against the truth, the median
pose NEES (3 dof; the suite's metrics) and the landmarks restored. Logs: seeds 100.. (simulator), filters: seeds 0.. .
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from datasets import get_regime, load_course, simulate
from fastslam import FastSLAM1, FastSLAM2
from validation.metrics.functions import ate, pose_nees


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="default")
    ap.add_argument("--loops", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--particles", type=int, default=100)
    args = ap.parse_args(argv)
    course = load_course(args.course)
    t0 = time.process_time()
    for cls in (FastSLAM1, FastSLAM2):
        res = {"unrestored": [], "restored": []}
        for s in range(args.seeds):
            log = simulate(course, get_regime("nominal"), loops=args.loops, rng=np.random.default_rng(100 + s))
            on = log.replace(header={**log.header, "coalescence": "odometry"})
            for kind, lg in (("unrestored", log), ("restored", on)):
                est = cls(n_particles=args.particles).run(lg, np.random.default_rng(s))
                res[kind].append((float(np.mean(est.nis_value)), ate(log, est),
                                  float(np.nanmedian(pose_nees(log, est))), est.info.get("n_landmarks_restored", 0)))
        for kind, v in res.items():
            a = np.array(v)
            print(f"{cls.__name__}-{args.particles} {kind}: mean NIS {a[:, 0].mean():.2f} (per seed "
                  f"{' '.join(f'{x:.2f}' for x in a[:, 0])}), ATE {a[:, 1].mean():.2f} m, median pose NEES "
                  f"{a[:, 2].mean():.0f} (3 dof), landmarks restored {a[:, 3].mean():.0f}", flush=True)
    print(f"cpu {time.process_time() - t0:.0f} s")


if __name__ == "__main__":
    main()
