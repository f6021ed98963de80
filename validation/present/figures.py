"""The report's figures (matplotlib ``Figure`` objects saved as PNG, without pyplot: drawing a report
never changes the caller's matplotlib backend, e.g. a notebook's). Each function draws from the store's tables or
the kept estimate files and returns the paths it wrote ([] when the sweep lacks the data it needs).

Intervals are percentile bootstraps across seeds (``validation.stats``) from a seeded Generator.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from validation.judge.consistency import consistency, epoch_shares
from validation.rundir.results import (
    ACCURACY,
    CAP,
    DEFAULT_WEIGHTING,
    label_order,
    ladder_regimes,
    nees_matrix,
    pick_label,
    values,
)
from validation.stats import binomial, bootstrap, exceedance

DPI = 150  # figures users read
COLORS = {"fastslam1": "tab:red", "fastslam2": "tab:blue", "ekf": "tab:green", "smoother": "tab:purple",
          "isam2": "tab:brown"}


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text)).strip("_") or "x"


def _color(est: str, weighting=None) -> str:
    if est == "fastslam2" and weighting and weighting != DEFAULT_WEIGHTING:
        return "tab:cyan"
    return COLORS.get(est, "tab:gray")


#: line style per particle count (a colour per estimator, a style per M: FS1 at M = 1 and M = 100 differ)
M_STYLES = {1: ":", 10: "-.", 100: "-", 1000: "--", 10000: (0, (5, 1, 1, 1))}
M_HATCHES = {1: "..", 10: "xx", 100: "", 1000: "//", 10000: "\\\\"}


def particles_of(label: str) -> int | None:
    """The particle count in a configuration label (``fastslam2-M100-marginal`` -> 100), None without one."""
    m = re.search(r"(?:^|-)M(\d+)(?:-|$)", str(label))
    return int(m.group(1)) if m else None


def line_style(label: str):
    """The line style of a configuration: by its particle count, solid without one."""
    m = particles_of(label)
    return M_STYLES.get(m, "-") if m is not None else "-"


def _layout(fig, top: float = 0.92, bottom: float = 0.08, left: float = 0.07, hspace: float = 0.45,
            wspace: float = 0.3) -> None:
    """Fixed margins (tight_layout measures every tick label and dominated the report's run time)."""
    fig.subplots_adjust(top=top, bottom=bottom, left=left, right=0.98, hspace=hspace, wspace=wspace)


def _quiet_log(ax, axis: str = "y") -> None:
    """No labels on minor ticks of a log axis (they crowd the panel and are slow to lay out)."""
    getattr(ax, f"{axis}axis").set_minor_formatter(NullFormatter())


def _save(fig, path: Path) -> Path:
    """Write the figure atomically (a temporary file renamed into place: a reader never sees half a PNG)."""
    from datasets.files import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=DPI, format=path.suffix.lstrip(".") or "png")
    return path


def _grid(n: int, ncols: int = 4):
    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    return nrows, ncols


def ellipse_lines(means: np.ndarray, covs: np.ndarray, k: float = 2.0, n: int = 40) -> list[np.ndarray]:
    """k-sigma ellipses of 2-D Gaussians as closed polylines (non-PD or non-finite covariances skipped)."""
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    out = []
    for m, c in zip(means, covs, strict=True):
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
            continue
        w, v = np.linalg.eigh(0.5 * (c + c.T))
        if w.min() <= 0:
            continue
        out.append((m[:, None] + k * (v * np.sqrt(w)) @ circle).T)
    return out


# ------------------------------------------------------------------------------------ trajectories


