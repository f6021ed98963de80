"""``fastslam-bench metrics LOG EST [--reference REF_EST] [--json]``: the metrics of one estimate against
its log's truth, or (``--reference``) against a reference estimate made from the same log;
``fastslam-bench metrics LOG --tum FILE | --kitti FILE``: a trajectory written by another tool;
``fastslam-bench metrics --ref-tum REF --est-tum EST`` (or ``--ref-kitti`` / ``--est-kitti``): two trajectory
files against each other, without a log, as ``evo_ape`` / ``evo_rpe``. evo's alignments (``--align``,
``--correct-scale``, ``--align-origin``, ``--n-to-align``), ``--t-offset``, ``--plot`` and ``--save-results`` (a
result zip ``evo_res`` reads) work with every trajectory pair (:mod:`validation.present.evo`).

An undefined value (NaN) prints ``n/a`` and is ``null`` in JSON; an infinite one (the mean pose NEES
of an estimator claiming certainty while wrong) prints ``inf`` and is the string ``"inf"`` in JSON.
"""

from __future__ import annotations

import json
import math

# The default of --divergence-threshold: that of the built-in profiles of the default course (demo, ci, nightly:
# 25 m; docs/sweeps.md "Divergence" says why not 10 m), so that `metrics` and the demo's report agree (a test checks)
DEFAULT_DIVERGENCE_THRESHOLD_HELP = 25.0

from . import _limits, add_verb  # noqa: E402

EXAMPLES = """examples:
  fastslam-bench metrics log.npz est.npz --json
  fastslam-bench metrics log.npz est.npz --stats --rpe-delta 10
  fastslam-bench metrics log.npz --tum other_tool.tum --rpe-delta 5 --rpe-unit m
  fastslam-bench metrics log.npz --kitti poses.txt --times times.txt --json
  fastslam-bench metrics --ref-tum groundtruth.tum --est-tum other.tum -a -s --plot ape.png --save-results ape.zip
  fastslam-bench metrics --ref-kitti ref.kitti --est-kitti est.kitti --align-origin
"""

DESCRIPTION = """Score an estimate (.npz) against the log it was made from, or a trajectory written by another
tool (TUM or KITTI) against the log's true poses. A TUM trajectory is associated with the log's steps by
timestamp (nearest time within --max-diff, as evo does). ATE and RPE come with evo's statistics (rmse, mean,
median, std, max, min). Two trajectory files are scored against each other without a log
(--ref-tum/--ref-kitti with --est-tum/--est-kitti), with evo's alignment options."""


def register(sub):
    p = add_verb(sub, "metrics",
                 "ATE, RPE, map RMSE, NEES, NIS and divergence of an estimate",
                 EXAMPLES,
                 description=DESCRIPTION)
    p.add_argument("log", nargs="?", help="log file (.npz); not with --ref-tum/--ref-kitti")
    p.add_argument("estimate", nargs="?", help="estimate file (.npz) made from that log")
    p.add_argument("--reference", metavar="REF_EST", default=None,
                   help="a reference estimate from the same log (e.g. the smoother's) in place of the truth "
                        "(for logs without ground truth); adds NIS consistency")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--tum", "--est-tum", dest="tum", metavar="FILE",
                     help="score a TUM trajectory (timestamp tx ty tz qx qy qz qw)")
    src.add_argument("--kitti", "--est-kitti", dest="kitti", metavar="FILE",
                     help="score a KITTI pose file (12 numbers a row)")
    ref = p.add_mutually_exclusive_group()
    ref.add_argument("--ref-tum", metavar="REF", help="the reference as a TUM file instead of a log's truth")
    ref.add_argument("--ref-kitti", metavar="REF", help="the reference as a KITTI file (rows paired by index)")
    ev = p.add_argument_group("evo's options (with a trajectory pair: --tum/--kitti, --ref-*, or EST with --stats)")
    ev.add_argument("-a", "--align", action="store_true", help="SE(2) Umeyama alignment (evo -a)")
    ev.add_argument("-s", "--correct-scale", action="store_true",
                    help="correct the scale (evo -s; with -a: Sim(2) Umeyama, evo -as)")
    ev.add_argument("--align-origin", action="store_true", help="move the estimate's first pose onto the reference's")
    ev.add_argument("--n-to-align", type=int, default=-1, metavar="N",
                    help="fit the alignment to the first N poses (default -1: all)")
    ev.add_argument("--t-offset", type=float, default=0.0, metavar="S",
                    help="time offset added to the estimate's stamps for the association (s, default 0)")
    ev.add_argument("--plot", metavar="FILE", help="write a PNG: both trajectories and the APE over time")
    ev.add_argument("--save-results", metavar="FILE",
                    help="write evo's result zip (evo_res reads it; evo.tools.file_interface.load_res_file)")
    _limits.add_force(p)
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
STAT_UNITS = {"ate_raw": "m", "ate_aligned": "m", "ape": "m", "rpe_trans": "m", "rpe_rot": "rad"}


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
        if k in ("stats", "rpe", "association", "ape"):
            continue
        print(f"{k:22s} {_text(v)} {UNITS.get(k, '') if v is not None else ''}".rstrip())
    if "association" in m:
        a = m["association"]
        print(f"{'associated':22s} {a['matched']} of {a['poses']} poses (max diff {a['max_diff']:g} s)")
    if "ape" in m:
        a = m["ape"]
        print(f"{'ape':22s} {a['title']}: rmse {_text(a['stats']['rmse'])} m over {a['poses']} poses"
              + (f", scale {a['scale']:.6g}" if a["alignment"] in ("sim2", "scale") else ""))
        for key, what in (("plot", "plot"), ("results", "evo result zip")):
            if key in a:
                print(f"{'':22s} wrote {what} {a[key]}")
    if "rpe" in m:
        r = m["rpe"]
        every = ", all pairs" if r["all_pairs"] else ""
        print(f"{'rpe pairs':22s} {r['pairs']} (delta {r['delta']:g} {r['unit']}{every})")
    if "stats" in m:
        from ..metrics import STAT_KEYS

        print(f"{'':12s}" + "".join(f" {s:>11s}" for s in STAT_KEYS))
        for name, st in m["stats"].items():
            print(f"{name:12s}" + "".join(f" {_text(st[s]):>11s}" for s in STAT_KEYS) + f"  {STAT_UNITS[name]}")


