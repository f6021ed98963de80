"""Claim 5: filters become optimistic over long runs.

Over FS1, FS2 and EKF on nominal, per log (trial): the share of its epochs whose pose NEES lies above
the single-run chi-square(3) band in the last third of the run minus the share in the first third,
averaged over the filters (:func:`per_log_growth`). All filters ran on the same logs, so a log's trend
is shared by them and by both thirds: the statistic is one number per log, and its median over the
logs gets the exact sign-test interval (:func:`validation.stats.median_interval`, coverage at least
the level at any number of logs). Holds if the interval's lower bound > 0, does not hold if its upper
bound <= 0. (Resampling the thirds and the filters independently ignores that sharing and decides
falsely far more often than the level says: docs/measurements.md.)"""

from __future__ import annotations

import numpy as np

from validation.rundir.results import NOMINAL, degraded, nees_matrix
from validation.stats import median_interval

from ..consistency import epoch_shares
from .verdicts import FILTERS, NEES_ALPHA, Claim, ClaimContext, conditions, decide, judges


@judges("5", "filters become optimistic over long runs (share of epochs above the band grows with time)",
        needs="FS1/FS2/EKF on nominal with per-epoch NEES series over two or more runs")
def claim5(ctx: ClaimContext, rng, claim: Claim):
    runs, series, level = ctx.runs, ctx.series, ctx.level
    if series is None or series.empty:
        return claim.not_tested("no per-epoch series in the sweep")
    regime = NOMINAL if NOMINAL in set(runs["regime"]) else None
    if regime is None:
        return claim.not_tested("no nominal regime in the sweep")
    labels = sorted(set(runs.loc[(runs.regime == regime) & runs.estimator.isin(FILTERS), "label"]))
    labels = [lab for lab in labels if not runs.loc[runs.label == lab, "params"].map(degraded).any()] \
        if "params" in runs else labels
    mats = {}
    for lab in labels:
        trials, epochs, m = nees_matrix(series, regime, lab)
        if m.shape[0] >= 2 and m.shape[1] >= 6:
            mats[lab] = (trials, m)
    if not mats:
        return claim.not_tested("no filter (FS1, FS2, EKF) with per-epoch NEES over two or more runs on nominal")
    common, per_filter, pooled = per_log_growth(mats)
    if common.size < 2:
        return claim.not_tested("fewer than two logs with per-epoch NEES of every filter in both thirds")
    details = []
    for lab, d in per_filter.items():
        sh = epoch_shares(mats[lab][1], 3, NEES_ALPHA)
        ci = median_interval(d[np.isfinite(d)], level)
        details.append(f"{lab}: per log, share of epochs with NEES above the single-run band, last third minus first "
                       f"third: median {ci.fmt()} (sign test, {int(np.isfinite(d).sum())} logs; overall below "
                       f"{sh.share_below:.2f}, inside {sh.share_inside:.2f}, above {sh.share_above:.2f})")
    ci = median_interval(pooled, level)
    verdict = decide(ci, 0.0, ">")
    stat = (f"median over logs of the share of NEES above the band, last third minus first third, mean over "
            f"{len(mats)} filters")
    return claim.result(verdict, statistic=stat,
                        estimate=ci.estimate, ci=(ci.lo, ci.hi), criterion="lower bound > 0",
                        details=details, decided_by="per-log growth of the share above the band (exact sign test)",
                        conditions=conditions(runs, [regime], list(mats), int(pooled.size)))


def per_log_growth(mats: dict) -> tuple[np.ndarray, dict, np.ndarray]:
    """(the logs every filter ran on, per filter the per-log growth on them, their mean over the filters
    on the logs where every filter's is defined). ``mats``: label -> (trials, N x K pose-NEES matrix). A
    log's growth is the share of its defined epochs above the single-run band in the last third of its
    epochs minus the share in the first third (NaN where a third has no defined epoch)."""
    common = np.array(sorted(set.intersection(*(set(np.asarray(t).tolist()) for t, _ in mats.values()))))
    per = {}
    for lab, (trials, m) in mats.items():
        rows = {t: i for i, t in enumerate(np.asarray(trials).tolist())}
        m = m[[rows[t] for t in common.tolist()]] if common.size else m[:0]
        sh = epoch_shares(m, 3, NEES_ALPHA) if common.size else None
        k = m.shape[1]
        third = k // 3
        if sh is None or third == 0:
            per[lab] = np.full(common.size, np.nan)
            continue
        above, defined = sh.above_cells.astype(float), sh.defined_cells.astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            last = above[:, k - third:].sum(axis=1) / defined[:, k - third:].sum(axis=1)
            first = above[:, :third].sum(axis=1) / defined[:, :third].sum(axis=1)
        per[lab] = last - first
    stacked = np.vstack(list(per.values())) if per else np.zeros((0, common.size))
    ok = np.all(np.isfinite(stacked), axis=0)
    return common, per, stacked[:, ok].mean(axis=0) if ok.any() else np.zeros(0)
