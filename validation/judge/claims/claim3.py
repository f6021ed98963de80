"""Claim 3: FS2 converges with a single particle (nominal).

The divergence rate of FS2-1 with its exact (Clopper-Pearson) interval at most MAX_DIVERGENCE_SINGLE and its median
ATE below the divergence threshold, over [0.5x, 2x] the threshold; judged on the absolute threshold
and relative to the smoother (relative divergence, excess error), the relative criterion deciding
where the smoother ran. The exact interval keeps the one-sided error of "holds" at most (1 - level) / 2
at any number of logs, which the Wilson interval does not at small n. If every run of FS2-1 crashed
it does not hold."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import NOMINAL, excess_error, pick_label, relative_diverged, trial_table, values
from validation.stats import binomial, bootstrap, mcnemar, median_log_ratio

from .verdicts import (
    MAX_DIVERGENCE_SINGLE,
    N_BOOT,
    Claim,
    ClaimContext,
    combine,
    conditions,
    decide,
    final,
    fs2_label,
    judges,
    robust_verdict,
    smoother_label,
)


@judges("3", "FS2 converges with a single particle (nominal)", needs="FS2-1 on the nominal regime", regime=NOMINAL)
def claim3(ctx: ClaimContext, rng, claim: Claim):
    runs, level = ctx.runs, ctx.level
    threshold, k = ctx.divergence_threshold, ctx.relative_divergence
    lab, dead = fs2_label(runs, 1, NOMINAL)
    if dead:
        return claim.crashed(runs, dead, NOMINAL)
    if lab is None:
        return claim.not_tested("no FS2 with 1 particle on nominal with finished runs in the sweep")
    mx = values(runs, NOMINAL, lab, "max_error").to_numpy(dtype=float)
    ate = values(runs, NOMINAL, lab).to_numpy(dtype=float)
    med = bootstrap(ate, rng, n_boot=N_BOOT, level=level)

    def absolute(thr):
        div = mx > thr
        rate = binomial(int(div.sum()), div.size, method="exact", level=level)
        return combine([decide(rate, MAX_DIVERGENCE_SINGLE, "<="), decide(med, thr, "<=")])

    div = mx > threshold
    rate = binomial(int(div.sum()), div.size, method="exact", level=level)
    rob_abs = robust_verdict(absolute, threshold) if np.isfinite(threshold) else None
    abs_v = rob_abs.verdict if rob_abs else decide(rate, MAX_DIVERGENCE_SINGLE, "<=")
    details = [f"{lab}: {int(div.sum())}/{div.size} diverged (max position error > {threshold:g} m), rate "
               f"{rate.fmt()} (Clopper-Pearson), bound {MAX_DIVERGENCE_SINGLE:g}",
               f"median ATE {med.fmt()} m, threshold {threshold:g} m",
               "absolute criterion over the threshold range: "
               + (rob_abs.text("threshold", " m") if rob_abs else abs_v)]
    fs1 = pick_label(runs, "fastslam1", 1, regime=NOMINAL)
    if fs1:
        t = trial_table(runs, NOMINAL, [lab, fs1], "max_error")
        mc = mcnemar(t[lab].to_numpy() > threshold, t[fs1].to_numpy() > threshold, level)
        details.append(f"for comparison, divergence a = {lab}, b = {fs1}: {mc.fmt()}; {fs1} median ATE "
                       f"{np.median(values(runs, NOMINAL, fs1).to_numpy(dtype=float)):.3g} m")
    sm = smoother_label(runs, NOMINAL)
    rel_v, est, ci, stat = None, rate.estimate, (rate.lo, rate.hi), f"divergence rate of {lab}"
    if sm is not None:
        _, a, s = excess_error(runs, NOMINAL, lab, sm)
        tr, flags = relative_diverged(runs, NOMINAL, lab, sm, k)
        if a.size >= 2:
            ex = median_log_ratio(a, s, rng, N_BOOT, level)
            t = trial_table(runs, NOMINAL, [lab, sm], "max_error")
            ra, rs = t[lab].to_numpy(dtype=float), t[sm].to_numpy(dtype=float)

            def relative(kk):
                with np.errstate(invalid="ignore"):
                    f = np.where(np.isinf(ra) & np.isinf(rs), False, ra > kk * rs)
                r = binomial(int(f.sum()), f.size, method="exact", level=level)
                return combine([decide(r, MAX_DIVERGENCE_SINGLE, "<="), decide(ex, float(np.log(kk)), "<=")])

            rob_rel = robust_verdict(relative, k)
            rel_v = rob_rel.verdict
            rrate = binomial(int(flags.sum()), flags.size, method="exact", level=level)
            details += [f"relative divergence (max position error > {k:g} x {sm}'s on the same log): "
                        f"{int(flags.sum())}/{flags.size}, rate {rrate.fmt()} (Clopper-Pearson)",
                        f"excess error, median ln(ATE {lab} / ATE {sm}): {ex.fmt()} (x{np.exp(ex.estimate):.3g}), "
                        f"bound ln {k:g} = {np.log(k):.3g}",
                        "relative criterion over the k range: " + rob_rel.text("k")]
            est, ci, stat = rrate.estimate, (rrate.lo, rrate.hi), f"relative divergence rate of {lab} (k = {k:g})"
    verdict, decided = final(abs_v, rel_v)
    if rel_v is None:
        est, ci = rate.estimate, (rate.lo, rate.hi)
    return claim.result(verdict, statistic=stat, estimate=est, ci=ci,
                        criterion=f"divergence rate upper bound <= {MAX_DIVERGENCE_SINGLE:g} and median error below "
                                  "the threshold (absolute: ATE < threshold; relative: excess error < k), "
                                  "over [0.5x, 2x]",
                        details=details, decided_by=decided, criteria={"absolute": abs_v, "relative": rel_v},
                        conditions=conditions(runs, [NOMINAL], [lab], int(mx.size), divergence_threshold=threshold,
                                               relative_divergence=k))
