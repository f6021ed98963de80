"""The history of sweeps: one DuckDB file of sweep summaries, added to night after night.

``fastslam-bench history add DIR --db FILE`` appends one sweep; ``fastslam-bench history report --db FILE
-o DIR`` draws the trends; ``fastslam-bench gate DIR --db FILE --window K`` compares a sweep with the
pooled last K sweeps of the same profile (:func:`reference_from_history`).

Tables::

    sweeps   sweep_id (key), profile (the sweep's name), sweep_hash (the config hash of the whole sweep),
             created (when the sweep directory was made), added, code_version, package_version,
             library_versions (JSON), host, n_tasks, n_runs, n_failed, calibration_s, gate_passed,
             gate_summary
    entries  sweep_id, regime, label, estimator, config_hash, metric, median, lo, hi, n, k, vals
             (key: sweep_id, regime, label, metric)

``entries`` holds, per (regime, label) and metric, what the gate's reference holds
(:func:`validation.judge.gate.distributions`): ``ate``, ``map_rmse``, ``nees_in_band`` (median over
seeds, 95 % bootstrap interval, the per-seed values), ``divergence`` (k of n, Wilson interval),
``wall_time`` (the estimator wall time divided by the sweep's calibration time, when the sweep has
one) and, as plain medians, ``nees_below``/``nees_above`` (shares of epochs under / over the
chi-square band) and ``wall_time_s`` (seconds, not normalised).

**Idempotent**: ``sweep_id`` is a digest of the sweep's config hash, its creation time and the
(task id, status) list of its runs, so adding the same sweep directory twice is a no-op, and adding
it again after a resume that finished more tasks adds the new state. **Concurrent adds** from several
processes are serialised by an exclusive lock on ``FILE.lock`` (DuckDB allows one writing process per
file); each add is one transaction, so a killed add leaves the file as it was.

Gate results: when the sweep directory holds ``gate.json`` (written by ``fastslam-bench gate``), its
pass/fail and summary line are stored with the sweep and marked on the trend plots.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import socket
import time
from pathlib import Path

from datasets.errors import ConfigError

HISTORY_METRICS = ("ate", "map_rmse", "nees_in_band", "divergence", "wall_time")
PLAIN_METRICS = {"nees_below": "nees_share_below", "nees_above": "nees_share_above", "wall_time_s": "wall_time_s"}
LOCK_TIMEOUT_S = 120.0

_SCHEMA = """
CREATE TABLE IF NOT EXISTS sweeps (
    sweep_id VARCHAR PRIMARY KEY, profile VARCHAR, sweep_hash VARCHAR, created VARCHAR, added VARCHAR,
    code_version VARCHAR, package_version VARCHAR, library_versions VARCHAR, host VARCHAR, n_tasks INTEGER,
    n_runs INTEGER, n_failed INTEGER, calibration_s DOUBLE, gate_passed BOOLEAN, gate_summary VARCHAR);
CREATE TABLE IF NOT EXISTS entries (
    sweep_id VARCHAR, regime VARCHAR, label VARCHAR, estimator VARCHAR, config_hash VARCHAR, metric VARCHAR,
    median DOUBLE, lo DOUBLE, hi DOUBLE, n INTEGER, k INTEGER, vals DOUBLE[],
    PRIMARY KEY (sweep_id, regime, label, metric));
