"""Claim 2: as motion noise grows relative to measurement noise, FS1's error and divergence rate grow
faster than FS2's, and FS2's error stays bounded.

Over the regimes with nominal sensor noise (the ladder, ``high_motion``, ``very_high_motion``), at 100
particles (or the largest count both have): (a) slope of log median ATE against log motion scale, FS1
minus FS2: holds if > 0; (b) divergence at the highest scale, McNemar on the paired logs: counts against
the claim only if significantly against FS2 (no divergences at all is not informative); (c) FS2's
median ATE at the highest scale below the divergence threshold. Holds if (a) and (c) hold and (b) is
not contradicted; does not hold if any part does not hold. Judged on the absolute threshold and
relative to the smoother on the same logs (excess error, relative divergence); the relative criterion
decides where the smoother ran. One result per FS2 weighting present."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import (
    CAP,
    DEFAULT_RELATIVE_DIVERGENCE,
    DEFAULT_WEIGHTING,
    excess_error,
    ladder_regimes,
    paired,
    pick_label,
    trial_table,
    values,
)
from validation.stats import DEFAULT_LEVEL, bootstrap, log_ratios, mcnemar, median_log_ratio

from .verdicts import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    N_BOOT,
    Claim,
    ClaimContext,
    ClaimResult,
    conditions,
    decide,
    final,
    interval,
    judges,
    not_tested,
    robust_verdict,
    smoother_label,
)

TEXT = ("as motion noise grows relative to measurement noise, FS1's error and divergence rate grow faster than "
        "FS2's, and FS2's error stays bounded")


def _ladder_pair(runs, regimes, weighting):
    """Particle count and labels per regime for FS1 and FS2(weighting) on every regime in ``regimes``."""
    def label_map(est, m, w):
        out = {}
        for reg in regimes:
            lab = pick_label(runs, est, m, w, reg)
            if lab is None:
                return None
            out[reg] = lab
        return out

    counts1 = set(runs.loc[runs.estimator == "fastslam1", "n_particles"].dropna().astype(int))
    counts2 = set(runs.loc[runs.estimator == "fastslam2", "n_particles"].dropna().astype(int))
    common = sorted(counts1 & counts2)
    order = ([100] if 100 in common else []) + sorted((m for m in common if m != 100), reverse=True)
    for m in order:
        l1, l2 = label_map("fastslam1", m, None), label_map("fastslam2", m, weighting)
        if l1 and l2:
            return m, l1, l2
    return None


def claim2(runs, rng, threshold: float, weighting: str, k: float = DEFAULT_RELATIVE_DIVERGENCE,
           level: float = DEFAULT_LEVEL) -> ClaimResult:
    text = f"{TEXT} ({weighting} weighting of FS2)"
    cid = "2" if weighting == DEFAULT_WEIGHTING else f"2-{weighting}"
    lad = ladder_regimes(runs)
    usable = [reg for reg in lad["regime"]
              if not runs[(runs.regime == reg) & (runs.estimator == "fastslam1")].empty
              and not runs[(runs.regime == reg) & (runs.estimator == "fastslam2")].empty]
    sub = lad[lad.regime.isin(usable)]
    pair = _ladder_pair(runs, list(sub.regime), weighting) if sub["motion_scale"].nunique() >= 2 else None
    if pair is None:
        return not_tested(cid, text, f"needs FS1 and FS2 ({weighting}) at a common particle count on at least "
                           "two motion-noise scales with nominal sensor noise")
    m, l1, l2 = pair
    regs = list(sub.regime)
    scales = sub.set_index("regime")["motion_scale"].astype(float)
    x = np.log(scales.loc[regs].to_numpy())
    xc = x - x.mean()
    hi_reg = regs[int(np.argmax(x))]
    # (a) per regime the paired log ratios ln(ATE_FS1 / ATE_FS2); trials resampled per regime, each
    # keeping its pair; the slope of the per-regime median against log motion scale
    med = np.empty((N_BOOT + 1, len(regs)))
    n_per = []
    for j, reg in enumerate(regs):
        a, b = paired(runs, reg, l1[reg], l2[reg])
        n = a.size
        n_per.append(n)
        if n == 0:
            return not_tested(cid, text, f"no common trials for FS1 and FS2 in regime {reg}")
        lr = log_ratios(a, b)
        idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
        med[:, j] = np.median(lr[idx], axis=1)
    slope = (med - med.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
    n_min = min(n_per)
    ci_a = interval(slope, level, n=n_min)
    va = decide(ci_a, 0.0, ">")
    # (b) divergence at the highest scale, McNemar on the paired logs; (c) FS2's error there
    mx = runs  # has max_error (evaluate adds it)
    f2 = values(runs, hi_reg, l2[hi_reg]).to_numpy(dtype=float)
    ci_c = bootstrap(np.minimum(f2, CAP), rng, n_boot=N_BOOT, level=level)
    t = trial_table(mx, hi_reg, [l1[hi_reg], l2[hi_reg]], "max_error")
    e1, e2 = t[l1[hi_reg]].to_numpy(dtype=float), t[l2[hi_reg]].to_numpy(dtype=float)

    def part_b(d1, d2):
        mc = mcnemar(d1, d2, level)
        side = mc.direction(1 - level)
        return (FAILS if side == "b" else HOLDS if side == "a" else INCONCLUSIVE), mc

    def absolute(thr):
        vb, _ = part_b(e1 > thr, e2 > thr)
        vc = decide(ci_c, thr, "<=")
        return FAILS if FAILS in (va, vb, vc) else HOLDS if (va == HOLDS and vc == HOLDS) else INCONCLUSIVE

    rob_abs = robust_verdict(absolute, threshold) if np.isfinite(threshold) else None
    abs_v = rob_abs.verdict if rob_abs else va
    vb0, mc0 = part_b(e1 > threshold, e2 > threshold)
    detail = [
        f"(a) slope of the median paired ln(ATE FS1 / ATE FS2) against ln motion scale: {ci_a.fmt()} -> {va}",
        f"(b) divergence at {hi_reg} (x{scales[hi_reg]:g}), a = FS1, b = FS2, threshold {threshold:g} m: "
        f"{mc0.fmt()} -> {vb0 if mc0.discordant else 'no discordant logs, not informative'}",
        f"(c) FS2 median ATE at {hi_reg}: {ci_c.fmt()} m, threshold {threshold:g} m -> {decide(ci_c, threshold, '<=')}",
        "absolute criterion ((a), (b), (c) over the threshold range): "
        + (rob_abs.text("threshold", " m") if rob_abs else abs_v),
        "median paired ln(ATE FS1 / ATE FS2) per regime: " + ", ".join(
            f"{r} (x{scales[r]:g}): {med[0, j]:.3g} ({n_per[j]} trials)" for j, r in enumerate(regs)),
    ]
    # relative to the smoother on the same logs at the highest scale: excess error and relative divergence
    sm = smoother_label(runs, hi_reg)
    rel_v, rob_rel = None, None
    if sm is not None:
        tr2, a2, s2 = excess_error(runs, hi_reg, l2[hi_reg], sm)
        ts = trial_table(mx, hi_reg, [l1[hi_reg], l2[hi_reg], sm], "max_error")
        if a2.size >= 2 and len(ts) >= 2:
            ex2 = median_log_ratio(a2, s2, rng, N_BOOT, level)
            _, a1, s1 = excess_error(runs, hi_reg, l1[hi_reg], sm)
            ex1 = median_log_ratio(a1, s1, rng, N_BOOT, level) if a1.size >= 2 else None
            r1, r2, rs = (ts[c].to_numpy(dtype=float) for c in (l1[hi_reg], l2[hi_reg], sm))

            def rel_div(a_, kk):
                with np.errstate(invalid="ignore"):
                    return np.where(np.isinf(a_) & np.isinf(rs), False, a_ > kk * rs)

            def relative(kk):
                vb, _ = part_b(rel_div(r1, kk), rel_div(r2, kk))
                vc = decide(ex2, float(np.log(kk)), "<=")
                return FAILS if FAILS in (va, vb, vc) else HOLDS if (va == HOLDS and vc == HOLDS) else INCONCLUSIVE

            rob_rel = robust_verdict(relative, k)
            rel_v = rob_rel.verdict
            _, mck = part_b(rel_div(r1, k), rel_div(r2, k))
            detail += [
                f"(b') relative divergence at {hi_reg} (max position error > {k:g} x the smoother's, same log), "
                f"a = FS1, b = FS2: {mck.fmt()}",
                f"(c') FS2 excess error at {hi_reg}, median ln(ATE FS2 / ATE {sm}): {ex2.fmt()} "
                f"(x{np.exp(ex2.estimate):.3g}), bound ln {k:g} = {np.log(k):.3g}"
                + (f"; FS1: {ex1.fmt()} (x{np.exp(ex1.estimate):.3g})" if ex1 else ""),
                "relative criterion ((a), (b'), (c') over the k range): " + rob_rel.text("k"),
            ]
    else:
        detail.append(f"no smoother on {hi_reg}: the relative criterion is not judged")
    verdict, decided = final(abs_v, rel_v)
    return ClaimResult(cid, text, verdict,
                       statistic=f"slope of median ln(ATE FS1-M{m} / ATE FS2-M{m}-{weighting}) vs ln motion scale",
                       estimate=ci_a.estimate, ci=(ci_a.lo, ci_a.hi),
                       criterion="(a) > 0 and FS2 bounded at the highest scale ((c) ATE below threshold / (c') "
                                 "excess error below k), divergence ((b) / (b')) not against FS2",
                       details=detail, decided_by=decided,
                       criteria={"absolute": abs_v, "relative": rel_v},
                       conditions=conditions(runs, regs, [*l1.values(), *l2.values()], n_min,
                                              divergence_threshold=threshold, relative_divergence=k))


@judges("2", TEXT, needs="FS1 and FS2 at a common particle count on two or more motion-noise scales with nominal "
        "sensor noise")
def _judge2(ctx: ClaimContext, rng, claim: Claim) -> list[ClaimResult]:
    runs = ctx.runs
    weightings = [DEFAULT_WEIGHTING]
    present = set(runs.loc[runs.estimator == "fastslam2", "weighting"].dropna())
    weightings += sorted(present - {DEFAULT_WEIGHTING})
    rng2 = [np.random.default_rng(s) for s in np.random.SeedSequence([ctx.seed, 2]).spawn(len(weightings))]
    return [claim2(runs, r, ctx.divergence_threshold, w, ctx.relative_divergence, ctx.level)
            for r, w in zip(rng2, weightings, strict=True)]
