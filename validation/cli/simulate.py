"""``fastslam-bench simulate``: simulate one trial and write its log file."""

from __future__ import annotations

import numpy as np

from datasets import Vehicle, get_regime, load_course, save_log, simulate
from datasets.files import check_output
from datasets.limits import MAX_STEPS

from . import _limits


def register(sub):
    p = sub.add_parser("simulate", help="simulate a log file from a course, a noise regime and a seed")
    p.add_argument("--course", default="default", help="built-in course name (default) or a .json/.mat file")
    p.add_argument("--regime", default="nominal",
                   help="nominal, high_motion, very_high_motion or precise_sensor (default: nominal)")
    p.add_argument("--inflation", type=_limits.scale, default=1.0,
                   help="factor on the noise sigmas the estimators are told (default 1: the true noise)")
    p.add_argument("--loops", type=_limits.int_range(1), default=1,
                   help=f"loops around the course (default 1; at most about {MAX_STEPS} control steps in all "
                        "unless --allow-large)")
    p.add_argument("--seed", type=_limits.seed, default=0, help="seed of the noise (default 0)")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    _limits.add_force(p)
    _limits.add_allow_large(p, "--loops")
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets.errors import ConfigError

    if args.loops < 1:
        raise ConfigError(f"must be >= 1, got {args.loops}", field="--loops")
    course = load_course(args.course)
    check_output(args.output, inputs=[args.course], force=args.force)
    vehicle = Vehicle()
    per_loop = course.loop_length() / (vehicle.speed * vehicle.dt)
    if per_loop * args.loops > MAX_STEPS and not args.allow_large:
        raise ConfigError(f"{args.loops} loops of course {course.name!r} (about {per_loop:.0f} control steps "
                          f"each) would be about {per_loop * args.loops:.3g} steps, above the limit of {MAX_STEPS} "
                          f"(at most {max(1, int(MAX_STEPS // per_loop))} loops; give --allow-large to lift it)",
                          field="--loops")
    regime = get_regime(args.regime, inflation=args.inflation)
    log = simulate(course, regime, loops=args.loops, rng=np.random.default_rng(args.seed), seed=args.seed)
    save_log(log, args.output)
    print(f"wrote {args.output}: {log.n_steps} steps, {len(log.obs_step)} observations, "
          f"course {course.name}, regime {regime.name}, seed {args.seed}")
    return 0
