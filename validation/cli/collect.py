"""``fastslam-bench collect DIR``: (re)build runs.parquet and series.parquet from a sweep's result files."""

from __future__ import annotations

from ..sweep.store import Store


def register(sub):
    p = sub.add_parser("collect", help="build runs.parquet and series.parquet of a sweep directory")
    p.add_argument("directory", help="sweep directory")
    p.set_defaults(func=run)


def run(args) -> int:
    store = Store(args.directory)
    manifest = store.read_manifest()
    if manifest is None:
        from datasets.errors import ConfigError

        raise ConfigError("not a sweep directory (no manifest.json)", path=args.directory)
    runs, n_series = store.collect(manifest.get("sweep_hash"))
    n_tasks = manifest.get("n_tasks", len(runs))
    failed = int((runs["status"] == "failed").sum()) if len(runs) else 0
    print(f"{args.directory}: {len(runs)} of {n_tasks} tasks finished ({failed} failed), {n_series} series rows "
          f"-> runs.parquet, series.parquet")
    return 0
