"""The regression gate's reference: build it from a sweep (:func:`distributions`,
:func:`make_reference`) or from pooled history rows (:func:`reference_from_pool`), read it
(:func:`load_reference`), compare a sweep with it (:func:`compare`) and write the comparison as
Markdown. The verb ``fastslam-bench gate`` (:mod:`validation.cli.gate`) does the files, the history
database and ``$GITHUB_STEP_SUMMARY``.

The reference holds, per (regime, label) of a sweep (label = one estimator configuration):

- ``ate`` and ``map_rmse``: the median over seeds of the raw ATE and raw map RMSE, with a 95 %
  percentile-bootstrap interval (seeded per entry, so an entry's interval does not depend on what else
  the sweep holds), and the per-seed values;
- ``divergence``: diverged runs k of n (a failed run counts as diverged), with a Wilson interval;
- ``nees_in_band``: the median over seeds of the per-run share of epochs whose pose NEES lies inside
  the 95 % chi-square(3) band, with its bootstrap interval;
- ``nees_above``: the same for the share of epochs *above* the band (over-confidence). Shares are
  robust to a particle filter's collapse epochs (NEES 1e8 or inf count as one epoch above, where they
  would dominate a mean).

Each entry also holds its trial indices and log digests (``trials``, ``logs``) and each metric its
trials. Where the sweep shares trials with the reference (same index, same log), ATE, map RMSE and the
NEES shares are compared **paired**, trial by trial (:mod:`validation.judge.paired`): an entry fails
when every shared trial is worse beyond the tolerance, an estimator when the stratified signed-rank
test over its entries, Holm-adjusted over the pooled rows, is below ``paired_alpha``; identical values
are "bit-identical". The interval rules below apply only where no trial is shared (the row says so).

A change is a **regression** (gate fails, exit 1) only when the intervals make it meaningful:

- ATE / map RMSE: the new interval lies entirely above the reference interval widened by the
  tolerance, ``new.lo > ref.hi * (1 + rel_tol) + abs_tol``;
- divergence: the new rate is higher and Fisher's exact test (one-sided) gives p < ``alpha``;
- NEES share in band: ``new.hi < ref.lo * (1 - rel_tol) - abs_tol``; share above the band:
  ``new.lo > ref.hi * (1 + rel_tol) + abs_tol``.

- wall time and CPU time (when both sides have a calibration, :mod:`validation.rundir.calibration`): per entry the
  estimator time of each run divided by the sweep's calibration time of the same clock (the median wall
  or CPU time of a fixed workload on the sweep's workers; a reference records which clock divided its
  times in ``calibration_clocks``, and one without that field divided both by the wall time, so the sweep
  is then divided the same way), median and bootstrap interval as above; a regression when
  ``new.lo > ref.hi * (1 + wall_rel_tol)`` (default 0.5: a 2x slower estimator fails, timing noise does
  not). A slower machine slows the calibration as much as the estimators, so it does not fail; the gate
  notes when the calibration itself moved by more than a factor ``calibration_warn`` (default 1.5).

The mirror-image conditions are reported as **improved** (the gate passes; ``--update`` adopts them).
Entries present in only one of the two are reported as ``missing`` / ``new``. A gate that compares
too little fails too (exit 1): no entry compared (e.g. a sweep with no readable results), fewer
entries compared than the reference holds, or a gated metric the sweep has and a compared reference
entry lacks (named; e.g. a reference older than the metric, or one without a calibration while the
sweep has one: its wall time would go ungated) unless ``--allow-new``. A reference with no entries,
or an entry whose interval has a null bound, is refused as bad input (exit 2); ``--update`` refuses
to write a reference from a sweep with no results or only failed ones. The verb prints a Markdown
table of what moved and by how much, and writes ``gate.md`` (every entry) and ``gate.json`` into DIR.
``--update`` rewrites the reference from the sweep.

Before the table the verb prints, first, how many runs of the sweep failed (they count as diverged), and a
warning when the sweep's profile (name) or config hash differs from the reference's: the comparison is
then across different sweeps. ``--db FILE [--window K]`` compares with the pooled last K sweeps of the
same profile in the history (:mod:`validation.history`), instead of or besides ``--reference``; the gate
fails if any comparison fails. When ``$GITHUB_STEP_SUMMARY`` is set, the Markdown is appended to it.
"""

