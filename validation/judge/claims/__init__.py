"""The seed paper's claims, each judged from a sweep's results: one module per claim with its
registration beside it (:mod:`.claim1` ... :mod:`.claim6`), the verdict tools in :mod:`.verdicts`.

Every verdict is computed from ``runs`` / ``series`` (the store's tables, :mod:`validation.metrics`);
nothing is hard-coded. A claim is

- "holds" when the interval of its statistic lies on the claimed side of the criterion,
- "does not hold" when it lies entirely on the other side,
- "inconclusive" when it straddles the criterion,
- "not tested" when the sweep lacks the estimators or regimes the claim needs (the reason is given);
  a claim whose subject ran and crashed on every run "does not hold", with the reason (a crash is no
  evidence for a claim).

Intervals: a comparison of two estimators is paired by log (trial): the median over trials of
``ln(ATE_a / ATE_b)`` with the exact sign-test interval of the median of the paired log ratios
(:func:`validation.stats.median_log_ratio`), and for divergence McNemar's discordant counts (logs on
which only one of the two diverged) with the exact binomial test. Other statistics (slopes, single
medians) use the percentile bootstrap over trials, ``N_BOOT`` resamples, resampling paired
estimators with the same trial indices. Every interval is at the context's level
(:class:`ClaimContext`, 95 % unless ``sweep --until-decided`` passes its per-look level). A
divergence verdict must hold at every threshold of [0.5x, 2x] the configured one (13 thresholds),
else it is "threshold-dependent" with the range where it holds. Accuracy is the raw ATE (RMSE of the
position error over all epochs, the start pose being known); an undefined error (non-finite output)
counts as +inf, capped at ``CAP`` m where a logarithm is taken.

Shares of epochs relative to the NEES band (claims 4 and 5) are shares of (run, epoch) cells with a
bootstrap over runs; the ANEES over all runs is reported beside them (``anees``, ``block_means``).

Each claim draws from its own stream: child i of ``SeedSequence(seed)`` for the i-th registered claim,
so appending a claim changes no existing claim's numbers.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from validation.metrics import DEFAULT_DIVERGENCE_THRESHOLD
from validation.rundir.results import DEFAULT_RELATIVE_DIVERGENCE, prepare_runs, with_max_error
from validation.stats import DEFAULT_LEVEL

from . import claim1, claim2, claim3, claim4, claim5, claim6  # noqa: F401  (registration order = report order)
from .verdicts import (
    CLAIMS,
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    NOT_TESTED,
    THRESHOLD_DEPENDENT,
    VERDICTS,
    Claim,
    ClaimContext,
    ClaimResult,
    conditions_text,
    decide,
    not_tested,
    register,
    robust_verdict,
)

__all__ = ["CLAIMS", "FAILS", "HOLDS", "INCONCLUSIVE", "NOT_TESTED", "THRESHOLD_DEPENDENT", "VERDICTS", "Claim",
           "ClaimContext", "ClaimResult", "conditions_text", "decide", "evaluate", "register", "robust_verdict"]


def evaluate(runs: pd.DataFrame, series: pd.DataFrame | None, seed: int = 0,
             divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
             relative_divergence: float = DEFAULT_RELATIVE_DIVERGENCE, level: float | None = None) -> list[ClaimResult]:
    """Every registered claim, in order; deterministic for a given ``seed``. ``level``: the intervals'
    confidence level (default 95 %; ``sweep --until-decided`` passes its per-look level)."""
    runs = with_max_error(prepare_runs(runs), divergence_threshold)
    if runs.empty:
        return [not_tested(c.id, c.text, "the sweep has no runs") for c in CLAIMS.values()]
    if "status" in runs and (runs["status"].astype(str) != "ok").all():
        return [ClaimResult(c.id, c.text, FAILS, reason=f"every run of the sweep crashed ({len(runs)} of {len(runs)} "
                            "failed)", decided_by="crashed runs") for c in CLAIMS.values()]
    ctx = ClaimContext(runs, series, seed, divergence_threshold, relative_divergence,
                       DEFAULT_LEVEL if level is None else float(level))
    streams = np.random.SeedSequence(seed).spawn(len(CLAIMS))
    out = []
    for claim, ss in zip(CLAIMS.values(), streams, strict=True):
        out += claim(ctx, np.random.default_rng(ss))
    return out