def trajectories(out: Path, regime: str, items: list, title: str = "", tag: str = "") -> list[Path]:
    """One panel per estimator: true path and landmarks against the estimated path and the landmark
    estimates with 2-sigma ellipses. ``items``: list of (label, estimator, log, estimate)."""
    if not items:
        return []
    nrows, ncols = _grid(len(items))
    fig = Figure(figsize=(4.2 * ncols, 3.8 * nrows + 0.5))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, (label, est_name, log, est) in zip(axes.flat, items, strict=False):
        pm = np.asarray(est.pose_mean)
        # a log without ground truth (Victoria Park): the extent comes from the estimate itself
        tp = log.true_poses if log.has_truth else pm
        true_lm = log.landmarks if log.has_map_truth else np.asarray(est.landmark_mean).reshape(-1, 2)
        if log.has_truth:
            ax.plot(tp[:, 0], tp[:, 1], color="0.4", lw=1.0, label="true path")
        if log.has_map_truth:
            ax.plot(true_lm[:, 0], true_lm[:, 1], "k+", ms=6, label="true landmarks")
        ok = np.all(np.isfinite(pm[:, :2]), axis=1)
        ax.plot(pm[ok, 0], pm[ok, 1], color=_color(est_name), lw=1.0, label="estimate")
        lm = np.asarray(est.landmark_mean)
        if len(lm):
            ax.plot(lm[:, 0], lm[:, 1], ".", color="tab:orange", ms=4, label="landmark estimates")
            ax.add_collection(LineCollection(ellipse_lines(lm, np.asarray(est.landmark_cov)), colors="tab:orange",
                                             linewidths=0.8, label="2-sigma"))
        ax.set_title(label, fontsize=10)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=8)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        lo = np.nanmin(np.vstack([tp[:, :2], true_lm]), axis=0)
        hi = np.nanmax(np.vstack([tp[:, :2], true_lm]), axis=0)
        pad = 0.15 * (hi - lo).max()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    for ax in list(axes.flat)[len(items):]:
        ax.axis("off")
    handles, names = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", ncol=len(names), fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 1 - 0.42 / (3.8 * nrows + 0.5)))
    fig.suptitle(title or f"Trajectories and maps, regime {regime} (representative seed)", fontsize=11)
    _layout(fig, top=1 - 0.85 / (3.8 * nrows + 0.5), bottom=0.45 / (3.8 * nrows), left=0.06, hspace=0.35,
            wspace=0.3)
    return [_save(fig, out / f"trajectories_{slug(regime)}{'_' + slug(tag) if tag else ''}.png")]


# ------------------------------------------------------------------------------------ particle counts


def _particle_curves(runs, regime):
    """[(name, estimator, weighting, [(M, label)])] for FS1 and FS2 per weighting on ``regime``."""
    r = runs[(runs.regime == regime) & runs.estimator.isin(["fastslam1", "fastslam2"])]
    curves = []
    for est in ("fastslam1", "fastslam2"):
        sub = r[r.estimator == est]
        weightings = [None] if est == "fastslam1" else sorted(set(sub.weighting.dropna()) or {DEFAULT_WEIGHTING})
        for w in weightings:
            pts = []
            for m in sorted(set(sub.n_particles.dropna().astype(int))):
                lab = pick_label(runs, est, m, w, regime)
                if lab is not None:
                    pts.append((m, lab))
            if pts:
                name = "FS1" if est == "fastslam1" else f"FS2 ({w})"
                curves.append((name, est, w, pts))
    return curves


