"""``fastslam-bench victoria -o LOG.npz``: the Victoria Park run (GTSAM's example file) as a log."""

from __future__ import annotations

from . import LazyChoices, LazyText, _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench victoria -o victoria.npz
  fastslam-bench victoria -o vp500.npz --start 0 --duration 500 --noise floor --observation-noise propagated
  fastslam-bench victoria -o vp-cal.npz --noise calibrated
"""


def _noise_choices():
    from datasets.victoria import OBSERVATION_NOISE  # not at registration: datasets imports numpy

    return OBSERVATION_NOISE


def register(sub):
    p = add_verb(sub, "victoria",
                 "convert the Victoria Park run shipped with gtsam into a log file",
                 EXAMPLES,
                 description="Read gtsam's victoria_park.txt (relative odometry with covariances, "
                             "body-frame landmark sightings, known association, no ground truth) and "
                             "write it as an ordinary log (se2_increment controls, range-bearing "
                             "observations; how they were converted is in the header; see "
                             "datasets/victoria.py).")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    p.add_argument("--file", default=None, help="the data file (default: the gtsam wheel's victoria_park.txt)")
    p.add_argument("--start", type=int, default=None, help="first step (pose index along the chain, default 0)")
    p.add_argument("--duration", type=int, default=None, help="number of steps to keep (default: to the end)")
    p.add_argument("--observation-noise", choices=LazyChoices(_noise_choices), default=None, metavar="KIND",
                   help=LazyText(lambda: f"range-bearing noise, one of {', '.join(_noise_choices())}: gtsam's own "
                                         "reading of the file (default gtsam) or the file's (x, y) covariance "
                                         "propagated at the median range; only with --noise file, floor or turn "
                                         "(conditional, the default, and calibrated set their own: refused "
                                         "with them)"))
    p.add_argument("--noise", choices=("file", "floor", "turn", "conditional", "calibrated"), default=None,
                   help="the noise the estimators are told: the file's own covariances, the same with the odometry "
                        "sigmas x 3 (floor: what a particle filter needs), the floor plus a heading component "
                        "proportional to each step's turn (turn, estimated from the data), turn with the "
                        "observation noise estimated given it (conditional, the default), or every sigma calibrated "
                        "from the data (variance components of the smoother's residuals); docs/realdata.md")
    p.add_argument("--odometry-inflation", type=float, default=1.0,
                   help="a further factor on the odometry sigmas of --noise (default 1: none)")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets import save_log
    from datasets.files import check_output, guarded_file
    from datasets.victoria import load_victoria

    check_output(args.output, inputs=[args.file] if args.file else [], force=args.force)
    log = load_victoria(args.file, start=args.start, duration=args.duration,
                        observation_noise=args.observation_noise, odometry_inflation=args.odometry_inflation,
                        **({} if args.noise is None else {"noise": args.noise}))
    with guarded_file(args.output, inputs=[args.file] if args.file else [], force=args.force) as tmp:
        save_log(log, tmp)
    v = log.header["victoria"]
    print(f"wrote {args.output}: victoria_park steps {v['start']}..{v['start'] + v['duration']}, "
          f"{len(log.obs_step)} observations of {len(log.landmark_ids)} landmarks, no ground truth")
    return 0