from __future__ import annotations

import json
import math
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.errors import ConfigError
from validation.encoding import fmt, from_json_number, json_number
from validation.metrics import GATED
from validation.rundir.results import CAP, prepare_runs
from validation.stats import DEFAULT_SEED, binomial, bootstrap, fisher_greater

from .paired import BIT_IDENTICAL, DEFAULT_PAIRED_ALPHA, check_trials, paired_rows, trial_lists

REFERENCE_SCHEMA = "fastslam-bench.gate-reference"
REFERENCE_VERSION = 1
DEFAULT_SETTINGS = {
    "level": 0.95,
    "n_boot": 2000,
    "rel_tol": 0.10,
    "abs_tol": {k: m.gate.abs_tol for k, m in GATED.items() if m.gate.kind == "median"},
    "alpha": 0.01,
    "wall_rel_tol": 0.5,
    "calibration_warn": 1.5,
    "paired_alpha": DEFAULT_PAIRED_ALPHA,
}
#: the gated metrics summarised by a median with an interval (reference key -> registry entry); the
#: registry's "rate" metric is divergence, its "per_calibration" one the wall time
METRICS = {k: m for k, m in GATED.items() if m.gate.kind == "median"}
_RATE = next(k for k, m in GATED.items() if m.gate.kind == "rate")
#: the times compared in units of the sweep's calibration workload (wall time, CPU time)
_TIMED = tuple(k for k, m in GATED.items() if m.gate.kind == "per_calibration")
REGRESSED, IMPROVED, UNCHANGED, MISSING, NEW = "REGRESSED", "improved", "unchanged", "missing", "new"


def _entry_rng(regime: str, label: str, what: str) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(f"{regime}\x00{label}\x00{what}".encode()), DEFAULT_SEED])


def _median_entry(v, regime: str, label: str, name: str, s: dict, trials=None) -> dict:
    """The reference entry of one metric: median of the per-seed values ``v`` with its bootstrap interval
    (seeded per entry), the values and, when given, the trial of each value (what the paired comparison
    matches on)."""
    ci = bootstrap(v, _entry_rng(regime, label, name), n_boot=int(s["n_boot"]), level=float(s["level"]))
    out = {"median": json_number(ci.estimate), "ci": [json_number(ci.lo), json_number(ci.hi)],
           "values": [json_number(x) for x in v]}
    if trials is not None:
        out["trials"] = [int(t) for t in trials]
    return out


def _rate_entry(k: int, n: int, s: dict) -> dict:
    b = binomial(k, n, "wilson", float(s["level"]))
    return {"k": k, "n": n, "rate": json_number(b.estimate), "ci": [json_number(b.lo), json_number(b.hi)]}


#: the clock each timed metric of a reference made now is divided by (recorded in the reference)
CLOCKS = {k: GATED[k].gate.clock for k in _TIMED}


def reference_clocks(ref: dict) -> dict:
    """The clock each timed metric of ``ref`` was divided by: its ``calibration_clocks``, else the wall
    clock for all (references made before CPU calibrations were recorded)."""
    rec = ref.get("calibration_clocks")
    return {k: rec.get(k, CLOCKS[k]) if rec is not None else "wall" for k in _TIMED}


def sweep_clocks(calibration) -> dict:
    """The clocks a reference made from a sweep with ``calibration`` ({"wall": s, "cpu": s}) divides its
    times by: :data:`CLOCKS`, but the wall clock for every time when the sweep has no CPU-clock
    calibration (a calibration file written before it was recorded: the old rule, so the CPU time stays
    gated and later sweeps are divided the same way)."""
    if isinstance(calibration, dict) and not calibration.get("cpu"):
        return {k: "wall" for k in _TIMED}
    return dict(CLOCKS)


def _divisor(calibration, key: str, clocks: dict | None) -> float | None:
    """The calibration seconds the timed metric ``key`` is divided by: ``calibration`` a number (one time
    for every clock) or {"wall": s, "cpu": s}; the clock from ``clocks`` or :data:`CLOCKS`."""
    if calibration is None or not isinstance(calibration, dict):
        return calibration or None
    return calibration.get((clocks or CLOCKS).get(key, "wall")) or None


