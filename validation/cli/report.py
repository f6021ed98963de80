"""``fastslam-bench report DIR -o REPORT_DIR``: the HTML + Markdown report of a sweep."""

from __future__ import annotations

from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench report out/ci                  # out/ci/report/index.html, summary.md, claims.json, map.json
  fastslam-bench report out/ci -o /tmp/ci-report --seed 7
"""


def register(sub):
    p = add_verb(sub, "report", "write the report of a sweep: index.html, summary.md (Markdown) and figures", EXAMPLES)
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet, series.parquet, estimates/)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR", help="report directory (default: DIR/report)")
    p.add_argument("--seed", type=_limits.seed, default=None, help="seed of the bootstrap intervals (default: fixed)")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from datasets.files import guarded_outputs

    from ..present.report import DEFAULT_SEED, build_report
    from ..rundir.results import load_sweep_dir

    out = Path(args.output or Path(args.sweep_dir) / "report")
    runs = load_sweep_dir(args.sweep_dir, series=False).runs
    n_failed = int((runs["status"].astype(str) != "ok").sum()) if "status" in runs and len(runs) else 0
    if n_failed:  # first: a sweep with failed tasks
        print(f"report: {n_failed} of {len(runs)} runs FAILED (counted as diverged; see runs.parquet, column error)")
    # staged: the figures' names are known once drawn; all of them pass the output guard before any
    # replaces a file, and a fault (a full disk) leaves the directory as it was
    with guarded_outputs(out, names=("index.html", "summary.md", "claims.json"), force=args.force) as st:
        build_report(args.sweep_dir, st, seed=DEFAULT_SEED if args.seed is None else args.seed)
    print(f"report: {out / 'index.html'}")
    return 0
