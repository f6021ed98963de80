"""The tables of a sweep directory are caches of its result files, trusted only when checked.

``runs.parquet`` and ``series.parquet`` are built from ``results/*.json`` (each result carries its
own digest). When they are built, ``tables.json`` records the sha256 of both tables and of the
result files they were built from (:func:`write_record`). A reader (report, gate, history) first
checks that record against the files as they are now (:func:`tables_current`): a table edited by
hand (ATE divided by 100), a result file edited, added or removed since, or a missing record, and the
tables are rebuilt from the results (which refuses an edited result, its digest no longer matching)
instead of being trusted. A directory with tables but no ``results/`` can only be checked against
the record, when it has one.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from datasets.files import file_sha256, parse_json, write_text_atomic

RECORD = "tables.json"
SCHEMA = "fastslam-bench.tables/1"
TABLES = ("runs.parquet", "series.parquet")


def results_digest(result_files) -> str:
    """sha256 over the sorted (name, sha256 of bytes) of the result files."""
    h = hashlib.sha256()
    for p in sorted(Path(p) for p in result_files):
        h.update(f"{p.name}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


def _state(root: Path, result_files) -> dict:
    return {"schema": SCHEMA, "tables": {t: file_sha256(root / t) for t in TABLES if (root / t).is_file()},
            "results": None if result_files is None else results_digest(result_files)}


def write_record(root, result_files) -> None:
    """Record the tables just built from ``result_files``."""
    root = Path(root)
    write_text_atomic(root / RECORD, json.dumps(_state(root, result_files), indent=1, sort_keys=True) + "\n")


def read_record(root) -> dict | None:
    p = Path(root) / RECORD
    try:
        if not p.is_file() or p.stat().st_size > 1 << 20:
            return None
        doc = parse_json(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeError):
        return None
    return doc if isinstance(doc, dict) and doc.get("schema") == SCHEMA else None


def tables_current(root, result_files) -> bool:
    """Whether the tables of ``root`` are the ones recorded as built from ``result_files`` as they are
    now (``result_files`` None: the directory has no results; only the tables are checked)."""
    root = Path(root)
    rec = read_record(root)
    if rec is None or "runs.parquet" not in (rec.get("tables") or {}):
        return False
    try:
        now = _state(root, result_files)
    except OSError:
        return False
    return now["tables"] == rec["tables"] and (result_files is None or now["results"] == rec.get("results"))
