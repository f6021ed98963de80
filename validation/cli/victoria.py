"""``fastslam-bench victoria -o LOG.npz``: the Victoria Park run (GTSAM's example file) as a log."""

from __future__ import annotations

from datasets import save_log
from datasets.victoria import OBSERVATION_NOISE, load_victoria


def register(sub):
    p = sub.add_parser("victoria", help="convert the Victoria Park run shipped with gtsam into a log file",
                       description="Read gtsam's victoria_park.txt (relative odometry with covariances, "
                                   "body-frame landmark sightings, known association, no ground truth) and "
                                   "write it as an ordinary log (se2_increment controls, range-bearing "
                                   "observations; how they were converted is in the header; see "
                                   "datasets/victoria.py).")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    p.add_argument("--file", default=None, help="the data file (default: the gtsam wheel's victoria_park.txt)")
    p.add_argument("--start", type=int, default=None, help="first step (pose index along the chain, default 0)")
    p.add_argument("--duration", type=int, default=None, help="number of steps to keep (default: to the end)")
    p.add_argument("--observation-noise", choices=OBSERVATION_NOISE, default="gtsam",
                   help="range-bearing noise: gtsam's own reading of the file (default) or the file's (x, y) "
                        "covariance propagated at the median range")
    p.add_argument("--odometry-inflation", type=float, default=1.0,
                   help="factor on the odometry sigmas (default 1: the file's covariances)")
    p.set_defaults(func=run)


def run(args) -> int:
    log = load_victoria(args.file, start=args.start, duration=args.duration,
                        observation_noise=args.observation_noise, odometry_inflation=args.odometry_inflation)
    save_log(log, args.output)
    v = log.header["victoria"]
    print(f"wrote {args.output}: victoria_park steps {v['start']}..{v['start'] + v['duration']}, "
          f"{len(log.obs_step)} observations of {len(log.landmark_ids)} landmarks, no ground truth")
    return 0