def versus_particles(out: Path, runs, rng) -> list[Path]:
    """Median ATE and final position error against the particle count, per regime, bootstrap CIs."""
    regimes = [reg for reg in sorted(set(runs.regime)) if _particle_curves(runs, reg)]
    regimes = [reg for reg in regimes if any(len(c[3]) >= 2 for c in _particle_curves(runs, reg))]
    if not regimes:
        return []
    metrics = [(ACCURACY, "ATE [m]"), ("final_position_error", "final position error [m]")]
    fig = Figure(figsize=(10, 3.2 * len(regimes)))
    axes = fig.subplots(len(regimes), 2, squeeze=False)
    for i, reg in enumerate(regimes):
        for j, (col, name) in enumerate(metrics):
            ax = axes[i, j]
            for cname, est, w, pts in _particle_curves(runs, reg):
                ms, med, lo, hi = [], [], [], []
                for m, lab in pts:
                    v = runs.loc[(runs.regime == reg) & (runs.label == lab), col].to_numpy(dtype=float)
                    ci = bootstrap(np.minimum(v, CAP), rng)
                    ms.append(m)
                    med.append(ci.estimate)
                    lo.append(ci.lo)
                    hi.append(ci.hi)
                med, lo, hi = map(np.asarray, (med, lo, hi))
                ax.errorbar(ms, med, yerr=[med - lo, hi - med], marker="o", capsize=3, color=_color(est, w),
                            label=cname)
            for est in ("ekf", "smoother"):
                lab = pick_label(runs, est, regime=reg)
                if lab:
                    v = runs.loc[(runs.regime == reg) & (runs.label == lab), col].to_numpy(dtype=float)
                    ax.axhline(np.median(np.minimum(v, CAP)), color=_color(est), ls="--", lw=1, label=f"{lab} (median)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            _quiet_log(ax)
            ax.set_xlabel("particles")
            ax.set_ylabel(name)
            ax.set_title(f"{reg}: {name.split(' [')[0]} vs particles (median, 95% CI)", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
    _layout(fig, top=1 - 0.35 / (3.2 * len(regimes)), bottom=0.6 / (3.2 * len(regimes)), left=0.09,
            hspace=0.5, wspace=0.25)
    return [_save(fig, out / "error_vs_particles.png")]


# ------------------------------------------------------------------------------------ the ladder


def ladder(out: Path, runs, rng) -> list[Path]:
    """Median ATE and divergence rate against the motion-noise scale (nominal sensor noise), FS1 against
    FS2 in both weightings, at 100 particles (or the largest count on every rung)."""
    lad = ladder_regimes(runs)
    if lad["motion_scale"].nunique() < 2:
        return []
    curves = []
    counts = sorted(set(runs.loc[runs.estimator.isin(["fastslam1", "fastslam2"]), "n_particles"].dropna().astype(int)))
    order = ([100] if 100 in counts else []) + sorted((m for m in counts if m != 100), reverse=True)
    for est, ws in (("fastslam1", [None]), ("fastslam2", sorted(set(runs.loc[runs.estimator == "fastslam2",
                                                                               "weighting"].dropna())) or [None])):
        for w in ws:
            for m in order:
                pts = [(float(row.motion_scale), row.regime, pick_label(runs, est, m, w, row.regime))
                       for row in lad.itertuples()]
                pts = [p for p in pts if p[2] is not None]
                if len({p[0] for p in pts}) >= 2:
                    curves.append((f"{'FS1' if est == 'fastslam1' else 'FS2'}-M{m}" + (f" ({w})" if w else ""),
                                   est, w, pts))
                    break
    if not curves:
        return []
    fig = Figure(figsize=(11, 4))
    axes = fig.subplots(1, 2, squeeze=False)
    for name, est, w, pts in curves:
        xs, med, lo, hi, dr, dlo, dhi = [], [], [], [], [], [], []
        for x, reg, lab in sorted(pts):
            sel = runs[(runs.regime == reg) & (runs.label == lab)]
            ci = bootstrap(np.minimum(sel[ACCURACY].to_numpy(dtype=float), CAP), rng)
            b = binomial(int(sel.diverged.sum()), len(sel))
            xs.append(x)
            med.append(ci.estimate)
            lo.append(ci.lo)
            hi.append(ci.hi)
            dr.append(b.estimate)
            dlo.append(b.lo)
            dhi.append(b.hi)
        med, lo, hi, dr, dlo, dhi = map(np.asarray, (med, lo, hi, dr, dlo, dhi))
        axes[0, 0].errorbar(xs, med, yerr=[med - lo, hi - med], marker="o", capsize=3, color=_color(est, w), label=name)
        axes[0, 1].errorbar(xs, dr, yerr=[dr - dlo, dhi - dr], marker="o", capsize=3, color=_color(est, w), label=name)
    axes[0, 0].set_yscale("log")
    _quiet_log(axes[0, 0])
    axes[0, 0].set_ylabel("ATE [m] (median, 95% CI)")
    axes[0, 1].set_ylabel("divergence rate (Wilson 95% CI)")
    axes[0, 1].set_ylim(-0.02, 1.02)
    rungs = sorted({x for _, _, _, pts in curves for x, _, _ in pts})
    for ax in axes.flat:
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(rungs, [f"x{r:g}" for r in rungs], minor=False)  # every rung labelled
        ax.set_xticks([], minor=True)
        ax.set_xlabel("motion-noise scale (x nominal), nominal sensor noise")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("FS1 against FS2 as motion noise grows relative to measurement noise", fontsize=10)
    _layout(fig, top=0.9, bottom=0.14, left=0.08, wspace=0.25)
    return [_save(fig, out / "ladder.png")]


# ------------------------------------------------------------------------------------ ANEES


def anees_vs_time(out: Path, runs, series) -> list[Path]:
    """Pose NEES against time (log y), one figure per regime, one panel per estimator: the per-epoch
    median across runs (robust to a filter's collapse epochs) with the 95% band of a single NEES, and
    the average (ANEES, dashed) with its own band; the title gives the shares of (run, epoch) NEES
    below / inside / above the single-NEES band."""
    if series is None or series.empty:
        return []
    paths = []
    for reg in sorted(set(series.regime)):
        labels = sorted(set(series.loc[series.regime == reg, "label"]))
        panels = []
        for lab in labels:
            trials, epochs, m = nees_matrix(series, reg, lab)
            if m.size == 0:
                continue
            c = consistency(m, 3, 0.05)
            t = series.loc[(series.regime == reg) & (series.label == lab)].groupby("epoch")["time_s"].first()
            panels.append((lab, t.reindex(epochs).to_numpy(dtype=float), c, epoch_shares(m, 3, 0.05)))
        if not panels:
            continue
        nrows, ncols = _grid(len(panels), 2)  # two wide panels a row: readable at the page's width
        fig = Figure(figsize=(6.2 * ncols, 3.4 * nrows))
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for ax, (lab, t, c, sh) in zip(axes.flat, panels, strict=False):
            est = runs.loc[runs.label == lab, "estimator"]
            color = _color(est.iloc[0] if len(est) else "")
            ax.axhspan(sh.lower, sh.upper, color="0.93", label="95% band of one NEES")
            ax.fill_between(t, c.lower, c.upper, color="0.8", label="95% band of the ANEES")
            # clipped for drawing: a diverged filter's NEES can reach 1e300, beyond what a log axis lays out
            a = np.clip(np.where(np.isfinite(c.anees) & (c.anees > 0), c.anees, np.nan), 1e-3, 1e9)
            ax.plot(t, a, color=color, lw=0.6, ls="--", alpha=0.7, label="ANEES (mean)")
            med = np.clip(np.where(sh.median > 0, sh.median, np.nan), 1e-3, 1e9)
            ax.plot(t, med, color=color, lw=1.0, label="median NEES")
            ax.axhline(3.0, color="k", lw=0.5, ls=":")
            ax.set_yscale("log")
            ax.set_title(f"{lab}: NEES below/inside/above {sh.share_below:.0%}/{sh.share_inside:.0%}/"
                         f"{sh.share_above:.0%} (N={int(c.n_runs.max())})", fontsize=10)
            ax.set_xlabel("time [s]", fontsize=9)
            ax.set_ylabel("pose NEES", fontsize=9)
            ax.tick_params(labelsize=8)
        for ax in list(axes.flat)[len(panels):]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=8, loc="upper left")
        fig.suptitle(f"Pose NEES (3 dof) against time: median and mean across runs, regime {reg}", fontsize=11)
        _layout(fig, top=1 - 0.55 / (3.4 * nrows), bottom=0.5 / (3.4 * nrows), left=0.07, hspace=0.55,
                wspace=0.18)
        paths.append(_save(fig, out / f"anees_{slug(reg)}.png"))
    return paths


# ------------------------------------------------------------------------------------ distributions


def distributions(out: Path, runs) -> list[Path]:
    """Box plots of ATE and map RMSE per estimator, one row per regime."""
    regimes = sorted(set(runs.regime))
    if not regimes:
        return []
    fig = Figure(figsize=(12, 3.4 * len(regimes)))
    axes = fig.subplots(len(regimes), 2, squeeze=False)
    for i, reg in enumerate(regimes):
        labels = label_order(runs, reg)
        for j, (col, name) in enumerate([(ACCURACY, "ATE [m]"), ("map_rmse_raw", "map RMSE [m]")]):
            ax = axes[i, j]
            data = []
            for lab in labels:
                v = runs.loc[(runs.regime == reg) & (runs.label == lab), col].to_numpy(dtype=float)
                v = np.minimum(v[~np.isnan(v)], CAP)
                data.append(v if v.size else np.array([np.nan]))
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=7)
            ax.set_yscale("log")
            _quiet_log(ax)
            ax.set_ylabel(name)
            ax.set_title(f"{reg}: {name.split(' [')[0]}", fontsize=9)
            ax.grid(True, axis="y", which="both", alpha=0.3)
    _layout(fig, top=1 - 0.3 / (3.4 * len(regimes)), bottom=1.3 / (3.4 * len(regimes)), hspace=0.9, wspace=0.2)
    return [_save(fig, out / "distributions.png")]