def distributions(runs, settings: dict | None = None, calibration_s=None, clocks: dict | None = None) -> dict:
    """(regime|label) -> the entry's distributions (see the module docstring); with ``calibration_s`` (a
    number, or {"wall": s, "cpu": s}: :func:`validation.rundir.calibration.calibration_clocks`) also the
    normalised wall and CPU times, each divided by the clock ``clocks`` names (default :data:`CLOCKS`)."""
    s = {**DEFAULT_SETTINGS, **(settings or {})}
    runs = prepare_runs(runs)  # (leaves wall_time_s as it is: NaN for a failed run)
    out = {}
    for (reg, lab), g in runs.groupby(["regime", "label"], sort=True):
        e = {"regime": reg, "label": lab, "estimator": str(g["estimator"].iloc[0]),
             "config_hash": str(g["config_hash"].iloc[0]) if "config_hash" in g else None, "n": int(len(g)),
             **trial_lists(g)}
        for name, m in GATED.items():
            col, kind = m.name, m.gate.kind
            if kind == "rate":
                e[name] = _rate_entry(int(g[col].sum()), int(len(g)), s)
                continue
            if col not in g:
                continue
            v = g.sort_values("trial")[col].to_numpy(dtype=float)
            tr = g.sort_values("trial")["trial"].to_numpy()
            if kind == "per_calibration":
                div = _divisor(calibration_s, name, clocks)
                if not div:
                    continue
                v = v / float(div)
                v = v[np.isfinite(v) & (v > 0)]  # failed runs have no wall time
                if not v.size:
                    continue
                e[name] = _median_entry(v, reg, lab, name, s)  # no trials: the wall time is not paired
                continue
            elif m.error:  # an undefined error counts as +inf (capped)
                v = np.minimum(v, CAP)
                if np.all(np.isnan(v)):
                    continue
            else:  # a share: the runs where it is defined
                v, tr = v[~np.isnan(v)], tr[~np.isnan(v)]
                if v.size == 0:
                    continue
            e[name] = _median_entry(v, reg, lab, name, s, trials=tr)
        out[f"{reg}|{lab}"] = e
    return out


def reference_from_pool(sweeps, entries, profile: str, source: str) -> dict:
    """A reference (the schema of :func:`make_reference`) pooling history rows: ``sweeps`` the pooled
    sweeps' rows (oldest first), ``entries`` their entry rows (:mod:`validation.history`'s tables). Per
    (regime, label) and metric the per-seed values of every pooled sweep are concatenated and the
    interval drawn from them as for one sweep; divergence counts are summed."""
    s = dict(DEFAULT_SETTINGS)
    out = []
    # the CPU times of rows added before the CPU clock was recorded were divided by the wall clock: pooled
    # with the newer rows they would mix two units, so they are left out while any newer row exists (and,
    # when every pooled row is old, kept under the wall clock: the gated sweep is divided the same way)
    clocks = dict(CLOCKS)
    has_cpu = sweeps["calibration_cpu_s"].notna() if "calibration_cpu_s" in sweeps else np.zeros(len(sweeps), bool)
    new_rule = set(sweeps.loc[has_cpu, "sweep_id"])
    cpu_keys = [k for k in _TIMED if CLOCKS[k] == "cpu"]
    if new_rule:
        old = entries["metric"].isin(cpu_keys) & ~entries["sweep_id"].isin(new_rule)
        if old.any():
            source += (f"; {', '.join(cpu_keys)} from the {len(new_rule)} of {len(sweeps)} sweeps with a CPU-clock "
                       "calibration")
        entries = entries[~old]
    else:
        clocks.update({k: "wall" for k in cpu_keys})
    for (reg, lab), g in entries.groupby(["regime", "label"], sort=True):
        e = {"regime": reg, "label": lab, "estimator": str(g["estimator"].iloc[0]),
             "config_hash": str(g.sort_values("sweep_id")["config_hash"].iloc[-1]),
             "config_hashes": sorted({str(h) for h in g["config_hash"]}), "n_sweeps": int(g["sweep_id"].nunique())}
        for name, m in GATED.items():
            rows = g[g["metric"] == name]
            if rows.empty:
                continue
            if m.gate.kind == "rate":
                e[name] = _rate_entry(int(rows["k"].sum()), int(rows["n"].sum()), s)
                continue
            parts = [np.asarray(x, dtype=float) for x in rows["vals"] if isinstance(x, list | tuple | np.ndarray)]
            if not parts:  # stored without its values (a plain median): not comparable
                continue
            v = np.concatenate(parts)
            v = v[~np.isnan(v)]
            if v.size == 0:
                continue
            e[name] = _median_entry(v, reg, lab, name, s)
        out.append(e)
    cal = sweeps["calibration_s"].dropna()
    return {"schema": REFERENCE_SCHEMA, "version": REFERENCE_VERSION, "sweep": profile,
            "sweep_hash": str(sweeps["sweep_hash"].iloc[-1]), "sweep_hashes": sorted(set(sweeps["sweep_hash"])),
            "code_version": str(sweeps["code_version"].iloc[-1]),
            "created": str(sweeps["created"].iloc[-1]), "settings": s, "entries": out,
            "calibration_s": float(np.median(cal)) if len(cal) else None, "calibration_clocks": clocks,
            "source": source}