"""


# ------------------------------------------------------------------------------------ the database


@contextlib.contextmanager
def _locked(db: Path):
    """Exclusive lock on ``db.lock`` for the duration (waits up to LOCK_TIMEOUT_S)."""
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(str(db) + ".lock", "a+") as f:
        t0 = time.monotonic()
        while True:
            try:
                fcntl.lockf(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if time.monotonic() - t0 > LOCK_TIMEOUT_S:
                    raise ConfigError(f"another process has held the history lock for {LOCK_TIMEOUT_S:g} s",
                                      path=db) from None
                time.sleep(0.05)
        try:
            yield
        finally:
            fcntl.lockf(f.fileno(), fcntl.LOCK_UN)


@contextlib.contextmanager
def connect(db, write: bool = False):
    """A DuckDB connection to the history file (created with its tables when writing)."""
    import duckdb

    from validation import history_input

    db = Path(db)
    existed = history_input.check_db_file(db, write=write)  # before DuckDB opens (or makes) anything
    if existed:  # read-only, before the lock file is made: a refused file leaves nothing behind
        history_input.check_readable(db)
    with _locked(db):
        try:
            con = duckdb.connect(str(db), read_only=existed and not write)
        except duckdb.Error as e:
            raise ConfigError(history_input.describe_open_error(e), path=db, field="--db") from None
        try:
            if existed:
                history_input.check_schema(con, db)
            else:
                con.execute(_SCHEMA)
        except BaseException:
            con.close()
            if not existed:  # never leave a table-less file behind
                for p in (db, Path(str(db) + ".wal")):
                    p.unlink(missing_ok=True)
            raise
        try:
            yield con
        except duckdb.Error as e:
            raise ConfigError(history_input.describe_open_error(e), path=db, field="--db") from None
        finally:
            con.close()


# ------------------------------------------------------------------------------- summarising a sweep


def _finite(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


def sweep_id(manifest: dict, runs) -> str:
    ids = runs["task_id"] if "task_id" in runs else runs["trial_id"].astype(str) + "--" + runs["label"].astype(str)
    state = sorted(zip(ids.astype(str), runs["status"].astype(str), strict=True)) if len(runs) else []
    text = json.dumps([manifest.get("sweep_hash"), manifest.get("created"), state])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def summarize(sweep_dir) -> tuple[dict, list[dict]]:
    """(the sweeps row, the entries rows) of a sweep directory."""
    import numpy as np

    from validation.judge.gate import distributions
    from validation.results import load_sweep_dir
    from validation.sweep.calibration import calibration_seconds, read_calibration

    data = load_sweep_dir(sweep_dir)
    runs, m = data.runs, data.manifest
    cal_doc = read_calibration(sweep_dir)
    cal = calibration_seconds(cal_doc)
    hosts = sorted({j.get("host") for r in (cal_doc or {}).get("runs", []) for j in r.get("jobs", [])} - {None})
    gate = {}
    gpath = Path(sweep_dir) / "gate.json"
    if gpath.exists():
        try:
            gate = json.loads(gpath.read_text())
        except (OSError, ValueError):
            gate = {}
    sid = sweep_id(m, runs)
    row = {"sweep_id": sid, "profile": data.name, "sweep_hash": m.get("sweep_hash"), "created": m.get("created"),
           "added": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "code_version": m.get("code_version"),
           "package_version": m.get("package_version"),
           "library_versions": json.dumps(m.get("library_versions"), sort_keys=True),
           "host": ",".join(hosts) if hosts else socket.gethostname(), "n_tasks": int(m.get("n_tasks", len(runs))),
           "n_runs": int(len(runs)), "n_failed": int((runs["status"] != "ok").sum()) if len(runs) else 0,
           "calibration_s": _finite(cal), "gate_passed": gate.get("passed"), "gate_summary": gate.get("summary")}
    entries = []
    dist = distributions(runs, calibration_s=cal if math.isfinite(cal) else None)
    for e in dist.values():
        base = {"sweep_id": sid, "regime": e["regime"], "label": e["label"], "estimator": e["estimator"],
                "config_hash": e.get("config_hash")}
        for name in ("ate", "map_rmse", "nees_in_band", "wall_time"):
            if name in e:
                d = e[name]
                vals = [float("nan") if v is None else float(v) for v in d["values"]]
                entries.append({**base, "metric": name, "median": d["median"], "lo": d["ci"][0], "hi": d["ci"][1],
                                "n": len(vals), "k": None, "vals": vals})
        dv = e["divergence"]
        entries.append({**base, "metric": "divergence", "median": dv["rate"], "lo": dv["ci"][0], "hi": dv["ci"][1],
                        "n": dv["n"], "k": dv["k"], "vals": None})
        g = runs[(runs["regime"] == e["regime"]) & (runs["label"] == e["label"])]
        for name, col in PLAIN_METRICS.items():
            if col in g:
                v = g[col].to_numpy(dtype=float)
                v = v[np.isfinite(v)]
                if v.size:
                    entries.append({**base, "metric": name, "median": float(np.median(v)), "lo": None, "hi": None,
                                    "n": int(v.size), "k": None, "vals": None})
    for en in entries:
        for key in ("median", "lo", "hi"):
            en[key] = _finite(en[key]) if en[key] is not None else None
    return row, entries


def add(db, sweep_dir) -> tuple[bool, dict]:
    """Append the sweep in ``sweep_dir`` to the history ``db``; (added?, its sweeps row). Idempotent."""
    from validation.history_input import check_addable

    row, entries = summarize(sweep_dir)
    check_addable(row, sweep_dir)
    with connect(db, write=True) as con:
        if con.execute("SELECT 1 FROM sweeps WHERE sweep_id = ?", [row["sweep_id"]]).fetchone():
            return False, row
        con.execute("BEGIN TRANSACTION")
        try:
            cols = list(row)
            con.execute(f"INSERT INTO sweeps ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                        [row[c] for c in cols])
            if entries:
                ecols = ["sweep_id", "regime", "label", "estimator", "config_hash", "metric", "median", "lo", "hi",
                         "n", "k", "vals"]
                con.executemany(f"INSERT INTO entries ({', '.join(ecols)}) VALUES ({', '.join('?' * len(ecols))})",
                                [[e[c] for c in ecols] for e in entries])
            con.execute("COMMIT")
        except Exception:
            con.execute("ROLLBACK")
            raise
    return True, row


def load(db, profile: str | None = None):
    """(sweeps, entries) DataFrames, sweeps in order of creation (oldest first)."""
    with connect(db) as con:
        where, args = ("WHERE profile = ?", [profile]) if profile else ("", [])
        sweeps = con.execute(f"SELECT * FROM sweeps {where} ORDER BY created, added", args).df()
        e_where = where.replace("profile", "s.profile")
        entries = con.execute(f"SELECT e.* FROM entries e JOIN sweeps s USING (sweep_id) {e_where}", args).df()
    return sweeps, entries


# ---------------------------------------------------------------------------------- gate on history


def reference_from_history(db, profile: str, window: int, exclude: str | None = None) -> dict:
    """A gate reference (the schema of :func:`validation.judge.gate.make_reference`) pooling the last
    ``window`` sweeps of ``profile`` in the history (``exclude``: a sweep id left out, e.g. the one gated)."""
    import numpy as np

    from validation.encoding import json_number
    from validation.judge.gate import DEFAULT_SETTINGS, REFERENCE_SCHEMA, REFERENCE_VERSION, _entry_rng
    from validation.judge.stats import binomial, bootstrap

    if window < 1:
        raise ConfigError(f"must be >= 1, got {window}", field="--window")
    from validation.history_input import check_comparable, usable_sweeps

    sweeps, entries = load(db, profile)
    if exclude is not None:
        sweeps = sweeps[sweeps["sweep_id"] != exclude]
    n_all, sweeps = len(sweeps), usable_sweeps(sweeps)  # a sweep whose runs all failed is never gated against
    if sweeps.empty:
        what = f"no usable sweep of profile {profile!r} ({n_all} whose runs all failed left out)" if n_all else \
            f"no sweep of profile {profile!r}"
        raise ConfigError(f"the history holds {what}", path=db, field="--db")
    last = sweeps.tail(window)
    ids = set(last["sweep_id"])
    entries = entries[entries["sweep_id"].isin(ids)]
    s = dict(DEFAULT_SETTINGS)
    out = []
    for (reg, lab), g in entries.groupby(["regime", "label"], sort=True):
        e = {"regime": reg, "label": lab, "estimator": str(g["estimator"].iloc[0]),
             "config_hash": str(g.sort_values("sweep_id")["config_hash"].iloc[-1]),
             "config_hashes": sorted({str(h) for h in g["config_hash"]}), "n_sweeps": int(g["sweep_id"].nunique())}
        for name in ("ate", "map_rmse", "nees_in_band", "wall_time"):
            rows = g[g["metric"] == name]
            if rows.empty:
                continue
            v = np.concatenate([np.asarray(x, dtype=float) for x in rows["vals"] if x is not None])
            v = v[~np.isnan(v)]
            if v.size == 0:
                continue
            ci = bootstrap(v, _entry_rng(reg, lab, name), n_boot=int(s["n_boot"]), level=float(s["level"]))
            e[name] = {"median": json_number(ci.estimate), "ci": [json_number(ci.lo), json_number(ci.hi)],
                       "values": [json_number(x) for x in v]}
        d = g[g["metric"] == "divergence"]
        if not d.empty:
            k, n = int(d["k"].sum()), int(d["n"].sum())
            b = binomial(k, n, "wilson", float(s["level"]))
            e["divergence"] = {"k": k, "n": n, "rate": json_number(b.estimate),
                               "ci": [json_number(b.lo), json_number(b.hi)]}
        out.append(e)
    cal = last["calibration_s"].dropna()
    ref = {"schema": REFERENCE_SCHEMA, "version": REFERENCE_VERSION, "sweep": profile,
            "sweep_hash": str(last["sweep_hash"].iloc[-1]), "sweep_hashes": sorted(set(last["sweep_hash"])),
            "code_version": str(last["code_version"].iloc[-1]),
            "created": str(last["created"].iloc[-1]), "settings": s, "entries": out,
            "calibration_s": float(np.median(cal)) if len(cal) else None,
            "source": f"history {db}: last {len(last)} sweep(s) of profile {profile!r}"}
    check_comparable(ref, db)
    return ref
