"""The regression gate: compare a sweep with a committed reference of metric distributions.

``fastslam-bench gate DIR --reference FILE [--update]``

The reference holds, per (regime, label) of a sweep (label = one estimator configuration):

- ``ate`` and ``map_rmse``: the median over seeds of the raw ATE and raw map RMSE, with a 95 %
  percentile-bootstrap interval (seeded per entry, so an entry's interval does not depend on what else
  the sweep holds), and the per-seed values;
- ``divergence``: diverged runs k of n (a failed run counts as diverged), with a Wilson interval;
- ``nees_in_band``: the median over seeds of the per-run share of epochs whose pose NEES lies inside
  the 95 % chi-square(3) band, with its bootstrap interval;
- ``nees_above``: the same for the share of epochs *above* the band (over-confidence). Shares are
  robust to a particle filter's collapse epochs (NEES 1e8 or inf count as one epoch above, where they
  would dominate a mean). Added by issue 11 beside ``nees_in_band``, which keeps its meaning: a
  reference without it (validation/reference/ci.json, nightly.json) reports the entry as ``new``,
  never as a failure, until ``--update`` adopts it.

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

- wall time (when both sides have a calibration, :mod:`validation.sweep.calibration`): per entry the
  estimator wall time of each run divided by the sweep's calibration time (the median time of a fixed
  workload on the sweep's workers), median and bootstrap interval as above; a regression when
  ``new.lo > ref.hi * (1 + wall_rel_tol)`` (default 0.5: a 2x slower estimator fails, timing noise does
  not). A slower machine slows the calibration as much as the estimators, so it does not fail; the gate
  notes when the calibration itself moved by more than a factor ``calibration_warn`` (default 1.5).

The mirror-image conditions are reported as **improved** (the gate passes; ``--update`` adopts them).
Entries present in only one of the two are reported as ``missing`` / ``new``. A gate that compares
too little fails too (exit 1): no entry compared (e.g. a sweep with no readable results), or fewer
entries compared than the reference holds. A reference with no entries, or an entry whose interval has
a null bound, is refused as bad input (exit 2); ``--update`` refuses to write a reference from a
sweep with no results or only failed ones. The gate
prints a Markdown table of what moved and by how much, and writes ``gate.md`` (every entry) and
``gate.json`` into DIR. ``--update`` rewrites the reference from the sweep.

Before the table it prints, first, how many runs of the sweep failed (they count as diverged), and a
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
from datasets.files import write_text_atomic
from validation.encoding import fmt, from_json_number, json_number
from validation.results import CAP, load_sweep_dir, prepare_runs
from validation.schema import METRICS as SCHEMA

from .paired import BIT_IDENTICAL, DEFAULT_PAIRED_ALPHA, check_trials, paired_rows, trial_lists
from .stats import DEFAULT_SEED, binomial, bootstrap, fisher_greater

REFERENCE_SCHEMA = "fastslam-bench.gate-reference"
REFERENCE_VERSION = 1
DEFAULT_SETTINGS = {
    "level": 0.95,
    "n_boot": 2000,
    "rel_tol": 0.10,
    "abs_tol": {"ate": 0.02, "map_rmse": 0.02, "nees_in_band": 0.05, "nees_above": 0.05},
    "alpha": 0.01,
    "wall_rel_tol": 0.5,
    "calibration_warn": 1.5,
    "paired_alpha": DEFAULT_PAIRED_ALPHA,
}
#: gated metric (the reference file's key) -> (runs column, direction in which it gets worse: the schema's)
METRICS = {name: (col, SCHEMA[col].worse) for name, col in (
    ("ate", "ate_raw"), ("map_rmse", "map_rmse_raw"), ("nees_in_band", "nees_share_in_band"),
    ("nees_above", "nees_share_above"))}
REGRESSED, IMPROVED, UNCHANGED, MISSING, NEW = "REGRESSED", "improved", "unchanged", "missing", "new"


def _entry_rng(regime: str, label: str, what: str) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(f"{regime}\x00{label}\x00{what}".encode()), DEFAULT_SEED])


def distributions(runs, settings: dict | None = None, calibration_s: float | None = None) -> dict:
    """(regime|label) -> the entry's distributions (see the module docstring); with ``calibration_s``
    also the normalised wall time."""
    s = {**DEFAULT_SETTINGS, **(settings or {})}
    runs = prepare_runs(runs)  # (leaves wall_time_s as it is: NaN for a failed run)
    out = {}
    for (reg, lab), g in runs.groupby(["regime", "label"], sort=True):
        e = {"regime": reg, "label": lab, "estimator": str(g["estimator"].iloc[0]),
             "config_hash": str(g["config_hash"].iloc[0]) if "config_hash" in g else None, "n": int(len(g)),
             **trial_lists(g)}
        for name, (col, _) in METRICS.items():
            if col not in g:
                continue
            v = g.sort_values("trial")[col].to_numpy(dtype=float)
            tr = g.sort_values("trial")["trial"].to_numpy()
            if name in ("nees_in_band", "nees_above"):
                v, tr = v[~np.isnan(v)], tr[~np.isnan(v)]
                if v.size == 0:
                    continue
            else:
                v = np.minimum(v, CAP)
                if np.all(np.isnan(v)):
                    continue
            ci = bootstrap(v, _entry_rng(reg, lab, name), n_boot=int(s["n_boot"]), level=float(s["level"]))
            e[name] = {"median": json_number(ci.estimate), "ci": [json_number(ci.lo), json_number(ci.hi)],
                       "values": [json_number(x) for x in v], "trials": [int(t) for t in tr]}
        if calibration_s and "wall_time_s" in g:
            w = g.sort_values("trial")["wall_time_s"].to_numpy(dtype=float) / float(calibration_s)
            w = w[np.isfinite(w) & (w > 0)]  # failed runs have no wall time
            if w.size:
                ci = bootstrap(w, _entry_rng(reg, lab, "wall_time"), n_boot=int(s["n_boot"]), level=float(s["level"]))
                e["wall_time"] = {"median": json_number(ci.estimate), "ci": [json_number(ci.lo), json_number(ci.hi)],
                                  "values": [json_number(x) for x in w]}
        k = int(g["diverged"].sum())
        b = binomial(k, len(g), "wilson", float(s["level"]))
        e["divergence"] = {"k": k, "n": int(len(g)), "rate": json_number(b.estimate),
                           "ci": [json_number(b.lo), json_number(b.hi)]}
        out[f"{reg}|{lab}"] = e
    return out


def _calibration(data) -> float | None:
    from validation.sweep.calibration import calibration_seconds

    c = calibration_seconds(data.root)
    return c if np.isfinite(c) else None


def make_reference(data, settings: dict | None = None) -> dict:
    s = {**DEFAULT_SETTINGS, **(settings or {})}
    cal = _calibration(data)
    doc = {"schema": REFERENCE_SCHEMA, "version": REFERENCE_VERSION, "sweep": data.name,
           "sweep_hash": data.manifest.get("sweep_hash"), "code_version": data.manifest.get("code_version"),
           "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "settings": s,
           "entries": list(distributions(data.runs, s, cal).values())}
    if cal is not None:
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


def compare(reference: dict, current: dict, settings: dict | None = None) -> GateResult:
    s = {**DEFAULT_SETTINGS, **(reference.get("settings") or {}), **(settings or {})}
    rel = float(s["rel_tol"])
    abs_tol = {**DEFAULT_SETTINGS["abs_tol"], **(s.get("abs_tol") or {})}
    alpha = float(s["alpha"])
    ref = {f"{e['regime']}|{e['label']}": e for e in reference["entries"]}
    res = GateResult()
    p_alpha = float(s.get("paired_alpha", DEFAULT_PAIRED_ALPHA))
    ptol = {k: math.log1p(rel) if k in ("ate", "map_rmse") else float(abs_tol.get(k, 0.0)) for k in METRICS}
    paired = {(p.key, p.metric): p for p in paired_rows(ref, current, {k: w for k, (_, w) in METRICS.items()},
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
        for name, (_, worse) in METRICS.items():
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
        if "wall_time" in r and "wall_time" in c:
            wt = float(s.get("wall_rel_tol", DEFAULT_SETTINGS["wall_rel_tol"]))
            rlo, rhi = from_json_number(r["wall_time"]["ci"][0]), from_json_number(r["wall_time"]["ci"][1])
            nlo, nhi = from_json_number(c["wall_time"]["ci"][0]), from_json_number(c["wall_time"]["ci"][1])
            status = REGRESSED if nlo > rhi * (1 + wt) else IMPROVED if nhi < rlo / (1 + wt) else UNCHANGED
            rw, cw = r["wall_time"], c["wall_time"]
            res.rows.append(Row(r["regime"], r["label"], "wall_time", status, _ci_text(rw), _ci_text(cw),
                                _rel_change(cw["median"], rw["median"]),
                                f"x calibration; regression if new lower bound > {fmt(rhi * (1 + wt))}"))
        rd, cd = r.get("divergence"), c.get("divergence")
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


def calibration_note(ref: dict, cal: float | None, settings: dict) -> str | None:
    rc = ref.get("calibration_s")
    if not rc or not cal:
        if rc and not cal:
            return "this sweep has no calibration (calibration.json): wall time not gated"
        if cal and not rc:
            return "the reference has no calibration: wall time not gated"
        return None
    ratio = cal / float(rc)
    warn = float(settings.get("calibration_warn", DEFAULT_SETTINGS["calibration_warn"]))
    if ratio > warn or ratio < 1 / warn:
        return (f"the calibration workload took {cal:.3g} s here and {float(rc):.3g} s for the reference "
                f"(x{ratio:.2f}): a different machine or load; wall times are compared divided by it")
    return None


def _failed_runs(data) -> tuple[int, int]:
    runs = data.runs
    return (int((runs["status"] != "ok").sum()) if "status" in runs and len(runs) else 0), int(len(runs))


def run_gate(sweep_dir, reference_path=None, update: bool = False, stream=None, db=None, window: int = 5) -> int:
    """Compare with a reference file and/or the history (or with ``update``, rewrite the reference);
    returns the exit status (0 pass, 1 fail)."""
    import os
    import sys

    stream = stream or sys.stdout
    data = load_sweep_dir(sweep_dir)
    root = Path(sweep_dir)
    n_failed, n_runs = _failed_runs(data)
    if n_failed:  # first: a sweep with failed tasks is not what it claims to be
        print(f"gate: {n_failed} of {n_runs} runs of this sweep FAILED (counted as diverged; see runs.parquet, "
              f"column error)", file=stream)
    if update:
        if reference_path is None:
            raise ConfigError("--update needs --reference FILE", field="--update")
        old = None
        if Path(reference_path).exists():
            try:
                old = load_reference(reference_path)
            except ConfigError:
                old = None
        doc = make_reference(data, (old or {}).get("settings"))
        n_ok = int((data.runs["status"] == "ok").sum()) if len(data.runs) and "status" in data.runs else 0
        if not doc["entries"] or n_ok == 0:
            what = "no" if not len(data.runs) else "only failed"
            raise ConfigError(f"refusing to write a reference from a sweep with {what} results (a gate against it "
                              "would compare nothing)", path=root, field="--update")
        if old is not None:
            res = compare(old, {f"{e['regime']}|{e['label']}": e for e in doc["entries"]})
            print(markdown(res, res.moved(), "Changes adopted into the reference"), file=stream)
        write_text_atomic(reference_path, json.dumps(doc, indent=1) + "\n")
        print(f"gate: reference {reference_path} written from {root} ({len(doc['entries'])} entries)", file=stream)
        return 0
    refs = []
    if reference_path is not None:
        refs.append((str(reference_path), load_reference(reference_path)))
    if db is not None:
        from validation.history import reference_from_history, sweep_id

        ref = reference_from_history(db, data.name, window, exclude=sweep_id(data.manifest, data.runs))
        refs.append((ref["source"], ref))
    if not refs:
        raise ConfigError("give --reference FILE and/or --db FILE", field="--reference")
    cal = _calibration(data)
    results, sections, lines = [], [], []
    for what, ref in refs:
        for w in preamble(data, ref, f"the reference ({what})"):
            print(w, file=stream)
            lines.append(w)
        cur = distributions(data.runs, ref.get("settings"), cal if ref.get("calibration_s") else None)
        res = compare(ref, cur)
        note = calibration_note(ref, cal, {**DEFAULT_SETTINGS, **(ref.get("settings") or {})})
        if note:
            res.notes.insert(0, note)
        results.append((what, res))
    for what, res in results:
        moved = res.moved()
        line = summary_line(res) + (f" against {what}" if len(results) > 1 else "")
        text = markdown(res, moved, "What moved") if moved else "_nothing moved_\n" + "".join(
            f"- note: {n}\n" for n in res.notes)
        print(text, file=stream)
        print(line, file=stream)
        lines.append(line)
        sections.append((what, res, line))
    passed = all(res.passed for _, res in results)
    head = (f"**{n_failed} of {n_runs} runs failed** (counted as diverged)\n\n" if n_failed else "")
    full = f"# Regression gate: {data.name}\n\n{head}" + "".join(
        f"- {w}\n" for w in lines if w.startswith("warning")) + "\n"
    for what, res, line in sections:
        full += f"## Against {what}\n\n{line}\n\n" + markdown(res, res.moved(), "What moved") + "\n" \
            + markdown(res, res.rows, "Every entry") + "\n"
    write_text_atomic(root / "gate.md", full)
    write_text_atomic(root / "gate.json", json.dumps({
        "passed": passed, "summary": " | ".join(line for _, _, line in sections), "n_failed_runs": n_failed,
        "warnings": [w for w in lines if w.startswith("warning")],
        "comparisons": [{"reference": what, "passed": res.passed, "summary": line,
                         "rows": [r.__dict__ for r in res.rows], "notes": res.notes}
                        for what, res, line in sections],
        "reference": sections[0][0], "rows": [r.__dict__ for r in sections[0][1].rows],
        "notes": sections[0][1].notes}, indent=1) + "\n")
    summary_file = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary_file:
        step = f"# Regression gate: {data.name}\n\n{head}" + "".join(f"- {w}\n" for w in lines
                                                                    if w.startswith("warning")) + "\n"
        for what, res, line in sections:
            step += f"{line}\n\n" + markdown(res, res.moved(), f"What moved against {what}") + "\n"
        with open(summary_file, "a") as f:
            f.write(step)
    return 0 if passed else 1
