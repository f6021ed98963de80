"""``fastslam-bench simulate``: simulate one trial and write its log file."""

from __future__ import annotations

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench simulate -o log.npz
  fastslam-bench simulate --regime very_high_motion --seed 3 --loops 2 -o hard.npz
  fastslam-bench simulate --course ../shared/data/courses/bailey_webmap.json --inflation 2 -o web.npz
"""


def register(sub):
    p = add_verb(sub, "simulate", "simulate a log file from a course, a noise regime and a seed", EXAMPLES)
    p.add_argument("--course", default="default",
                   help="built-in course (default, lawnmower:LANES:LENGTH) or a .json/.mat file")
    p.add_argument("--regime", default="nominal",
                   help="nominal, high_motion, very_high_motion or precise_sensor (default: nominal)")
    p.add_argument("--inflation", type=float, default=1.0,
                   help="factor on the noise sigmas the estimators are told (default 1: the true noise)")
    p.add_argument("--loops", type=int, default=1, help="loops around the course (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from datasets import get_regime, load_course, save_log, simulate
    from datasets.errors import ConfigError

    if args.loops < 1:
        raise ConfigError(f"must be >= 1, got {args.loops}", field="--loops")
    course = load_course(args.course)
    regime = get_regime(args.regime, inflation=args.inflation)
    log = simulate(course, regime, loops=args.loops, rng=np.random.default_rng(args.seed), seed=args.seed)
    save_log(log, args.output)
    print(f"wrote {args.output}: {log.n_steps} steps, {len(log.obs_step)} observations, "
          f"course {course.name}, regime {regime.name}, seed {args.seed}")
    return 0
