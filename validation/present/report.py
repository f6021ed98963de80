"""The sweep report: ``fastslam-bench report DIR -o REPORT_DIR``.

Reads a sweep directory (``runs.parquet``, ``series.parquet``, the kept logs and estimates; the tables
are built from the result files first if they are missing) and writes into REPORT_DIR:

- ``index.html``: one static page that opens offline, the PNG figures beside it;
- ``summary.md``: the same tables in Markdown, with links to the figures;
- ``claims.json``: the claims with their verdicts, statistics, intervals, deciding criterion and conditions;
- ``map.json`` (when the grid holds FS1 and FS2 at a common M): the claim map's cells
  (:mod:`validation.judge.claim_map`), and its heat maps per course;
- the figures (``validation.figures``): trajectories and maps of the representative seed per regime,
  error against particle count, the motion-noise ladder, ANEES against time per regime, error
  distributions, divergence rates.

The report degrades gracefully: a figure or table whose data the sweep lacks is left out with a note,
a claim whose estimators or regimes are absent is "not tested" with the reason, and a figure that
fails to draw is reported (with the error) instead of stopping the report.
"""

from __future__ import annotations

import html
import json
import re
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from datasets import load_estimate, load_log
from datasets.errors import ConfigError
from datasets.files import is_environment_fault, write_text_atomic
from validation.encoding import fmt as _fmt
from validation.judge import claim_map
from validation.judge.claims import CLAIMS, conditions_text, evaluate
from validation.judge.claims.verdicts import FAILS, HOLDS, INCONCLUSIVE, NOT_TESTED, THRESHOLD_DEPENDENT
from validation.judge.consistency import consistency, epoch_shares
from validation.rundir.results import (
    ACCURACY,
    CAP,
    SweepData,
    label_order,
    load_sweep_dir,
    nees_matrix,
    prepare_runs,
    read_json,
    with_max_error,
)
from validation.sources import has_truth
from validation.stats import DEFAULT_SEED, binomial, bootstrap, report_streams

# ------------------------------------------------------------------------------------------ tables


def summary_table(runs: pd.DataFrame, rng: np.random.Generator) -> pd.DataFrame:
    """Per (regime, label): runs, failures, median ATE / map RMSE with bootstrap CIs, divergence rate
    (Wilson), median per-run share of epochs with NEES in the band, median wall time."""
    rows = []
    for (reg, lab), g in runs.groupby(["regime", "label"], sort=True):
        ate = bootstrap(np.minimum(g[ACCURACY].to_numpy(dtype=float), CAP), rng)
        mp = g["map_rmse_raw"].to_numpy(dtype=float) if "map_rmse_raw" in g else np.full(len(g), np.nan)
        mp_ci = bootstrap(np.minimum(mp, CAP), rng) if np.isfinite(mp).any() else None
        div = binomial(int(g["diverged"].sum()), len(g))
        band = g["nees_share_in_band"].to_numpy(dtype=float) if "nees_share_in_band" in g else np.array([np.nan])
        wall = g["wall_time_s"].to_numpy(dtype=float) if "wall_time_s" in g else np.array([np.nan])
        failed = int((g["status"].astype(str) != "ok").sum()) if "status" in g else 0
        all_failed = failed == len(g)
        rows.append({
            "regime": reg, "label": lab, "estimator": g["estimator"].iloc[0], "runs": len(g), "failed": failed,
            "ATE median [m]": "n/a (all runs failed)" if all_failed else ate.fmt(),
            "map RMSE median [m]": mp_ci.fmt() if (mp_ci and not all_failed) else "n/a",
            "diverged": f"{int(g['diverged'].sum())}/{len(g)} ({div.fmt(2)})",
            "NEES in band (median share)": _fmt(np.nanmedian(band), 2) if np.isfinite(band).any() else "n/a",
            "wall time median [s]": _fmt(np.nanmedian(wall)) if np.isfinite(wall).any() else "n/a",
        })
    return pd.DataFrame(rows)


def nees_table(series: pd.DataFrame) -> pd.DataFrame:
    """Per (regime, label): NEES beside the mean: the mean ANEES over epochs, the median over epochs of
    the per-epoch median NEES across runs, and the shares of (run, epoch) pose NEES below / inside /
    above the 95 % band of a single chi-square(3) NEES (shares and medians survive collapse epochs)."""
    if series is None or series.empty or "pose_nees" not in series:
        return pd.DataFrame()
    rows = []
    for (reg, lab), _ in series.groupby(["regime", "label"], sort=True, observed=True):
        _, _, m = nees_matrix(series, reg, lab)
        if m.size == 0:
            continue
        c = consistency(m, 3, 0.05)
        sh = epoch_shares(m, 3, 0.05)
        rows.append({"regime": reg, "label": lab, "runs": m.shape[0], "mean ANEES": _fmt(c.mean_anees),
                     "median NEES (median over epochs)": _fmt(float(np.nanmedian(sh.median))),
                     "below band": _fmt(sh.share_below, 2), "inside band": _fmt(sh.share_inside, 2),
                     "above band": _fmt(sh.share_above, 2)})
    return pd.DataFrame(rows)


