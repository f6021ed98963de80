"""``fastslam-bench gate DIR --reference FILE [--update]``: the regression gate (exit 1 on a regression)."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("gate", help="compare a sweep with a reference of metric distributions (exit 1 on a "
                       "statistically meaningful regression)")
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet)")
    p.add_argument("--reference", required=True, metavar="FILE", help="reference JSON (e.g. validation/reference/"
                   "ci.json)")
    p.add_argument("--update", action="store_true", help="rewrite the reference from this sweep")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..judge.gate import run_gate

    return run_gate(args.sweep_dir, args.reference, update=args.update)
