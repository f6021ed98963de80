"""``fastslam-bench demo [-o DIR]``: the small ``demo`` sweep of the default course and its report.

Prints where index.html is (its time: docs/measurements.md). Re-running on the same directory resumes
(finished runs are kept), so a second call only rebuilds the report.
"""

from __future__ import annotations

import time

from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench demo                     # out/demo, report in out/demo/report/index.html
  fastslam-bench demo -o /tmp/demo --workers 2 --no-progress
"""


def register(sub):
    p = add_verb(sub, "demo", "run the small demo sweep (default course) and write its report", EXAMPLES)
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR",
                   help="sweep directory (default: out/demo); the report goes to DIR/report")
    p.add_argument("--workers", type=_limits.workers,
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--profile", default="demo", help="sweep profile to run (default: demo)")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..present.report import build_report
    from ..profiles import load_profile
    from ..sweep import run_sweep

    t0 = time.perf_counter()
    cfg = load_profile(args.profile)
    summary = run_sweep(cfg, args.output, workers=args.workers, progress=not args.no_progress)
    print(summary.line())
    index = build_report(args.output, Path(args.output) / "report")
    print(f"demo: sweep and report in {time.perf_counter() - t0:.0f} s")
    print(f"demo: open {index.resolve()}")
    return 0
