"""The sweep report: ``fastslam-bench report DIR -o REPORT_DIR``.

Reads a sweep directory (``runs.parquet``, ``series.parquet``, the kept logs and estimates; the tables
are built from the result files first if they are missing) and writes into REPORT_DIR:

- ``index.html``: one static page that opens offline, the PNG figures beside it;
- ``summary.md``: the same tables in Markdown, with links to the figures;
- ``claims.json``: the claims with their verdicts, statistics and intervals;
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
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from datasets import load_estimate, load_log
from datasets.files import write_text_atomic
from validation.encoding import fmt as _fmt
from validation.judge.claims import FAILS, HOLDS, INCONCLUSIVE, NOT_TESTED, evaluate
from validation.judge.stats import DEFAULT_SEED, binomial, bootstrap
from validation.results import ACCURACY, CAP, SweepData, label_order, load_sweep_dir, prepare_runs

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


def runtime_table(runs: pd.DataFrame) -> pd.DataFrame:
    if "wall_time_s" not in runs:
        return pd.DataFrame()
    g = runs.groupby("label")["wall_time_s"]
    t = pd.DataFrame({"runs": g.size(), "median [s]": g.median(), "mean [s]": g.mean(), "max [s]": g.max(),
                      "total [s]": g.sum()}).reset_index()
    est = runs.groupby("label")["estimator"].first()
    t.insert(1, "estimator", t["label"].map(est))
    return t.sort_values(["estimator", "label"]).reset_index(drop=True)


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
            klass = {HOLDS: "holds", FAILS: "fails", INCONCLUSIVE: "inconclusive", NOT_TESTED: "nottested"}.get(s)
            cells.append(f'<td class="{klass}">{html.escape(s)}</td>' if klass else f"<td>{html.escape(s)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'


def claims_table(claims) -> pd.DataFrame:
    rows = []
    for c in claims:
        ci = "" if c.verdict == NOT_TESTED else f"{_fmt(c.estimate)} [{_fmt(c.ci[0])}, {_fmt(c.ci[1])}]"
        rows.append({"claim": f"({c.id}) {c.claim}", "verdict": c.verdict,
                     "statistic (95% CI)": f"{c.statistic}: {ci}" if c.statistic else "",
                     "criterion / reason": c.reason if c.verdict == NOT_TESTED else c.criterion})
    return pd.DataFrame(rows)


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


@dataclass
class Figure:
    title: str
    path: Path | None
    note: str = ""


def _draw(title, fn, notes, *args):
    try:
        paths = fn(*args)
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
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
.note { color: #666; font-style: italic; }
details { margin-bottom: 0.4em; }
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
    ss = np.random.SeedSequence(seed)
    r_claims, r_tab, r_fig = (int(s.generate_state(1)[0]) for s in ss.spawn(3))
    claims = evaluate(runs, series, seed=r_claims, divergence_threshold=data.divergence_threshold)
    summ = summary_table(runs, np.random.default_rng(r_tab))
    rt = runtime_table(runs)
    rng_fig = np.random.default_rng(r_fig)

    figs: list[Figure] = []
    notes: list[Figure] = []
    no_truth = "source" in runs and bool((runs["source"] == "victoria").any())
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
    if not any(f.title.startswith("Trajectories") for f in figs):
        notes.append(Figure("Trajectories and maps", None, "not drawn: no estimate files kept in the sweep"))
    figs += _draw("Error against particle count", figures.versus_particles, notes, out, runs, rng_fig)
    figs += _draw("ATE and divergence against motion-noise scale (the ladder)", figures.ladder, notes, out, runs,
                  rng_fig)
    for f in ([] if no_truth else _draw("ANEES against time", figures.anees_vs_time, notes, out, runs, series)):
        f.title = f"ANEES against time, {f.path.stem.removeprefix('anees_')}"
        figs.append(f)
    figs += _draw("Distributions of ATE and map RMSE", figures.distributions, notes, out, runs)
    figs += _draw("Divergence rates", figures.divergence, notes, out, runs)

    ctab = claims_table(claims)
    write_text_atomic(out / "claims.json", json.dumps([c.as_dict() for c in claims], indent=1) + "\n")
    info = _info(data, runs, time.perf_counter() - t0)
    write_text_atomic(out / "summary.md", _markdown(data, info, claims, ctab, summ, rt, figs, notes, out))
    index = out / "index.html"
    write_text_atomic(index, _html(data, info, claims, ctab, summ, rt, figs, notes, out))
    return index


def _info(data: SweepData, runs, elapsed) -> dict:
    m = data.manifest
    return {
        "sweep": data.name, "directory": str(data.root), "course": data.config.get("course", {}),
        "loops": data.config.get("loops"), "seeds": data.config.get("seeds"),
        "regimes": ", ".join(sorted(set(runs.regime))), "estimator configs": runs.label.nunique(),
        "runs": len(runs), "failed runs": int((runs.status.astype(str) != "ok").sum()) if "status" in runs else 0,
        "divergence threshold [m]": data.divergence_threshold, "code version": m.get("code_version", "unknown"),
        "package version": m.get("package_version", "unknown"), "created": m.get("created", "unknown"),
        "report made": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }


def _course_text(c) -> str:
    if isinstance(c, dict):
        return str(c.get("name") or c.get("spec") or c.get("path") or c)
    return str(c)


def _markdown(data, info, claims, ctab, summ, rt, figs, notes, out) -> str:
    lines = [f"# fastslam-bench report: {info['sweep']}", ""]
    for k, v in info.items():
        lines.append(f"- {k}: {_course_text(v) if k == 'course' else v}")
    lines += ["", "## Claims", "", _md_table(ctab)]
    for c in claims:
        if c.details:
            lines.append(f"({c.id}) {c.verdict}:")
            lines += [f"  - {d}" for d in c.details]
    lines += ["", "## Results per regime and estimator", "", _md_table(summ), "## Run time per estimator", "",
              _md_table(rt), "## Figures", ""]
    for f in figs:
        lines.append(f"- [{f.title}]({f.path.relative_to(out).as_posix()})")
    for n in notes:
        lines.append(f"- {n.title}: {n.note}")
    return "\n".join(lines) + "\n"


def _html(data, info, claims, ctab, summ, rt, figs, notes, out) -> str:
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>fastslam-bench report: {e(info['sweep'])}"
             f"</title><style>{CSS}</style></head><body>",
             f"<h1>fastslam-bench report: {e(info['sweep'])}</h1><table>"]
    for k, v in info.items():
        parts.append(f"<tr><th>{e(k)}</th><td>{e(_course_text(v) if k == 'course' else str(v))}</td></tr>")
    parts.append("</table><h2>Claims</h2>")
    parts.append("<p>Each verdict is computed from this sweep's data with a seeded bootstrap interval (95%): "
                 "<em>holds</em> when the interval lies on the claimed side of the criterion, <em>does not "
                 "hold</em> when it lies on the other side, <em>inconclusive</em> when it straddles, <em>not "
                 "tested</em> when the sweep lacks the estimators or regimes the claim needs.</p>")
    parts.append(_html_table(ctab, "claims"))
    for c in claims:
        if c.details:
            parts.append(f"<details><summary>({e(c.id)}) details: {e(c.verdict)}</summary><ul>"
                         + "".join(f"<li>{e(d)}</li>" for d in c.details) + "</ul></details>")
    parts.append("<h2>Results per regime and estimator</h2>")
    parts.append("<p>Medians with 95% bootstrap intervals across seeds; divergence rates with Wilson "
                 "intervals.</p>")
    parts.append(_html_table(summ))
    parts.append("<h2>Run time per estimator</h2>" + _html_table(rt))
    parts.append("<h2>Figures</h2>")
    for f in figs:
        rel = f.path.relative_to(out).as_posix()
        parts.append(f"<h3>{e(f.title)}</h3><a href='{e(rel)}'><img src='{e(rel)}' alt='{e(f.title)}'></a>")
    for n in notes:
        parts.append(f"<p class='note'>{e(n.title)}: {e(n.note)}</p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
