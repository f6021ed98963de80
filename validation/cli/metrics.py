"""``fastslam-bench metrics LOG EST [--reference REF_EST] [--json]``: the metrics of one estimate against
its log's truth, or (``--reference``) against a reference estimate made from the same log.

An undefined value (NaN) prints ``n/a`` and is ``null`` in JSON; an infinite one (the mean pose NEES
of an estimator claiming certainty while wrong) prints ``inf`` and is the string ``"inf"`` in JSON.
"""

from __future__ import annotations

import json

from datasets import load_estimate, load_log

from ..judge.metrics import CLI_KEYS, DEFAULT_DIVERGENCE_THRESHOLD, REFERENCE_KEYS, cli_metrics, reference_metrics
from . import _limits


def register(sub):
    p = sub.add_parser("metrics", help="ATE, map RMSE, NEES, NIS and divergence of an estimate")
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("estimate", help="estimate file (.npz) made from that log")
    p.add_argument("--reference", metavar="REF_EST", default=None,
                   help="a reference estimate from the same log (e.g. the smoother's) in place of the truth "
                        "(for logs without ground truth); adds NIS consistency")
    p.add_argument("--json", action="store_true",
                   help='print a JSON object (undefined, NaN: null; infinite, e.g. the mean NEES of an '
                        'overconfident estimator: the string "inf")')
    p.add_argument("--divergence-threshold", type=_limits.positive, default=DEFAULT_DIVERGENCE_THRESHOLD, metavar="M",
                   help="position error (m) above which a run counts as diverged (default %(default)s)")
    p.set_defaults(func=run)


UNITS = {"ate_raw": "m", "ate_aligned": "m", "map_rmse_raw": "m", "map_rmse_aligned": "m",
         "final_position_error": "m"}


def run(args) -> int:
    from datasets.errors import ConfigError

    if not args.divergence_threshold > 0:
        raise ConfigError(f"must be positive, got {args.divergence_threshold}", field="--divergence-threshold")
    log = load_log(args.log)
    est = load_estimate(args.estimate)
    if args.reference is not None:
        m = reference_metrics(log, est, load_estimate(args.reference), args.divergence_threshold)
        keys = (*CLI_KEYS, *REFERENCE_KEYS)
    elif not log.has_truth:
        raise ConfigError(f"{args.log} has no ground truth: give a reference estimate (--reference REF_EST, e.g. "
                          "the smoother's on the same log)", field="--reference")
    else:
        m = cli_metrics(log, est, args.divergence_threshold)
        keys = CLI_KEYS
    if args.json:
        print(json.dumps(m, indent=2))
        return 0
    if args.reference is not None:
        print(f"against the reference estimate {args.reference} (not the truth)")
    for k in keys:
        v = m[k]
        text = ("n/a" if v is None else str(v).lower() if isinstance(v, bool) else v if isinstance(v, str)
                else f"{v:.6g}")  # str: "inf" / "-inf"
        print(f"{k:22s} {text} {UNITS.get(k, '') if v is not None else ''}".rstrip())
    return 0
