"""A sweep directory's tables and settings, and the selection of runs from them.

Every consumer of a finished sweep (the claims, the gate, the report, its figures) reads through here:
:func:`load_sweep_dir` (the tables, built from the result files if they are missing),
:func:`prepare_runs` (a failed run counts as diverged with undefined, i.e. +inf, errors), and the
selectors :func:`pick_label`, :func:`values`, :func:`paired`, :func:`nees_matrix`,
:func:`ladder_regimes`, :func:`label_order`; the per-trial joins :func:`trial_table`,
:func:`with_max_error`, :func:`excess_error` and :func:`relative_diverged` (an estimator against the
smoother on the same log).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from datasets.errors import ConfigError
from validation.metrics import DEFAULT_DIVERGENCE_THRESHOLD, DEFAULT_RELATIVE_DIVERGENCE, ERROR_METRICS
from validation.stats import as_finite_or_inf

#: the accuracy metric of the claims and the report: raw ATE (the start pose is known)
ACCURACY = "ate_raw"
#: errors are capped at this many metres where a logarithm or a plot needs a finite value
CAP = 1e3
DEFAULT_WEIGHTING = "marginal"
NOMINAL = "nominal"


@dataclass
class SweepData:
    root: Path
    runs: pd.DataFrame
    series: pd.DataFrame
    config: dict = field(default_factory=dict)
    manifest: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.config.get("name") or self.manifest.get("name") or self.root.name)

    @property
    def divergence_threshold(self) -> float:
        v = self.config.get("divergence_threshold")
        if v is None and "divergence_threshold" in self.runs and self.runs["divergence_threshold"].notna().any():
            v = float(self.runs["divergence_threshold"].dropna().iloc[0])
        return float(v if v is not None else DEFAULT_DIVERGENCE_THRESHOLD)

    @property
    def relative_divergence(self) -> float:
        v = self.config.get("relative_divergence")
        return float(v if v is not None else DEFAULT_RELATIVE_DIVERGENCE)


def plain_frame(df: pd.DataFrame) -> pd.DataFrame:
    """pandas' nullable string columns to object with None (plain comparisons, no pd.NA)."""
    df = df.copy()
    for col in df.columns:
        if isinstance(df[col].dtype, pd.StringDtype):
            df[col] = df[col].astype(object).where(df[col].notna(), None)
    return df


def read_json(path) -> dict:
    """A JSON file of a sweep directory (config.json, manifest.json, until_decided.json, gate.json):
    {} when absent; read bounded, a regular file only (:func:`datasets.files.read_input_text`), and
    ConfigError naming the file when it is not one, too large, or not JSON."""
    from datasets.files import parse_json, read_input_text
    from datasets.limits import MAX_TEXT_INPUT_BYTES

    path = Path(path)
    if not path.exists():
        return {}
    text = read_input_text(path, limit=MAX_TEXT_INPUT_BYTES, error_cls=ConfigError)
    try:
        return parse_json(text)
    except ValueError as e:
        raise ConfigError(f"not valid JSON ({e})", path=path) from None


def _read_series(path: Path) -> pd.DataFrame:
    """series.parquet with its string columns (task, regime, estimator, label, hash: a few distinct
    values repeated on every epoch) as pandas categoricals: measured on the 150-seed claims map
    (32,400 runs, 39.8 M rows, 1.3 GB file), 5 of its 127 row groups take 117 MB so, 403 MB as
    pandas strings and 813 MB as Python objects (the earlier reading: ~20 GB for the whole file)."""
    import pyarrow.parquet as pq

    names = pq.read_schema(path).names
    strings = [c for c in ("task_id", "regime", "estimator", "label", "config_hash") if c in names]
    df = pq.read_table(path, read_dictionary=strings).to_pandas()
    for c in strings:  # categories in sorted order, so sorting and grouping order as the strings did
        if isinstance(df[c].dtype, pd.CategoricalDtype):
            df[c] = df[c].cat.reorder_categories(sorted(df[c].cat.categories))
    return df