def make_reference(data, settings: dict | None = None, calibration_s=None) -> dict:
    """The reference document of a sweep (``data``: :func:`validation.rundir.results.load_sweep_dir`'s) with the
    sweep's calibration times ``calibration_s`` ({"wall": s, "cpu": s}, or one number for both; None:
    none, times not gated)."""
    s = {**DEFAULT_SETTINGS, **(settings or {})}
    s["abs_tol"] = {**DEFAULT_SETTINGS["abs_tol"], **((settings or {}).get("abs_tol") or {})}  # a new metric's too
    cal = calibration_s
    clocks = sweep_clocks(cal)
    doc = {"schema": REFERENCE_SCHEMA, "version": REFERENCE_VERSION, "sweep": data.name,
           "sweep_hash": data.manifest.get("sweep_hash"), "code_version": data.manifest.get("code_version"),
           "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "settings": s,
           "entries": list(distributions(data.runs, s, cal, clocks).values())}
    if isinstance(cal, dict):
        if cal.get("wall"):
            doc["calibration_s"], doc["calibration_clocks"] = cal["wall"], clocks
        if cal.get("cpu"):
            doc["calibration_cpu_s"] = cal["cpu"]
    elif cal is not None:
        doc["calibration_s"] = cal
    return doc


def load_reference(path) -> dict:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError("reference file not found (make one with --update)", path=path) from None
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"not valid JSON ({e})", path=path) from None
    if not isinstance(doc, dict) or doc.get("schema") != REFERENCE_SCHEMA:
        raise ConfigError(f"not a gate reference (schema must be {REFERENCE_SCHEMA!r})", path=path, field="schema")
    if doc.get("version") != REFERENCE_VERSION:
        raise ConfigError(f"unsupported version {doc.get('version')!r}", path=path, field="version")
    rec = doc.get("calibration_clocks")
    ok = isinstance(rec, dict) and all(k in _TIMED and c in ("wall", "cpu") for k, c in rec.items())
    if rec is not None and not ok:
        raise ConfigError(f"must map timed metrics ({', '.join(_TIMED)}) to \"wall\" or \"cpu\", got {rec!r}",
                          path=path, field="calibration_clocks")
    if not isinstance(doc.get("entries"), list):
        raise ConfigError("must be a list", path=path, field="entries")
    if not doc["entries"]:
        raise ConfigError("the reference has no entries: a gate against it would compare nothing (rewrite it "
                          "with --update from a sweep with results)", path=path, field="entries")
    for i, e in enumerate(doc["entries"]):
        if not isinstance(e, dict) or not isinstance(e.get("regime"), str) or not isinstance(e.get("label"), str):
            raise ConfigError("each entry needs string regime and label", path=path, field=f"entries[{i}]")
        _check_entry(e, path, f"entries[{i}]")
    return doc


def _number(x) -> bool:
    """A JSON number of the reference (a float, or the strings "inf"/"-inf"; never null)."""
    if isinstance(x, str):
        return x in ("inf", "-inf")
    return isinstance(x, int | float) and not isinstance(x, bool) and not np.isnan(x)


