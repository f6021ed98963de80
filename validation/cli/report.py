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

    out = args.output or str(Path(args.sweep_dir) / "report")
    index = build_report(args.sweep_dir, out, seed=DEFAULT_SEED if args.seed is None else args.seed)
    print(f"report: {index}")
    return 0
