"""The trend report of a history database: how each metric moved from sweep to sweep.

``fastslam-bench history report --db FILE -o DIR [--profile NAME]`` writes, per profile and regime, one
PNG (150 dpi) with a panel per gated metric of the registry that has one
(:data:`validation.metrics.TREND_PANELS`: median raw ATE, map RMSE, shares of epochs in and above the
NEES band, divergence rate, wall time / calibration), a line per label with its 95 % interval as a band; the
x axis is the sequence of sweeps (oldest left, labelled with date and code version). Vertical lines
mark the sweeps where the code version changed (dotted grey) or the sweep's config hash changed
(dashed orange); a red cross under a sweep marks a failed gate. ``index.html`` holds every figure
inline (base64 PNG: one self-contained file, works offline) and the table of sweeps; ``trends.md`` the
same table in Markdown.

The page is interactive where plotly is installed (a dependency of the suite): each regime is a plotly
figure with hover (sweep, code version, config hash, median and interval of every point) and zoom/pan,
plotly.js inlined once in the page (no network: the file works offline and can be archived as one
artifact), the static PNG one click below it. Without plotly (``interactive=False``, or the import fails)
the page inlines the PNGs instead.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from datasets.files import write_bytes_atomic, write_text_atomic
from validation.encoding import fmt
from validation.metrics import TREND_PANELS

#: (history metric, title, log scale allowed): the registry's gated metrics that have a trend panel
PANELS = TREND_PANELS
DPI = 150


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def _gate(v):
    """The stored gate outcome: True, False or None (no gate result)."""
    import pandas as pd

    return None if v is None or pd.isna(v) else bool(v)


def _fig_png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _marks(sw) -> tuple[list[int], list[int], list[int]]:
    """Sweep positions where the code version changed, where the config hash changed, whose gate failed."""
    code = [i for i in range(1, len(sw)) if sw["code_version"].iloc[i] != sw["code_version"].iloc[i - 1]]
    cfg = [i for i in range(1, len(sw)) if sw["sweep_hash"].iloc[i] != sw["sweep_hash"].iloc[i - 1]]
    return code, cfg, [i for i, g in enumerate(sw["gate_passed"]) if _gate(g) is False]


def _line(rows, label, pos):
    """One label's points of one metric in sweep order: (x, median, lo, hi, finite-interval mask) or None."""
    r = rows[rows["label"] == label].assign(x=lambda d: d["sweep_id"].map(pos)).sort_values("x")
    if r.empty:
        return None
    lo, hi = r["lo"].to_numpy(dtype=float), r["hi"].to_numpy(dtype=float)
    return r["x"].to_numpy(), r["median"].to_numpy(dtype=float), lo, hi, np.isfinite(lo) & np.isfinite(hi)


def _panel_lines(ent, panels, labels, pos):
    """Per panel: (title, log scale allowed, its rows, [(label, _line(...)) for the labels it has])."""
    for metric, title, log in panels:
        rows = ent[ent["metric"] == metric]
        yield title, log, rows, [(lab, line) for lab in labels if (line := _line(rows, lab, pos)) is not None]