def load_sweep_dir(root, *, series: bool = True) -> SweepData:
    """The tables and settings of a sweep directory (ConfigError if it is not one).

    ``series=False``: the per-epoch table is not read (an empty frame instead), for readers that need
    only the runs. The series' string columns are categoricals (:func:`_read_series`): a 30,000-run
    sweep's series fits in memory (about twice its file size)."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError("not a directory", path=root)
    from validation.rundir.cache import read_record, tables_current

    runs_p, series_p = root / "runs.parquet", root / "series.parquet"
    if (root / "results").is_dir():  # the tables are a cache of the results: rebuilt unless they match them
        from validation.rundir.store import Store

        store = Store(root)
        if not runs_p.exists() or not tables_current(root, store.result_files()):
            store.collect()
    elif runs_p.exists() and read_record(root) is not None and not tables_current(root, None):
        raise ConfigError("the tables do not match their record tables.json (edited?) and there are no results/ "
                          "to rebuild them from", path=runs_p)
    if not runs_p.exists():
        raise ConfigError("no runs.parquet (and no results/ to build it from): not a sweep directory", path=root)
    try:
        runs = pd.read_parquet(runs_p)
        series = _read_series(series_p) if series and series_p.exists() else pd.DataFrame()
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read the sweep tables ({e})", path=root) from None
    missing = [c for c in ("regime", "label", "estimator", "trial", ACCURACY) if c not in runs]
    if missing:
        raise ConfigError(f"runs.parquet lacks column {missing[0]!r}", path=runs_p, field=missing[0])
    return SweepData(root, plain_frame(runs), series, read_json(root / "config.json"),
                     read_json(root / "manifest.json"))


def prepare_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """A copy with a failed run counted as diverged with undefined (+inf) errors, and pandas' nullable
    string columns as plain objects (None for missing)."""
    r = runs.copy()
    for col in r.columns:
        if isinstance(r[col].dtype, pd.StringDtype):
            r[col] = r[col].astype(object).where(r[col].notna(), None)
    if "status" in r:
        failed = r["status"].astype(str) != "ok"
    else:
        failed = pd.Series(False, index=r.index)
    r["diverged"] = r.get("diverged", pd.Series(False, index=r.index)).fillna(True).astype(bool) | failed
    for col in ERROR_METRICS:
        if col in r:
            r[col] = as_finite_or_inf(r[col].to_numpy(dtype=float))
    if "n_particles" in r:
        r["n_particles"] = pd.to_numeric(r["n_particles"], errors="coerce")
    else:
        r["n_particles"] = np.nan
    if "weighting" not in r:
        r["weighting"] = None
    return r


def degraded(params: str) -> bool:
    """A deliberately degraded configuration (a negative control) is never the claim's subject."""
    try:
        p = json.loads(params) if isinstance(params, str) else dict(params or {})
    except (ValueError, TypeError):
        return False
    return p.get("proposal", True) is False or any(float(p.get(k, 1.0) or 1.0) != 1.0
                                                   for k in ("sensor_noise_scale", "motion_noise_scale"))


def pick_label(runs: pd.DataFrame, estimator: str, n_particles=None, weighting=None, regime=None):
    """The label of the (standard) configuration of ``estimator`` with these settings, or None."""
    r = runs[runs["estimator"] == estimator]
    if regime is not None:
        r = r[r["regime"] == regime]
    if n_particles is not None:
        r = r[r["n_particles"] == n_particles]
    if weighting is not None and estimator == "fastslam2":
        w = r["weighting"]
        r = r[(w == weighting) | (w.isna() & (weighting == DEFAULT_WEIGHTING))]
    if "status" in r:  # a configuration none of whose runs finished is absent, not "worst"
        ok_labels = set(r.loc[r["status"].astype(str) == "ok", "label"])
        r = r[r["label"].isin(ok_labels)]
    if r.empty:
        return None
    if "params" in r:
        ok = ~r["params"].map(degraded)
        if ok.any():
            r = r[ok]
    counts = r.groupby("label").size()
    best = sorted(counts.index, key=lambda lab: (-counts[lab], len(lab), lab))
    return best[0]


def values(runs, regime, label, metric=ACCURACY) -> pd.Series:
    sel = (runs["regime"].to_numpy() == regime) & (runs["label"].to_numpy() == label)
    r = runs.loc[sel, ["trial", metric]]
    return r.set_index("trial")[metric].sort_index()


def paired(runs, regime, label_a, label_b, metric=ACCURACY):
    a = values(runs, regime, label_a, metric)
    b = values(runs, regime, label_b, metric)
    common = a.index.intersection(b.index)
    return a.loc[common].to_numpy(dtype=float), b.loc[common].to_numpy(dtype=float)


def nees_matrix(series: pd.DataFrame, regime: str, label: str):
    """(trials, epochs, N x K pose-NEES matrix); undefined NEES (NaN, e.g. the known start) stays NaN
    and epochs where no run is defined are dropped."""
    s = series[(series["regime"] == regime) & (series["label"] == label)]
    if s.empty:
        return np.array([], dtype=int), np.array([], dtype=int), np.zeros((0, 0))
    m = s.pivot_table(index="trial", columns="epoch", values="pose_nees", aggfunc="first", dropna=False)
    a = m.to_numpy(dtype=float)
    keep = np.isfinite(a).any(axis=0)
    return m.index.to_numpy(), m.columns.to_numpy()[keep], a[:, keep]