def divergence(out: Path, runs) -> list[Path]:
    """Divergence rate per estimator and regime with Wilson 95% intervals."""
    regimes = sorted(set(runs.regime))
    if not regimes:
        return []
    width = 3.9 * len(regimes)  # per panel: 1.7 in of labels, 2.2 in of bars
    fig = Figure(figsize=(width, 4.5))
    axes = fig.subplots(1, len(regimes), squeeze=False)
    for ax, reg in zip(axes.flat, regimes, strict=True):
        labels = label_order(runs, reg)
        rates, lo, hi, colors, hatches = [], [], [], [], []
        for lab in labels:
            sel = runs[(runs.regime == reg) & (runs.label == lab)]
            b = binomial(int(sel.diverged.sum()), len(sel))
            rates.append(b.estimate)
            lo.append(b.estimate - b.lo)
            hi.append(b.hi - b.estimate)
            colors.append(_color(sel.estimator.iloc[0], sel.weighting.iloc[0]))
            m = particles_of(lab)
            hatches.append(M_HATCHES.get(m, "") if m is not None else "")
        y = np.arange(len(labels))
        bars = ax.barh(y, rates, xerr=[lo, hi], color=colors, capsize=2, edgecolor="k", linewidth=0.4)
        for bar, h in zip(bars, hatches, strict=True):
            bar.set_hatch(h)
        ax.set_yticks(y, labels, fontsize=7)
        ax.set_xlim(0, 1)
        ax.set_title(reg, fontsize=9)
        ax.set_xlabel("divergence rate (Wilson 95% CI)")
    fig.suptitle("Divergence rate per configuration\n(colour: estimator; hatching: particles, none M = 100, "
                 "dots 1, crosses 10, slashes 1000)", fontsize=8)
    _layout(fig, top=0.84, bottom=0.12, left=1.7 / width, wspace=1.7 / 2.2)
    return [_save(fig, out / "divergence.png")]


