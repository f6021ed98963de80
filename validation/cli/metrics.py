"""``fastslam-bench metrics LOG EST [--reference REF_EST] [--json]``: the metrics of one estimate against
its log's truth, or (``--reference``) against a reference estimate made from the same log;
``fastslam-bench metrics LOG --tum FILE | --kitti FILE``: a trajectory written by another tool.

An undefined value (NaN) prints ``n/a`` and is ``null`` in JSON; an infinite one (the mean pose NEES
of an estimator claiming certainty while wrong) prints ``inf`` and is the string ``"inf"`` in JSON.
"""

from __future__ import annotations

import argparse
import json
import math

# validation.judge.metrics.DEFAULT_DIVERGENCE_THRESHOLD; not imported here (it pulls in scipy), checked by a test
DEFAULT_DIVERGENCE_THRESHOLD_HELP = 10.0

from . import _limits  # noqa: E402

EXAMPLES = """examples:
  fastslam-bench metrics log.npz est.npz --json
  fastslam-bench metrics log.npz est.npz --stats --rpe-delta 10
  fastslam-bench metrics log.npz --tum other_tool.tum --rpe-delta 5 --rpe-unit m
  fastslam-bench metrics log.npz --kitti poses.txt --times times.txt --json
"""


def register(sub):
    p = sub.add_parser("metrics", help="ATE, RPE, map RMSE, NEES, NIS and divergence of an estimate",
                       description="Score an estimate (.npz) against the log it was made from, or a trajectory "
                                   "written by another tool (TUM or KITTI) against the log's true poses. A TUM "
                                   "trajectory is associated with the log's steps by timestamp (nearest time "
                                   "within --max-diff, as evo does). ATE and RPE come with evo's statistics "
                                   "(rmse, mean, median, std, max, min).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("estimate", nargs="?", help="estimate file (.npz) made from that log")
    p.add_argument("--reference", metavar="REF_EST", default=None,
                   help="a reference estimate from the same log (e.g. the smoother's) in place of the truth "
                        "(for logs without ground truth); adds NIS consistency")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--tum", metavar="FILE", help="score a TUM trajectory (timestamp tx ty tz qx qy qz qw)")
    src.add_argument("--kitti", metavar="FILE", help="score a KITTI pose file (12 numbers a row)")
    p.add_argument("--times", metavar="FILE", help="KITTI: timestamps, one a line (default: the rows are every "
                   "step of the log, or every scan epoch, whichever count matches)")
    p.add_argument("--max-diff", type=float, default=0.01, metavar="S",
                   help="time association: largest time difference, s (default %(default)s, as evo)")
    p.add_argument("--json", action="store_true",
                   help='print a JSON object (undefined, NaN: null; infinite, e.g. the mean NEES of an '
                        'overconfident estimator: the string "inf")')
    p.add_argument("--stats", action="store_true", help="with EST: also the ATE and RPE statistics")
    p.add_argument("--rpe-delta", type=float, default=1, metavar="D", help="RPE pair distance (default 1)")
    p.add_argument("--rpe-unit", choices=("frames", "m"), default="frames",
                   help="unit of --rpe-delta: poses or metres of travelled path (default frames)")
    p.add_argument("--all-pairs", action="store_true", help="RPE over all pairs, not consecutive ones (as evo)")
    p.add_argument("--divergence-threshold", type=_limits.positive, default=None, metavar="M",
                   help="position error (m) above which a run counts as diverged (default "
                        f"{DEFAULT_DIVERGENCE_THRESHOLD_HELP:g})")
    p.set_defaults(func=run)


UNITS = {"ate_raw": "m", "ate_aligned": "m", "map_rmse_raw": "m", "map_rmse_aligned": "m",
         "final_position_error": "m", "max_position_error": "m", "final_heading_error": "rad"}
STAT_UNITS = {"ate_raw": "m", "ate_aligned": "m", "rpe_trans": "m", "rpe_rot": "rad"}


def _clean(v):
    """For JSON: undefined (NaN) -> null, infinite -> the string "inf" / "-inf" (validation.encoding)."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _text(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v).lower()
    return v if isinstance(v, str) else f"{v:.6g}"  # str: "inf" / "-inf"


def _print(m: dict) -> None:
    for k, v in m.items():
        if k in ("stats", "rpe", "association"):
            continue
        print(f"{k:22s} {_text(v)} {UNITS.get(k, '') if v is not None else ''}".rstrip())
    if "association" in m:
        a = m["association"]
        print(f"{'associated':22s} {a['matched']} of {a['poses']} poses (max diff {a['max_diff']:g} s)")
    if "rpe" in m:
        r = m["rpe"]
        every = ", all pairs" if r["all_pairs"] else ""
        print(f"{'rpe pairs':22s} {r['pairs']} (delta {r['delta']:g} {r['unit']}{every})")
    if "stats" in m:
        from ..judge.metrics import STAT_KEYS

        print(f"{'':12s}" + "".join(f" {s:>11s}" for s in STAT_KEYS))
        for name, st in m["stats"].items():
            print(f"{name:12s}" + "".join(f" {_text(st[s]):>11s}" for s in STAT_KEYS) + f"  {STAT_UNITS[name]}")


def _external(args, log) -> dict:
    import numpy as np

    from datasets.errors import ConfigError, TrajectoryFormatError

    from ..judge.metrics import associate_stamps
    from ..present.export import read_kitti, read_times, read_tum

    if args.tum:
        stamps, poses = read_tum(args.tum)
        path = args.tum
    else:
        poses = read_kitti(args.kitti)
        path = args.kitti
        if args.times:
            stamps = read_times(args.times)
            if len(stamps) != len(poses):
                raise TrajectoryFormatError(f"{len(stamps)} timestamps for {len(poses)} poses", path=args.times)
        elif len(poses) == log.n_steps + 1:
            stamps = np.arange(log.n_steps + 1) * log.dt
        elif len(poses) == len(log.epochs):
            stamps = np.asarray(log.epochs) * log.dt
        else:
            raise ConfigError(f"{len(poses)} KITTI poses match neither the log's {log.n_steps + 1} steps nor its "
                              f"{len(log.epochs)} scan epochs: give --times FILE", field="--times")
    ref_t = np.arange(log.n_steps + 1) * log.dt
    i_ref, i_est = associate_stamps(ref_t, stamps, args.max_diff)
    if len(i_est) == 0:
        raise TrajectoryFormatError(f"no pose within {args.max_diff:g} s of a step of the log (steps every "
                                    f"{log.dt:g} s from 0 to {ref_t[-1]:g} s)", path=path)
    return log.true_poses[i_ref], poses[i_est], {"matched": int(len(i_est)), "poses": int(len(poses)),
                                                 "max_diff": args.max_diff}


def run(args) -> int:
    import numpy as np

    from datasets import load_estimate, load_log
    from datasets.errors import ConfigError

    from ..judge.metrics import (
        CLI_KEYS,
        DEFAULT_DIVERGENCE_THRESHOLD,
        REFERENCE_KEYS,
        check_pair,
        cli_metrics,
        reference_metrics,
        trajectory_metrics,
    )

    if args.divergence_threshold is None:
        args.divergence_threshold = DEFAULT_DIVERGENCE_THRESHOLD
    if not args.divergence_threshold > 0:
        raise ConfigError(f"must be positive, got {args.divergence_threshold}", field="--divergence-threshold")
    if not (math.isfinite(args.max_diff) and args.max_diff >= 0):
        raise ConfigError(f"must be a finite number >= 0, got {args.max_diff}", field="--max-diff")
    if not (math.isfinite(args.rpe_delta) and args.rpe_delta > 0) or (
            args.rpe_unit == "frames" and args.rpe_delta != int(args.rpe_delta)):
        raise ConfigError(f"must be a positive {'integer' if args.rpe_unit == 'frames' else 'number'}, got "
                          f"{args.rpe_delta:g}", field="--rpe-delta")
    external = args.tum or args.kitti
    if bool(external) == bool(args.estimate):
        raise ConfigError("give an estimate file EST or --tum/--kitti FILE (one of them)", field="estimate")
    if args.times and not args.kitti:
        raise ConfigError("--times goes with --kitti", field="--times")
    if args.reference is not None and (external or args.stats):
        raise ConfigError("--reference goes with an estimate file EST, without --stats", field="--reference")
    delta = int(args.rpe_delta) if args.rpe_unit == "frames" else args.rpe_delta
    log = load_log(args.log)
    if args.reference is None and not log.has_truth:
        raise ConfigError(f"{args.log} has no ground truth: give a reference estimate (--reference REF_EST, e.g. "
                          "the smoother's on the same log)", field="--reference")
    if args.reference is not None:
        full = reference_metrics(log, load_estimate(args.estimate), load_estimate(args.reference),
                                 args.divergence_threshold)
        m = {k: full[k] for k in (*CLI_KEYS, *REFERENCE_KEYS)}
        if not args.json:
            print(f"against the reference estimate {args.reference} (not the truth)")
    elif external:
        truth, poses, assoc = _external(args, log)
        m = trajectory_metrics(truth, poses, args.divergence_threshold, delta, args.rpe_unit, args.all_pairs)
        m["association"] = assoc
    else:
        est = load_estimate(args.estimate)
        m = cli_metrics(log, est, args.divergence_threshold)
        if args.stats:
            check_pair(log, est)
            t = trajectory_metrics(log.true_poses[np.asarray(est.epochs)], est.pose_mean, args.divergence_threshold,
                                   delta, args.rpe_unit, args.all_pairs)
            m["stats"], m["rpe"] = t["stats"], t["rpe"]
    m = _clean(m)
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        _print(m)
    return 0
