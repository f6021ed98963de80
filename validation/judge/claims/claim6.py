"""Claim 6: under ambiguity and clutter, FastSLAM's per-particle association degrades less than the
EKF's single hypothesis.

Per regime whose runs have unknown association (some run with an association error rate), the
FastSLAM configuration with ``association = "ml"`` (FS2 before FS1, 100 particles if present) against
every EKF variant present with ``nn`` / ``jcbb`` (all of them, not the one that looks best on these
data), paired per trial: (a) the EKF's excess ATE over the smoother on the same log minus FastSLAM's
(without the smoother in that regime, the raw ATEs; an unbounded error against an unbounded one is a
tie, 0); (b) the difference of the association error rates, EKF minus FastSLAM. Each median paired
difference gets the exact sign-test interval at the Bonferroni level over the EKF variants. Holds if
both lower bounds are > 0 against every variant, does not hold if the claim does not hold against
some variant. One result per such regime."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import pick_label, values
from validation.stats import as_finite_or_inf, look_level, median_interval

from .verdicts import FAILS, HOLDS, INCONCLUSIVE, Claim, ClaimContext, ClaimResult, combine, decide, judges


def _association(params) -> str:
    import json

    try:
        return json.loads(params).get("association", "known") if isinstance(params, str) else "known"
    except ValueError:
        return "known"


def _median_difference(a, b):
    with np.errstate(all="ignore"):
        return np.median(a - b, axis=-1)


@judges("6", "under ambiguity and clutter, FastSLAM's per-particle association degrades less than the EKF's single "
        "hypothesis (excess ATE over the smoother, association error rate)",
        needs="FastSLAM with association ml and the EKF with nn or jcbb (and the smoother) on a cluttered or "
              "ambiguous regime")
def claim6(ctx: ClaimContext, rng, claim: Claim) -> list[ClaimResult]:
    runs, level = ctx.runs, ctx.level
    if "association_error_rate" not in runs or "params" not in runs:
        return [claim.not_tested("the sweep has no association metrics")]
    has = runs[np.isfinite(runs["association_error_rate"].astype(float))]
    regimes = sorted(set(has["regime"]))
    if not regimes:
        return [claim.not_tested("no regime with unknown data association (association error rates)")]
    assoc = runs["params"].map(_association)
    out = []
    for reg in regimes:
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
            out.append(claim.not_tested(f"{reg}: needs FastSLAM with association ml and the EKF with nn or jcbb"))
            continue
        out.append(_judge_regime(runs, reg, fs[0], ekf, level, claim))
    return out


def tied_differences(a, b) -> np.ndarray:
    """Per log ``a - b`` with an undefined value (NaN) counted as +inf and +inf against +inf a tie (0)."""
    a, b = as_finite_or_inf(a), as_finite_or_inf(b)
    with np.errstate(invalid="ignore"):
        d = a - b
    d[np.isinf(a) & np.isinf(b) & (np.sign(a) == np.sign(b))] = 0.0
    return d


def _judge_regime(runs, reg: str, fs_lab: str, ekf_labels: list, level: float, claim: Claim) -> ClaimResult:
    """FastSLAM ``fs_lab`` against every EKF variant in ``ekf_labels`` on regime ``reg``, each at the
    Bonferroni level 1 - (1 - level) / (number of variants): holds if it holds against every variant,
    does not hold if it does not against any."""
    smoother = pick_label(runs, "smoother", regime=reg)
    what = "excess ATE over the smoother" if smoother is not None else "ATE (no smoother in this regime)"
    each = look_level(level, len(ekf_labels))
    verdicts, details, worst = [], [], None
    for ekf_lab in ekf_labels:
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
            details.append(f"{ekf_lab}: fewer than two common trials")
            verdicts.append(INCONCLUSIVE)
            continue
        with np.errstate(invalid="ignore"):  # inf - inf: both unbounded, a tie (tied_differences)
            ex_e = as_finite_or_inf(ate_e.loc[common].to_numpy(dtype=float)) - ref
            ex_f = as_finite_or_inf(ate_f.loc[common].to_numpy(dtype=float)) - ref
        ex_e[np.isnan(ex_e)] = np.inf  # an unbounded estimate against an unbounded smoother: unbounded
        ex_f[np.isnan(ex_f)] = np.inf
        ci_a = median_interval(tied_differences(ex_e, ex_f), each)
        ae_e = values(runs, reg, ekf_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        ae_f = values(runs, reg, fs_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        both = np.isfinite(ae_e) & np.isfinite(ae_f)
        ci_b = median_interval(ae_e[both] - ae_f[both], each)
        va, vb = decide(ci_a, 0.0, ">"), decide(ci_b, 0.0, ">")
        verdicts.append(combine([va, vb]))
        details += [f"{ekf_lab}: (a) {what}, EKF minus FastSLAM, median {ci_a.estimate:.3g} m "
                    f"[{ci_a.lo:.3g}, {ci_a.hi:.3g}] at {100 * each:.4g} %: {va}",
                    f"{ekf_lab}: (b) association error rate, EKF minus FastSLAM, median {ci_b.estimate:.3g} "
                    f"[{ci_b.lo:.3g}, {ci_b.hi:.3g}] ({int(both.sum())} logs): {vb}",
                    f"{ekf_lab}: {len(common)} paired trials"]
        if worst is None or ci_a.lo < worst[1].lo:
            worst = (ekf_lab, ci_a)
    if worst is None:
        return claim.not_tested(f"{reg}: fewer than two common trials")
    verdict = FAILS if FAILS in verdicts else HOLDS if all(v == HOLDS for v in verdicts) else INCONCLUSIVE
    ekf_lab, ci_a = worst
    return claim.result(
        verdict, statistic=f"{reg}: median {what}, {ekf_lab} minus {fs_lab} (the EKF variant with the "
                           f"lowest lower bound of {len(ekf_labels)})",
        estimate=ci_a.estimate, ci=(ci_a.lo, ci_a.hi),
        criterion=f"against every EKF variant ({', '.join(ekf_labels)}), each at the Bonferroni level "
                  f"{100 * each:.4g} %: lower bounds > 0 (ATE and association error; exact sign-test intervals)",
        details=details, decided_by="paired exact sign-test intervals against every EKF variant (Bonferroni)")
