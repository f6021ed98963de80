"""Claim 5: filters become optimistic over long runs.

Over FS1, FS2 and EKF on nominal, the share of epochs whose NEES lies above the single-run band, last
third of the run minus first third (mean over the filters): holds if > 0, does not hold if <= 0."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import (
    NOMINAL,
    degraded,
    nees_matrix,
)

from ..consistency import epoch_shares
from .verdicts import (
    FILTERS,
    NEES_ALPHA,
    Claim,
    ClaimContext,
    ClaimResult,
    conditions,
    decide,
    interval,
    not_tested,
    register,
    runs_share,
)

TEXT = "filters become optimistic over long runs (share of epochs above the band grows with time)"


def claim5(ctx: ClaimContext, rng) -> ClaimResult:
    runs, series, level, text = ctx.runs, ctx.series, ctx.level, TEXT
    if series is None or series.empty:
        return not_tested("5", text, "no per-epoch series in the sweep")
    regime = NOMINAL if NOMINAL in set(runs["regime"]) else None
    if regime is None:
        return not_tested("5", text, "no nominal regime in the sweep")
    labels = sorted(set(runs.loc[(runs.regime == regime) & runs.estimator.isin(FILTERS), "label"]))
    labels = [lab for lab in labels if not runs.loc[runs.label == lab, "params"].map(degraded).any()] \
        if "params" in runs else labels
    mats = {}
    for lab in labels:
        trials, epochs, m = nees_matrix(series, regime, lab)
        if m.shape[0] >= 2 and m.shape[1] >= 6:
            mats[lab] = (trials, m)
    if not mats:
        return not_tested("5", text, "no filter (FS1, FS2, EKF) with per-epoch NEES over two or more runs on nominal")
    diffs = []
    details = []
    for lab, (_trials, m) in mats.items():
        sh = epoch_shares(m, 3, NEES_ALPHA)
        k = m.shape[1]
        third = k // 3
        first, last = np.arange(third), np.arange(k - third, k)
        sub = np.random.default_rng(rng.integers(2 ** 63))
        d_last = runs_share(sh.above_cells, sh.defined_cells, sub, last)
        sub = np.random.default_rng(rng.integers(2 ** 63))
        d_first = runs_share(sh.above_cells, sh.defined_cells, sub, first)
        d = d_last - d_first
        diffs.append(d)
        ci = interval(d, level, n=m.shape[0])
        details.append(f"{lab}: share of (run, epoch) NEES above the single-run band, last third {d_last[0]:.2f} vs "
                       f"first third {d_first[0]:.2f}, difference {ci.fmt()} ({m.shape[0]} runs; overall below "
                       f"{sh.share_below:.2f}, inside {sh.share_inside:.2f}, above {sh.share_above:.2f})")
    n = min(m.shape[0] for _, m in mats.values())
    pooled = interval(np.mean(diffs, axis=0), level, n=n)
    verdict = decide(pooled, 0.0, ">")
    return ClaimResult("5", text, verdict, statistic=f"share of NEES above the band, last third minus first third, "
                                                     f"mean over {len(mats)} filters",
                       estimate=pooled.estimate, ci=(pooled.lo, pooled.hi), criterion="lower bound > 0",
                       details=details, decided_by="NEES shares above the band (bootstrap over runs)",
                       conditions=conditions(runs, [regime], list(mats), n))


register(Claim("5", TEXT, "FS1/FS2/EKF on nominal with per-epoch NEES series over two or more runs",
               lambda ctx, rng: [claim5(ctx, rng)]))
