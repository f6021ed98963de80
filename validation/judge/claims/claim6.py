"""Claim 6: under ambiguity and clutter, FastSLAM's per-particle association degrades less than the
EKF's single hypothesis.

Per regime whose runs have unknown association (some run with an association error rate), the
FastSLAM configuration with ``association = "ml"`` (FS2 before FS1, 100 particles if present) against
the EKF with ``nn`` / ``jcbb``, paired per trial: (a) the EKF's excess ATE over the smoother on the
same log minus FastSLAM's (without the smoother in that regime, the raw ATEs); (b) the difference of
the association error rates, EKF minus FastSLAM. Holds if both are > 0, does not hold if either is
not. One result per such regime."""

from __future__ import annotations

import numpy as np

from validation.rundir.results import (
    pick_label,
    values,
)
from validation.stats import (
    paired_bootstrap,
)

from .verdicts import (
    N_BOOT,
    Claim,
    ClaimContext,
    ClaimResult,
    combine,
    decide,
    not_tested,
    register,
)

TEXT = ("under ambiguity and clutter, FastSLAM's per-particle association degrades less than the EKF's single "
        "hypothesis (excess ATE over the smoother, association error rate)")


def _association(params) -> str:
    import json

    try:
        return json.loads(params).get("association", "known") if isinstance(params, str) else "known"
    except ValueError:
        return "known"


def _median_difference(a, b):
    with np.errstate(all="ignore"):
        return np.median(a - b, axis=-1)


def claim6(ctx: ClaimContext, rng) -> list[ClaimResult]:
    runs, level, text = ctx.runs, ctx.level, TEXT
    if "association_error_rate" not in runs or "params" not in runs:
        return [not_tested("6", text, "the sweep has no association metrics")]
    has = runs[np.isfinite(runs["association_error_rate"].astype(float))]
    regimes = sorted(set(has["regime"]))
    if not regimes:
        return [not_tested("6", text, "no regime with unknown data association (association error rates)")]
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
            out.append(not_tested("6", text, f"{reg}: needs FastSLAM with association ml and the EKF with nn or "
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
            out.append(not_tested("6", text, f"{reg}: fewer than two common trials"))
            continue
        ex_e = ate_e.loc[common].to_numpy(dtype=float) - ref
        ex_f = ate_f.loc[common].to_numpy(dtype=float) - ref
        ci_a = paired_bootstrap(ex_e, ex_f, rngs[2 * i], _median_difference, N_BOOT, level)
        ae_e = values(runs, reg, ekf_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        ae_f = values(runs, reg, fs_lab, "association_error_rate").loc[common].to_numpy(dtype=float)
        ci_b = paired_bootstrap(ae_e, ae_f, rngs[2 * i + 1], _median_difference, N_BOOT, level)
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


register(Claim("6", TEXT, "FastSLAM with association ml and the EKF with nn or jcbb (and the smoother) on a "
               "cluttered or ambiguous regime", claim6))
