"""``fastslam-bench collect DIR [--csv]``: (re)build runs.parquet and series.parquet from a sweep's result files."""

from __future__ import annotations

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench collect out/ci           # runs.parquet, series.parquet
  fastslam-bench collect out/ci --csv     # and runs.csv (one row per run, for spreadsheets)
"""


def register(sub):
    p = add_verb(sub, "collect",
                 "build runs.parquet and series.parquet (and runs.csv) of a sweep directory",
                 EXAMPLES,
                 description="Rebuild the tables of a sweep directory from its per-task result files "
                             "(also of a sweep that is still running or was killed).")
    p.add_argument("directory", help="sweep directory")
    p.add_argument("--csv", action="store_true", help="also write runs.csv (the runs table as CSV)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from datasets.files import write_output_text

    from ..rundir.store import Store

    store = Store(args.directory)
    manifest = store.read_manifest()
    if manifest is None:
        from datasets.errors import ConfigError

        raise ConfigError("not a sweep directory (no manifest.json)", path=args.directory)
    runs, n_series = store.collect(manifest.get("sweep_hash"))
    n_tasks = manifest.get("n_tasks", len(runs))
    failed = int((runs["status"] == "failed").sum()) if len(runs) else 0
    extra = ""
    if args.csv:
        write_output_text(Path(args.directory) / "runs.csv", runs.to_csv(index=False), field="DIR",
                          ours=lambda p: (p.parent / "manifest.json").is_file())  # the sweep manifest: its record
        extra = ", runs.csv"
    print(f"{args.directory}: {len(runs)} of {n_tasks} tasks finished ({failed} failed), {n_series} series rows "
          f"-> runs.parquet, series.parquet{extra}")
    return 0