# ------------------------------------------------------------------------------ unknown association


def association_regimes(runs) -> list[str]:
    """The regimes with an estimator that associated itself (a finite association error rate)."""
    if "association_error_rate" not in runs:
        return []
    has = np.isfinite(runs["association_error_rate"].to_numpy(dtype=float))
    return sorted(set(runs.loc[has, "regime"]))


def association(out: Path, runs, rng) -> list[Path]:
    """Association error rate and map OSPA per regime with unknown data association: one
    row per regime, the estimators that associate themselves side by side (median over seeds with its
    95 % bootstrap interval, one point per seed behind it); the OSPA panel adds the estimators given
    the true association (the smoother: what the data allow when the association is right) as
    reference lines at their median."""
    regimes = association_regimes(runs)
    if not regimes or "map_ospa" not in runs:
        return []
    panels = [("association_error_rate", "association error rate"), ("map_ospa", "map OSPA [m]")]
    height = 0.9 + 0.32 * max(len(label_order(runs, reg)) for reg in regimes)
    fig = Figure(figsize=(11, height * len(regimes)))
    axes = fig.subplots(len(regimes), 2, squeeze=False)
    for i, reg in enumerate(regimes):
        r = runs[runs.regime == reg]
        err = r["association_error_rate"].to_numpy(dtype=float)
        own = set(r.loc[np.isfinite(err), "label"])
        labels = [lab for lab in label_order(runs, reg) if lab in own]
        for j, (col, name) in enumerate(panels):
            ax = axes[i, j]
            top = 0.0  # the largest value drawn: a rate axis is zoomed to it (drift-free rates are ~1 %)
            for y, lab in enumerate(labels):
                sel = r[r.label == lab]
                v = np.minimum(sel[col].to_numpy(dtype=float), CAP)
                v = v[~np.isnan(v)]
                color = _color(sel.estimator.iloc[0], sel.weighting.iloc[0])
                if v.size:
                    ci = bootstrap(v, rng)
                    top = max(top, float(np.max(v)), float(ci.hi))
                    ax.plot(v, np.full(v.size, y) + 0.18, "|", color=color, alpha=0.5, ms=6)
                    ax.errorbar([ci.estimate], [y], xerr=[[ci.estimate - ci.lo], [ci.hi - ci.estimate]], fmt="o",
                                color=color, capsize=3)
            if col == "map_ospa":
                for est in ("smoother", "isam2"):
                    lab = pick_label(runs, est, regime=reg)
                    if lab is not None and lab not in own:
                        v = r.loc[r.label == lab, col].to_numpy(dtype=float)
                        v = v[np.isfinite(v)]
                        if v.size:
                            ax.axvline(float(np.median(v)), color=_color(est), ls="--", lw=1,
                                       label=f"{lab}, true association (median)")
                if ax.get_legend_handles_labels()[0]:
                    ax.legend(fontsize=7, loc="best", framealpha=0.6)
            else:
                ax.set_xlim(0, min(1.0, max(1.15 * top, 0.01)))
            ax.set_yticks(range(len(labels)), labels, fontsize=7)
            ax.set_ylim(len(labels) - 0.5, -0.5)
            ax.set_xlabel(name)
            ax.set_title(f"{reg}: {name.split(' [')[0]} (median, 95% CI; ticks: seeds)", fontsize=9)
            ax.grid(True, axis="x", alpha=0.3)
    total = height * len(regimes)
    _layout(fig, top=1 - 0.35 / total, bottom=0.5 / total, left=0.15, hspace=0.9 / height + 0.2, wspace=0.45)
    return [_save(fig, out / "association.png")]


