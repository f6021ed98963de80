"""``fastslam-bench run NAME LOG -o EST``: run one estimator on one log and write its estimate."""

from __future__ import annotations

import json

from ..registry import ESTIMATORS, estimator_class
from . import LazyChoices, LazyText, _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench run fastslam2 log.npz -o est.npz --particles 100 --seed 1
  fastslam-bench run ekf log.npz -o ekf.npz
  fastslam-bench run fastslam1 log.npz -o est.npz --set resample_threshold=0.5
  fastslam-bench run external log.npz -o est.npz --set 'command=["./my_slam", "{log}", "{out}"]'
  fastslam-bench run my_package.filters:MyFilter log.npz -o est.npz
"""

# command-line option -> estimator config field
OPTION_FIELDS = {
    "particles": "n_particles",
    "resampler": "resampler",
    "resample_threshold": "resample_threshold",
    "weighting": "weighting",
    "association": "association",
}


def register(sub):
    p = add_verb(sub, "run", "run one estimator on a log file and write its estimate", EXAMPLES)
    p.add_argument("estimator", metavar="ESTIMATOR",
                   help=f"a built-in ({', '.join(ESTIMATORS)}), an installed plugin's name (info --estimators) or "
                        "module:Class")
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("-o", "--output", required=True, help="estimate file to write (.npz)")
    p.add_argument("--seed", type=_limits.seed, default=0, help="seed of the estimator's random stream (default 0)")
    # defaults and choices are read from the estimators when the help is shown or the option is parsed
    # (LazyText, LazyChoices): building the parser must not import fastslam or baselines (gtsam)
    def fs1(key):
        return lambda: _defaults("fastslam1").get(key)

    p.add_argument("--particles", type=_limits.int_range(1),
                   help=LazyText(lambda: f"FastSLAM: number of particles (default {fs1('n_particles')()}; at most "
                                         f"{_limits.MAX_PARTICLES} unless --allow-large)"))
    p.add_argument("--resampler", choices=LazyChoices(_resamplers), metavar="SCHEME",  # metavar: not formatted now
                   help=LazyText(lambda: f"FastSLAM: resampling scheme, one of {', '.join(_resamplers())} "
                                         f"(default {fs1('resampler')()})"))
    p.add_argument("--resample-threshold", type=_limits.share,
                   help=LazyText(lambda: "FastSLAM: resample when Neff < F x particles (default "
                                         f"{fs1('resample_threshold')()})"))
    p.add_argument("--weighting", choices=LazyChoices(_weightings), metavar="W",
                   help=LazyText(lambda: f"FastSLAM 2.0 importance weighting, one of {', '.join(_weightings())} "
                                         f"(default {_defaults('fastslam2').get('weighting')})"))
    p.add_argument("--association", choices=("known", "ml", "nn", "jcbb"),
                   help="data association: known (the log's landmark ids; default), ml (FastSLAM), nn or jcbb "
                        "(EKF); the ids stay in the log for scoring only")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other config field of the estimator (value parsed as JSON, else a string)")
    _limits.add_force(p)
    _limits.add_allow_large(p, "--particles")
    p.set_defaults(func=run)


def _defaults(name: str) -> dict:
    """The config fields' defaults of estimator ``name`` (read from its dataclass, never restated)."""
    import dataclasses

    from datasets.errors import ConfigError

    try:
        return {f.name: f.default for f in dataclasses.fields(estimator_class(name))}
    except ConfigError:  # the estimator is not available in this build: no default to show
        return {}


def _resamplers() -> list[str]:
    from fastslam.resampling import RESAMPLERS

    return list(RESAMPLERS)


def _weightings() -> list[str]:
    from fastslam.fastslam2 import WEIGHTINGS

    return list(WEIGHTINGS)


def parse_sets(items) -> dict:
    from datasets.errors import ConfigError

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"expected KEY=VALUE, got {item!r}", field="--set")
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def run(args) -> int:
    import numpy as np

    from datasets import load_log, save_estimate
    from datasets.errors import ConfigError
    from datasets.files import check_output, guarded_file

    from ..runner import final_position_error, run_estimator

    params = parse_sets(args.set)
    for opt, field in OPTION_FIELDS.items():
        value = getattr(args, opt)
        if value is not None:
            params[field] = value
    n = params.get("n_particles")
    if isinstance(n, int) and not isinstance(n, bool) and n > _limits.MAX_PARTICLES and not args.allow_large:
        raise ConfigError(f"{n} particles is above the limit of {_limits.MAX_PARTICLES} (give --allow-large to lift "
                          "it)", field="--particles")
    check_output(args.output, inputs=[args.log], force=args.force)
    log = load_log(args.log)
    est = run_estimator(args.estimator, params, log, np.random.default_rng(args.seed), seed=args.seed)
    with guarded_file(args.output, inputs=[args.log], force=args.force) as tmp:
        save_estimate(est, tmp)
    final = (f"final position error {final_position_error(log, est):.3f} m" if log.has_truth
             else "no ground truth (judge it with metrics --reference)")
    res = est.info["resources"]
    print(f"{args.estimator}: {final}, wall time {est.wall_time_s:.2f} s, CPU {res['cpu_time_s']:.2f} s, peak memory "
          f"{res['peak_rss_mb']:.0f} MB, {est.n_resamples} resamplings "
          f"-> {args.output}")
    return 0
