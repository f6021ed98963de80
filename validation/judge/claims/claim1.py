"""Claim 1: FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal).

Statistic: the median over the nominal logs of the paired ln(ATE FS2-100 / ATE FS1-1000) with the
exact sign-test interval; holds if its upper bound <= ln(1 + MARGIN) (non-inferiority) and divergence
does not favour FS1-1000 (McNemar's exact test on the logs where only one of the two diverged: FS2-100
diverging on significantly more of them refutes the claim); does not hold if the lower bound
> ln(1 + MARGIN) or divergence favours FS1-1000. If every run of FS2-100 crashed it does not hold."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import NOMINAL, paired, pick_label
from validation.stats import mcnemar, median_log_ratio

from .verdicts import FAILS, HOLDS, MARGIN, N_BOOT, Claim, ClaimContext, combine, conditions, decide, fs2_label, judges


@judges("1", "FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal)",
        needs="FS2-100 and FS1-1000 on the nominal regime", regime=NOMINAL)
def claim1(ctx: ClaimContext, rng, claim: Claim):
    runs, level = ctx.runs, ctx.level
    fs2, dead = fs2_label(runs, 100, NOMINAL)
    fs1 = pick_label(runs, "fastslam1", 1000, regime=NOMINAL)
    if dead:
        return claim.crashed(runs, dead, NOMINAL)
    missing = [n for n, lab in (("FS2 with 100 particles", fs2), ("FS1 with 1000 particles", fs1)) if lab is None]
    if missing:
        return claim.not_tested(f"no {' and no '.join(missing)} on nominal with finished runs in the sweep")
    a, b = paired(runs, NOMINAL, fs2, fs1)
    if a.size < 2:
        return claim.not_tested("fewer than two common trials")
    ci = median_log_ratio(a, b, rng, N_BOOT, level)
    crit = float(np.log1p(MARGIN))
    v_ate = decide(ci, crit, "<=")
    da, db = paired(runs, NOMINAL, fs2, fs1, "diverged")
    mc = mcnemar(da, db, level)
    # divergence must not favour FS1-1000: FS2-100 diverging on significantly more logs refutes the claim
    v_div = FAILS if mc.direction(1 - level) == "a" else HOLDS
    verdict = combine([v_ate, v_div])
    return claim.result(verdict, statistic=f"median ln(ATE {fs2} / ATE {fs1}) (paired)",
                        estimate=ci.estimate, ci=(ci.lo, ci.hi),
                        criterion=f"upper bound <= ln(1 + {MARGIN:g}) = {crit:.3g}, and divergence not significantly "
                                  f"more often for {fs2} (McNemar, exact)",
                        details=[f"{fs2}: median ATE {np.median(a):.3g} m; {fs1}: {np.median(b):.3g} m "
                                 f"over {a.size} paired trials; ratio on the typical log exp(median) = "
                                 f"{np.exp(ci.estimate):.3g} [{np.exp(ci.lo):.3g}, {np.exp(ci.hi):.3g}]",
                                 f"divergence, a = {fs2}, b = {fs1}: {mc.fmt()} -> "
                                 + ("favours " + fs1 + ": does not hold" if v_div == FAILS else "not against " + fs2)],
                        decided_by="paired log ratio of ATE, and divergence (McNemar) not favouring " + fs1,
                        conditions=conditions(runs, [NOMINAL], [fs2, fs1], a.size, margin=MARGIN))
