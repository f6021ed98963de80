"""Calibrate Victoria Park's noise from the data: variance components of the smoother's residuals.

    nice -n 10 .venv/bin/python benchmarks/victoria_calibrate.py [--duration STEPS] [--json out.json]
        [--start file|floor] [--turn START] [--fix AXIS ...] [--warm SMOOTHER.npz]

Starts from the file's own noise (odometry sigmas sqrt(diag(1e-4, 4e-6, 4e-6)), gtsam's reading of the
observations: range 0.632 m, bearing 0.2 rad), or with ``--start floor`` from the floor (odometry sigmas
x 3), and iterates ``baselines.calibration.calibrate`` to its fixed point; prints each iteration (sigma,
chi-square, redundancy per axis). ``--turn START`` adds the heading's turn component (variance
``(sigma_turn dtheta)^2`` per step) from that start value; ``--fix`` keeps axes at their start values
(x, y, phi, phi_turn, bearing, range); ``--warm`` starts the first solve from a saved smoother estimate
of the same steps (``benchmarks/victoria_eval.py --save DIR``) instead of dead reckoning. Recorded
results: the whole run from the file's noise in ``datasets.victoria.CALIBRATED_NOISE``; the turn
component given the floor (``--start floor --turn 0.1 --fix x y phi bearing range --warm
DIR/smoother.npz``, DIR from ``victoria_eval.py --noise floor --save DIR``) in
``datasets.victoria.ODOMETRY_TURN_SIGMA`` (docs/realdata.md).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from baselines.calibration import calibrate
from datasets.victoria import ODOMETRY_FLOOR_FACTOR, load_victoria


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--probes", type=int, default=64)
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--max-iterations", type=int, default=40)
    ap.add_argument("--start", choices=("file", "floor"), default="file")
    ap.add_argument("--turn", type=float, default=None, metavar="START")
    ap.add_argument("--fix", nargs="*", default=[])
    ap.add_argument("--warm", default=None, metavar="SMOOTHER.npz")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    def load(odo, obs, turn=None):
        return load_victoria(duration=args.duration, noise="file", odometry_sigmas=odo, observation_sigmas=obs,
                             odometry_turn_sigma=turn)

    def show(it, row):
        print(it, json.dumps({k: {q: round(v, 6) if isinstance(v, float) else v for q, v in r.items()}
                              for k, r in row.items()}), flush=True)

    f = ODOMETRY_FLOOR_FACTOR if args.start == "floor" else 1.0
    start_odo = (f * math.sqrt(1e-4), f * math.sqrt(4e-6), f * math.sqrt(4e-6))
    start_obs = (math.sqrt(0.4), math.sqrt(0.04))
    warm = None
    if args.warm:
        from datasets import load_estimate

        warm = load_estimate(args.warm)
    cal = calibrate(load, start_odo, start_obs, np.random.default_rng(args.seed), probes=args.probes,
                    max_iterations=args.max_iterations, turn_sigma=args.turn, fixed=args.fix, start=warm,
                    progress=show)
    out = {**cal.as_dict(), "wall_s": cal.wall_s, "duration": args.duration, "history": cal.history}
    print(json.dumps(cal.as_dict()), f"{cal.wall_s:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
