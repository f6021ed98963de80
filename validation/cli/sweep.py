"""``fastslam-bench sweep CONFIG.toml | --profile NAME -o DIR``: run or resume a Monte Carlo sweep."""

from __future__ import annotations

import sys
import textwrap

from ..profiles import describe_profiles
from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench sweep --profile ci -o out/ci
  fastslam-bench sweep my_sweep.toml -o out/mine --workers 2
  fastslam-bench sweep --profile full -o runs/full --scheduler tcp://SCHEDULER:8786
  fastslam-bench sweep --profile mrclam --data ../shared/data/mrclam/MRCLAM_Dataset6 -o out/mrclam
exit status: 0 every task ok, 1 some task failed (unless --allow-failures), 2 bad input
"""


def _profiles_text() -> str:
    lines = ["profiles (--profile NAME):"]
    for name, desc in describe_profiles():
        lines += textwrap.wrap(desc or "-", width=100, initial_indent=f"  {name:9s} ", subsequent_indent=" " * 12)
    return "\n".join(lines) + "\n\n"


def register(sub):
    p = add_verb(sub, "sweep",
                 "run (or resume) a Monte Carlo sweep into a result directory",
                 _profiles_text() + EXAMPLES,
                 description="Run (or resume) a Monte Carlo sweep: a sweep file or a named profile gives "
                             "regimes, course, estimators and seeds; every finished task is stored at once, "
                             "so a killed sweep resumes where it stopped.")
    p.add_argument("config", nargs="?", help="sweep file (.toml)")
    p.add_argument("--profile", metavar="NAME", help="a named built-in profile instead of a file (listed below)")
    p.add_argument("-o", "--output", required=True, help="sweep directory (created, or resumed if it exists)")
    p.add_argument("--workers", type=_limits.workers,
                   help="local worker processes (default: the CPU count; 1 = in-process)")
    p.add_argument("--scheduler", metavar="ADDR", help="dask.distributed scheduler address, e.g. tcp://host:8786 "
                   "(default: $DASK_SCHEDULER_ADDRESS if set and --workers is not given)")
    p.add_argument("--scheduler-file", metavar="FILE", help="dask scheduler file (dask-scheduler --scheduler-file)")
    p.add_argument("--course", help="override the sweep's course (built-in name or file)")
    p.add_argument("--data", help="override the MRCLAM data directory (source.kind = mrclam)")
    p.add_argument("--retry-failed", action="store_true", help="run failed tasks again when resuming")
    p.add_argument("--allow-failures", action="store_true",
                   help="exit 0 even when tasks failed (default: exit 1 if any task of the sweep failed)")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.add_argument("--until-decided", action="store_true", help="add seeds in batches until every named claim and "
                   "claim-map cell is decided (intervals Bonferroni-split over the planned looks)")
    p.add_argument("--max-seeds", type=int, help="with --until-decided: stop here (default 4 x the sweep's seeds)")
    p.add_argument("--batch", type=int, help="with --until-decided: seeds added per look (default the sweep's seeds)")
    p.add_argument("--claims", help="with --until-decided: comma-separated claim ids to decide (default every "
                   "tested claim; '' for the map cells only)")
    _limits.add_allow_large(p, "a sweep file (seeds, tasks, loops, particles; see validation/cli/_limits.py)")
    p.set_defaults(func=run)


def check_until_decided(cfg, max_seeds, claims, allow_large: bool) -> None:
    """Before any work: every named claim exists, and the sweep at ``max_seeds`` seeds (what the
    directory is planned for) is within the sweep limits."""
    import dataclasses

    from datasets.errors import ConfigError

    from ..judge.claims import CLAIMS
    from ..sweep.config import _check_size

    known = set(CLAIMS) | {c.split("-")[0] for c in CLAIMS}
    unknown = [c for c in claims or () if c not in known]
    if unknown:
        raise ConfigError(f"unknown claim {unknown[0]!r} (the claims are {', '.join(sorted(known))})",
                          field="--claims")
    if max_seeds is not None:
        try:
            _check_size(dataclasses.replace(cfg, seeds=int(max_seeds)), None, allow_large)
        except ConfigError as e:
            raise ConfigError(e.detail, field="--max-seeds") from None


def run(args) -> int:
    from datasets.errors import ConfigError

    from ..profiles import load_profile
    from ..sweep import load_sweep, run_sweep

    if (args.config is None) == (args.profile is None):
        raise ConfigError("give a sweep file or --profile NAME (one of them)", field="config")
    if args.scheduler and args.scheduler_file:
        raise ConfigError("give --scheduler or --scheduler-file, not both", field="--scheduler")
    if args.config is not None:
        cfg = load_sweep(args.config, course=args.course, data=args.data, allow_large=args.allow_large)
    else:
        cfg = load_profile(args.profile, course=args.course, data=args.data)
    if not args.until_decided and (args.max_seeds is not None or args.batch is not None or args.claims is not None):
        raise ConfigError("--max-seeds, --batch and --claims go with --until-decided", field="--until-decided")
    kw = {"workers": args.workers, "scheduler": args.scheduler, "scheduler_file": args.scheduler_file,
          "retry_failed": args.retry_failed, "progress": not args.no_progress}
    if args.until_decided:
        from ..sweep.run import run_until_decided

        for opt in ("max_seeds", "batch"):
            v = getattr(args, opt)
            if v is not None and v < 1:
                raise ConfigError(f"must be >= 1, got {v}", field=f"--{opt.replace('_', '-')}")
        claims = None if args.claims is None else [c.strip() for c in args.claims.split(",") if c.strip()]
        check_until_decided(cfg, args.max_seeds, claims, getattr(args, "allow_large", False))
        res = run_until_decided(cfg, args.output, max_seeds=args.max_seeds, batch=args.batch, claims=claims, **kw)
        for s in res.summaries[-1:]:
            for task_id, err in s.failures[:5]:
                print(f"failed: {task_id}: {err.splitlines()[0] if err else '?'}", file=sys.stderr)
        print(res.line())
        return 0
    summary = run_sweep(cfg, args.output, **kw)
    for path, why in summary.unreadable[:5]:
        print(f"unreadable result file (recomputed): {path}: {why}", file=sys.stderr)
    if len(summary.unreadable) > 5:
        print(f"... and {len(summary.unreadable) - 5} more unreadable result files", file=sys.stderr)
    for task_id, err in summary.stored_failures[:5]:
        print(f"failed earlier (kept): {task_id}: {err.splitlines()[0] if err else '?'}", file=sys.stderr)
    if len(summary.stored_failures) > 5:
        print(f"... and {len(summary.stored_failures) - 5} more stored failures (--retry-failed runs them again)",
              file=sys.stderr)
    for task_id, err in summary.failures[:5]:
        print(f"failed: {task_id}: {err.splitlines()[0] if err else '?'}", file=sys.stderr)
    if len(summary.failures) > 5:
        print(f"... and {len(summary.failures) - 5} more failures (see runs.parquet, column error)", file=sys.stderr)
    print(summary.line())
    n_failed = _failed_in_directory(args.output)
    if n_failed and not args.allow_failures:
        print(f"sweep: {n_failed} of {summary.total} tasks failed (exit 1; --allow-failures to accept)",
              file=sys.stderr)
        return 1
    return 0


def _failed_in_directory(root) -> int:
    """Failed tasks of the whole sweep directory (also those of an earlier run that this one skipped)."""
    from pathlib import Path

    import pandas as pd

    path = Path(root) / "runs.parquet"
    if not path.exists():
        return 0
    runs = pd.read_parquet(path, columns=["status"])
    return int((runs["status"] != "ok").sum())
