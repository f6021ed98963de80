"""``fastslam-bench gate DIR --reference FILE | --db FILE [--window K] [--update]``: the regression gate."""

from __future__ import annotations

from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench gate out/ci --reference validation/reference/ci.json
  fastslam-bench gate out/nightly --db history.duckdb --window 5          # against the last 5 nightlies
  fastslam-bench gate out/nightly --reference validation/reference/nightly.json --db history.duckdb
  fastslam-bench gate out/ci --reference validation/reference/ci.json --update   # accept this sweep
exit status: 0 pass, 1 a regression (accuracy, divergence, consistency or normalised wall time), 2 bad input
"""


def register(sub):
    p = add_verb(sub, "gate", "compare a sweep with a reference of metric distributions (exit 1 on a "
                 "statistically meaningful regression)", EXAMPLES,
                 description="Compare a sweep with a reference file and/or the pooled last K sweeps of the same "
                             "profile in a history database: median errors with bootstrap intervals, divergence "
                             "rates (Fisher), NEES consistency, and the estimators' wall time divided by the "
                             "sweep's calibration workload. Prints failed runs and warnings (a different profile "
                             "or config hash) first; appends its Markdown to $GITHUB_STEP_SUMMARY when set.")
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet)")
    p.add_argument("--reference", metavar="FILE", help="reference JSON (e.g. validation/reference/ci.json)")
    p.add_argument("--db", metavar="FILE", help="history database (fastslam-bench history add)")
    p.add_argument("--window", type=int, default=5, metavar="K",
                   help="with --db: pool the last K sweeps of this sweep's profile (default %(default)s)")
    p.add_argument("--update", action="store_true", help="rewrite the reference from this sweep")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets.files import check_output

    from ..judge.gate import run_gate

    if args.update and args.reference:  # before any work: the reference is an output here
        check_output(args.reference, force=args.force, field="--reference")

    return run_gate(args.sweep_dir, args.reference, update=args.update, db=args.db, window=args.window)