def _warn(msg: str) -> None:
    import sys

    print(f"fastslam-bench metrics: warning: {msg}", file=sys.stderr)


def _read(path, kind: str, times=None):
    """(stamps or None, poses (N, 3)) of a TUM or KITTI file; warns when its z is not zero."""
    import numpy as np

    from datasets.errors import TrajectoryFormatError

    from ..present.export import read_kitti, read_times, read_tum

    if kind == "tum":
        stamps, poses, zmax = read_tum(path, with_z=True)
    else:
        (poses, zmax), stamps = read_kitti(path, with_z=True), None
        if times:
            stamps = read_times(times)
            if len(stamps) != len(poses):
                raise TrajectoryFormatError(f"{len(stamps)} timestamps for {len(poses)} poses", path=times)
    if zmax > 0:
        _warn(f"{path}: z is not zero (largest |z| {zmax:.6g} m): scored in 2-D on its x-y projection (evo_ape "
              "scores in 3-D, so its numbers will differ)")
    return (None if stamps is None else np.asarray(stamps, dtype=float)), poses


def _associate(args, ref_t, est_t, path, describe: str):
    from datasets.errors import ConfigError, TrajectoryFormatError

    from ..present.evo import associate

    if not args.max_diff >= 0:
        raise ConfigError(f"must be >= 0, got {args.max_diff}", field="--max-diff")
    i_ref, i_est = associate(ref_t, est_t, args.max_diff, args.t_offset)
    if len(i_est) == 0:
        raise TrajectoryFormatError(f"no pose within {args.max_diff:g} s of {describe}"
                                    + (f" (with --t-offset {args.t_offset:g} s)" if args.t_offset else ""), path=path)
    return i_ref, i_est


def _external(args, log) -> tuple:
    """(stamps, reference poses, estimate poses, association) of a TUM/KITTI trajectory against the log's truth."""
    import numpy as np

    from datasets.errors import ConfigError

    path = args.tum or args.kitti
    stamps, poses = _read(path, "tum" if args.tum else "kitti", args.times)
    if stamps is None:
        if len(poses) == log.n_steps + 1:
            stamps = np.arange(log.n_steps + 1) * log.dt
        elif len(poses) == len(log.epochs):
            stamps = np.asarray(log.epochs) * log.dt
        else:
            raise ConfigError(f"{len(poses)} KITTI poses match neither the log's {log.n_steps + 1} steps nor its "
                              f"{len(log.epochs)} scan epochs: give --times FILE", field="--times")
    ref_t = np.arange(log.n_steps + 1) * log.dt
    i_ref, i_est = _associate(args, ref_t, stamps, path, f"a step of the log (steps every {log.dt:g} s from 0 to "
                              f"{ref_t[-1]:g} s)")
    return stamps[i_est], log.true_poses[i_ref], poses[i_est], {"matched": int(len(i_est)), "poses": int(len(poses)),
                                                                  "max_diff": args.max_diff}