def runtime_table(runs: pd.DataFrame) -> pd.DataFrame:
    if "wall_time_s" not in runs:
        return pd.DataFrame()
    g = runs.groupby("label")["wall_time_s"]
    t = pd.DataFrame({"runs": g.size(), "median [s]": g.median(), "mean [s]": g.mean(), "max [s]": g.max(),
                      "total [s]": g.sum()}).reset_index()
    for col, head in (("cpu_time_s", "median CPU [s]"), ("peak_rss_mb", "median peak memory [MB]")):
        if col in runs and runs[col].notna().any():
            t[head] = runs.groupby("label")[col].median().reindex(t["label"]).to_numpy()
    est = runs.groupby("label")["estimator"].first()
    t.insert(1, "estimator", t["label"].map(est))
    return t.sort_values(["estimator", "label"]).reset_index(drop=True)


MAP_NOTE = ("Per cell the median over logs of ln(ATE FS2 / ATE FS1) with the exact sign-test interval of "
            "the median of the paired log ratios (negative: FS2 has the smaller error on the typical log); "
            "'a better' = FS2, 'b better' = FS1, 'equivalent within x1.1', or 'undecided', by sign-test "
            "p-values (difference; equivalence within +-ln 1.1) with Benjamini-Hochberg at 5 % over the map "
            "(q-value per cell; the expected number of false cells is at most 0.05 x the decided ones). "
            "Excess error: median ln(ATE / ATE smoother) on the same logs. "
            "The cells are in map.json.")


def map_table(cells) -> pd.DataFrame:
    rows = [{"course": c.course, "regime": c.regime, "M": c.n_particles, "sensor scale": _fmt(c.sensor_scale),
             "motion scale": _fmt(c.motion_scale), "a / b": f"{c.a} / {c.b}",
             "median ln(ATE a / ATE b) (95% CI)": f"{_fmt(c.statistic)} [{_fmt(c.ci_low)}, {_fmt(c.ci_high)}]",
             "trials": c.n_trials, "verdict": c.verdict, "q-value": _fmt(c.q_value),
             "excess a": _fmt(c.excess_a), "excess b": _fmt(c.excess_b)}
            for c in cells]
    return pd.DataFrame(rows)


def per_seed_tables(runs: pd.DataFrame) -> dict:
    """regime -> a table with a row per seed index and a column per label: the raw ATE of that run,
    marked ``(div)`` when it diverged and ``failed`` when the task failed."""
    out = {}
    if runs.empty or "seed_index" not in runs:
        return out
    for reg, g in runs.groupby("regime", sort=True):
        def cell(r):
            if str(r.get("status", "ok")) != "ok":
                return "failed"
            return _fmt(r[ACCURACY]) + (" (div)" if bool(r["diverged"]) else "")

        g = g.assign(cell=g.apply(cell, axis=1))
        t = g.pivot_table(index="seed_index", columns="label", values="cell", aggfunc="first")
        out[str(reg)] = t.reset_index().rename(columns={"seed_index": "seed"})
    return out


