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

    from datasets.files import check_output, check_output_dir, is_suite_file

    from ..present.report import DEFAULT_SEED, build_report
    from ..rundir.results import load_sweep_dir

    out = args.output or str(Path(args.sweep_dir) / "report")
    d = check_output_dir(out)

    def ours(p):  # claims.json / map.json are ours when the index.html beside it is
        return is_suite_file(p) or is_suite_file(p.parent / "index.html")

    for name in ("index.html", "summary.md", "claims.json", "map.json"):
        check_output(d / name, force=args.force, ours=ours)
    runs = load_sweep_dir(args.sweep_dir).runs
    n_failed = int((runs["status"].astype(str) != "ok").sum()) if "status" in runs and len(runs) else 0
    if n_failed:  # first: a sweep with failed tasks
        print(f"report: {n_failed} of {len(runs)} runs FAILED (counted as diverged; see runs.parquet, column error)")
    index = build_report(args.sweep_dir, out, seed=DEFAULT_SEED if args.seed is None else args.seed)
    print(f"report: {index}")
    return 0