def _file_pair(args) -> tuple:
    """(stamps, reference poses, estimate poses, association) of two trajectory files (no log)."""
    import numpy as np

    from datasets.errors import ConfigError

    ref_path, est_path = args.ref_tum or args.ref_kitti, args.tum or args.kitti
    ref_t, ref = _read(ref_path, "tum" if args.ref_tum else "kitti")
    est_t, est = _read(est_path, "tum" if args.tum else "kitti", args.times)
    if ref_t is None and est_t is None:  # two KITTI files: rows paired by index, as evo_ape kitti
        if len(ref) != len(est):
            raise ConfigError(f"{ref_path} has {len(ref)} poses and {est_path} {len(est)}: KITTI files are paired "
                              "row by row (give --times FILE with a TUM reference to associate by time)",
                              field="--est-kitti")
        stamps = np.arange(len(est), dtype=float)
        return stamps, ref, est, {"matched": int(len(est)), "poses": int(len(est)), "max_diff": 0.0}
    if ref_t is None or est_t is None:
        raise ConfigError("one trajectory has timestamps and the other has none: give --times FILE for the "
                          "KITTI estimate, or two KITTI files", field="--times")
    i_ref, i_est = _associate(args, ref_t, est_t, est_path, f"a pose of {ref_path}")
    return est_t[i_est], ref[i_ref], est[i_est], {"matched": int(len(i_est)), "poses": int(len(est)),
                                                  "max_diff": args.max_diff}


def _evo_requested(args) -> bool:
    return bool(args.align or args.correct_scale or args.align_origin or args.n_to_align != -1 or args.t_offset
                or args.plot or args.save_results)


def _check(args) -> list:
    """Option checks and the outputs' guards, before any work; returns the input files."""
    import math

    from datasets.errors import ConfigError
    from datasets.files import check_output


    if not (math.isfinite(args.max_diff) and args.max_diff >= 0):
        raise ConfigError(f"must be a finite number >= 0, got {args.max_diff}", field="--max-diff")
    if not (math.isfinite(args.rpe_delta) and args.rpe_delta > 0) or (
            args.rpe_unit == "frames" and args.rpe_delta != int(args.rpe_delta)):
        raise ConfigError(f"must be a positive {'integer' if args.rpe_unit == 'frames' else 'number'}, got "
                          f"{args.rpe_delta:g}", field="--rpe-delta")
    external = args.tum or args.kitti
    pair = args.ref_tum or args.ref_kitti
    if pair:
        if args.log or args.estimate:
            raise ConfigError("--ref-tum/--ref-kitti score two trajectory files without a log: give no LOG/EST",
                              field="--ref-tum" if args.ref_tum else "--ref-kitti")
        if not external:
            raise ConfigError("--ref-tum/--ref-kitti need the estimate as --est-tum FILE or --est-kitti FILE",
                              field="--est-tum")
    elif not args.log:
        raise ConfigError("give a log file LOG (or two trajectory files: --ref-tum REF --est-tum EST)", field="log")
    elif bool(external) == bool(args.estimate):
        raise ConfigError("give an estimate file EST or --tum/--kitti FILE (one of them)", field="estimate")
    if args.times and not args.kitti:
        raise ConfigError("--times goes with --kitti", field="--times")
    if args.reference is not None and (external or args.stats or _evo_requested(args)):
        raise ConfigError("--reference goes with an estimate file EST, without --stats or evo's options",
                          field="--reference")
    if args.align and args.align_origin:
        raise ConfigError("--align and --align-origin can't be used together (as in evo)", field="--align-origin")
    if args.n_to_align == 0 or args.n_to_align < -1:
        raise ConfigError(f"must be a positive number of poses or -1 (all), got {args.n_to_align}",
                          field="--n-to-align")
    if args.n_to_align != -1 and not (args.align or args.correct_scale):
        raise ConfigError("--n-to-align goes with --align or --correct-scale", field="--n-to-align")
    if args.t_offset and not (external or pair):
        raise ConfigError("--t-offset shifts a trajectory file's timestamps: it goes with --tum/--kitti or --ref-*",
                          field="--t-offset")
    inputs = [f for f in (args.log, args.estimate, args.reference, args.tum, args.kitti, args.ref_tum,
                          args.ref_kitti, args.times) if f]
    if args.plot:
        check_output(args.plot, inputs=inputs, force=args.force, field="--plot")
    if args.save_results:
        check_output(args.save_results, inputs=inputs, force=args.force, field="--save-results")
    return inputs