def trend_figure(sweeps, entries, profile: str, regime: str) -> Figure:
    """One regime of one profile: a panel per metric, a line per label (see the module docstring)."""
    sw = sweeps.reset_index(drop=True)
    pos = {sid: i for i, sid in enumerate(sw["sweep_id"])}
    ent = entries[(entries["regime"] == regime) & entries["sweep_id"].isin(pos)]
    panels = [p for p in PANELS if (ent["metric"] == p[0]).any()]
    fig = Figure(figsize=(10, 2.3 * max(len(panels), 1) + 0.8))
    axes = fig.subplots(max(len(panels), 1), 1, sharex=True, squeeze=False)[:, 0]
    labels = sorted(ent["label"].unique())
    colors = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    x_all = np.arange(len(sw))
    code_change, hash_change, failed_gate = _marks(sw)
    for ax, (title, log, rows, lines) in zip(axes, _panel_lines(ent, panels, labels, pos), strict=False):
        for lab, (x, y, lo, hi, ok) in lines:
            ax.plot(x, y, "o-", ms=3, lw=1.2, color=colors[lab], label=lab)
            if ok.any():
                ax.fill_between(x[ok], lo[ok], hi[ok], color=colors[lab], alpha=0.15, lw=0)
        for i in code_change:
            ax.axvline(i - 0.5, color="0.5", ls=":", lw=1)
        for i in hash_change:
            ax.axvline(i - 0.5, color="tab:orange", ls="--", lw=1)
        med = rows["median"].dropna()
        if log and len(med) and (med > 0).all() and med.max() / med.min() > 20:  # log only for a wide range
            ax.set_yscale("log")
        ax.set_ylabel(title, fontsize=8)
        ax.grid(alpha=0.3)
        if failed_gate:
            ax.plot(failed_gate, [0.02] * len(failed_gate), "x", color="red", ms=8, mew=2,
                    transform=ax.get_xaxis_transform(), clip_on=False, label="gate failed")
    if len(panels):
        handles, names = axes[0].get_legend_handles_labels()
        from matplotlib.lines import Line2D

        handles += [Line2D([], [], color="0.5", ls=":"), Line2D([], [], color="tab:orange", ls="--")]
        names += ["code version changed", "config hash changed"]
        axes[0].legend(handles, names, fontsize=7, ncol=4, loc="lower left", bbox_to_anchor=(0, 1.02),
                       frameon=False)
    ticks = [f"{str(c)[:16].replace('T', ' ')}\n{str(v)[:12]}"
             for c, v in zip(sw["created"], sw["code_version"], strict=True)]
    axes[-1].set_xticks(x_all, ticks, fontsize=7, rotation=0 if len(sw) <= 8 else 45)
    axes[-1].set_xlabel("sweep (created, code version)", fontsize=8)
    axes[-1].set_xlim(-0.5, max(len(sw) - 0.5, 0.5))
    fig.suptitle(f"{profile}: {regime}", fontsize=10, y=1.0 + 0.012 * (len(labels) // 4))
    return fig


def _sweep_labels(sw) -> list[str]:
    return [f"{str(c)[:16].replace('T', ' ')}<br>{str(v)[:12]}"
            for c, v in zip(sw["created"], sw["code_version"], strict=True)]


def trend_plotly(sweeps, entries, profile: str, regime: str):
    """The interactive twin of :func:`trend_figure`: the same panels, lines, bands and markers as a
    plotly figure (hover shows each point's sweep, code version, config hash, median and interval)."""
    from plotly.colors import qualitative
    from plotly.subplots import make_subplots

    sw = sweeps.reset_index(drop=True)
    pos = {sid: i for i, sid in enumerate(sw["sweep_id"])}
    ent = entries[(entries["regime"] == regime) & entries["sweep_id"].isin(pos)]
    panels = [p for p in PANELS if (ent["metric"] == p[0]).any()]
    n = max(len(panels), 1)
    fig = make_subplots(rows=n, cols=1, shared_xaxes=True, vertical_spacing=0.04,
                        subplot_titles=[p[1] for p in panels] or [""])
    labels = sorted(ent["label"].unique())
    palette = qualitative.D3
    colors = {lab: palette[i % len(palette)] for i, lab in enumerate(labels)}
    ticks = _sweep_labels(sw)
    code_change, hash_change, failed_gate = _marks(sw)
    for row, (title, log, rows, lines) in enumerate(_panel_lines(ent, panels, labels, pos), start=1):
        for lab, (x, y, lo, hi, ok) in lines:
            if ok.any():
                fig.add_scatter(x=np.r_[x[ok], x[ok][::-1]], y=np.r_[hi[ok], lo[ok][::-1]], fill="toself",
                                fillcolor=colors[lab], opacity=0.15, line={"width": 0}, hoverinfo="skip",
                                showlegend=False, legendgroup=lab, row=row, col=1)
            text = [f"{lab}<br>{ticks[int(i)]}<br>config {str(sw['sweep_hash'].iloc[int(i)])[:12]}<br>"
                    f"{title}: {fmt(m)} [{fmt(a)}, {fmt(b)}]" for i, m, a, b in zip(x, y, lo, hi, strict=True)]
            fig.add_scatter(x=x, y=y, mode="lines+markers", name=lab, legendgroup=lab, showlegend=row == 1,
                            line={"color": colors[lab], "width": 1.5}, marker={"size": 5},
                            text=text, hovertemplate="%{text}<extra></extra>", row=row, col=1)
        med = rows["median"].dropna()
        if log and len(med) and (med > 0).all() and med.max() / med.min() > 20:
            fig.update_yaxes(type="log", row=row, col=1)
        if failed_gate:
            y_mark = float(med.min()) if len(med) else 0.0  # at the panel's lowest median
            fig.add_scatter(x=failed_gate, y=[y_mark] * len(failed_gate), mode="markers", name="gate failed",
                            legendgroup="gate", showlegend=row == 1,
                            marker={"symbol": "x", "color": "red", "size": 10},
                            text=[f"gate failed<br>{ticks[i]}" for i in failed_gate],
                            hovertemplate="%{text}<extra></extra>", row=row, col=1)
    shapes = ([{"x": i - 0.5, "dash": "dot", "color": "grey"} for i in code_change]
              + [{"x": i - 0.5, "dash": "dash", "color": "orange"} for i in hash_change])
    for sh in shapes:
        fig.add_vline(x=sh["x"], line_dash=sh["dash"], line_color=sh["color"], line_width=1)
    fig.update_xaxes(tickmode="array", tickvals=list(range(len(sw))), ticktext=ticks, row=n, col=1)
    fig.update_xaxes(range=[-0.5, max(len(sw) - 0.5, 0.5)])
    fig.update_layout(title=f"{profile}: {regime} (dotted: code version changed; dashed: config hash changed)",
                      height=230 * n + 160, width=1050, template="plotly_white", hovermode="closest",
                      margin={"l": 60, "r": 20, "t": 80, "b": 60})
    return fig


def _plotly_available() -> bool:
    try:
        import plotly  # noqa: F401
    except ImportError:
        return False
    return True


def _sweep_table(sw) -> tuple[list[str], list[list[str]]]:
    head = ["created", "profile", "code version", "config hash", "host", "runs", "failed", "calibration [s]", "gate"]
    rows = []
    for _, r in sw.iterrows():
        gate = {None: "", True: "pass", False: "FAIL"}[_gate(r["gate_passed"])]
        rows.append([str(r["created"]), str(r["profile"]), str(r["code_version"]), str(r["sweep_hash"])[:12],
                     str(r["host"]), str(r["n_runs"]), str(r["n_failed"]), fmt(r["calibration_s"]), gate])
    return head, rows


def build_trends(db, out_dir, profile: str | None = None, interactive: bool | None = None) -> Path:
    """Write the trend report of ``db`` into ``out_dir``; returns the path of index.html. ``interactive``
    (default: whether plotly imports) chooses plotly figures with plotly.js inlined once, or inline PNGs."""
    from validation.history import load

    interactive = _plotly_available() if interactive is None else bool(interactive)
    js_done = False
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sweeps, entries = load(db, profile)
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>fastslam-bench trends</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}img{max-width:100%}"
             "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}</style>",
             "</head><body>", f"<h1>Trends: {html.escape(str(db))}</h1>",
             f"<p>{len(sweeps)} sweep(s). Bands: 95 % intervals. Dotted line: code version changed; dashed: "
             "config hash changed; red cross: gate failed. "
             + ("Interactive figures (hover for values, drag to zoom, double-click to reset; works offline), "
                "the PNG of each below it." if interactive else "Static images (plotly is not installed).")
             + "</p>"]
    md = [f"# Trends: {db}", "", f"{len(sweeps)} sweep(s).", ""]
    if sweeps.empty:
        parts.append("<p>The history is empty.</p>")
    for prof, sw in sweeps.groupby("profile", sort=True):
        sw = sw.sort_values(["created", "added"])
        parts.append(f"<h2>Profile {html.escape(str(prof))}</h2>")
        md += [f"## Profile {prof}", ""]
        head, rows = _sweep_table(sw)
        parts.append("<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>" + "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows) + "</table>")
        md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
        md.append("")
        ent = entries[entries["sweep_id"].isin(set(sw["sweep_id"]))]
        for regime in sorted(ent["regime"].unique()):
            fig = trend_figure(sw, ent, str(prof), str(regime))
            png = _fig_png(fig)
            name = f"trend_{_slug(str(prof))}_{_slug(str(regime))}.png"
            write_bytes_atomic(out / name, png)
            parts.append(f"<h3>{html.escape(str(regime))}</h3>")
            if interactive:
                pfig = trend_plotly(sw, ent, str(prof), str(regime))
                parts.append(pfig.to_html(full_html=False, include_plotlyjs=not js_done,
                                          config={"displaylogo": False}))
                js_done = True
                parts.append(f"<p><a href='{html.escape(name)}'>{html.escape(name)}</a> (static)</p>")
            else:
                parts.append(f"<img alt='{html.escape(name)}' "
                             f"src='data:image/png;base64,{base64.b64encode(png).decode()}'>")
            md.append(f"![{prof} {regime}]({name})")
        md.append("")
    parts.append("</body></html>")
    write_text_atomic(out / "trends.md", "\n".join(md) + "\n")
    index = out / "index.html"
    write_text_atomic(index, "\n".join(parts) + "\n")
    return index
