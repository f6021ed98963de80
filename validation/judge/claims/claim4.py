"""Claim 4: the smoother is consistent and the most accurate (nominal).

(a) The share of (run, epoch) pose NEES inside the single-run chi-square band at least
MIN_SHARE_IN_BAND (bootstrap over runs); (b) the median paired ln(ATE smoother / ATE X) at most
ln(1 + MARGIN) for every other estimator X (iSAM2 included: it reports its filtered poses). If every
run of the smoother crashed it does not hold."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import NOMINAL, nees_matrix, paired, pick_label
from validation.stats import median_log_ratio

from ..consistency import epoch_shares
from .verdicts import (
    INCONCLUSIVE,
    MARGIN,
    MIN_SHARE_IN_BAND,
    N_BOOT,
    NEES_ALPHA,
    Claim,
    ClaimContext,
    anees,
    combine,
    conditions,
    crashed,
    decide,
    interval,
    judges,
    runs_share,
)


@judges("4", "the smoother is consistent (ANEES in the band) and the most accurate (nominal)",
        needs="the smoother and other estimators on nominal, per-epoch NEES series", regime=NOMINAL)
def claim4(ctx: ClaimContext, rng, claim: Claim):
    runs, series, level = ctx.runs, ctx.series, ctx.level
    sm = pick_label(runs, "smoother", regime=NOMINAL)
    if sm is None and (dead := crashed(runs, "smoother", regime=NOMINAL)):
        return claim.crashed(runs, dead, NOMINAL)
    if sm is None:
        return claim.not_tested("no smoother on nominal with finished runs in the sweep")
    details = []
    verdicts = []
    est = ci = None
    n_runs = 0
    if series is None or series.empty:
        details.append("(a) no per-epoch series: consistency not tested")
        verdicts.append(INCONCLUSIVE)
    else:
        _, _, m = nees_matrix(series, NOMINAL, sm)
        if m.shape[0] < 2 or m.shape[1] == 0:
            details.append("(a) fewer than two runs with NEES: consistency not tested")
            verdicts.append(INCONCLUSIVE)
        else:
            n_runs = m.shape[0]
            sh = epoch_shares(m, 3, NEES_ALPHA)
            ci_a = interval(runs_share(sh.inside_cells, sh.defined_cells, rng), level, n=n_runs)
            va = decide(ci_a, MIN_SHARE_IN_BAND, ">=")
            verdicts.append(va)
            est, ci = ci_a.estimate, (ci_a.lo, ci_a.hi)
            ane, lo, hi = anees(m)
            details.append(f"(a) share of (run, epoch) pose NEES inside the single-run 95% band "
                           f"[{sh.lower:.3g}, {sh.upper:.3g}] over {n_runs} runs (bootstrap over runs): "
                           f"{ci_a.fmt()} (below {sh.share_below:.2f}, above {sh.share_above:.2f}; median over epochs "
                           f"of the per-epoch median NEES {np.nanmedian(sh.median):.3g}) -> {va}")
            details.append(f"(a, for reference) share of epochs whose ANEES lies in its band: "
                           f"{np.mean((ane >= lo) & (ane <= hi)):.2f} (a mean: where a filter collapses, its "
                           "few collapse epochs dominate it; the shares above do not)")
    others = sorted(set(runs.loc[(runs.regime == NOMINAL) & (runs.label != sm), "label"]))
    if not others:
        details.append("(b) no other estimator on nominal: accuracy not compared")
        verdicts.append(INCONCLUSIVE)
    crit = float(np.log1p(MARGIN))
    for lab in others:
        a, b = paired(runs, NOMINAL, sm, lab)
        if a.size < 2:
            continue
        r = median_log_ratio(a, b, rng, N_BOOT, level)
        v = decide(r, crit, "<=")
        verdicts.append(v)
        details.append(f"(b) median paired ln(ATE {sm} / ATE {lab}): {r.fmt()} (x{np.exp(r.estimate):.3g}) -> {v}")
    return claim.result(combine(verdicts), statistic=f"share of NEES inside the band ({sm})",
                        estimate=np.nan if est is None else est, ci=ci or (np.nan, np.nan),
                        criterion=f"(a) lower bound >= {MIN_SHARE_IN_BAND:g}; (b) every median paired log ratio's "
                                  f"upper bound <= ln(1 + {MARGIN:g}) = {crit:.3g}", details=details,
                        decided_by="(a) NEES shares and (b) paired log ratios, all must hold",
                        conditions=conditions(runs, [NOMINAL], [sm, *others], n_runs, margin=MARGIN))