def _md_table(df: pd.DataFrame) -> str:
    if df.empty:
        return "_(none)_\n"
    cols = list(df.columns)

    def cell(v):
        if isinstance(v, float):
            v = _fmt(v)
        return str(v).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def _html_table(df: pd.DataFrame, cls: str = "") -> str:
    if df.empty:
        return "<p><em>(none)</em></p>"
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = []
    for row in df.itertuples(index=False):
        cells = []
        for v in row:
            if isinstance(v, float):
                v = _fmt(v)
            s = str(v)
            klass = _VERDICT_CLASS.get(s)
            cells.append(f'<td class="{klass}">{html.escape(s)}</td>' if klass else f"<td>{html.escape(s)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'


def claims_table(claims) -> pd.DataFrame:
    rows = []
    for c in claims:
        ci = "" if c.verdict == NOT_TESTED else f"{_fmt(c.estimate)} [{_fmt(c.ci[0])}, {_fmt(c.ci[1])}]"
        rows.append({"claim": f"({c.id}) {c.claim}", "verdict": c.verdict,
                     "statistic (95% CI)": f"{c.statistic}: {ci}" if c.statistic else "",
                     "criterion / reason": c.reason if c.verdict == NOT_TESTED else c.criterion,
                     "decided by": c.decided_by,
                     "conditions": conditions_text(c.conditions)})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------------ verdict summary

VERDICT_ORDER = (HOLDS, FAILS, THRESHOLD_DEPENDENT, INCONCLUSIVE, NOT_TESTED)
_VERDICT_WORDS = "|".join(re.escape(v) for v in VERDICT_ORDER)
_NUM = r"-?\d+(?:\.\d*)?(?:e[-+]?\d+)?"


def criterion_threshold(criterion: str) -> tuple[float | None, str | None]:
    """(threshold, side) of a claim's criterion text: side "below" when the statistic's interval must lie below
    the threshold ("upper bound <= t"), "above" when above ("lower bound >= t", "(a) > 0"); (None, None) when the
    text names no threshold."""
    m = re.search(rf"(upper|lower)?\s*bounds?\s*(<=|>=|<|>)\s*(?:ln\([^)]*\)\s*=\s*)?({_NUM})", criterion) or \
        re.search(rf"(?:^|\s|\))(<=|>=|<|>)\s*(?:ln\([^)]*\)\s*=\s*)?({_NUM})", criterion)
    if not m:
        return None, None
    op, num = m.group(m.lastindex - 1), m.group(m.lastindex)
    return float(num), ("below" if op.startswith("<") else "above")


def claim_parts(c) -> str:
    """A split claim's parts and their verdicts from its details ("(a) ... -> holds"): "(a) holds; (b) 3 of 5
    hold, 2 inconclusive"; "" for a claim of one part."""
    parts: dict[str, list[str]] = {}
    for d in c.details:
        m = re.match(r"^\((\w)\)\s", str(d))
        v = re.search(rf"(?:->|:)\s*({_VERDICT_WORDS})\s*\)?\s*$", str(d))
        if m and v:
            parts.setdefault(m.group(1), []).append(v.group(1))
    if len(parts) < 2 and not any(len(v) > 1 for v in parts.values()):
        return ""
    out = []
    for key, vs in parts.items():
        if len(vs) == 1:
            out.append(f"({key}) {vs[0]}")
            continue
        counts = [(v, vs.count(v)) for v in VERDICT_ORDER if v in vs]
        out.append(f"({key}) " + ", ".join(f"{n} of {len(vs)} {'hold' if v == HOLDS else v}" if i == 0 else
                                           f"{n} {v}" for i, (v, n) in enumerate(counts)))
    return "; ".join(out)


def what_would_decide(c) -> str:
    """For an undecided claim, what would decide it: the estimators or regimes it needs, more seeds (with an
    estimate of how many, from the interval's width), or which threshold it depends on."""
    if c.verdict == NOT_TESTED:
        needs = CLAIMS[c.id].needs if c.id in CLAIMS else ""
        return f"needs {needs}" + (f" ({c.reason})" if c.reason else "") if needs else c.reason
    if c.verdict == THRESHOLD_DEPENDENT:
        crit = {k: v for k, v in (c.criteria or {}).items() if v}
        which = "; ".join(f"{k} criterion: {v}" for k, v in crit.items())
        return ("depends on the divergence threshold (see its details and the divergence-against-threshold "
                "figure): fix the threshold your application needs" + (f"; {which}" if which else ""))
    if c.verdict != INCONCLUSIVE:
        return ""
    seeds = (c.conditions or {}).get("seeds")
    cmd = f"`fastslam-bench sweep CONFIG -o DIR --until-decided --claims {c.id}`"
    parts = claim_parts(c)
    first = re.match(rf"^\((\w)\) ({_VERDICT_WORDS})", parts) if parts else None
    if first and first.group(2) == HOLDS:  # the headline statistic's part holds: the others are undecided
        rest = "; ".join(x for x in parts.split("; ")[1:] if not re.search(rf"\) \d+ of \d+ hold$|\) {HOLDS}$", x))
        return f"the undecided parts ({rest or 'see the details'}): more seeds ({cmd})"
    thr, side = criterion_threshold(c.criterion or "")
    est, lo, hi = c.estimate, c.ci[0], c.ci[1]
    if seeds and thr is not None and all(np.isfinite([est, lo, hi])) and est != thr:
        # the half-width on the side facing the threshold shrinks about as 1/sqrt(seeds)
        half = (hi - est) if est < thr else (est - lo)
        n = int(np.ceil(seeds * (half / abs(est - thr)) ** 2)) if half > 0 else seeds
        toward = "hold" if (est < thr) == (side == "below") else "not hold"
        if n > 50 * seeds:  # the estimate sits close to the criterion: seeds alone will not decide it soon
            return (f"the estimate lies close to the criterion: at this spread about {n} seeds (now {seeds}) would "
                    f"show it {toward}; {cmd} with a larger --max-seeds, or a sharper design")
        return (f"more seeds: about {max(n, seeds + 1)} (now {seeds}) would show it {toward} if the estimate "
                f"stays; {cmd}")
    return f"more seeds ({cmd})"


def verdict_counts(claims) -> str:
    n = {v: sum(c.verdict == v for c in claims) for v in VERDICT_ORDER}
    return f"{len(claims)} claims: " + ", ".join(f"{k} {v}" for v, k in n.items() if k)


def verdict_rows(claims) -> list[dict]:
    """One row per claim for the summary at the top: verdict, claim, statistic with interval, parts, and what
    would decide an undecided claim."""
    rows = []
    for c in claims:
        if c.verdict == NOT_TESTED or not np.isfinite(c.estimate):
            stat = ""
        else:
            stat = f"{c.statistic}: {_fmt(c.estimate)} [{_fmt(c.ci[0])}, {_fmt(c.ci[1])}]"
            thr, side = criterion_threshold(c.criterion or "")
            if thr is not None:
                stat += f" (holds if the interval lies {side} {_fmt(thr)})"
        rows.append({"id": c.id, "verdict": c.verdict, "claim": c.claim, "statistic": stat, "parts": claim_parts(c),
                     "decide": what_would_decide(c)})
    return rows


def forest_rows(claims) -> list[tuple]:
    out = []
    for c in claims:
        if c.verdict == NOT_TESTED:
            continue
        thr, side = criterion_threshold(c.criterion or "")
        short = c.claim if len(c.claim) <= 90 else c.claim[:87] + "..."
        out.append((c.id, short, c.verdict, float(c.estimate), float(c.ci[0]), float(c.ci[1]), thr, side,
                    c.statistic if len(c.statistic) <= 110 else c.statistic[:107] + "..."))
    return out


# ------------------------------------------------------------------------------------------ figures


def representative_items(data: SweepData, runs: pd.DataFrame, regime: str, max_panels: int = 12):
    """(label, estimator, log, estimate) of the representative seed (lowest seed index with kept
    estimates) of ``regime``; [] if no estimate was kept."""

    runs = runs[runs.regime == regime]
    est_dir = data.root / "estimates"
    if runs.empty or not est_dir.is_dir():
        return [], None
    log_ids = {t.get("trial_id"): t.get("log_id") for t in data.manifest.get("trials", []) if isinstance(t, dict)}
    for seed_index in sorted(set(runs.seed_index)):
        sel = runs[runs.seed_index == seed_index]
        trial_id = sel.trial_id.iloc[0]
        order = label_order(sel, regime)
        items = []
        log = None
        for lab in order:
            row = sel[sel.label == lab].iloc[0]
            task_id = row.get("task_id") or f"{trial_id}--{lab}"
            p = est_dir / f"{task_id}.npz"
            if not p.exists():
                continue
            if log is None:
                lp = data.root / "logs" / f"{log_ids.get(trial_id) or trial_id}.npz"
                if not lp.exists():
                    break
                log = load_log(lp)
            items.append((lab, row.estimator, log, load_estimate(p)))
            if len(items) >= max_panels:
                break
        if items:
            return items, int(seed_index)
    return [], None


def trial_items(data: SweepData, runs: pd.DataFrame, regime: str, seed_index: int, labels=None,
                budget_s: float = 20.0, max_panels: int = 12):
    """(label, estimator, log, estimate) of one trial: the kept estimate where there is one, else the
    run made again from the stored log with the task's own configuration and random stream (so it is
    the same estimate, bit for bit), within ``budget_s`` seconds of estimator time; [] without the log."""
    import json as _json

    from validation.runner import run_estimator
    from validation.sweep.plan import rng_from

    sel = runs[(runs.regime == regime) & (runs.seed_index == seed_index)]
    if "status" in sel:
        sel = sel[sel.status.astype(str) == "ok"]
    if sel.empty:
        return []
    log_ids = {t.get("trial_id"): t.get("log_id") for t in data.manifest.get("trials", []) if isinstance(t, dict)}
    trial_id = sel.trial_id.iloc[0]
    lp = data.root / "logs" / f"{log_ids.get(trial_id) or trial_id}.npz"
    if not lp.exists():
        return []
    log = load_log(lp)
    items, spent = [], 0.0
    for lab in label_order(sel, regime):
        if labels is not None and lab not in labels:
            continue
        row = sel[sel.label == lab].iloc[0]
        p = data.root / "estimates" / f"{row.get('task_id') or f'{trial_id}--{lab}'}.npz"
        if p.exists():
            est = load_estimate(p)
        else:
            if spent > budget_s:
                continue
            try:
                seed = _json.loads(row["estimator_seed"])
                t0 = time.perf_counter()
                est = run_estimator(row.estimator, _json.loads(row["params"]), log, rng_from(seed), seed=seed)
                spent += time.perf_counter() - t0
            except Exception:  # noqa: BLE001 - a run that cannot be made again is left out of the figure
                continue
        items.append((lab, row.estimator, log, est))
        if len(items) >= max_panels:
            break
    return items


def worst_and_diverged_seeds(runs: pd.DataFrame, regime: str, skip=()) -> tuple[int | None, int | None]:
    """The seed index whose median ATE over the configurations is the largest (the worst trial), and
    the lowest seed index with a diverged run (None when none diverged), leaving out ``skip``."""
    r = runs[(runs.regime == regime) & ~runs.seed_index.isin(list(skip))]
    if r.empty:
        return None, None
    per = r.groupby("seed_index")[ACCURACY].median()
    worst = int(per.idxmax()) if per.notna().any() else None
    div = sorted(set(r.loc[r.diverged.astype(bool), "seed_index"])) if "diverged" in r else []
    return worst, (int(div[0]) if div else None)


@dataclass
class Figure:
    title: str
    path: Path | None
    note: str = ""


def _draw(title, fn, notes, *args):
    try:
        paths = fn(*args)
    except OSError as e:
        if is_environment_fault(e):  # a full disk is no figure's fault: the report stops (and can be rerun)
            raise
        notes.append(Figure(title, None, f"could not be drawn: {type(e).__name__}: {e}"))
        traceback.print_exc()
        return []
    except Exception as e:  # noqa: BLE001 - one figure failing must not take the report down
        notes.append(Figure(title, None, f"could not be drawn: {type(e).__name__}: {e}"))
        traceback.print_exc()
        return []
    if not paths:
        notes.append(Figure(title, None, "not drawn: the sweep lacks the data it needs"))
    return [Figure(title, p) for p in paths]


# ------------------------------------------------------------------------------------------ report


CSS = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1400px; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em 0; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #eee; }
td.holds { background: #c8f0c8; } td.fails { background: #f4c0c0; }
td.inconclusive { background: #f5e6b0; } td.nottested { background: #ddd; }
td.thresholddep { background: #f0d8f5; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
.note { color: #666; font-style: italic; }
details { margin-bottom: 0.4em; }
h1 { font-size: 1.35em; margin: 0.2em 0; } h2 { font-size: 1.15em; margin: 0.8em 0 0.3em 0; }
.lede { color: #444; margin: 0.2em 0 0.6em 0; font-size: 0.9em; }
.counts span { display: inline-block; padding: 0.1em 0.5em; margin-right: 0.3em; border-radius: 0.3em; }
table.verdicts { font-size: 0.88em; width: 100%; margin-bottom: 0.6em; }
table.verdicts td { padding: 0.25em 0.5em; } table.verdicts td.v { white-space: nowrap; font-weight: bold; }
table.verdicts .decide { color: #5a4500; } table.verdicts .parts { color: #333; }
.glance { display: flex; gap: 1em; align-items: flex-start; flex-wrap: wrap; }
.glance figure { margin: 0; flex: 1 1 600px; } .glance img { max-width: 100%; }
.glance figcaption { font-size: 0.8em; color: #555; }
span.holds { background: #c8f0c8; } span.fails { background: #f4c0c0; } span.inconclusive { background: #f5e6b0; }
span.nottested { background: #ddd; } span.thresholddep { background: #f0d8f5; }
"""


def build_report(sweep_dir, out_dir, seed: int = DEFAULT_SEED) -> Path:
    """Write the report of ``sweep_dir`` into ``out_dir``; returns the path of index.html."""
    from validation.present import figures

    t0 = time.perf_counter()
    data = load_sweep_dir(sweep_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = prepare_runs(data.runs)
    series = data.series
    r_claims, r_tab, r_fig = report_streams(seed)
    looks = claim_map.until_decided_levels(data.root)  # judged at the level --until-decided used
    level = looks["look_level"] if looks else claim_map.DEFAULT_LEVEL
    claims = evaluate(runs, series, seed=r_claims, divergence_threshold=data.divergence_threshold,
                      relative_divergence=data.relative_divergence, level=level)
    summ = summary_table(runs, np.random.default_rng(r_tab))
    ntab = nees_table(series)
    rt = runtime_table(runs)
    per_seed = per_seed_tables(runs)
    if per_seed:
        write_text_atomic(out / "per_seed.csv", pd.concat([t.assign(regime=r) for r, t in per_seed.items()])
                          .to_csv(index=False))
    rng_fig = np.random.default_rng(r_fig)

    figs: list[Figure] = []
    notes: list[Figure] = []
    no_truth = "source" in runs and not runs["source"].map(has_truth).all()
    if no_truth:
        notes.append(Figure("Without ground truth", None,
                            "the data have no ground truth: every error is relative to the GTSAM smoother's "
                            "estimate on the same log, and NEES is not a consistency measure here (NIS, run "
                            "time and the relative errors are what the report shows); no ANEES figure"))
    for reg in sorted(set(runs.regime)):
        items, seed_index = representative_items(data, runs, reg)
        if items:
            title = f"Trajectories and maps, {reg}, seed index {seed_index}"
            figs += _draw(title, figures.trajectories, notes, out, reg, items, title)
        worst, diverged = worst_and_diverged_seeds(runs, reg, skip=() if seed_index is None else (seed_index,))
        for tag, s in (("worst", worst), ("diverged", diverged)):
            if s is None or (tag == "diverged" and s == worst):
                continue
            labels = None if tag == "worst" else set(runs.loc[(runs.regime == reg) & (runs.seed_index == s)
                                                             & runs.diverged.astype(bool), "label"])
            it = trial_items(data, runs, reg, s, labels)
            if it:
                title = f"Trajectories and maps, {reg}, {'the worst' if tag == 'worst' else 'a diverged'} seed ({s})"
                figs += _draw(title, figures.trajectories, notes, out, reg, it, title, tag)
    if not any(f.title.startswith("Trajectories") for f in figs):
        notes.append(Figure("Trajectories and maps", None, "not drawn: no estimate files kept in the sweep"))
    figs += _draw("Error against particle count", figures.versus_particles, notes, out, runs, rng_fig)
    figs += _draw("ATE and divergence against motion-noise scale (the ladder)", figures.ladder, notes, out, runs,
                  rng_fig)
    for f in ([] if no_truth else _draw("ANEES against time", figures.anees_vs_time, notes, out, runs, series)):
        f.title = f"ANEES against time, {f.path.stem.removeprefix('anees_')}"
        figs.append(f)
    figs += _draw("Position error against time, with the smoother's 3-sigma band", figures.position_error_vs_time,
                  notes, out, runs, series)
    figs += _draw("Distributions of ATE and map RMSE", figures.distributions, notes, out, runs)
    figs += _draw("Divergence rates", figures.divergence, notes, out, runs)
    if figures.association_regimes(runs):  # only sweeps with estimators that associate themselves
        figs += _draw("Association error and map OSPA per regime (unknown data association)", figures.association,
                      notes, out, runs, rng_fig)
    for f in _draw("Divergence rate against the threshold", figures.threshold_curves, notes, out,
                   with_max_error(runs, data.divergence_threshold), data.divergence_threshold,
                   data.relative_divergence):
        f.title = f"Divergence rate against the threshold, {f.path.stem.removeprefix('threshold_')}"
        figs.append(f)

    figs += _draw("The claims against their criteria", figures.claims_forest, notes, out, forest_rows(claims))
    course_name = _course_text(data.config.get("course", "")) if data.config.get("course") else ""
    cells = claim_map.cells(runs, seed=r_claims, default_course=course_name, level=level)
    mtab = map_table(cells)
    if cells:
        figs += _draw("Claim map", figures.claim_map, notes, out, cells)
        mdoc = claim_map.map_document(cells, level, looks)
        notes.append(Figure("Claim map: false cells", None, claim_map.map_line(mdoc)))
        write_text_atomic(out / "map.json", json.dumps(mdoc, indent=1) + "\n")
    elif (out / "map.json").exists():
        (out / "map.json").unlink()
    ctab = claims_table(claims)
    write_text_atomic(out / "claims.json", json.dumps([c.as_dict() for c in claims], indent=1) + "\n")
    info = _info(data, runs, time.perf_counter() - t0)
    write_text_atomic(out / "summary.md", _markdown(data, info, claims, ctab, summ, rt, figs, notes, out, ntab, mtab))
    index = out / "index.html"
    write_text_atomic(index, _html(data, info, claims, ctab, summ, rt, figs, notes, out, ntab, mtab))
    return index


def _failed_banner(info: dict) -> str | None:
    n = info.get("failed runs", 0)
    return f"{n} of {info['runs']} runs FAILED (counted as diverged; see runs.parquet, column error)" if n else None


def _provenance(data: SweepData) -> dict:
    """Host (where the calibration ran), library versions and the gate's result, when the sweep has them."""
    from validation.rundir.calibration import calibration_seconds, read_calibration

    out = {}
    cal = read_calibration(data.root)
    hosts = sorted({j.get("host") for r in (cal or {}).get("runs", []) for j in r.get("jobs", [])} - {None})
    if hosts:
        out["host"] = ", ".join(hosts)
        out["calibration [s]"] = _fmt(calibration_seconds(cal))
    libs = data.manifest.get("library_versions")
    if isinstance(libs, dict) and libs:
        out["library versions"] = ", ".join(f"{k} {v}" for k, v in sorted(libs.items()))
    try:
        gate = read_json(data.root / "gate.json")
    except ConfigError:
        gate = {}
    if isinstance(gate, dict) and gate.get("summary"):
        out["gate"] = str(gate["summary"])
    return out


def _info(data: SweepData, runs, elapsed) -> dict:
    m = data.manifest
    return {
        "sweep": data.name, "directory": str(data.root), "course": data.config.get("course", {}),
        # the courses the runs are on (a courses axis, a regime's own course), when more than one
        **({"courses": sorted({str(c) for c in runs["course"].dropna()})}
           if "course" in runs and runs["course"].nunique() > 1 else {}),
        "loops": data.config.get("loops"), "seeds": data.config.get("seeds"),
        "regimes": ", ".join(sorted(set(runs.regime))), "estimator configs": runs.label.nunique(),
        "runs": len(runs), "failed runs": int((runs.status.astype(str) != "ok").sum()) if "status" in runs else 0,
        "divergence threshold [m]": data.divergence_threshold,
        "relative divergence k (x the smoother's maximum error)": data.relative_divergence,
        "code version": m.get("code_version", "unknown"),
        "package version": m.get("package_version", "unknown"), "created": m.get("created", "unknown"),
        "report made": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        **_provenance(data),
    }


def _course_text(c) -> str:
    if isinstance(c, dict):
        return str(c.get("name") or c.get("spec") or c.get("path") or c)
    return str(c)


def _markdown(data, info, claims, ctab, summ, rt, figs, notes, out, ntab=None, mtab=None) -> str:
    lines = [f"# fastslam-bench report: {info['sweep']}", ""]
    if _failed_banner(info):
        lines += [f"**{_failed_banner(info)}**", ""]
    lines += [_lede(info), "", "## Verdicts", "", verdict_counts(claims), ""]
    for r in verdict_rows(claims):
        line = f"- **{r['verdict']}** ({r['id']}) {r['claim']}" + (f": {r['statistic']}" if r["statistic"] else "")
        if r["parts"]:
            line += f"; parts: {r['parts']}"
        if r["decide"]:
            line += f"; what would decide it: {r['decide']}"
        lines.append(line)
    lines += ["", "## Claims in detail", "", _md_table(ctab)]
    for c in claims:
        if c.details:
            lines.append(f"({c.id}) {c.verdict}:")
            lines += [f"  - {d}" for d in c.details]
    if mtab is not None and not mtab.empty:
        lines += ["", "## Claim map: FS2 against FS1 per course, noise scales and M", "", MAP_NOTE, "",
                  _md_table(mtab)]
    lines += ["", "## Results per regime and estimator", "", _md_table(summ),
              "## Pose NEES: mean, median and shares against the band", "",
              _md_table(ntab if ntab is not None else pd.DataFrame()), "## Run time per estimator", "",
              _md_table(rt), "## Per seed", "", "Raw ATE of every run by seed and configuration: "
              "[per_seed.csv](per_seed.csv)", "", "## Figures", ""]
    for f in figs:
        lines.append(f"- [{f.title}]({f.path.relative_to(out).as_posix()})")
    for n in notes:
        lines.append(f"- {n.title}: {n.note}")
    lines += ["", "## Sweep metadata", ""]
    for k, v in info.items():
        lines.append(f"- {k}: {_course_text(v) if k == 'course' else ', '.join(v) if k == 'courses' else v}")
    return "\n".join(lines) + "\n"


_VERDICT_CLASS = {HOLDS: "holds", FAILS: "fails", INCONCLUSIVE: "inconclusive", NOT_TESTED: "nottested",
                  THRESHOLD_DEPENDENT: "thresholddep"}
AT_A_GLANCE = ("The claims against their criteria", "Claim map")


def _lede(info: dict) -> str:
    courses = info.get("courses") or [_course_text(info.get("course", ""))]
    where = f"course {courses[0]}" if len(courses) == 1 else f"courses {', '.join(courses)}"
    return (f"{info['runs']} runs of {info['estimator configs']} estimator configurations on {where}, "
            f"regimes {info['regimes']}, {info['seeds']} seeds; divergence threshold "
            f"{info['divergence threshold [m]']:g} m; "
            f"code {info['code version']}, created {info['created']}. Sweep metadata at the bottom.")


def _verdict_summary_html(claims) -> str:
    e = html.escape
    n = {v: sum(c.verdict == v for c in claims) for v in VERDICT_ORDER}
    counts = "".join(f"<span class='{_VERDICT_CLASS[v]}'>{k} {e(v)}</span>" for v, k in n.items() if k)
    rows = []
    for r in verdict_rows(claims):
        extra = []
        if r["parts"]:
            extra.append(f"<div class='parts'>parts: {e(r['parts'])}</div>")
        if r["decide"]:
            extra.append(f"<div class='decide'>what would decide it: {e(r['decide'])}</div>")
        rows.append(f"<tr><td class='v {_VERDICT_CLASS.get(r['verdict'], '')}'>{e(r['verdict'])}</td>"
                    f"<td>({e(r['id'])}) {e(r['claim'])}</td><td>{e(r['statistic'])}{''.join(extra)}</td></tr>")
    return (f"<h2>Verdicts</h2><p class='counts'>{len(claims)} claims: {counts}</p>"
            "<table class='verdicts'><thead><tr><th>verdict</th><th>claim</th><th>statistic (95% interval); "
            "parts; what would decide it</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def _html(data, info, claims, ctab, summ, rt, figs, notes, out, ntab=None, mtab=None) -> str:
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>fastslam-bench report: {e(info['sweep'])}"
             f"</title><style>{CSS}</style></head><body>",
             f"<h1>fastslam-bench report: {e(info['sweep'])}</h1>"]
    if _failed_banner(info):
        parts.append(f"<p class='fails'><strong>{e(_failed_banner(info))}</strong></p>")
    parts.append(f"<p class='lede'>{e(_lede(info))}</p>")
    parts.append(_verdict_summary_html(claims))
    glance = [f for f in figs if f.title.startswith(AT_A_GLANCE)]
    if glance:
        rels = [e(f.path.relative_to(out).as_posix()) for f in glance]
        parts.append("<div class='glance'>" + "".join(
            f"<figure><a href='{rel}'><img src='{rel}' alt='{e(f.title)}'></a><figcaption>{e(f.title)}"
            "</figcaption></figure>" for f, rel in zip(glance, rels, strict=True)) + "</div>")
    parts.append("<h2>Claims in detail</h2>")
    parts.append("<p>Each verdict is computed from this sweep's data with a seeded bootstrap interval (95%): "
                 "<em>holds</em> when the interval lies on the claimed side of the criterion, <em>does not "
                 "hold</em> when it lies on the other side, <em>inconclusive</em> when it straddles, <em>not "
                 "tested</em> when the sweep lacks the estimators or regimes the claim needs. Comparisons of two "
                 "estimators are paired by log: the median over logs of ln(ATE a / ATE b) with the exact "
                 "sign-test interval of the median (distribution-free), and for divergence the logs on which "
                 "only one of the two diverged (exact binomial test). "
                 "A divergence verdict must hold over [0.5x, 2x] of its threshold, "
                 "else it is <em>threshold-dependent</em> (with the range where it holds); claims 2 and 3 are "
                 "judged against the absolute threshold and relative to the smoother on the same log (excess "
                 "error ATE / ATE smoother, relative divergence k), and <em>decided by</em> says which "
                 "criterion decided. Each verdict states its conditions.</p>")
    parts.append(_html_table(ctab, "claims"))
    for c in claims:
        if c.details:
            parts.append(f"<details><summary>({e(c.id)}) details: {e(c.verdict)}</summary><ul>"
                         + "".join(f"<li>{e(d)}</li>" for d in c.details) + "</ul></details>")
    if mtab is not None and not mtab.empty:
        parts.append(f"<h2>Claim map: FS2 against FS1 per course, noise scales and M</h2><p>{e(MAP_NOTE)}</p>")
        parts.append(_html_table(mtab))
    parts.append("<h2>Results per regime and estimator</h2>")
    parts.append("<p>Medians with 95% bootstrap intervals across seeds; divergence rates with Wilson "
                 "intervals.</p>")
    parts.append(_html_table(summ))
    parts.append("<h2>Pose NEES: mean, median and shares against the band</h2><p>The mean (ANEES) of a "
                 "particle filter is dominated by a few collapse epochs (NEES 1e8 or inf); the median across "
                 "runs and the shares of NEES below / inside / above the 95% band of a single chi-square(3) "
                 "NEES are not.</p>")
    parts.append(_html_table(ntab if ntab is not None else pd.DataFrame()))
    parts.append("<h2>Run time per estimator</h2>" + _html_table(rt))
    per_seed = per_seed_tables(prepare_runs(data.runs))
    if per_seed:
        parts.append("<h2>Per seed</h2><p>Raw ATE [m] of every run, by seed index (rows) and estimator "
                     "configuration (columns); (div) = diverged. Also in per_seed.csv.</p>")
        for reg, t in per_seed.items():
            parts.append(f"<details><summary>{e(reg)}</summary>{_html_table(t)}</details>")
    parts.append("<h2>Figures</h2>")
    for f in figs:
        if f in glance:
            continue
        rel = f.path.relative_to(out).as_posix()
        parts.append(f"<h3>{e(f.title)}</h3><a href='{e(rel)}'><img src='{e(rel)}' alt='{e(f.title)}'></a>")
    for n in notes:
        parts.append(f"<p class='note'>{e(n.title)}: {e(n.note)}</p>")
    parts.append("<details id='metadata'><summary>Sweep metadata</summary><table>")
    for k, v in info.items():
        parts.append(f"<tr><th>{e(k)}</th><td>{e(_course_text(v) if k == 'course' else str(v))}</td></tr>")
    parts.append("</table></details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