def known_association(params) -> bool:
    """A run whose recorded configuration has known association (``association`` is recorded only
    when it is not "known")."""
    try:
        p = json.loads(params) if isinstance(params, str) else dict(params or {})
    except (ValueError, TypeError):
        return True
    return p.get("association", "known") == "known"


def ladder_regimes(runs) -> pd.DataFrame:
    """The motion-noise ladder: regimes with nominal sensor noise, truthful assumed noise and FastSLAM
    run with known association (the paper's setting; a regime where FastSLAM runs only with "ml",
    as the association regimes cluttered and ambiguous do, is not a rung): (regime, motion_scale)."""
    r = runs
    ok = np.isclose(r["sensor_scale"].astype(float), 1.0)
    if "inflation" in r:
        ok &= np.isclose(r["inflation"].astype(float), 1.0)
    if "params" in r:
        fs = r["estimator"].isin(["fastslam1", "fastslam2"])
        known = fs & r["params"].map(known_association).astype(bool)
        ok &= r["regime"].isin(set(r.loc[known, "regime"])) | ~r["regime"].isin(set(r.loc[fs, "regime"]))
    reg = r[ok].groupby("regime")["motion_scale"].first().astype(float)
    return reg.sort_values().reset_index()


def label_order(runs, regime):
    """The labels of ``regime`` in display order: FS1, FS2, EKF, smoother, iSAM2, then by particle count."""
    r = runs[runs.regime == regime]
    key = r.groupby("label").agg(est=("estimator", "first"), m=("n_particles", "first"))
    key["m"] = pd.to_numeric(key["m"], errors="coerce").astype(float)
    order = {"fastslam1": 0, "fastslam2": 1, "ekf": 2, "smoother": 3, "isam2": 4}
    return sorted(key.index, key=lambda lab: (order.get(key.loc[lab, "est"], 9),
                                              np.nan_to_num(float(key.loc[lab, "m"]), nan=0.0), lab))


# ---------------------------------------------------------------------------------------------------
# Per-trial joins: two or more estimators on the same logs


def trial_table(runs, regime, labels, metric=ACCURACY) -> pd.DataFrame:
    """``metric`` of each of ``labels`` on ``regime``, one row per trial that all of them ran (inner
    join on the trial: the same log), columns in the order of ``labels``."""
    cols = {lab: values(runs, regime, lab, metric) for lab in labels}
    df = pd.concat(cols, axis=1, join="inner") if cols else pd.DataFrame()
    return df.sort_index()


def with_max_error(runs: pd.DataFrame, threshold: float = DEFAULT_DIVERGENCE_THRESHOLD) -> pd.DataFrame:
    """A copy with column ``max_error``: the maximum position error, +inf where it is undefined (a
    failed run, non-finite output) or where the run is diverged without exceeding its own threshold
    (the non-finite-output rule), so that "diverged at threshold t" is exactly ``max_error > t`` and at
    the sweep's threshold equals the stored ``diverged``."""
    r = runs.copy()
    mx = pd.to_numeric(r["max_position_error"], errors="coerce").to_numpy(dtype=float) \
        if "max_position_error" in r else np.full(len(r), np.nan)
    thr = np.full(len(r), float(threshold))
    if "divergence_threshold" in r:
        col = pd.to_numeric(r["divergence_threshold"], errors="coerce").to_numpy(dtype=float)
        thr = np.where(np.isfinite(col), col, thr)
    div = r["diverged"].to_numpy(dtype=bool) if "diverged" in r else np.zeros(len(r), bool)
    failed = (r["status"].astype(str) != "ok").to_numpy() if "status" in r else np.zeros(len(r), bool)
    eff = np.where(np.isfinite(mx) & ~failed, mx, np.inf)
    eff = np.where(div & (eff <= thr), np.inf, eff)
    r["max_error"] = eff
    return r


def excess_error(runs, regime, label, reference, metric=ACCURACY):
    """(trials, a, b): ``metric`` of ``label`` and of ``reference`` (the smoother) on the trials both ran;
    the excess error of a run is ``a / b`` (what the filter loses against what the data allow)."""
    t = trial_table(runs, regime, [label, reference], metric)
    return t.index.to_numpy(), t[label].to_numpy(dtype=float), t[reference].to_numpy(dtype=float)


def relative_diverged(runs, regime, label, reference, k: float):
    """(trials, flags): per trial whether ``label``'s maximum position error exceeds ``k`` times the
    ``reference``'s on the same log (needs the ``max_error`` column of :func:`with_max_error`; an
    undefined error is +inf: a filter failing where the smoother did not is diverged, both failing is
    not a relative divergence)."""
    t = trial_table(runs, regime, [label, reference], "max_error")
    a, b = t[label].to_numpy(dtype=float), t[reference].to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        flags = np.where(np.isinf(a) & np.isinf(b), False, a > k * b)
    return t.index.to_numpy(), flags.astype(bool)
