"""``fastslam-bench run NAME LOG -o EST``: run one estimator on one log and write its estimate."""

from __future__ import annotations

import json

import numpy as np

from datasets import load_log, save_estimate
from datasets.errors import ConfigError
from datasets.files import check_output

from ..registry import ESTIMATORS, estimator_class
from ..runner import final_position_error, run_estimator
from . import _limits

# command-line option -> estimator config field
OPTION_FIELDS = {
    "particles": "n_particles",
    "resampler": "resampler",
    "resample_threshold": "resample_threshold",
    "weighting": "weighting",
}


def register(sub):
    p = sub.add_parser("run", help="run one estimator on a log file and write its estimate")
    p.add_argument("estimator", choices=sorted(ESTIMATORS), metavar="ESTIMATOR",
                   help=f"one of: {', '.join(ESTIMATORS)}")
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("-o", "--output", required=True, help="estimate file to write (.npz)")
    p.add_argument("--seed", type=_limits.seed, default=0, help="seed of the estimator's random stream (default 0)")
    fs1, fs2 = _defaults("fastslam1"), _defaults("fastslam2")
    p.add_argument("--particles", type=_limits.int_range(1),
                   help=f"FastSLAM: number of particles (default {fs1.get('n_particles')}; at most "
                        f"{_limits.MAX_PARTICLES} unless --allow-large)")
    p.add_argument("--resampler", choices=_resamplers(),
                   help=f"FastSLAM: resampling scheme (default {fs1.get('resampler')})")
    p.add_argument("--resample-threshold", type=_limits.share,
                   help=f"FastSLAM: resample when Neff < F x particles (default {fs1.get('resample_threshold')})")
    p.add_argument("--weighting", choices=_weightings(),
                   help=f"FastSLAM 2.0 importance weighting (default {fs2.get('weighting')})")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other config field of the estimator (value parsed as JSON, else a string)")
    _limits.add_force(p)
    _limits.add_allow_large(p, "--particles")
    p.set_defaults(func=run)


def _defaults(name: str) -> dict:
    """The config fields' defaults of estimator ``name`` (read from its dataclass, never restated)."""
    import dataclasses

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
    save_estimate(est, args.output)
    final = (f"final position error {final_position_error(log, est):.3f} m" if log.has_truth
             else "no ground truth (judge it with metrics --reference)")
    print(f"{args.estimator}: {final}, wall time {est.wall_time_s:.2f} s, {est.n_resamples} resamplings "
          f"-> {args.output}")
    return 0
