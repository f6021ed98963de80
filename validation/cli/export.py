"""``fastslam-bench export LOG EST -o DIR --format tum``: trajectories for evo."""

from __future__ import annotations

from datasets import load_estimate, load_log
from datasets.files import check_output, check_output_dir

from ..judge.metrics import check_pair
from ..present.export import FORMATS, export_tum
from . import _limits


def register(sub):
    p = sub.add_parser("export", help="write the true and estimated trajectories (TUM format, for evo)")
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("estimate", help="estimate file (.npz) made from that log")
    p.add_argument("-o", "--output", required=True, help="directory to write true.tum and estimate.tum into")
    p.add_argument("--format", choices=FORMATS, default="tum", help="output format (default tum)")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    out = check_output_dir(args.output)
    for name in ("true.tum", "estimate.tum"):
        check_output(out / name, inputs=[args.log, args.estimate], force=args.force)
    log = load_log(args.log)
    est = load_estimate(args.estimate)
    check_pair(log, est)
    true_path, est_path = export_tum(log, est, args.output)
    print(f"wrote {true_path} and {est_path} ({len(est.epochs)} poses); e.g. evo_ape tum {true_path} {est_path} -a")
    return 0
