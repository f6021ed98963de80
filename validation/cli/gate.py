"""``fastslam-bench gate DIR --reference FILE [--update]``: the regression gate (exit 1 on a regression)."""

from __future__ import annotations

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench gate out/ci --reference validation/reference/ci.json
  fastslam-bench gate out/ci --reference validation/reference/ci.json --update   # accept this sweep
exit status: 0 pass, 1 a regression, 2 bad input
"""


def register(sub):
    p = add_verb(sub, "gate", "compare a sweep with a reference of metric distributions (exit 1 on a "
                 "statistically meaningful regression)", EXAMPLES)
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet)")
    p.add_argument("--reference", required=True, metavar="FILE", help="reference JSON (e.g. validation/reference/"
                   "ci.json)")
    p.add_argument("--update", action="store_true", help="rewrite the reference from this sweep")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..judge.gate import run_gate

    return run_gate(args.sweep_dir, args.reference, update=args.update)