# ------------------------------------------------------------------------------------ threshold curves


def threshold_curves(out: Path, runs, threshold: float, k: float) -> list[Path]:
    """Per regime the divergence rate as a function of the threshold: the survival curve of each
    estimator's maximum position error (top), and, where the smoother ran, of the maximum error
    relative to the smoother's on the same log (bottom; the relative divergence's k). The configured
    threshold / k is the dashed line; the shaded span [0.5x, 2x] is where a verdict must hold.
    ``runs`` needs the ``max_error`` column of ``validation.rundir.results.with_max_error``."""
    if "max_error" not in runs or not np.isfinite(runs["max_error"]).any():
        return []
    paths = []
    for reg in sorted(set(runs.regime)):
        r = runs[runs.regime == reg]
        labels = label_order(runs, reg)
        sm = pick_label(runs, "smoother", regime=reg)
        rows = 2 if sm is not None else 1
        fig = Figure(figsize=(7.5, 3.2 * rows))
        axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
        finite = r["max_error"].to_numpy(dtype=float)
        finite = finite[np.isfinite(finite) & (finite > 0)]
        if finite.size == 0:
            continue
        ts = np.geomspace(max(finite.min() / 2, 1e-3), max(finite.max() * 1.2, 2 * threshold), 200)
        ax = axes[0]
        for lab in labels:
            g = r[r.label == lab]
            ax.step(ts, exceedance(g["max_error"].to_numpy(dtype=float), ts), where="post", lw=1.1,
                    color=_color(g.estimator.iloc[0], g.weighting.iloc[0]), ls=line_style(lab), label=lab)
        ax.axvline(threshold, color="k", ls="--", lw=0.8)
        ax.axvspan(0.5 * threshold, 2 * threshold, color="0.9", zorder=0)
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("threshold on the maximum position error [m]", fontsize=8)
        ax.set_ylabel("share of runs above", fontsize=8)
        ax.set_title(f"{reg}: divergence rate against the threshold (configured {threshold:g} m)", fontsize=9)
        ax.legend(fontsize=6, ncol=2)
        if sm is not None:
            ax = axes[1]
            ref = values(runs, reg, sm, "max_error")
            ks = np.geomspace(0.1, 1000, 200)
            for lab in labels:
                if lab == sm:
                    continue
                g = values(runs, reg, lab, "max_error")
                common = g.index.intersection(ref.index)
                if common.empty:
                    continue
                with np.errstate(invalid="ignore", divide="ignore"):
                    ratio = g.loc[common].to_numpy(dtype=float) / ref.loc[common].to_numpy(dtype=float)
                ratio = np.where(np.isnan(ratio), 1.0, ratio)  # both undefined: not a relative divergence
                est = r.loc[r.label == lab]
                ax.step(ks, exceedance(ratio, ks), where="post", lw=1.1, ls=line_style(lab),
                        color=_color(est.estimator.iloc[0], est.weighting.iloc[0]), label=lab)
            ax.axvline(k, color="k", ls="--", lw=0.8)
            ax.axvspan(0.5 * k, 2 * k, color="0.9", zorder=0)
            ax.set_xscale("log")
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel(f"k: maximum position error / {sm}'s on the same log", fontsize=8)
            ax.set_ylabel("share of runs above", fontsize=8)
            ax.set_title(f"{reg}: relative divergence rate against k (configured {k:g})", fontsize=9)
        _layout(fig, top=0.93, bottom=0.1, left=0.1, hspace=0.45)
        paths.append(_save(fig, out / f"threshold_{slug(reg)}.png"))
    return paths


# ------------------------------------------------------------------------------------ the claim map


_MAP_MARKS = {"a better": "FS2", "b better": "FS1", "equivalent within x1.1": "="}


