"""``fastslam-bench simulate``: simulate one trial and write its log file."""

from __future__ import annotations

from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench simulate -o log.npz
  fastslam-bench simulate --regime very_high_motion --seed 3 --loops 2 -o hard.npz
  fastslam-bench simulate --course ../shared/data/courses/bailey_webmap.json --inflation 2 -o web.npz
"""


def register(sub):
    p = add_verb(sub, "simulate", "simulate a log file from a course, a noise regime and a seed", EXAMPLES)
    p.add_argument("--course", default=None,
                   help="built-in course (default, ambiguous, lawnmower:LANES:LENGTH), a catalogue name or a "
                        ".json/.mat file (default: the regime's course, else default)")
    p.add_argument("--regime", default="nominal",
                   help="nominal, high_motion, very_high_motion, precise_sensor, cluttered or ambiguous "
                        "(default: nominal)")
    p.add_argument("--clutter", type=_limits.non_negative, default=None, metavar="RATE",
                   help="false returns per scan (Poisson, uniform over the field of view; default: the regime's, 0)")
    p.add_argument("--detection-probability", type=float, default=None, metavar="P",
                   help="probability that a landmark in view is detected, in (0, 1] (default: the regime's, 1)")
    p.add_argument("--inflation", type=_limits.scale, default=1.0,
                   help="factor on the noise sigmas the estimators are told (default 1: the true noise)")
    p.add_argument("--loops", type=_limits.int_range(1), default=1,
                   help=f"loops around the course (default 1; at most about {_limits.MAX_STEPS} control steps in all "
                        "unless --allow-large)")
    p.add_argument("--seed", type=_limits.seed, default=0, help="seed of the noise (default 0)")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    _limits.add_force(p)
    _limits.add_allow_large(p, "--loops")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from datasets import Vehicle, get_regime, load_course, save_log, simulate
    from datasets.errors import ConfigError
    from datasets.files import check_output, guarded_file
    from datasets.world import check_clutter

    max_steps = _limits.MAX_STEPS

    if args.loops < 1:
        raise ConfigError(f"must be >= 1, got {args.loops}", field="--loops")
    regime = get_regime(args.regime, inflation=args.inflation)
    for opt, v in (("--clutter", args.clutter), ("--detection-probability", args.detection_probability)):
        try:
            check_clutter(0.0 if opt != "--clutter" else v, 1.0 if opt == "--clutter" else v)
        except ConfigError as e:
            if v is not None:
                raise ConfigError(e.detail, field=opt) from None
    course = load_course(args.course or regime.course or "default")
    check_output(args.output, inputs=[args.course] if args.course else [], force=args.force)
    vehicle = Vehicle()
    per_loop = course.loop_length() / (vehicle.speed * vehicle.dt)
    if per_loop * args.loops > max_steps and not args.allow_large:
        raise ConfigError(f"{args.loops} loops of course {course.name!r} (about {per_loop:.0f} control steps "
                          f"each) would be about {per_loop * args.loops:.3g} steps, above the limit of {max_steps} "
                          f"(at most {max(1, int(max_steps // per_loop))} loops; give --allow-large to lift it)",
                          field="--loops")
    log = simulate(course, regime, loops=args.loops, rng=np.random.default_rng(args.seed), seed=args.seed,
                   clutter=args.clutter, detection_probability=args.detection_probability)
    with guarded_file(args.output, inputs=[args.course] if args.course else [], force=args.force) as tmp:
        save_log(log, tmp)
    print(f"wrote {args.output}: {log.n_steps} steps, {len(log.obs_step)} observations, "
          f"course {course.name}, regime {regime.name}, seed {args.seed}"
          + (f", {int(log.is_clutter.sum())} false returns" if log.clutter > 0 else ""))
    return 0