def _evo(args, m: dict, stamps, truth, poses, delta) -> None:
    """evo's APE with the requested alignment (and the RPE of the aligned estimate) into ``m``; plot and zip."""
    from pathlib import Path

    from ..metrics import error_stats, rpe
    from ..present import evo

    names = ("reference", "estimate")
    if args.ref_tum or args.ref_kitti:
        names = (Path(args.ref_tum or args.ref_kitti).stem, Path(args.tum or args.kitti).stem)
    r = evo.ape(stamps, truth, poses, ref_name=names[0], est_name=names[1], align=args.align,
                correct_scale=args.correct_scale, n_to_align=args.n_to_align, align_origin=args.align_origin)
    m["ape"] = r.as_dict()
    tr, rot, _ = rpe(r.ref, r.est, delta, args.rpe_unit, args.all_pairs)
    m.setdefault("stats", {})
    m["stats"]["ape"] = {k: v for k, v in r.stats.items() if k != "sse"}
    m["stats"]["rpe_trans"], m["stats"]["rpe_rot"] = error_stats(tr), error_stats(rot)
    from datasets.files import guarded_file

    if args.plot:  # through the output guard (checked before the work; recorded when written)
        with guarded_file(args.plot, force=args.force, field="--plot") as tmp:
            evo.plot(tmp, r)
        m["ape"]["plot"] = str(args.plot)
    if args.save_results:
        with guarded_file(args.save_results, force=args.force, field="--save-results") as tmp:
            evo.save_results(tmp, r)
        m["ape"]["results"] = str(args.save_results)


def run(args) -> int:
    import numpy as np

    from datasets import load_estimate, load_log
    from datasets.errors import ConfigError

    from ..metrics import (
        CLI_KEYS,
        REFERENCE_KEYS,
        check_pair,
        cli_metrics,
        reference_metrics,
        trajectory_metrics,
    )

    if args.divergence_threshold is None:
        args.divergence_threshold = DEFAULT_DIVERGENCE_THRESHOLD_HELP
    if not args.divergence_threshold > 0:
        raise ConfigError(f"must be positive, got {args.divergence_threshold}", field="--divergence-threshold")
    _check(args)
    external = args.tum or args.kitti
    delta = int(args.rpe_delta) if args.rpe_unit == "frames" else args.rpe_delta
    pair = None
    if args.ref_tum or args.ref_kitti:
        pair = _file_pair(args)
    else:
        log = load_log(args.log)
        if args.reference is None and not log.has_truth:
            raise ConfigError(f"{args.log} has no ground truth: give a reference estimate (--reference REF_EST, e.g. "
                              "the smoother's on the same log)", field="--reference")
    if pair is not None or external:
        stamps, truth, poses, assoc = pair if pair is not None else _external(args, log)
        m = trajectory_metrics(truth, poses, args.divergence_threshold, delta, args.rpe_unit, args.all_pairs)
        m["association"] = assoc
        if pair is not None or _evo_requested(args):  # two files: always evo_ape's APE block
            _evo(args, m, stamps, truth, poses, delta)
    elif args.reference is not None:
        full = reference_metrics(log, load_estimate(args.estimate), load_estimate(args.reference),
                                 args.divergence_threshold)
        m = {k: full[k] for k in (*CLI_KEYS, *REFERENCE_KEYS)}
        if not args.json:
            print(f"against the reference estimate {args.reference} (not the truth)")
    else:
        est = load_estimate(args.estimate)
        m = cli_metrics(log, est, args.divergence_threshold)
        if args.stats or _evo_requested(args):
            check_pair(log, est)
            truth = log.true_poses[np.asarray(est.epochs)]
            t = trajectory_metrics(truth, est.pose_mean, args.divergence_threshold, delta, args.rpe_unit,
                                   args.all_pairs)
            m["stats"], m["rpe"] = t["stats"], t["rpe"]
            if _evo_requested(args):
                _evo(args, m, np.asarray(est.epochs) * log.dt, truth, est.pose_mean, delta)
    m = _clean(m)
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        _print(m)
    return 0
