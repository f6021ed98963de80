"""The seed paper's claims, each judged from a sweep's results with a seeded bootstrap interval.

Every verdict is computed from ``runs`` / ``series`` (the store's tables, :mod:`validation.schema`);
nothing is hard-coded. A claim is

- "holds" when the interval of its statistic lies on the claimed side of the criterion,
- "does not hold" when it lies entirely on the other side,
- "inconclusive" when it straddles the criterion,
- "not tested" when the sweep lacks the estimators or regimes the claim needs (the reason is given).

Intervals (issue 11): a comparison of two estimators is paired by log (trial): the median over trials
of ``ln(ATE_a / ATE_b)`` with the exact sign-test interval of the median of the paired log ratios
(:func:`validation.judge.stats.median_log_ratio`), and for divergence McNemar's discordant counts (logs
on which only one of the two diverged) with the exact binomial test. Other statistics (slopes, single
medians) use the percentile bootstrap over trials, ``N_BOOT`` resamples at level ``LEVEL`` from
``numpy.random.default_rng(seed)``, resampling paired estimators with the same trial indices.
A divergence verdict must hold at every threshold of [0.5x, 2x] the configured one (13 thresholds),
else it is "threshold-dependent" with the range where it holds. Claims 2 and 3 are judged on the
absolute threshold and relative to the smoother on the same log (excess error ``ATE / ATE_smoother``,
relative divergence ``max error > k x the smoother's``); the relative criterion decides where the
smoother ran (``decided_by`` says so, ``criteria`` gives both verdicts). Accuracy is the raw ATE (RMSE
of the position error over all epochs, the start pose being known); an undefined error (non-finite
output) counts as +inf, capped at ``CAP`` m
where a logarithm is taken.

The claims (entries of the registry :data:`CLAIMS`) and their criteria:

1. FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal). Statistic: median paired
   ln(ATE FS2-100 / ATE FS1-1000). Holds if its upper bound <= ln(1 + ``MARGIN``) (non-inferiority),
   does not hold if its lower bound > ln(1 + ``MARGIN``).
2. As motion noise grows relative to measurement noise, FS1's error and divergence rate grow faster
   than FS2's, and FS2's error stays bounded. Over the regimes with nominal sensor noise (the ladder,
   ``high_motion``, ``very_high_motion``), at 100 particles (or the largest count both have):
   (a) slope of log median ATE against log motion scale, FS1 minus FS2: holds if > 0;
   (b) slope of the divergence rate against log motion scale, FS1 minus FS2: counts against the
   claim only if significantly < 0 (no divergences at all is not informative);
   (c) FS2's median ATE at the highest scale below the divergence threshold.
   Holds if (a) and (c) hold and (b) is not contradicted; does not hold if any part does not hold.
   One row per FS2 weighting present.
3. FS2 converges with a single particle (nominal): divergence rate of FS2-1 (Wilson interval) at most
   ``MAX_DIVERGENCE_SINGLE`` and its median ATE below the divergence threshold. (With 12 seeds and no
   divergence the Wilson upper bound is 0.24, so the nightly profile can conclude.)
4. The smoother is consistent and the most accurate (nominal): (a) share of epochs whose ANEES lies in
   the chi-square band at least ``MIN_SHARE_IN_BAND``; (b) ratio of median ATEs smoother / X at most
   1 + ``MARGIN`` for every other estimator X (iSAM2 included: it reports its filtered poses, the
   incremental estimate at each epoch).
5. Filters become optimistic over long runs: over FS1, FS2 and EKF on nominal, the share of epochs
   whose ANEES lies above the band, last third of the run minus first third (mean over the filters):
   holds if > 0, does not hold if <= 0.

6. Under ambiguity and clutter, FastSLAM's per-particle association degrades less than the EKF's
   single hypothesis (issue 13). Per regime whose runs have unknown association (some run with an
   association error rate: ``cluttered``, ``ambiguous``, inline regimes with clutter), the FastSLAM
   configuration with ``association = "ml"`` (FS2 before FS1, 100 particles if present) against the
   better (lower median ATE) of the EKF's ``nn`` / ``jcbb``, paired per trial: (a) the median over
   trials of the EKF's excess ATE over the smoother on the same log minus FastSLAM's (holds if > 0;
   without the smoother in that regime, the raw ATEs); (b) the median difference of the association
   error rates, EKF minus FastSLAM (holds if > 0). Holds if both hold, does not hold if either does
   not. One row per such regime.

Shares of epochs relative to the ANEES band (claims 4 and 5) get a moving-block bootstrap over epochs
(``block_means``) instead: the ANEES is an average over all runs, and resampling the runs would change
its variance and so bias the shares.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from validation.encoding import json_number
from validation.judge.metrics import DEFAULT_DIVERGENCE_THRESHOLD
from validation.results import (
    CAP,
    DEFAULT_RELATIVE_DIVERGENCE,
    DEFAULT_WEIGHTING,
    NOMINAL,
    degraded,
    excess_error,
    ladder_regimes,
    nees_matrix,
    paired,
    pick_label,
    prepare_runs,
    relative_diverged,
    trial_table,
    values,
    with_max_error,
)

from .consistency import consistency, epoch_shares
from .stats import (
    DEFAULT_LEVEL,
    Interval,
    binomial,
    bootstrap,
    log_ratios,
    mcnemar,
    median_log_ratio,
    paired_bootstrap,
    threshold_grid,
)

HOLDS, FAILS, INCONCLUSIVE, NOT_TESTED = "holds", "does not hold", "inconclusive", "not tested"
#: a divergence verdict that holds over part of [0.5x, 2x] of its threshold only
THRESHOLD_DEPENDENT = "threshold-dependent"
VERDICTS = (HOLDS, FAILS, INCONCLUSIVE, THRESHOLD_DEPENDENT, NOT_TESTED)
LEVEL = DEFAULT_LEVEL
N_BOOT = 2000
MARGIN = 0.10
MAX_DIVERGENCE_SINGLE = 0.25
MIN_SHARE_IN_BAND = 0.8
NEES_ALPHA = 0.05
FILTERS = ("fastslam1", "fastslam2", "ekf")
SMOOTHERS = ("smoother", "isam2")


@dataclass
class ClaimResult:
    id: str
    claim: str
    verdict: str
    statistic: str = ""
    estimate: float = float("nan")
    ci: tuple = (float("nan"), float("nan"))
    criterion: str = ""
    reason: str = ""
    details: list = field(default_factory=list)
    decided_by: str = ""  # which criterion decided the verdict (claims 2 and 3: relative or absolute)
    criteria: dict = field(default_factory=dict)  # verdict per criterion ("absolute", "relative")
    conditions: dict = field(default_factory=dict)  # course, scales, M, seeds, thresholds (_conditions)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["estimate"] = json_number(self.estimate)
        d["ci"] = [json_number(x) for x in self.ci]
        return d




def _not_tested(cid, text, reason):
    return ClaimResult(cid, text, NOT_TESTED, reason=reason)


def decide(ci: Interval, threshold: float, claimed: str = ">") -> str:
    """Verdict of "statistic <claimed> threshold" from its interval."""
    lo, hi = ci.lo, ci.hi
    if np.isnan(lo) or np.isnan(hi):
        return INCONCLUSIVE
    if claimed == ">":
        return HOLDS if lo > threshold else FAILS if hi <= threshold else INCONCLUSIVE
    if claimed == "<=":
        return HOLDS if hi <= threshold else FAILS if lo > threshold else INCONCLUSIVE
    if claimed == ">=":
        return HOLDS if lo >= threshold else FAILS if hi < threshold else INCONCLUSIVE
    raise ValueError(claimed)


def combine(verdicts) -> str:
    verdicts = list(verdicts)
    if any(v == FAILS for v in verdicts):
        return FAILS
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    return INCONCLUSIVE


# ---------------------------------------------------------------------------------------------------
# Selecting runs


def anees(nees: np.ndarray, dof: int = 3, alpha: float = NEES_ALPHA):
    """ANEES per epoch over the runs (rows) of ``nees`` and the band, per validation.judge.consistency
    (runs with an undefined NEES at an epoch are left out there).

    Returns (anees, lower, upper) over the epochs where some run is defined.
    """
    c = consistency(nees, dof, alpha)
    has = c.n_runs > 0
    return c.anees[has], c.lower[has], c.upper[has]


def block_means(indicator: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT, block: int | None = None):
    """Moving-block bootstrap of the mean of a per-epoch series (row 0: the series' own mean).

    Used for shares of epochs in/above the ANEES band: the ANEES is kept over all N runs (resampling
    runs would change its variance and so bias the shares), and the epochs, which are autocorrelated,
    are resampled in blocks of ``block`` (default: a tenth of the series) consecutive epochs.
    """
    x = np.asarray(indicator, dtype=float)
    k = x.size
    b = max(1, int(np.ceil(k / 10))) if block is None else max(1, min(int(block), k))
    n_blocks = int(np.ceil(k / b))
    starts = rng.integers(0, k - b + 1, size=(n_boot, n_blocks))
    idx = (starts[:, :, None] + np.arange(b)).reshape(n_boot, -1)[:, :k]
    return np.concatenate([[x.mean()], x[idx].mean(axis=1)])


def _interval(boot_with_point: np.ndarray, level=None, n=0) -> Interval:
    level = LEVEL if level is None else level
    b = np.asarray(boot_with_point, dtype=float)
    rest = b[1:][~np.isnan(b[1:])]
    if rest.size == 0:
        return Interval(float(b[0]), np.nan, np.nan, n)
    lo, hi = np.percentile(rest, [100 * (1 - level) / 2, 100 * (1 + level) / 2], method="nearest")
    return Interval(float(b[0]), float(lo), float(hi), n)


def _fmt_range(r) -> str:
    if r is None:
        return "nowhere"
    return f"= {r[0]:.3g}" if f"{r[0]:.3g}" == f"{r[1]:.3g}" else f"[{r[0]:.3g}, {r[1]:.3g}]"


@dataclass(frozen=True)
class Robust:
    """A threshold-based verdict judged over the grid of :func:`threshold_grid` around ``t0``."""

    verdict: str  # the verdict at every threshold of the grid, or THRESHOLD_DEPENDENT
    t0: float
    at: tuple  # ((threshold, verdict), ...)
    holds: tuple | None  # (lowest, highest) threshold of the grid at which it holds

    def text(self, what: str, unit: str = "") -> str:
        lo, hi = self.at[0][0], self.at[-1][0]
        if self.verdict != THRESHOLD_DEPENDENT:
            return f"{self.verdict} at every {what} in [{lo:.3g}, {hi:.3g}]{unit}"
        fails = [t for t, v in self.at if v == FAILS]
        one = fails and f"{fails[0]:.3g}" == f"{fails[-1]:.3g}"  # one threshold: not "12.5-12.5 m"
        nf = (f"; does not hold at {fails[0]:.3g}{unit}" if one else
              f"; does not hold at {fails[0]:.3g}-{fails[-1]:.3g}{unit}" if fails else "")
        rng = _fmt_range(self.holds) if self.holds else ""
        where = (f"holds for {what} {rng}{unit}" if rng.startswith("=") else f"holds for {what} in {rng}{unit}") \
            if self.holds else \
            f"holds at no {what} in [{lo:.3g}, {hi:.3g}]{unit}"
        return f"threshold-dependent: {where}{nf} (at {self.t0:g}{unit}: {dict(self.at).get(self.t0, '?')})"


def robust_verdict(judge: Callable[[float], str], t0: float) -> Robust:
    """``judge(t)`` over thresholds from 0.5 t0 to 2 t0: the common verdict if it is the same at all of
    them, else "threshold-dependent" with the range where it holds."""
    ts = threshold_grid(t0) if np.isfinite(t0) else np.array([t0])
    at = tuple((float(t), judge(float(t))) for t in ts)
    vs = {v for _, v in at}
    held = [t for t, v in at if v == HOLDS]
    holds = (held[0], held[-1]) if held else None
    return Robust(vs.pop() if len(vs) == 1 else THRESHOLD_DEPENDENT, float(t0), at, holds)


def _conditions(runs, regimes, labels, seeds: int, **thresholds) -> dict:
    """The conditions a verdict holds under (item 7 of issue 11): course, landmarks seen per epoch,
    sensor and motion scales, particle counts, seeds, thresholds."""
    r = runs[runs.regime.isin(list(regimes)) & runs.label.isin(list(labels))]
    out = {"course": sorted({str(c) for c in r["course"].dropna()}) if "course" in r else [],
           "regimes": list(regimes),
           "sensor_scale": sorted({float(x) for x in r["sensor_scale"].dropna()}) if "sensor_scale" in r else [],
           "motion_scale": sorted({float(x) for x in r["motion_scale"].dropna()}) if "motion_scale" in r else [],
           "n_particles": sorted({int(x) for x in r["n_particles"].dropna()}),
           "labels": list(dict.fromkeys(labels)), "seeds": int(seeds)}
    if "n_nis" in r and "n_epochs" in r:
        ep = pd.to_numeric(r["n_epochs"], errors="coerce").replace(0, np.nan)
        e = pd.to_numeric(r["n_nis"], errors="coerce") / ep
        e = e[np.isfinite(e.to_numpy(dtype=float))]
        if len(e):
            out["landmarks_reobserved_per_epoch"] = round(float(np.median(e)), 3)
    out.update({k: json_number(v) for k, v in thresholds.items()})
    return out


def conditions_text(c: dict) -> str:
    if not c:
        return ""
    parts = []
    if c.get("course"):
        parts.append("course " + ", ".join(c["course"]))
    if "landmarks_reobserved_per_epoch" in c:
        parts.append(f"{c['landmarks_reobserved_per_epoch']:g} landmarks re-observed per epoch")
    for k, name in (("sensor_scale", "sensor scale"), ("motion_scale", "motion scale"), ("n_particles", "M")):
        if c.get(k):
            parts.append(f"{name} {', '.join(f'{x:g}' for x in c[k])}")
    parts.append(f"{c.get('seeds', 0)} seeds")
    for k, name in (("divergence_threshold", "divergence threshold {} m"),
                    ("relative_divergence", "relative divergence k = {}"), ("margin", "margin {}")):
        if c.get(k) is not None:
            parts.append(name.format(f"{c[k]:g}"))
    return "; ".join(parts)


# ---------------------------------------------------------------------------------------------------
# The claims


def _smoother_label(runs, regime):
    return pick_label(runs, "smoother", regime=regime)


def claim1(runs, rng) -> ClaimResult:
    text = CLAIMS["1"].text
    if NOMINAL not in set(runs["regime"]):
        return _not_tested("1", text, "no nominal regime in the sweep")
    fs2 = pick_label(runs, "fastslam2", 100, DEFAULT_WEIGHTING, NOMINAL) or pick_label(runs, "fastslam2", 100,
                                                                                        regime=NOMINAL)
    fs1 = pick_label(runs, "fastslam1", 1000, regime=NOMINAL)
    missing = [n for n, lab in (("FS2 with 100 particles", fs2), ("FS1 with 1000 particles", fs1)) if lab is None]
    if missing:
        return _not_tested("1", text, f"no {' and no '.join(missing)} on nominal with finished runs in the sweep")
    a, b = paired(runs, NOMINAL, fs2, fs1)
    if a.size < 2:
        return _not_tested("1", text, "fewer than two common trials")
    ci = median_log_ratio(a, b, rng, N_BOOT, LEVEL)
    crit = float(np.log1p(MARGIN))
    verdict = decide(ci, crit, "<=")
    da, db = paired(runs, NOMINAL, fs2, fs1, "diverged")
    mc = mcnemar(da, db, LEVEL)
    return ClaimResult("1", text, verdict, statistic=f"median ln(ATE {fs2} / ATE {fs1}) (paired)",
                       estimate=ci.estimate, ci=(ci.lo, ci.hi),
                       criterion=f"upper bound <= ln(1 + {MARGIN:g}) = {crit:.3g}",
                       details=[f"{fs2}: median ATE {np.median(a):.3g} m; {fs1}: {np.median(b):.3g} m "
                                f"over {a.size} paired trials; ratio on the typical log exp(median) = "
                                f"{np.exp(ci.estimate):.3g} [{np.exp(ci.lo):.3g}, {np.exp(ci.hi):.3g}]",
                                f"divergence, a = {fs2}, b = {fs1}: {mc.fmt()}"],
                       decided_by="paired log ratio of ATE",
                       conditions=_conditions(runs, [NOMINAL], [fs2, fs1], a.size, margin=MARGIN))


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


def _final(abs_v: str, rel_v: str | None) -> tuple[str, str]:
    """(verdict, which criterion decided): the smoother-relative criterion decides when it could be
    judged (the smoother's error is what the data allow), else the absolute threshold."""
    if rel_v is None:
        return abs_v, "absolute threshold (no smoother on these logs)"
    if rel_v == abs_v:
        return rel_v, "relative to the smoother and absolute threshold agree"
    return rel_v, f"relative to the smoother (the absolute threshold says: {abs_v})"


def claim2(runs, rng, threshold: float, weighting: str, k: float = DEFAULT_RELATIVE_DIVERGENCE) -> ClaimResult:
    text = f"{CLAIMS['2'].text} ({weighting} weighting of FS2)"
    cid = "2" if weighting == DEFAULT_WEIGHTING else f"2-{weighting}"
    lad = ladder_regimes(runs)
    usable = [reg for reg in lad["regime"]
              if not runs[(runs.regime == reg) & (runs.estimator == "fastslam1")].empty
              and not runs[(runs.regime == reg) & (runs.estimator == "fastslam2")].empty]
    sub = lad[lad.regime.isin(usable)]
    pair = _ladder_pair(runs, list(sub.regime), weighting) if sub["motion_scale"].nunique() >= 2 else None
    if pair is None:
        return _not_tested(cid, text, f"needs FS1 and FS2 ({weighting}) at a common particle count on at least "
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
            return _not_tested(cid, text, f"no common trials for FS1 and FS2 in regime {reg}")
        lr = log_ratios(a, b)
        idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
        med[:, j] = np.median(lr[idx], axis=1)
    slope = (med - med.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
    n_min = min(n_per)
    ci_a = _interval(slope, n=n_min)
    va = decide(ci_a, 0.0, ">")
    # (b) divergence at the highest scale, McNemar on the paired logs; (c) FS2's error there
    mx = runs  # has max_error (evaluate adds it)
    f2 = values(runs, hi_reg, l2[hi_reg]).to_numpy(dtype=float)
    ci_c = bootstrap(np.minimum(f2, CAP), rng, n_boot=N_BOOT, level=LEVEL)
    t = trial_table(mx, hi_reg, [l1[hi_reg], l2[hi_reg]], "max_error")
    e1, e2 = t[l1[hi_reg]].to_numpy(dtype=float), t[l2[hi_reg]].to_numpy(dtype=float)

    def part_b(d1, d2):
        mc = mcnemar(d1, d2, LEVEL)
        side = mc.direction(1 - LEVEL)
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
    sm = _smoother_label(runs, hi_reg)
    rel_v, rob_rel = None, None
    if sm is not None:
        tr2, a2, s2 = excess_error(runs, hi_reg, l2[hi_reg], sm)
        ts = trial_table(mx, hi_reg, [l1[hi_reg], l2[hi_reg], sm], "max_error")
        if a2.size >= 2 and len(ts) >= 2:
            ex2 = median_log_ratio(a2, s2, rng, N_BOOT, LEVEL)
            _, a1, s1 = excess_error(runs, hi_reg, l1[hi_reg], sm)
            ex1 = median_log_ratio(a1, s1, rng, N_BOOT, LEVEL) if a1.size >= 2 else None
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
    verdict, decided = _final(abs_v, rel_v)
    return ClaimResult(cid, text, verdict,
                       statistic=f"slope of median ln(ATE FS1-M{m} / ATE FS2-M{m}-{weighting}) vs ln motion scale",
                       estimate=ci_a.estimate, ci=(ci_a.lo, ci_a.hi),
                       criterion="(a) > 0 and FS2 bounded at the highest scale ((c) ATE below threshold / (c') "
                                 "excess error below k), divergence ((b) / (b')) not against FS2",
                       details=detail, decided_by=decided,
                       criteria={"absolute": abs_v, "relative": rel_v},
                       conditions=_conditions(runs, regs, [*l1.values(), *l2.values()], n_min,
                                              divergence_threshold=threshold, relative_divergence=k))


def claim3(runs, rng, threshold: float, k: float = DEFAULT_RELATIVE_DIVERGENCE) -> ClaimResult:
    text = CLAIMS["3"].text
    if NOMINAL not in set(runs["regime"]):
        return _not_tested("3", text, "no nominal regime in the sweep")
    lab = pick_label(runs, "fastslam2", 1, DEFAULT_WEIGHTING, NOMINAL) or pick_label(runs, "fastslam2", 1,
                                                                                      regime=NOMINAL)
    if lab is None:
        return _not_tested("3", text, "no FS2 with 1 particle on nominal with finished runs in the sweep")
    mx = values(runs, NOMINAL, lab, "max_error").to_numpy(dtype=float)
    ate = values(runs, NOMINAL, lab).to_numpy(dtype=float)
    med = bootstrap(ate, rng, n_boot=N_BOOT, level=LEVEL)

    def absolute(thr):
        div = mx > thr
        rate = binomial(int(div.sum()), div.size, method="wilson", level=LEVEL)
        return combine([decide(rate, MAX_DIVERGENCE_SINGLE, "<="), decide(med, thr, "<=")])

    div = mx > threshold
    rate = binomial(int(div.sum()), div.size, method="wilson", level=LEVEL)
    rob_abs = robust_verdict(absolute, threshold) if np.isfinite(threshold) else None
    abs_v = rob_abs.verdict if rob_abs else decide(rate, MAX_DIVERGENCE_SINGLE, "<=")
    details = [f"{lab}: {int(div.sum())}/{div.size} diverged (max position error > {threshold:g} m), rate "
               f"{rate.fmt()} (Wilson), bound {MAX_DIVERGENCE_SINGLE:g}",
               f"median ATE {med.fmt()} m, threshold {threshold:g} m",
               "absolute criterion over the threshold range: "
               + (rob_abs.text("threshold", " m") if rob_abs else abs_v)]
    fs1 = pick_label(runs, "fastslam1", 1, regime=NOMINAL)
    if fs1:
        t = trial_table(runs, NOMINAL, [lab, fs1], "max_error")
        mc = mcnemar(t[lab].to_numpy() > threshold, t[fs1].to_numpy() > threshold, LEVEL)
        details.append(f"for comparison, divergence a = {lab}, b = {fs1}: {mc.fmt()}; {fs1} median ATE "
                       f"{np.median(values(runs, NOMINAL, fs1).to_numpy(dtype=float)):.3g} m")
    sm = _smoother_label(runs, NOMINAL)
    rel_v, est, ci, stat = None, rate.estimate, (rate.lo, rate.hi), f"divergence rate of {lab}"
    if sm is not None:
        _, a, s = excess_error(runs, NOMINAL, lab, sm)
        tr, flags = relative_diverged(runs, NOMINAL, lab, sm, k)
        if a.size >= 2:
            ex = median_log_ratio(a, s, rng, N_BOOT, LEVEL)
            t = trial_table(runs, NOMINAL, [lab, sm], "max_error")
            ra, rs = t[lab].to_numpy(dtype=float), t[sm].to_numpy(dtype=float)

            def relative(kk):
                with np.errstate(invalid="ignore"):
                    f = np.where(np.isinf(ra) & np.isinf(rs), False, ra > kk * rs)
                r = binomial(int(f.sum()), f.size, method="wilson", level=LEVEL)
                return combine([decide(r, MAX_DIVERGENCE_SINGLE, "<="), decide(ex, float(np.log(kk)), "<=")])

            rob_rel = robust_verdict(relative, k)
            rel_v = rob_rel.verdict
            rrate = binomial(int(flags.sum()), flags.size, method="wilson", level=LEVEL)
            details += [f"relative divergence (max position error > {k:g} x {sm}'s on the same log): "
                        f"{int(flags.sum())}/{flags.size}, rate {rrate.fmt()} (Wilson)",
                        f"excess error, median ln(ATE {lab} / ATE {sm}): {ex.fmt()} (x{np.exp(ex.estimate):.3g}), "
                        f"bound ln {k:g} = {np.log(k):.3g}",
                        "relative criterion over the k range: " + rob_rel.text("k")]
            est, ci, stat = rrate.estimate, (rrate.lo, rrate.hi), f"relative divergence rate of {lab} (k = {k:g})"
    verdict, decided = _final(abs_v, rel_v)
    if rel_v is None:
        est, ci = rate.estimate, (rate.lo, rate.hi)
    return ClaimResult("3", text, verdict, statistic=stat, estimate=est, ci=ci,
                       criterion=f"divergence rate upper bound <= {MAX_DIVERGENCE_SINGLE:g} and median error below the "
                                 "threshold (absolute: ATE < threshold; relative: excess error < k), over [0.5x, 2x]",
                       details=details, decided_by=decided, criteria={"absolute": abs_v, "relative": rel_v},
                       conditions=_conditions(runs, [NOMINAL], [lab], int(mx.size), divergence_threshold=threshold,
                                              relative_divergence=k))


def _runs_share(mat_flags: np.ndarray, defined: np.ndarray, rng, cols=None):
    """Share of the defined (run, epoch) cells flagged, with the bootstrap over runs (rows): row 0 the
    share itself. ``cols``: restrict to these epochs."""
    f = mat_flags if cols is None else mat_flags[:, cols]
    d = defined if cols is None else defined[:, cols]
    num, den = f.sum(axis=1).astype(float), d.sum(axis=1).astype(float)
    n = num.size
    idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
    with np.errstate(invalid="ignore", divide="ignore"):
        return num[idx].sum(axis=1) / den[idx].sum(axis=1)


def claim4(runs, series, rng) -> ClaimResult:
    text = CLAIMS["4"].text
    if NOMINAL not in set(runs["regime"]):
        return _not_tested("4", text, "no nominal regime in the sweep")
    sm = pick_label(runs, "smoother", regime=NOMINAL)
    if sm is None:
        return _not_tested("4", text, "no smoother on nominal with finished runs in the sweep")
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
            ci_a = _interval(_runs_share(sh.inside_cells, sh.defined_cells, rng), n=n_runs)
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
        r = median_log_ratio(a, b, rng, N_BOOT, LEVEL)
        v = decide(r, crit, "<=")
        verdicts.append(v)
        details.append(f"(b) median paired ln(ATE {sm} / ATE {lab}): {r.fmt()} (x{np.exp(r.estimate):.3g}) -> {v}")
    return ClaimResult("4", text, combine(verdicts), statistic=f"share of NEES inside the band ({sm})",
                       estimate=np.nan if est is None else est, ci=ci or (np.nan, np.nan),
                       criterion=f"(a) lower bound >= {MIN_SHARE_IN_BAND:g}; (b) every median paired log ratio's "
                                 f"upper bound <= ln(1 + {MARGIN:g}) = {crit:.3g}", details=details,
                       decided_by="(a) NEES shares and (b) paired log ratios, all must hold",
                       conditions=_conditions(runs, [NOMINAL], [sm, *others], n_runs, margin=MARGIN))


def claim5(runs, series, rng) -> ClaimResult:
    text = CLAIMS["5"].text
    if series is None or series.empty:
        return _not_tested("5", text, "no per-epoch series in the sweep")
    regime = NOMINAL if NOMINAL in set(runs["regime"]) else None
    if regime is None:
        return _not_tested("5", text, "no nominal regime in the sweep")
    labels = sorted(set(runs.loc[(runs.regime == regime) & runs.estimator.isin(FILTERS), "label"]))
    labels = [lab for lab in labels if not runs.loc[runs.label == lab, "params"].map(degraded).any()] \
        if "params" in runs else labels
    mats = {}
    for lab in labels:
        trials, epochs, m = nees_matrix(series, regime, lab)
        if m.shape[0] >= 2 and m.shape[1] >= 6:
            mats[lab] = (trials, m)
    if not mats:
        return _not_tested("5", text, "no filter (FS1, FS2, EKF) with per-epoch NEES over two or more runs on nominal")
    diffs = []
    details = []
    for lab, (_trials, m) in mats.items():
        sh = epoch_shares(m, 3, NEES_ALPHA)
        k = m.shape[1]
        third = k // 3
        first, last = np.arange(third), np.arange(k - third, k)
        sub = np.random.default_rng(rng.integers(2 ** 63))
        d_last = _runs_share(sh.above_cells, sh.defined_cells, sub, last)
        sub = np.random.default_rng(rng.integers(2 ** 63))
        d_first = _runs_share(sh.above_cells, sh.defined_cells, sub, first)
        d = d_last - d_first
        diffs.append(d)
        ci = _interval(d, n=m.shape[0])
        details.append(f"{lab}: share of (run, epoch) NEES above the single-run band, last third {d_last[0]:.2f} vs "
                       f"first third {d_first[0]:.2f}, difference {ci.fmt()} ({m.shape[0]} runs; overall below "
                       f"{sh.share_below:.2f}, inside {sh.share_inside:.2f}, above {sh.share_above:.2f})")
    n = min(m.shape[0] for _, m in mats.values())
    pooled = _interval(np.mean(diffs, axis=0), n=n)
    verdict = decide(pooled, 0.0, ">")
    return ClaimResult("5", text, verdict, statistic=f"share of NEES above the band, last third minus first third, "
                                                     f"mean over {len(mats)} filters",
                       estimate=pooled.estimate, ci=(pooled.lo, pooled.hi), criterion="lower bound > 0",
                       details=details, decided_by="NEES shares above the band (bootstrap over runs)",
                       conditions=_conditions(runs, [regime], list(mats), n))


def _association(params) -> str:
    import json

    try:
        return json.loads(params).get("association", "known") if isinstance(params, str) else "known"
    except ValueError:
        return "known"


def _median_difference(a, b):
    with np.errstate(all="ignore"):
        return np.median(a - b, axis=-1)


def claim6(runs, rng) -> list[ClaimResult]:
    text = CLAIMS["6"].text
    if "association_error_rate" not in runs or "params" not in runs:
        return [_not_tested("6", text, "the sweep has no association metrics")]
    has = runs[np.isfinite(runs["association_error_rate"].astype(float))]
    regimes = sorted(set(has["regime"]))
    if not regimes:
        return [_not_tested("6", text, "no regime with unknown data association (association error rates)")]
    assoc = runs["params"].map(_association)
    out = []
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(int(rng.integers(2**63))).spawn(
        2 * len(regimes))]
    for i, reg in enumerate(regimes):
        r = runs[(runs["regime"] == reg)]
        a = assoc[r.index]

        def labels(est, mode, r=r, a=a):
            sel = r[(r["estimator"] == est) & (a == mode)]
            return sorted(set(sel["label"]))

        fs = []
        for est in ("fastslam2", "fastslam1"):
            labs = labels(est, "ml")
            if labs:
                m100 = [lab for lab in labs if (r.loc[r.label == lab, "n_particles"] == 100).all()]
                fs = m100 or labs
                break
        ekf = labels("ekf", "nn") + labels("ekf", "jcbb")
        if not fs or not ekf:
            out.append(_not_tested("6", text, f"{reg}: needs FastSLAM with association ml and the EKF with nn or "
                                              "jcbb"))
            continue
        fs_lab = fs[0]
        ekf_lab = min(ekf, key=lambda lab: float(np.median(values(runs, reg, lab))))
        smoother = pick_label(runs, "smoother", regime=reg)
        ate_f = values(runs, reg, fs_lab)
        ate_e = values(runs, reg, ekf_lab)
        common = ate_f.index.intersection(ate_e.index)
        if smoother is not None:
            ate_s = values(runs, reg, smoother)
            common = common.intersection(ate_s.index)
            ref = ate_s.loc[common].to_numpy(dtype=float)
        else:
            ref = np.zeros(len(common))
        if len(common) < 2:
            out.append(_not_tested("6", text, f"{reg}: fewer than two common trials"))
            continue
        ex_e = ate_e.loc[common].to_numpy(dtype=float) - ref
        ex_f = ate_f.loc[common].to_numpy(dtype=float) - ref
        ci_a = paired_bootstrap(ex_e, ex_f, rngs[2 * i], _median_difference, N_BOOT, LEVEL)
        ae_e = values(runs, reg, ekf_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        ae_f = values(runs, reg, fs_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        ci_b = paired_bootstrap(ae_e, ae_f, rngs[2 * i + 1], _median_difference, N_BOOT, LEVEL)
        va, vb = decide(ci_a, 0.0, ">"), decide(ci_b, 0.0, ">")
        what = "excess ATE over the smoother" if smoother is not None else "ATE (no smoother in this regime)"
        out.append(ClaimResult(
            "6", text, combine([va, vb]), statistic=f"{reg}: median {what}, {ekf_lab} minus {fs_lab}",
            estimate=ci_a.estimate, ci=(ci_a.lo, ci_a.hi), criterion="lower bounds > 0 (ATE and association error)",
            details=[f"(a) {what}: EKF minus FastSLAM {ci_a.estimate:.3g} m [{ci_a.lo:.3g}, {ci_a.hi:.3g}]: {va}",
                     f"(b) association error rate, EKF minus FastSLAM {ci_b.estimate:.3g} "
                     f"[{ci_b.lo:.3g}, {ci_b.hi:.3g}]: {vb}",
                     f"{len(common)} paired trials; EKF configuration {ekf_lab} (the better of nn/jcbb by median "
                     f"ATE)"]))
    return out


@dataclass(frozen=True)
class ClaimContext:
    """What a claim is judged on: the prepared runs, the per-epoch series, the sweep's settings."""

    runs: pd.DataFrame
    series: pd.DataFrame | None
    seed: int
    divergence_threshold: float
    relative_divergence: float = DEFAULT_RELATIVE_DIVERGENCE


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: its id and text, the data it needs (said when it is not tested) and its
    judge, ``judge(ctx, rng) -> [ClaimResult, ...]`` (one result, or one per variant, e.g. per FS2
    weighting)."""

    id: str
    text: str
    needs: str
    judge: Callable


#: The registry, in report order. Adding a claim is one entry here (the report, claims.json and the gate
#: pick it up). Each claim draws from its own stream: child i of ``SeedSequence(seed)`` for the i-th
#: entry, so appending a claim changes no existing claim's numbers.
CLAIMS: dict[str, Claim] = {}


def register(claim: Claim) -> Claim:
    if claim.id in CLAIMS:
        raise ValueError(f"claim {claim.id!r} is registered twice")
    CLAIMS[claim.id] = claim
    return claim


def _judge2(ctx: ClaimContext, rng) -> list[ClaimResult]:
    runs = ctx.runs
    weightings = [DEFAULT_WEIGHTING]
    present = set(runs.loc[runs.estimator == "fastslam2", "weighting"].dropna())
    weightings += sorted(present - {DEFAULT_WEIGHTING})
    rng2 = [np.random.default_rng(s) for s in np.random.SeedSequence([ctx.seed, 2]).spawn(len(weightings))]
    return [claim2(runs, r, ctx.divergence_threshold, w, ctx.relative_divergence)
            for r, w in zip(rng2, weightings, strict=True)]


register(Claim("1", 'FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal)',
               'FS2-100 and FS1-1000 on the nominal regime',
               lambda ctx, rng: [claim1(ctx.runs, rng)]))
register(Claim("2", "as motion noise grows relative to measurement noise, FS1's error and divergence rate grow "
               "faster than FS2's, and FS2's error stays bounded",
               'FS1 and FS2 at a common particle count on two or more motion-noise scales with nominal sensor noise',
               _judge2))
register(Claim("3", 'FS2 converges with a single particle (nominal)',
               'FS2-1 on the nominal regime',
               lambda ctx, rng: [claim3(ctx.runs, rng, ctx.divergence_threshold, ctx.relative_divergence)]))
register(Claim("4", 'the smoother is consistent (ANEES in the band) and the most accurate (nominal)',
               'the smoother and other estimators on nominal, per-epoch NEES series',
               lambda ctx, rng: [claim4(ctx.runs, ctx.series, rng)]))
register(Claim("5", 'filters become optimistic over long runs (share of epochs above the band grows with time)',
               'FS1/FS2/EKF on nominal with per-epoch NEES series over two or more runs',
               lambda ctx, rng: [claim5(ctx.runs, ctx.series, rng)]))


register(Claim("6", "under ambiguity and clutter, FastSLAM's per-particle association degrades less than the "
               "EKF's single hypothesis (excess ATE over the smoother, association error rate)",
               'FastSLAM with association ml and the EKF with nn or jcbb (and the smoother) on a cluttered or '
               'ambiguous regime',
               lambda ctx, rng: claim6(ctx.runs, rng)))


def evaluate(runs: pd.DataFrame, series: pd.DataFrame | None, seed: int = 0,
             divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
             relative_divergence: float = DEFAULT_RELATIVE_DIVERGENCE, level: float | None = None) -> list[ClaimResult]:
    """Every registered claim, in order; deterministic for a given ``seed``. ``level``: the intervals'
    confidence level (default ``LEVEL``, 95 %; ``sweep --until-decided`` passes its per-look level)."""
    global LEVEL
    if level is None or level == LEVEL:
        return _evaluate(runs, series, seed, divergence_threshold, relative_divergence)
    old, LEVEL = LEVEL, float(level)
    try:
        return _evaluate(runs, series, seed, divergence_threshold, relative_divergence)
    finally:
        LEVEL = old


def _evaluate(runs, series, seed, divergence_threshold, relative_divergence) -> list[ClaimResult]:
    runs = with_max_error(prepare_runs(runs), divergence_threshold)
    if runs.empty:
        return [_not_tested(c.id, c.text, "the sweep has no runs") for c in CLAIMS.values()]
    ctx = ClaimContext(runs, series, seed, divergence_threshold, relative_divergence)
    streams = np.random.SeedSequence(seed).spawn(len(CLAIMS))
    out = []
    for claim, ss in zip(CLAIMS.values(), streams, strict=True):
        out += claim.judge(ctx, np.random.default_rng(ss))
    return out