def _check_entry(e: dict, path, where: str) -> None:
    """Every gated metric of an entry must be comparable: a median and a two-number interval (a null
    bound would make every comparison false, so a regression could never be seen); the divergence
    counts 0 <= k <= n, n >= 1."""
    for name in METRICS:
        if name not in e:
            continue
        d = e[name]
        ci = d.get("ci") if isinstance(d, dict) else None
        if not (isinstance(ci, list) and len(ci) == 2 and all(_number(x) for x in ci) and _number(d.get("median"))):
            raise ConfigError("needs a numeric median and ci [lo, hi] (no nulls)", path=path, field=f"{where}.{name}")
    d = e.get("divergence")
    if d is not None:
        k, n = (d.get("k"), d.get("n")) if isinstance(d, dict) else (None, None)
        if not all(isinstance(x, int) and not isinstance(x, bool) for x in (k, n)) or not 0 <= k <= n or n < 1:
            raise ConfigError("needs integer counts 0 <= k <= n, n >= 1", path=path, field=f"{where}.divergence")
    if (bad := check_trials(e)) is not None:
        raise ConfigError(bad, path=path, field=where)
    if not any(name in e for name in METRICS) and d is None:
        raise ConfigError("holds no gated metric", path=path, field=where)


@dataclass
class Row:
    regime: str
    label: str
    metric: str
    status: str
    reference: str = ""
    new: str = ""
    change: str = ""
    detail: str = ""


@dataclass
class GateResult:
    rows: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def regressions(self) -> list:
        return [r for r in self.rows if r.status == REGRESSED]

    #: why the gate compared too little to pass (set by :func:`compare`): no entries compared, or
    #: reference entries missing from the sweep
    vacuous: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.regressions and not self.vacuous

    def moved(self) -> list:
        return [r for r in self.rows if r.status not in (UNCHANGED, BIT_IDENTICAL)]


def _ci_text(d) -> str:
    return f"{fmt(d['median'])} [{fmt(d['ci'][0])}, {fmt(d['ci'][1])}]"


def _rel_change(new, ref) -> str:
    new, ref = from_json_number(new), from_json_number(ref)
    if not (np.isfinite(new) and np.isfinite(ref)):
        return "n/a"
    if ref == 0:
        return f"{new - ref:+.3g} (abs)"
    return f"{100 * (new - ref) / abs(ref):+.0f}%"


