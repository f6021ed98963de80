"""The seed paper's claims, each judged from a sweep's results with a seeded bootstrap interval.

Every verdict is computed from ``runs`` / ``series`` (the store's tables, :mod:`validation.schema`);
nothing is hard-coded. A claim is

- "holds" when the interval of its statistic lies on the claimed side of the criterion,
- "does not hold" when it lies entirely on the other side,
- "inconclusive" when it straddles the criterion,
- "not tested" when the sweep lacks the estimators or regimes the claim needs (the reason is given).

Intervals: percentile bootstrap over trials (seeds), ``N_BOOT`` resamples at level ``LEVEL`` from
``numpy.random.default_rng(seed)``. Estimators compared on the same trials are resampled with the same
trial indices (paired). Accuracy is the raw ATE (RMSE of the position error over all epochs, the
start pose being known); an undefined error (non-finite output) counts as +inf, capped at ``CAP`` m
where a logarithm is taken.

The claims (entries of the registry :data:`CLAIMS`) and their criteria:

1. FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal). Statistic: ratio of
   median ATEs FS2-100 / FS1-1000 (paired). Holds if its upper bound <= 1 + ``MARGIN``
   (non-inferiority), does not hold if its lower bound > 1 + ``MARGIN``.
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
    DEFAULT_WEIGHTING,
    NOMINAL,
    degraded,
    ladder_regimes,
    nees_matrix,
    paired,
    pick_label,
    prepare_runs,
    values,
)

from .consistency import consistency
from .stats import (
    DEFAULT_LEVEL,
    Interval,
    binomial,
    bootstrap,
    paired_bootstrap,
    ratio_of_medians,
)

HOLDS, FAILS, INCONCLUSIVE, NOT_TESTED = "holds", "does not hold", "inconclusive", "not tested"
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


def _interval(boot_with_point: np.ndarray, level=LEVEL, n=0) -> Interval:
    b = np.asarray(boot_with_point, dtype=float)
    rest = b[1:][~np.isnan(b[1:])]
    if rest.size == 0:
        return Interval(float(b[0]), np.nan, np.nan, n)
    lo, hi = np.percentile(rest, [100 * (1 - level) / 2, 100 * (1 + level) / 2], method="nearest")
    return Interval(float(b[0]), float(lo), float(hi), n)


# ---------------------------------------------------------------------------------------------------
# The claims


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
    ci = paired_bootstrap(a, b, rng, ratio_of_medians, N_BOOT, LEVEL)
    verdict = decide(ci, 1 + MARGIN, "<=")
    return ClaimResult("1", text, verdict, statistic=f"median ATE {fs2} / {fs1}", estimate=ci.estimate,
                       ci=(ci.lo, ci.hi), criterion=f"upper bound <= {1 + MARGIN:g}",
                       details=[f"{fs2}: median ATE {np.median(a):.3g} m; {fs1}: {np.median(b):.3g} m "
                                f"over {a.size} paired trials"])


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


def claim2(runs, rng, threshold: float, weighting: str) -> ClaimResult:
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
    # per regime paired samples, resampled independently per regime with shared indices for FS1/FS2
    med1 = np.empty((N_BOOT + 1, len(regs)))
    med2 = np.empty_like(med1)
    div1 = np.empty_like(med1)
    div2 = np.empty_like(med1)
    n_per = []
    for j, reg in enumerate(regs):
        a, b = paired(runs, reg, l1[reg], l2[reg])
        da, db = paired(runs, reg, l1[reg], l2[reg], "diverged")
        n = a.size
        n_per.append(n)
        if n == 0:
            return _not_tested(cid, text, f"no common trials for FS1 and FS2 in regime {reg}")
        idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
        med1[:, j] = np.median(np.minimum(a, CAP)[idx], axis=1)
        med2[:, j] = np.median(np.minimum(b, CAP)[idx], axis=1)
        div1[:, j] = da.astype(float)[idx].mean(axis=1)
        div2[:, j] = db.astype(float)[idx].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        y1, y2 = np.log(np.maximum(med1, 1e-12)), np.log(np.maximum(med2, 1e-12))
        slope1 = (y1 - y1.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
        slope2 = (y2 - y2.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
    jhi = regs.index(hi_reg)
    ddiv = ((div1 - div1.mean(axis=1, keepdims=True)) - (div2 - div2.mean(axis=1, keepdims=True))) @ xc / (xc @ xc)
    n_min = min(n_per)
    ci_a = _interval(slope1 - slope2, n=n_min)
    ci_b = _interval(ddiv, n=n_min)
    ci_c = _interval(med2[:, jhi], n=n_per[jhi])
    va = decide(ci_a, 0.0, ">")
    vb = FAILS if ci_b.hi < 0 else (HOLDS if ci_b.lo > 0 else INCONCLUSIVE)
    vc = decide(ci_c, threshold, "<=") if np.isfinite(threshold) else HOLDS
    verdict = FAILS if FAILS in (va, vb, vc) else HOLDS if (va == HOLDS and vc == HOLDS) else INCONCLUSIVE
    detail = [
        f"(a) slope of log median ATE vs log motion scale, FS1 - FS2: {ci_a.fmt()} -> {va} "
        f"(FS1 {_interval(slope1).fmt()}, FS2 {_interval(slope2).fmt()})",
        f"(b) slope of divergence rate vs log motion scale, FS1 - FS2: {ci_b.fmt()} -> "
        f"{'no divergences, not informative' if np.all(div1 == 0) and np.all(div2 == 0) else vb}",
        f"(c) FS2 median ATE at {hi_reg} (x{scales[hi_reg]:g}): {ci_c.fmt()} m, threshold {threshold:g} m -> {vc}",
        "median ATE / divergence rate per regime: " + ", ".join(
            f"{r} (x{scales[r]:g}): FS1 {med1[0, j]:.3g} m / {div1[0, j]:.2f}, "
            f"FS2 {med2[0, j]:.3g} m / {div2[0, j]:.2f}" for j, r in enumerate(regs)),
    ]
    return ClaimResult(cid, text, verdict, statistic=f"slope difference FS1-M{m} minus FS2-M{m}-{weighting}",
                       estimate=ci_a.estimate, ci=(ci_a.lo, ci_a.hi),
                       criterion="(a) > 0 and (c) below threshold, (b) not < 0", details=detail)


def claim3(runs, rng, threshold: float) -> ClaimResult:
    text = CLAIMS["3"].text
    if NOMINAL not in set(runs["regime"]):
        return _not_tested("3", text, "no nominal regime in the sweep")
    lab = pick_label(runs, "fastslam2", 1, DEFAULT_WEIGHTING, NOMINAL) or pick_label(runs, "fastslam2", 1,
                                                                                      regime=NOMINAL)
    if lab is None:
        return _not_tested("3", text, "no FS2 with 1 particle on nominal with finished runs in the sweep")
    div = values(runs, NOMINAL, lab, "diverged").to_numpy(dtype=bool)
    ate = values(runs, NOMINAL, lab).to_numpy(dtype=float)
    rate = binomial(int(div.sum()), div.size, method="wilson", level=LEVEL)
    med = bootstrap(ate, rng, n_boot=N_BOOT, level=LEVEL)
    v_div = decide(rate, MAX_DIVERGENCE_SINGLE, "<=")
    v_ate = decide(med, threshold, "<=") if np.isfinite(threshold) else HOLDS
    details = [f"{lab}: {int(div.sum())}/{div.size} diverged, rate {rate.fmt()} (Wilson) -> {v_div}",
               f"median ATE {med.fmt()} m, threshold {threshold:g} m -> {v_ate}"]
    fs1 = pick_label(runs, "fastslam1", 1, regime=NOMINAL)
    if fs1:
        d1 = values(runs, NOMINAL, fs1, "diverged").to_numpy(dtype=bool)
        details.append(f"for comparison {fs1}: {int(d1.sum())}/{d1.size} diverged, median ATE "
                       f"{np.median(values(runs, NOMINAL, fs1).to_numpy(dtype=float)):.3g} m")
    return ClaimResult("3", text, combine([v_div, v_ate]), statistic=f"divergence rate of {lab}",
                       estimate=rate.estimate, ci=(rate.lo, rate.hi),
                       criterion=f"upper bound <= {MAX_DIVERGENCE_SINGLE:g} and median ATE below threshold",
                       details=details)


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
    if series is None or series.empty:
        details.append("(a) no per-epoch series: consistency not tested")
        verdicts.append(INCONCLUSIVE)
    else:
        _, _, m = nees_matrix(series, NOMINAL, sm)
        if m.shape[0] < 2 or m.shape[1] == 0:
            details.append("(a) fewer than two runs with NEES: consistency not tested")
            verdicts.append(INCONCLUSIVE)
        else:
            ane, lo, hi = anees(m)
            inside = (ane >= lo) & (ane <= hi)
            ci_a = _interval(block_means(inside, rng), n=m.shape[0])
            va = decide(ci_a, MIN_SHARE_IN_BAND, ">=")
            verdicts.append(va)
            est, ci = ci_a.estimate, (ci_a.lo, ci_a.hi)
            details.append(f"(a) share of epochs with ANEES in the band (about "
                           f"[{np.median(lo):.3g}, {np.median(hi):.3g}])"
                           f" over {m.shape[0]} runs: {ci_a.fmt()} (above {np.mean(ane > hi):.2f}, below "
                           f"{np.mean(ane < lo):.2f}) -> {va}")
    others = sorted(set(runs.loc[(runs.regime == NOMINAL) & (runs.label != sm), "label"]))
    if not others:
        details.append("(b) no other estimator on nominal: accuracy not compared")
        verdicts.append(INCONCLUSIVE)
    for lab in others:
        a, b = paired(runs, NOMINAL, sm, lab)
        if a.size < 2:
            continue
        r = paired_bootstrap(a, b, rng, ratio_of_medians, N_BOOT, LEVEL)
        v = decide(r, 1 + MARGIN, "<=")
        verdicts.append(v)
        details.append(f"(b) median ATE {sm} / {lab}: {r.fmt()} -> {v}")
    return ClaimResult("4", text, combine(verdicts), statistic=f"share of epochs in band ({sm})",
                       estimate=np.nan if est is None else est, ci=ci or (np.nan, np.nan),
                       criterion=f"(a) lower bound >= {MIN_SHARE_IN_BAND:g}; (b) every ratio's upper bound "
                                 f"<= {1 + MARGIN:g}", details=details)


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
        ane, _lo, hi = anees(m)
        above = ane > hi
        third = above.size // 3
        d = block_means(above[-third:], rng) - block_means(above[:third], rng)
        diffs.append(d)
        ci = _interval(d, n=m.shape[0])
        details.append(f"{lab}: share of epochs above the band, last third {above[-third:].mean():.2f} vs first "
                       f"third {above[:third].mean():.2f}, difference {ci.fmt()} ({m.shape[0]} runs)")
    n = min(m.shape[0] for _, m in mats.values())
    pooled = _interval(np.mean(diffs, axis=0), n=n)
    verdict = decide(pooled, 0.0, ">")
    return ClaimResult("5", text, verdict, statistic=f"share above band, last third minus first third, mean over "
                                                     f"{len(mats)} filters",
                       estimate=pooled.estimate, ci=(pooled.lo, pooled.hi), criterion="lower bound > 0",
                       details=details)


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
    return [claim2(runs, r, ctx.divergence_threshold, w) for r, w in zip(rng2, weightings, strict=True)]


register(Claim("1", 'FS2 with 100 particles is at least as accurate as FS1 with 1000 (nominal)',
               'FS2-100 and FS1-1000 on the nominal regime',
               lambda ctx, rng: [claim1(ctx.runs, rng)]))
register(Claim("2", "as motion noise grows relative to measurement noise, FS1's error and divergence rate grow "
               "faster than FS2's, and FS2's error stays bounded",
               'FS1 and FS2 at a common particle count on two or more motion-noise scales with nominal sensor noise',
               _judge2))
register(Claim("3", 'FS2 converges with a single particle (nominal)',
               'FS2-1 on the nominal regime',
               lambda ctx, rng: [claim3(ctx.runs, rng, ctx.divergence_threshold)]))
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
             divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD) -> list[ClaimResult]:
    """Every registered claim, in order; deterministic for a given ``seed``."""
    runs = prepare_runs(runs)
    if runs.empty:
        return [_not_tested(c.id, c.text, "the sweep has no runs") for c in CLAIMS.values()]
    ctx = ClaimContext(runs, series, seed, divergence_threshold)
    streams = np.random.SeedSequence(seed).spawn(len(CLAIMS))
    out = []
    for claim, ss in zip(CLAIMS.values(), streams, strict=True):
        out += claim.judge(ctx, np.random.default_rng(ss))
    return out
