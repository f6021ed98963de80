"""``fastslam-bench report DIR -o REPORT_DIR``: the HTML + Markdown report of a sweep."""

from __future__ import annotations

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench report out/ci                  # out/ci/report/index.html and report.md
  fastslam-bench report out/ci -o /tmp/ci-report --seed 7
"""


def register(sub):
    p = add_verb(sub, "report", "write the HTML/Markdown report (figures, claims table) of a sweep", EXAMPLES)
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet, series.parquet, estimates/)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR", help="report directory (default: DIR/report)")
    p.add_argument("--seed", type=int, default=None, help="seed of the bootstrap intervals (default: fixed)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..present.report import DEFAULT_SEED, build_report
    from ..results import load_sweep_dir

    out = args.output or str(Path(args.sweep_dir) / "report")
    runs = load_sweep_dir(args.sweep_dir).runs
    n_failed = int((runs["status"].astype(str) != "ok").sum()) if "status" in runs and len(runs) else 0
    if n_failed:  # first: a sweep with failed tasks
        print(f"report: {n_failed} of {len(runs)} runs FAILED (counted as diverged; see runs.parquet, column error)")
    index = build_report(args.sweep_dir, out, seed=DEFAULT_SEED if args.seed is None else args.seed)
    print(f"report: {index}")
    return 0
