"""``fastslam-bench export LOG EST -o DIR --format tum|kitti|g2o|open``: trajectories for evo, the factor graph
for g2o, the log in the open format an external estimator reads (docs/plugins.md)."""

from __future__ import annotations

from . import _limits, add_verb

FORMATS = ("tum", "kitti", "g2o", "open")  # validation.present.export.FORMATS (not imported here: numpy); a test checks

EXAMPLES = """examples:
  fastslam-bench export log.npz est.npz -o out/tum              # true.tum, estimate.tum
  evo_ape tum out/tum/true.tum out/tum/estimate.tum -a
  fastslam-bench export log.npz est.npz -o out/kitti --format kitti   # true.kitti, estimate.kitti, times.txt
  fastslam-bench export log.npz -o out/graph --format g2o       # graph.g2o (gtsam.readG2o)
  fastslam-bench export log.npz -o out/open --format open       # header.json, controls/observations/epochs.csv
"""


def register(sub):
    p = add_verb(sub, "export",
                 "write trajectories (TUM, KITTI: for evo) or the log's factor graph (g2o)",
                 EXAMPLES,
                 description="Write the true and estimated trajectories at the estimate's epochs (TUM or "
                             "KITTI, for evo and other trajectory tools), or the log's factor graph as "
                             "the GTSAM smoother builds it (g2o, readable by gtsam.readG2o; initial values "
                             "from EST if given, else dead reckoning).")
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("estimate", nargs="?", help="estimate file (.npz) made from that log (optional for g2o)")
    p.add_argument("-o", "--output", required=True, help="directory to write the files into")
    p.add_argument("--format", choices=FORMATS, default="tum", help="output format (default tum)")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from datasets import load_estimate, load_log
    from datasets.errors import ConfigError
    from datasets.files import guarded_outputs

    from ..metrics import check_pair
    from ..present.export import export_g2o, export_kitti, export_tum

    names = {"tum": ("true.tum", "estimate.tum"), "kitti": ("true.kitti", "estimate.kitti", "times.txt"),
             "g2o": ("graph.g2o",),
             "open": ("header.json", "controls.csv", "observations.csv", "epochs.csv")}[args.format]
    inputs = [args.log] + ([args.estimate] if args.estimate else [])
    out = Path(args.output)
    # staged: every file passes the output guard before any replaces one (see datasets.files)
    with guarded_outputs(out, names=names, inputs=inputs, force=args.force) as st:
        log = load_log(args.log)
        est = None
        if args.estimate:
            est = load_estimate(args.estimate)
            check_pair(log, est)
        elif args.format not in ("g2o", "open"):
            raise ConfigError(f"--format {args.format} needs an estimate file EST", field="estimate")
        if args.format == "tum":
            written = export_tum(log, est, st)
        elif args.format == "kitti":
            written = export_kitti(log, est, st)
        elif args.format == "open":
            from ..external import write_open

            write_open(log, st)
            written = names
        else:
            path, c = export_g2o(log, est, st)
            written = (path,)
    final = [None if p is None else out / Path(p).name for p in written]  # the committed paths
    no_truth = (f"; {args.log} has no ground truth, so there is no true.{args.format} (compare with a reference "
                f"estimate exported the same way, e.g. the smoother's)")
    if args.format in ("tum", "kitti"):
        true_path, est_path, *times = final
        wrote = ", ".join(str(p) for p in (est_path, *times))
        if true_path is None:
            print(f"wrote {wrote} ({len(est.epochs)} poses){no_truth}")
        else:
            print(f"wrote {true_path}, {wrote} ({len(est.epochs)} poses); "
                  f"e.g. evo_ape {args.format} {true_path} {est_path} -a")
    elif args.format == "open":
        print(f"wrote {out}: header.json, controls.csv, observations.csv, epochs.csv ({log.n_steps} steps, "
              f"{len(log.obs_step)} observations, {len(log.epochs)} epochs; no truth)")
    else:
        print(f"wrote {final[0]}: {c['poses']} poses, {c['landmarks']} landmarks, {c['odometry']} odometry and "
              f"{c['range_bearing']} range-bearing edges (initial values: "
              f"{'the estimate' if est is not None else 'dead reckoning'}); read with gtsam.readG2o(path, False)")
    return 0
