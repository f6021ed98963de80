"""Calibrate Victoria Park's noise from the data: variance components of the smoother's residuals.

    nice -n 10 .venv/bin/python benchmarks/victoria_calibrate.py [--duration STEPS] [--json out.json]

Starts from the file's own noise (odometry sigmas sqrt(diag(1e-4, 4e-6, 4e-6)), gtsam's reading of the
observations: range 0.632 m, bearing 0.2 rad) and iterates ``baselines.calibration.calibrate`` to its
fixed point; prints each iteration (sigma, chi-square, redundancy per axis). The result of the whole run
is recorded in ``datasets.victoria.CALIBRATED_NOISE`` (docs/realdata.md).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from baselines.calibration import calibrate
from datasets.victoria import load_victoria


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--probes", type=int, default=64)
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--max-iterations", type=int, default=40)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    def load(odo, obs):
        return load_victoria(duration=args.duration, noise="file", odometry_sigmas=odo, observation_sigmas=obs)

    def show(it, row):
        print(it, json.dumps({k: {q: round(v, 6) if isinstance(v, float) else v for q, v in r.items()}
                              for k, r in row.items()}), flush=True)

    start_odo = (math.sqrt(1e-4), math.sqrt(4e-6), math.sqrt(4e-6))
    start_obs = (math.sqrt(0.4), math.sqrt(0.04))
    cal = calibrate(load, start_odo, start_obs, np.random.default_rng(args.seed), probes=args.probes,
                    max_iterations=args.max_iterations, progress=show)
    out = {**cal.as_dict(), "wall_s": cal.wall_s, "duration": args.duration, "history": cal.history}
    print(json.dumps(cal.as_dict()), f"{cal.wall_s:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