def compare(reference: dict, current: dict, settings: dict | None = None, allow_new: bool = False) -> GateResult:
    """Compare the sweep's entries ``current`` (:func:`distributions`) with ``reference``. A gated metric
    the sweep has and a compared reference entry lacks fails the gate (named) unless ``allow_new``: a
    reference that does not hold what is gated would pass it unseen."""
    s = {**DEFAULT_SETTINGS, **(reference.get("settings") or {}), **(settings or {})}
    rel = float(s["rel_tol"])
    abs_tol = {**DEFAULT_SETTINGS["abs_tol"], **(s.get("abs_tol") or {})}
    alpha = float(s["alpha"])
    ref = {f"{e['regime']}|{e['label']}": e for e in reference["entries"]}
    res = GateResult()
    missing_ref: dict = {}  # gated metric -> entries of the sweep that have it and the reference lacks
    p_alpha = float(s.get("paired_alpha", DEFAULT_PAIRED_ALPHA))
    ptol = {k: math.log1p(rel) if k in ("ate", "map_rmse") else float(abs_tol.get(k, 0.0)) for k in METRICS}
    paired = {(p.key, p.metric): p for p in paired_rows(ref, current, {k: m.worse for k, m in METRICS.items()},
                                                        p_alpha, tol=ptol)}
    for key in sorted(set(ref) | set(current)):
        if key not in current:
            e = ref[key]
            res.rows.append(Row(e["regime"], e["label"], "all", MISSING, detail="in the reference, not in this sweep"))
            continue
        if key not in ref:
            e = current[key]
            res.rows.append(Row(e["regime"], e["label"], "all", NEW, detail="not in the reference"))
            continue
        r, c = ref[key], current[key]
        if r.get("config_hash") and c.get("config_hash") and r["config_hash"] != c["config_hash"]:
            res.notes.append(f"{key}: configuration hash differs from the reference's")
        for name, m in METRICS.items():
            worse = m.worse
            if name not in r or name not in c:
                if name in r or name in c:
                    res.rows.append(Row(r["regime"], r["label"], name, MISSING if name in r else NEW,
                                        detail="metric undefined on one side"))
                continue
            if (key, name) in paired:  # shared trials: the paired test decides
                p = paired[(key, name)]
                res.rows.append(Row(r["regime"], r["label"], name, p.status, _ci_text(r[name]), _ci_text(c[name]),
                                    p.change(), p.detail(p_alpha)))
                continue
            rlo, rhi = from_json_number(r[name]["ci"][0]), from_json_number(r[name]["ci"][1])
            nlo, nhi = from_json_number(c[name]["ci"][0]), from_json_number(c[name]["ci"][1])
            tol = float(abs_tol.get(name, 0.0))
            if worse == "up":
                regressed = nlo > rhi * (1 + rel) + tol
                improved = nhi < rlo * (1 - rel) - tol
                crit = f"unpaired (no shared trials): regression if new lower bound > {fmt(rhi * (1 + rel) + tol)}"
            else:
                regressed = nhi < rlo * (1 - rel) - tol
                improved = nlo > rhi * (1 + rel) + tol
                crit = f"unpaired (no shared trials): regression if new upper bound < {fmt(rlo * (1 - rel) - tol)}"
            status = REGRESSED if regressed else IMPROVED if improved else UNCHANGED
            res.rows.append(Row(r["regime"], r["label"], name, status, _ci_text(r[name]), _ci_text(c[name]),
                                _rel_change(c[name]["median"], r[name]["median"]), crit))
        unref = [n for n in GATED if n in c and n not in r and n not in METRICS]
        for name in unref:
            res.rows.append(Row(r["regime"], r["label"], name, NEW, detail="not in the reference"))
        for name in [n for n in METRICS if n in c and n not in r] + unref:
            missing_ref.setdefault(name, []).append(key)
        for tname in _TIMED:
            if tname not in r or tname not in c:
                continue
            wt = float(s.get("wall_rel_tol", DEFAULT_SETTINGS["wall_rel_tol"]))
            rw, cw = r[tname], c[tname]
            rlo, rhi = from_json_number(rw["ci"][0]), from_json_number(rw["ci"][1])
            nlo, nhi = from_json_number(cw["ci"][0]), from_json_number(cw["ci"][1])
            status = REGRESSED if nlo > rhi * (1 + wt) else IMPROVED if nhi < rlo / (1 + wt) else UNCHANGED
            res.rows.append(Row(r["regime"], r["label"], tname, status, _ci_text(rw), _ci_text(cw),
                                _rel_change(cw["median"], rw["median"]),
                                f"x calibration; regression if new lower bound > {fmt(rhi * (1 + wt))}"))
        rd, cd = r.get(_RATE), c.get(_RATE)
        if rd and cd:
            p_up = fisher_greater(cd["k"], cd["n"], rd["k"], rd["n"])
            p_down = fisher_greater(rd["k"], rd["n"], cd["k"], cd["n"])
            rr, cr = rd["k"] / max(rd["n"], 1), cd["k"] / max(cd["n"], 1)
            status = REGRESSED if (cr > rr and p_up < alpha) else IMPROVED if (cr < rr and p_down < alpha) \
                else UNCHANGED
            res.rows.append(Row(r["regime"], r["label"], "divergence", status, f"{rd['k']}/{rd['n']}",
                                f"{cd['k']}/{cd['n']}", f"{100 * (cr - rr):+.0f} pts",
                                f"Fisher one-sided p = {min(p_up, p_down):.3g} (alpha {alpha:g})"))
    for p in paired.values():
        if p.pooled:
            res.rows.append(Row(p.regime, p.label, p.metric, p.status, "", "", p.change(), p.detail(p_alpha)))
    n_p = sum(not p.pooled for p in paired.values())
    n_u = sum(r.detail.startswith("unpaired") for r in res.rows)
    if n_p or n_u:
        res.notes.append(f"{n_p} rows paired on shared trials (per entry: every shared trial worse "
                         f"beyond the tolerance; per estimator: stratified Wilcoxon signed-rank, Holm at {p_alpha:g}), "
                         f"{n_u} unpaired (no shared trials: interval comparison)")
    if paired and all(p.identical for p in paired.values()) and not n_u:
        res.notes.append("bit-identical: every shared trial's gated values equal the reference's")
    compared = len(set(ref) & set(current))
    if compared == 0:
        res.vacuous.append("nothing compared: no entry of the reference is in this sweep"
                           + ("" if current else " (the sweep has no readable results)"))
    elif compared < len(ref):
        res.vacuous.append(f"only {compared} of the reference's {len(ref)} entries compared "
                           f"({len(ref) - compared} missing from this sweep)")
    if missing_ref:
        what = ", ".join(f"{n} ({len(k)} entr{'y' if len(k) == 1 else 'ies'})" for n, k in missing_ref.items())
        if allow_new:
            res.notes.append(f"gated metric(s) missing from the reference, not gated (--allow-new): {what}")
        else:
            res.vacuous.append(f"gated metric(s) missing from the reference: {what} (rewrite it with --update, or "
                               "pass --allow-new)")
    return res