def claim_map(out: Path, cells) -> list[Path]:
    """Per course (and association: cells of FastSLAM with "ml" in a figure of their own) a figure, per
    particle count M a row of heat maps (rows sensor scale, columns motion
    scale): the median paired ln(ATE FS2 / ATE FS1) with each cell's verdict ("FS2" / "FS1" better,
    "=" equivalent within x1.1, "?" undecided), and where the smoother ran the excess error ln(ATE / ATE smoother) of
    FS2 and of FS1."""
    paths = []
    # one figure per course and association: an association regime's cells (FastSLAM with "ml") sit at
    # the same scales as the known-association ones and would overwrite them on one grid
    for course, assoc in sorted({(c.course, c.association) for c in cells}, key=lambda k: (k[0], k[1] != "known")):
        cc = [c for c in cells if c.course == course and c.association == assoc]
        name = course if assoc == "known" else f"{course}, association {assoc}"
        ms_all = sorted({c.n_particles for c in cc})
        motion = sorted({c.motion_scale for c in cc})
        sensor = sorted({c.sensor_scale for c in cc}, reverse=True)
        has_ex = any(np.isfinite(c.excess_a) for c in cc)
        ncols = 3 if has_ex else 1
        fig = Figure(figsize=(4.2 * ncols, 2.9 * len(ms_all)))
        axes = fig.subplots(len(ms_all), ncols, squeeze=False)
        for row, m in zip(axes, ms_all, strict=True):
            grid = {(c.sensor_scale, c.motion_scale): c for c in cc if c.n_particles == m}
            panels = [("median ln(ATE FS2 / ATE FS1)", lambda c: c.statistic, "RdBu_r")]
            if has_ex:
                panels += [("FS2 excess ln(ATE / smoother)", lambda c: c.excess_a, "Purples"),
                           ("FS1 excess ln(ATE / smoother)", lambda c: c.excess_b, "Purples")]
            for ax, (title, get, cmap) in zip(row, panels, strict=True):
                z = np.full((len(sensor), len(motion)), np.nan)
                for (s, mo), c in grid.items():
                    z[sensor.index(s), motion.index(mo)] = get(c)
                finite = z[np.isfinite(z)]
                if cmap == "RdBu_r":
                    v = max(float(np.max(np.abs(finite))) if finite.size else 1.0, 0.1)
                    im = ax.imshow(z, cmap=cmap, vmin=-v, vmax=v, aspect="auto")
                else:
                    im = ax.imshow(z, cmap=cmap, vmin=0, vmax=max(float(finite.max()) if finite.size else 1.0, 0.1),
                                   aspect="auto")
                for (s, mo), c in grid.items():
                    val = get(c)
                    mark = _MAP_MARKS.get(c.verdict, "?") if cmap == "RdBu_r" else ""
                    dark = np.isfinite(val) and abs(im.norm(val) - (0.5 if cmap == "RdBu_r" else 0.0)) > 0.3
                    ax.text(motion.index(mo), sensor.index(s), f"{val:.2f}\n{mark}" if np.isfinite(val) else "n/a",
                            ha="center", va="center", fontsize=7, color="white" if dark else "black")
                ax.set_xticks(range(len(motion)), [f"x{x:g}" for x in motion], fontsize=7)
                ax.set_yticks(range(len(sensor)), [f"x{x:.3g}" for x in sensor], fontsize=7)
                ax.set_xlabel("motion-noise scale", fontsize=7)
                ax.set_ylabel("sensor-noise scale", fontsize=7)
                ax.set_title(f"M = {m}: {title}", fontsize=8)
                cb = fig.colorbar(im, ax=ax, shrink=0.8)
                cb.set_label("ln(ATE FS2 / ATE FS1)" if cmap == "RdBu_r" else "ln(ATE / ATE smoother)", fontsize=7)
                cb.ax.tick_params(labelsize=6)
        fig.suptitle(f"Claim map, course {name}: where FS2 beats FS1 (blue, 'FS2': interval below 0)", fontsize=9)
        _layout(fig, top=1 - 0.8 / (2.9 * len(ms_all)), bottom=0.5 / (2.9 * len(ms_all)), left=0.07, hspace=0.6,
                wspace=0.35)
        paths.append(_save(fig, out / (f"map_{slug(course)}.png" if assoc == "known"
                                       else f"map_{slug(course)}_{slug(assoc)}.png")))
    return paths


# ------------------------------------------------------------------------------ error against time


