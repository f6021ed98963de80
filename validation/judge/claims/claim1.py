"""Claim 1: FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal).

Statistic: the median over the nominal logs of the paired ln(ATE FS2-100 / ATE FS1-1000) with the
exact sign-test interval; holds if its upper bound <= ln(1 + MARGIN) (non-inferiority), does not hold
if its lower bound > ln(1 + MARGIN)."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import (
    DEFAULT_WEIGHTING,
    NOMINAL,
    paired,
    pick_label,
)
from validation.stats import (
    mcnemar,
    median_log_ratio,
)

from .verdicts import (
    MARGIN,
    N_BOOT,
    Claim,
    ClaimContext,
    ClaimResult,
    conditions,
    decide,
    not_tested,
    register,
)

TEXT = "FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal)"


def claim1(ctx: ClaimContext, rng) -> ClaimResult:
    runs, level, text = ctx.runs, ctx.level, TEXT
    if NOMINAL not in set(runs["regime"]):
        return not_tested("1", text, "no nominal regime in the sweep")
    fs2 = pick_label(runs, "fastslam2", 100, DEFAULT_WEIGHTING, NOMINAL) or pick_label(runs, "fastslam2", 100,
                                                                                        regime=NOMINAL)
    fs1 = pick_label(runs, "fastslam1", 1000, regime=NOMINAL)
    missing = [n for n, lab in (("FS2 with 100 particles", fs2), ("FS1 with 1000 particles", fs1)) if lab is None]
    if missing:
        return not_tested("1", text, f"no {' and no '.join(missing)} on nominal with finished runs in the sweep")
    a, b = paired(runs, NOMINAL, fs2, fs1)
    if a.size < 2:
        return not_tested("1", text, "fewer than two common trials")
    ci = median_log_ratio(a, b, rng, N_BOOT, level)
    crit = float(np.log1p(MARGIN))
    verdict = decide(ci, crit, "<=")
    da, db = paired(runs, NOMINAL, fs2, fs1, "diverged")
    mc = mcnemar(da, db, level)
    return ClaimResult("1", text, verdict, statistic=f"median ln(ATE {fs2} / ATE {fs1}) (paired)",
                       estimate=ci.estimate, ci=(ci.lo, ci.hi),
                       criterion=f"upper bound <= ln(1 + {MARGIN:g}) = {crit:.3g}",
                       details=[f"{fs2}: median ATE {np.median(a):.3g} m; {fs1}: {np.median(b):.3g} m "
                                f"over {a.size} paired trials; ratio on the typical log exp(median) = "
                                f"{np.exp(ci.estimate):.3g} [{np.exp(ci.lo):.3g}, {np.exp(ci.hi):.3g}]",
                                f"divergence, a = {fs2}, b = {fs1}: {mc.fmt()}"],
                       decided_by="paired log ratio of ATE",
                       conditions=conditions(runs, [NOMINAL], [fs2, fs1], a.size, margin=MARGIN))


register(Claim("1", TEXT, "FS2-100 and FS1-1000 on the nominal regime", lambda ctx, rng: [claim1(ctx, rng)]))
