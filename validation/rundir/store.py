"""The sweep store: one directory per sweep, every finished task in its own atomically written file.

Layout (the contract between the sweep that writes it and the judge and the report that read it; the
table columns are :mod:`validation.metrics`)::

    DIR/sweep.toml              the sweep file as given (for the record)
    DIR/config.json             the resolved sweep configuration
    DIR/manifest.json           sweep hash, package and code version, the trials and tasks, created time
    DIR/logs/<log_id>.npz       one log per trial (per robot for real data); beside it <log_id>.sha256 and,
                                for a source without truth, <log_id>.reference.npz (the smoother's estimate)
    DIR/results/<task_id>.json  one per finished task: the table row, the per-epoch series, status
    DIR/estimates/<task_id>.npz estimate files kept by ``keep_estimates``
    DIR/runs.parquet            one row per estimator run       (built by collect)
    DIR/series.parquet          one row per (run, epoch)        (built by collect)
    DIR/last_run.json           the summary of the latest (partial) run: counts, times, overhead
    DIR/calibration.json        the calibration workload's times per worker (validation.rundir.calibration)
    DIR/until_decided.json      the looks of ``sweep --until-decided`` (validation.judge.claim_map)

Every file is written to a temporary name beside its target and ``os.replace``d, so a reader sees
either the whole file or none. A result file counts only if its name is ``<task_id>.json`` (temporary
names start with a dot and are ignored), it parses, it says ``"complete": true`` and its task id and
sweep hash match; anything else is treated as missing (the task is run again and the file replaced).
Result files are JSON as written by Python's ``json`` module, with ``NaN``/``Infinity`` tokens for
non-finite floats (they round-trip exactly, as do all floats).

Trust: every result file carries ``digest``, the SHA-256 of its canonical JSON (sorted keys,
no spaces) without the digest; the row holds ``log_sha256``, the digest of the log it was computed
from. A file whose digest does not match (edited values), or that does not parse, or whose row or
series are malformed (wrong types, bad base64, shapes) is *unreadable*: :meth:`Store.scan` names it,
a resume moves it aside (``results/.unreadable.<name>``) and recomputes its task, and ``collect``
refuses to build tables while any remains. Each log has ``logs/<log_id>.sha256`` (its content digest,
written with it); a log whose digest does not match is made again before its tasks run.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import fcntl
import hashlib
import json
import math
import os
import stat
import subprocess
import time
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from datasets.errors import ConfigError
from datasets.files import atomic_path, parse_json, write_text_atomic
from validation.encoding import plain
from validation.metrics import RUN_COLUMNS, SERIES_COLUMNS

RESULT_SCHEMA = "fastslam-bench.result"
MANIFEST_SCHEMA = "fastslam-bench.sweep"
STORE_VERSION = 1

# --------------------------------------------------------------------------------------- provenance


@lru_cache(maxsize=1)
def code_version() -> str:
    """``git describe --always --dirty`` of the source tree this package runs from, else "unknown"."""
    root = Path(__file__).resolve().parents[2]  # validation/rundir/store.py -> the source tree
    if not (root / ".git").exists():
        return "unknown"
    try:
        out = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
                             text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


@lru_cache(maxsize=1)
def library_versions() -> str:
    """JSON of the versions of the libraries the numbers depend on."""
    libs = ("numpy", "scipy", "filterpy", "gtsam", "pandas", "pyarrow")
    return json.dumps({lib: _version(lib) for lib in libs}, sort_keys=True)


# --------------------------------------------------------------------------------------- the store


class Store:
    """Paths and atomic reads/writes of one sweep directory."""

    def __init__(self, root):
        self.root = Path(root)

    # paths
    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    @property
    def config_path(self) -> Path:
        return self.root / "config.json"

    @property
    def results_dir(self) -> Path:
        return self.root / "results"

    def log_path(self, log_id: str) -> Path:
        return self.root / "logs" / f"{log_id}.npz"

    def result_path(self, task_id: str) -> Path:
        return self.results_dir / f"{task_id}.json"

    def estimate_path(self, task_id: str) -> Path:
        return self.root / "estimates" / f"{task_id}.npz"

    @contextlib.contextmanager
    def lock(self):
        """Hold ``DIR/.lock`` (an exclusive POSIX record lock) while a sweep runs here: a second sweep on
        the same directory is refused. The lock belongs to this process only (forked pool workers do
        not inherit it) and the kernel drops it when the process dies, even by SIGKILL."""
        self.root.mkdir(parents=True, exist_ok=True)
        lock = self.root / ".lock"
        if os.path.lexists(lock) and not stat.S_ISREG(os.lstat(lock).st_mode):
            raise ConfigError("the sweep's lock file is not a regular file (remove it)", path=lock)
        f = open(lock, "a+")  # held for the duration of the context
        try:
            try:
                fcntl.lockf(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # EACCES or EAGAIN: another process holds it
                raise ConfigError("another sweep is running in this directory", path=self.root) from None
            yield
        finally:
            f.close()

    # manifest
    def read_manifest(self) -> dict | None:
        try:
            doc = parse_json(self.manifest_path.read_text())
        except FileNotFoundError:
            return None
        except (ValueError, UnicodeDecodeError, OSError) as e:
            raise ConfigError(f"not a sweep manifest ({e})", path=self.manifest_path) from None
        if not isinstance(doc, dict) or doc.get("schema") != MANIFEST_SCHEMA:
            raise ConfigError("not a fastslam-bench sweep manifest (a JSON object with schema "
                              f"{MANIFEST_SCHEMA!r})", path=self.manifest_path)
        if not isinstance(doc.get("sweep_hash"), str):
            raise ConfigError("must be a string", path=self.manifest_path, field="sweep_hash")
        return doc

    def empty_or_opened(self) -> bool:
        """Whether the directory (without a manifest) holds nothing but what :meth:`open` makes before
        the manifest (the empty subdirectories, config.json, sweep.toml, dot files): a start stopped
        there (a full disk) is started again by the same command."""
        def opening(p):
            return p.name.startswith(".") or p.name in ("config.json", "sweep.toml") or (
                p.name in ("logs", "results", "estimates") and p.is_dir() and not any(p.iterdir()))

        return all(opening(p) for p in self.root.iterdir())

    def open(self, sweep_hash: str, resolved: dict, manifest: dict, source_text: str | None = None) -> bool:
        """Create the store, or check that an existing one holds the same sweep. True if it existed."""
        old = self.read_manifest()
        if old is not None:
            if old.get("schema") != MANIFEST_SCHEMA:
                raise ConfigError("not a fastslam-bench sweep directory", path=self.manifest_path, field="schema")
            if old.get("sweep_hash") != sweep_hash:
                raise ConfigError(
                    f"directory holds a different sweep (config hash {str(old.get('sweep_hash'))[:12]}..., this "
                    f"sweep {sweep_hash[:12]}...); use another output directory", path=self.root, field="sweep_hash")
            return True
        if self.root.exists() and not self.empty_or_opened():
            raise ConfigError("output directory exists, is not empty and holds no sweep manifest", path=self.root)
        for sub in ("logs", "results", "estimates"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.config_path, json.dumps(resolved, indent=1, sort_keys=True) + "\n")
        if source_text is not None:
            write_text_atomic(self.root / "sweep.toml", source_text)
        manifest = {"schema": MANIFEST_SCHEMA, "version": STORE_VERSION, "sweep_hash": sweep_hash,
                    "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **manifest}
        write_text_atomic(self.manifest_path, json.dumps(manifest, indent=1) + "\n")
        return False

    # results
    def write_result(self, task_id: str, sweep_hash: str, row: dict, series: dict | None) -> None:
        enc = {k: encode_array(v) for k, v in (series or {}).items()}
        doc = {"schema": RESULT_SCHEMA, "version": STORE_VERSION, "task_id": task_id, "sweep_hash": sweep_hash,
               "row": plain(row), "series": enc, "complete": True}
        doc["digest"] = result_digest(doc)
        write_text_atomic(self.result_path(task_id), json.dumps(doc, separators=(",", ":")))

    def read_result(self, task_id: str, sweep_hash: str | None = None) -> dict | None:
        """The finished result of ``task_id`` or None (missing, half-written, foreign or malformed)."""
        return read_result_file(self.result_path(task_id), task_id, sweep_hash)

    def log_digest_path(self, log_id: str) -> Path:
        return self.root / "logs" / f"{log_id}.sha256"

    def scan(self, sweep_hash: str | None = None) -> tuple[dict[str, dict], list[tuple[Path, str]]]:
        """(task_id -> row of every readable result, [(path, why) of every unreadable result file])."""
        out, bad = {}, []
        for p in self.result_files():
            doc, why = check_result_file(p, p.stem, sweep_hash)
            if doc is None:
                bad.append((p, why))
            else:
                out[doc["task_id"]] = doc["row"]
        return out, bad

    def result_files(self) -> list[Path]:
        if not self.results_dir.is_dir():
            return []
        return sorted(p for p in self.results_dir.iterdir()
                      if p.suffix == ".json" and not p.name.startswith("."))

    def finished(self, sweep_hash: str | None = None) -> dict[str, dict]:
        """task_id -> table row, for every complete result file (the series are not kept in memory)."""
        out = {}
        for p in self.result_files():
            doc = read_result_file(p, p.stem, sweep_hash)
            if doc is not None:
                out[doc["task_id"]] = doc["row"]
        return out

    # tables
    def collect(self, sweep_hash: str | None = None, batch: int = 256) -> tuple[pd.DataFrame, int]:
        """Build and write runs.parquet and series.parquet from the result files.

        Returns the runs table and the number of series rows. The series are streamed to the file in
        row groups of ``batch`` runs, so memory stays bounded for sweeps of any size.
        """
        import pyarrow.parquet as pq

        if sweep_hash is None:
            m = self.read_manifest()
            if m is None:
                raise ConfigError("not a sweep directory (no manifest.json)", path=self.root)
            sweep_hash = m.get("sweep_hash")
        rows, pending, n_series, bad = [], [], 0, []
        with atomic_path(self.root / "series.parquet") as tmp:
            writer = pq.ParquetWriter(tmp, SERIES_SCHEMA, store_schema=False)
            try:
                for p in self.result_files():
                    doc, why = check_result_file(p, p.stem, sweep_hash)
                    if doc is None:
                        bad.append((p, why))
                        continue
                    rows.append(doc["row"])
                    if doc["series"].get("epoch"):
                        pending.append((doc["row"], {k: decode_array(v) for k, v in doc["series"].items()}))
                    if len(pending) >= batch:
                        n_series += _write_series(writer, pending)
                        pending = []
                if pending:
                    n_series += _write_series(writer, pending)
            finally:
                writer.close()
            if bad:  # no table is written while a result cannot be trusted
                raise ConfigError(f"{len(bad)} unreadable result file(s), first {bad[0][0]}: {bad[0][1]} (run the "
                                  "sweep again to recompute them)", path=self.root)
        runs = runs_frame(rows)
        with atomic_path(self.root / "runs.parquet") as tmp:
            runs.to_parquet(tmp, index=False, engine="pyarrow")
        from validation.rundir.cache import write_record

        write_record(self.root, self.result_files())  # the tables are a cache of these results
        return runs, n_series


def result_digest(doc: dict) -> str:
    """SHA-256 of a result document's canonical JSON without its ``digest``."""
    body = {k: v for k, v in doc.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


_INT_COLUMNS = [c for c, t in RUN_COLUMNS.items() if t == "int64"]


def _row_problem(row: dict) -> str | None:
    """Why a result row cannot go into runs.parquet (wrong types, missing keys), or None."""
    for col in ("task_id", "status", *_INT_COLUMNS):
        if col not in row:
            return f"row lacks {col!r}"
    if row["status"] not in ("ok", "failed"):
        return f"row status {row['status']!r}"
    for col, dtype in RUN_COLUMNS.items():
        if col not in row:
            continue
        v = row[col]
        if dtype == "int64":
            ok = isinstance(v, int) and not isinstance(v, bool) and -2**63 <= v < 2**63
        elif dtype == "Int64":
            ok = v is None or isinstance(v, int) and not isinstance(v, bool) and -2**63 <= v < 2**63
        elif dtype == "float64":
            ok = v is None or isinstance(v, int | float) and not isinstance(v, bool)
        elif dtype == "bool":
            ok = v is None or isinstance(v, bool)
        else:
            ok = v is None or isinstance(v, str)
        if not ok:
            return f"row {col!r} has the wrong type ({type(v).__name__})"
    return None


def _series_problem(series: dict) -> str | None:
    if not series:
        return None
    if set(series) - set(SERIES_COLUMNS) or "epoch" not in series:
        return "series keys " + ", ".join(sorted(map(str, series)))
    n = None
    for k, v in series.items():
        try:
            a = decode_array(v)
        except (KeyError, TypeError, ValueError, AttributeError, binascii.Error) as e:
            return f"series {k!r} cannot be decoded ({type(e).__name__})"
        if a.ndim != 1 or a.dtype.kind not in "iuf" or (n is not None and len(a) != n):
            return f"series {k!r} has shape {a.shape} of {a.dtype}"
        n = len(a)
    return None


def check_result_file(path: Path, task_id: str | None = None, sweep_hash: str | None = None):
    """(document, None) for a trustworthy result file, else (None, why)."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        return None, f"cannot be read ({type(e).__name__})"
    if not text:
        return None, "empty"
    try:
        doc = parse_json(text)
    except ValueError as e:
        return None, str(e)
    if not isinstance(doc, dict) or doc.get("schema") != RESULT_SCHEMA:
        return None, "not a result file"
    if doc.get("complete") is not True:
        return None, "not complete"
    if task_id is not None and doc.get("task_id") != task_id:
        return None, f"holds task {str(doc.get('task_id'))[:40]!r}, not {task_id!r}"
    if sweep_hash is not None and doc.get("sweep_hash") != sweep_hash:
        return None, "belongs to another sweep (sweep hash)"
    if doc.get("digest") != result_digest(doc):
        return None, "content does not match its digest (edited or damaged)"
    if not isinstance(doc.get("row"), dict) or not isinstance(doc.get("series"), dict):
        return None, "row or series is not an object"
    why = _row_problem(doc["row"]) or _series_problem(doc["series"])
    if why:
        return None, why
    return doc, None


def read_result_file(path: Path, task_id: str | None = None, sweep_hash: str | None = None) -> dict | None:
    return check_result_file(path, task_id, sweep_hash)[0]


def runs_frame(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    for col in RUN_COLUMNS:
        if col not in df:
            df[col] = None
    extra = [c for c in df.columns if c not in RUN_COLUMNS]
    df = df[list(RUN_COLUMNS) + extra]
    for col, dtype in RUN_COLUMNS.items():
        s = df[col]
        if dtype == "float64":
            s = pd.to_numeric(s.astype(object).where(s.notna(), math.nan), errors="coerce").astype("float64")
        elif dtype == "bool":
            s = s.fillna(False).astype(bool)
        else:
            s = s.astype(dtype)
        df[col] = s
    return df


SERIES_SCHEMA = pa.schema([
    ("task_id", pa.string()), ("trial", pa.int64()), ("regime", pa.string()), ("seed_index", pa.int64()),
    ("estimator", pa.string()), ("label", pa.string()), ("config_hash", pa.string()), ("epoch", pa.int64()),
    ("time_s", pa.float64()), ("pose_nees", pa.float64()), ("position_error", pa.float64()),
    ("heading_error", pa.float64()), ("position_sigma", pa.float64()),
])


def _write_series(writer, pending) -> int:
    """One row group: the per-epoch series of ``pending`` runs (id columns dictionary-encoded)."""
    lengths = np.array([len(s["epoch"]) for _, s in pending])
    run_idx = np.repeat(np.arange(len(pending)), lengths).astype(np.int32)
    cols = []
    for name in SERIES_SCHEMA.names:
        if name in SERIES_COLUMNS:
            dtype = np.int64 if name == "epoch" else np.float64
            cols.append(pa.array(np.concatenate([  # a series written before a column existed: NaN
                np.asarray(s[name], dtype=dtype) if name in s else np.full(len(s["epoch"]), np.nan)
                for _, s in pending])))
        elif SERIES_SCHEMA.field(name).type == pa.int64():
            cols.append(pa.array(np.array([row.get(name) for row, _ in pending], dtype=np.int64)[run_idx]))
        else:
            vals = np.array([str(row.get(name)) for row, _ in pending], dtype=object)
            uniq, inv = np.unique(vals, return_inverse=True)
            cols.append(pa.DictionaryArray.from_arrays(pa.array(inv.astype(np.int32)[run_idx]),
                                                       pa.array(list(uniq), pa.string())).cast(pa.string()))
    writer.write_table(pa.Table.from_arrays(cols, schema=SERIES_SCHEMA))
    return int(lengths.sum())


def encode_array(a) -> dict:
    """A numpy array as JSON: dtype, shape and the base64 of its little-endian bytes (exact)."""
    a = np.ascontiguousarray(a)
    a = a.astype(a.dtype.newbyteorder("<"), copy=False)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "b64": base64.b64encode(a.tobytes()).decode("ascii")}


def decode_array(d) -> np.ndarray:
    if isinstance(d, list):  # plain list (hand-written files)
        return np.asarray(d)
    return np.frombuffer(base64.b64decode(d["b64"], validate=True), dtype=np.dtype(d["dtype"])).reshape(d["shape"])