def markdown(res: GateResult, rows=None, title: str = "") -> str:
    rows = res.rows if rows is None else rows
    out = [f"## {title}", ""] if title else []
    if not rows:
        out.append("_nothing moved_")
    else:
        out += ["| regime | label | metric | status | reference | new | change | test |",
                "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            status = f"**{r.status}**" if r.status == REGRESSED else r.status
            out.append(f"| {r.regime} | {r.label} | {r.metric} | {status} | {r.reference} | {r.new} | {r.change} | "
                       f"{r.detail} |")
    out += [f"- note: {n}" for n in res.notes]
    return "\n".join(out) + "\n"


def summary_line(res: GateResult) -> str:
    n_entries = len({(r.regime, r.label) for r in res.rows
                     if (r.status not in (MISSING, NEW) or r.metric != "all") and r.regime != "(all)"})
    reg = res.regressions
    who = sorted({f"{r.regime}/{r.label} ({r.metric})" for r in reg})
    counts = {s: sum(r.status == s for r in res.rows) for s in (IMPROVED, MISSING, NEW)}
    extra = ", ".join(f"{v} {k}" for k, v in counts.items() if v)
    if reg:
        head = f"gate: FAIL: {len(reg)} regression(s): {', '.join(who)}"
    elif res.vacuous:
        head = f"gate: FAIL: {'; '.join(res.vacuous)}"
    else:
        head = "gate: PASS" + (" (bit-identical)" if any(n.startswith("bit-identical") for n in res.notes) else "")
    return f"{head} ({n_entries} entries compared{', ' + extra if extra else ''})"


def preamble(data, ref: dict, what: str) -> list[str]:
    """Warnings printed before the table: a different profile or config hash than the reference's."""
    out = []
    name, h = data.name, data.manifest.get("sweep_hash")
    rname, rh = ref.get("sweep"), ref.get("sweep_hash")
    hashes = ref.get("sweep_hashes") or ([rh] if rh else [])
    if rname and rname != name:
        out.append(f"warning: this sweep is profile {name!r}, {what} is {rname!r}: comparing different sweeps")
    if h and hashes and h not in hashes:
        out.append(f"warning: this sweep's config hash {str(h)[:12]} differs from {what}'s "
                   f"({', '.join(str(x)[:12] for x in hashes)}): comparing different sweep configurations")
    return out


def calibration_note(ref: dict, cal, settings: dict) -> str | None:
    """A note on the calibrations: missing on one side, or the wall-clock workload moved by more than
    ``calibration_warn`` (``cal``: the sweep's {"wall": s, "cpu": s}, or its wall seconds)."""
    rc = ref.get("calibration_s")
    notes = []
    if isinstance(cal, dict):
        if cal.get("wall") and not cal.get("cpu") and reference_clocks(ref).get("cpu_time") == "cpu":
            notes.append("this sweep's calibration has no CPU time (calibration.json written before it was): "
                         "CPU time not gated")
        cal = cal.get("wall")
    if not rc or not cal:
        if rc and not cal:
            notes.append("this sweep has no calibration (calibration.json): wall and CPU time not gated")
        if cal and not rc:
            notes.append("the reference has no calibration: wall and CPU time not gated")
        return "; ".join(notes) or None
    ratio = cal / float(rc)
    warn = float(settings.get("calibration_warn", DEFAULT_SETTINGS["calibration_warn"]))
    if ratio > warn or ratio < 1 / warn:
        notes.append(f"the calibration workload took {cal:.3g} s here and {float(rc):.3g} s for the reference "
                     f"(x{ratio:.2f}): a different machine or load; wall and CPU times are compared divided by "
                     "the workload's wall and CPU times")
    return "; ".join(notes) or None