def position_error_vs_time(out: Path, runs, series) -> list[Path]:
    """Median position error across runs against time, one panel per regime and a line per label,
    with the smoother's 3-sigma band (3 x its median ``position_sigma``, sqrt of the trace of its
    position covariance: the smoother's own statement of what the data allow) shaded."""
    if series is None or series.empty or "position_error" not in series:
        return []
    regimes = sorted(set(series.regime))
    nrows, ncols = _grid(len(regimes), 2)
    fig = Figure(figsize=(6.5 * ncols, 3.6 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    drawn = False
    for ax, reg in zip(axes.flat, regimes, strict=False):
        s = series[series.regime == reg]
        order = label_order(runs[runs.regime == reg], reg) if (runs.regime == reg).any() else sorted(set(s.label))
        lows, band = [], None
        for lab in order:
            g = s[s.label == lab]
            if g.empty:
                continue
            est = str(g.estimator.iloc[0])
            med = g.groupby("time_s")["position_error"].median()
            if est == "smoother" and "position_sigma" in g and g["position_sigma"].notna().any():
                band = 3.0 * g.groupby("time_s")["position_sigma"].median()
            y = np.clip(med.to_numpy(), 1e-3, CAP)
            ax.plot(med.index, y, color=_color(est, g.weighting.iloc[0] if "weighting" in g else None),
                    ls=line_style(lab), lw=1.0, label=lab)
            later = y[len(y) // 10:]  # the start is known exactly: its near-zero error would set the axis
            if np.isfinite(later).any():
                lows.append(float(np.nanpercentile(later, 5)))
            drawn = True
        # the axis from a little below the typical error (not down to the exact start); the band from there
        floor = max(1e-3, 0.5 * min(lows)) if lows else 1e-3
        if band is not None:
            ax.fill_between(band.index, floor, np.maximum(band.to_numpy(), floor), color=_color("smoother"),
                            alpha=0.15, label="smoother 3-sigma")
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        _quiet_log(ax)
        ax.set_title(f"{reg}: position error (median over runs)", fontsize=10)
        ax.set_xlabel("time [s]", fontsize=9)
        ax.set_ylabel("position error [m]", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    for ax in list(axes.flat)[len(regimes):]:
        ax.axis("off")
    if not drawn:
        return []
    _layout(fig, top=1 - 0.3 / (3.6 * nrows), bottom=0.5 / (3.6 * nrows), hspace=0.5, wspace=0.2)
    return [_save(fig, out / "position_error_vs_time.png")]


# ------------------------------------------------------------------------------ the claims at a glance

VERDICT_COLORS = {"holds": "#2e8b3a", "does not hold": "#c0392b", "inconclusive": "#d4a017",
                  "threshold-dependent": "#9b59b6", "not tested": "#888888"}


def claims_forest(out: Path, rows) -> list[Path]:
    """A forest plot of the claims: one row per claim with a statistic, its point estimate and 95% interval
    against the claim's criterion (the dashed line; the shaded side is where the interval must lie for the
    claim to hold), coloured by the verdict. ``rows``: (id, short text, verdict, estimate, lo, hi, threshold,
    side "above"/"below"/None, statistic name)."""
    rows = [r for r in rows if np.isfinite(r[3]) and np.isfinite(r[4]) and np.isfinite(r[5])]
    if not rows:
        return []
    height = 0.95 * len(rows) + 0.7
    fig = Figure(figsize=(9.0, height))
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, (cid, text, verdict, est, lo, hi, thr, side, stat) in zip(axes, rows, strict=True):
        color = VERDICT_COLORS.get(verdict, "k")
        pts = [est, lo, hi] + ([thr] if thr is not None and np.isfinite(thr) else [])
        a, b = min(pts), max(pts)
        pad = 0.15 * (b - a) if b > a else 0.1 * max(abs(a), 1.0)
        ax.set_xlim(a - pad, b + pad)
        if thr is not None and np.isfinite(thr):
            ax.axvline(thr, color="k", ls="--", lw=0.9)
            if side == "below":
                ax.axvspan(a - pad, thr, color="#c8f0c8", alpha=0.6, lw=0)
            elif side == "above":
                ax.axvspan(thr, b + pad, color="#c8f0c8", alpha=0.6, lw=0)
        ax.errorbar([est], [0], xerr=[[est - lo], [hi - est]], fmt="o", color=color, capsize=4, lw=2, ms=6)
        ax.set_yticks([])
        ax.set_ylim(-1, 1)
        ax.tick_params(axis="x", labelsize=7, pad=1)
        ax.text(0.0, 1.04, f"({cid}) {text}: {verdict}", transform=ax.transAxes, fontsize=8, color=color,
                fontweight="bold", va="bottom")
        ax.set_xlabel(stat, fontsize=6.5, color="0.35", labelpad=1)
    fig.suptitle("The claims' statistics (95% interval) against their criteria (dashed; green: where the interval "
                 "must lie to hold)", fontsize=9)
    fig.subplots_adjust(top=1 - 0.5 / height, bottom=0.32 / height, left=0.03, right=0.97, hspace=2.2)
    return [_save(fig, out / "claims_forest.png")]
