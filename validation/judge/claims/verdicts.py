"""The verdict tools of the claims: the verdicts and their result record, deciding from an interval,
combining verdicts, robustness over a threshold range, the bootstrap helpers for shares of epochs,
the conditions a verdict holds under, and the registry of claims (:class:`Claim`, :func:`register`,
the decorator :func:`judges`) with the context a judge receives (:class:`ClaimContext`, which carries
the confidence level)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from validation.encoding import json_number
from validation.rundir.results import (
    DEFAULT_RELATIVE_DIVERGENCE,
    DEFAULT_WEIGHTING,
    pick_label,
)
from validation.stats import (
    DEFAULT_LEVEL,
    Interval,
    threshold_grid,
)

from ..consistency import consistency

HOLDS, FAILS, INCONCLUSIVE, NOT_TESTED = "holds", "does not hold", "inconclusive", "not tested"
#: a divergence verdict that holds over part of [0.5x, 2x] of its threshold only
THRESHOLD_DEPENDENT = "threshold-dependent"
VERDICTS = (HOLDS, FAILS, INCONCLUSIVE, THRESHOLD_DEPENDENT, NOT_TESTED)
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
    conditions: dict = field(default_factory=dict)  # course, scales, M, seeds, thresholds (conditions)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["estimate"] = json_number(self.estimate)
        d["ci"] = [json_number(x) for x in self.ci]
        return d


def not_tested(cid, text, reason):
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


def interval(boot_with_point: np.ndarray, level: float, n=0) -> Interval:
    """Percentile interval at ``level`` of a bootstrap distribution whose row 0 is the point estimate."""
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


def conditions(runs, regimes, labels, seeds: int, **thresholds) -> dict:
    """The conditions a verdict holds under: course, landmarks seen per epoch (median; per course as
    well when there are several), sensor and motion scales, particle counts, seeds, thresholds."""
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
        ok = np.isfinite(e.to_numpy(dtype=float))
        if ok.any():
            out["landmarks_reobserved_per_epoch"] = round(float(np.median(e[ok])), 3)
            if len(out["course"]) > 1:  # the pooled median hides the courses' own (densemap's is ~4x default's)
                by = e[ok].groupby(r.loc[ok, "course"].astype(str)).median()
                out["landmarks_reobserved_per_epoch_by_course"] = {str(k): round(float(v), 3) for k, v in by.items()}
    out.update({k: json_number(v) for k, v in thresholds.items()})
    return out


def conditions_text(c: dict) -> str:
    if not c:
        return ""
    parts = []
    if c.get("course"):
        parts.append("course " + ", ".join(c["course"]))
    if c.get("landmarks_reobserved_per_epoch_by_course"):
        parts.append("landmarks re-observed per epoch " + ", ".join(
            f"{k} {v:g}" for k, v in c["landmarks_reobserved_per_epoch_by_course"].items()))
    elif "landmarks_reobserved_per_epoch" in c:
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


def crashed(runs, estimator: str, n_particles=None, weighting=None, regime=None) -> str | None:
    """The label of the configuration :func:`validation.rundir.results.pick_label` would pick if it ignored the
    runs' status, when every one of its runs (on ``regime``) failed; else None."""
    if "status" not in runs:
        return None
    lab = pick_label(runs.assign(status="ok"), estimator, n_particles, weighting, regime)
    if lab is None:
        return None
    sel = runs["label"] == lab
    if regime is not None:
        sel &= runs["regime"] == regime
    st = runs.loc[sel, "status"].astype(str)
    return lab if len(st) and (st != "ok").all() else None


def fs2_label(runs, n_particles: int, regime: str) -> tuple[str | None, str | None]:
    """FS2 with ``n_particles`` on ``regime`` (the default weighting first): (its label, None), or (None,
    the label of the configuration every run of which crashed), or (None, None)."""
    lab = pick_label(runs, "fastslam2", n_particles, DEFAULT_WEIGHTING, regime) or pick_label(
        runs, "fastslam2", n_particles, regime=regime)
    return lab, (None if lab else crashed(runs, "fastslam2", n_particles, regime=regime))


def crashed_result(cid: str, text: str, runs, label: str, regime: str | None) -> ClaimResult:
    """"does not hold": the claim's subject ran and every run of it crashed (a crash is no evidence for
    it; the reason names the label and the first error)."""
    sel = runs["label"] == label
    if regime is not None:
        sel &= runs["regime"] == regime
    r = runs[sel]
    errors = [str(e).splitlines()[0] for e in r.get("error", pd.Series(dtype=object)).dropna() if str(e).strip()]
    where = f" on {regime}" if regime is not None else ""
    return ClaimResult(cid, text, FAILS, reason=f"every run of {label}{where} crashed ({len(r)} of {len(r)} failed"
                       + (f"; first error: {errors[0]}" if errors else "") + ")", decided_by="crashed runs")


def smoother_label(runs, regime):
    return pick_label(runs, "smoother", regime=regime)


def final(abs_v: str, rel_v: str | None) -> tuple[str, str]:
    """(verdict, which criterion decided): the smoother-relative criterion decides when it could be
    judged (the smoother's error is what the data allow), else the absolute threshold."""
    if rel_v is None:
        return abs_v, "absolute threshold (no smoother on these logs)"
    if rel_v == abs_v:
        return rel_v, "relative to the smoother and absolute threshold agree"
    return rel_v, f"relative to the smoother (the absolute threshold says: {abs_v})"


def runs_share(mat_flags: np.ndarray, defined: np.ndarray, rng, cols=None):
    """Share of the defined (run, epoch) cells flagged, with the bootstrap over runs (rows): row 0 the
    share itself. ``cols``: restrict to these epochs."""
    f = mat_flags if cols is None else mat_flags[:, cols]
    d = defined if cols is None else defined[:, cols]
    num, den = f.sum(axis=1).astype(float), d.sum(axis=1).astype(float)
    n = num.size
    idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
    with np.errstate(invalid="ignore", divide="ignore"):
        return num[idx].sum(axis=1) / den[idx].sum(axis=1)


@dataclass(frozen=True)
class ClaimContext:
    """What a claim is judged on: the prepared runs, the per-epoch series, the sweep's settings and the
    confidence level of the intervals."""

    runs: pd.DataFrame
    series: pd.DataFrame | None
    seed: int
    divergence_threshold: float
    relative_divergence: float = DEFAULT_RELATIVE_DIVERGENCE
    #: the confidence level of every interval (95 %; ``sweep --until-decided`` judges at its per-look level)
    level: float = DEFAULT_LEVEL


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: its id and text, the data it needs (said when it is not tested), its
    judge, ``judge(ctx, rng, claim) -> ClaimResult | [ClaimResult, ...]`` (one result, or one per
    variant, e.g. per FS2 weighting), and the regime it is judged on if one (without it in the sweep
    the claim is not tested and the judge is not called)."""

    id: str
    text: str
    needs: str
    judge: Callable
    regime: str | None = None

    def __call__(self, ctx: ClaimContext, rng: np.random.Generator) -> list[ClaimResult]:
        if self.regime is not None and self.regime not in set(ctx.runs["regime"]):
            return [self.not_tested(f"no {self.regime} regime in the sweep")]
        out = self.judge(ctx, rng, self)
        return out if isinstance(out, list) else [out]

    def result(self, verdict: str, **fields) -> ClaimResult:
        return ClaimResult(self.id, self.text, verdict, **fields)

    def not_tested(self, reason: str) -> ClaimResult:
        return not_tested(self.id, self.text, reason)

    def crashed(self, runs, label: str, regime: str | None) -> ClaimResult:
        return crashed_result(self.id, self.text, runs, label, regime)


#: The registry, in report order (the order the claim modules are imported in by the package). Adding a
#: claim is one module with its registration (the report, claims.json and ``sweep --until-decided`` pick it up). Each
#: claim draws from its own stream: child i of ``SeedSequence(seed)`` for the i-th entry, so appending a
#: claim changes no existing claim's numbers.
CLAIMS: dict[str, Claim] = {}


def register(claim: Claim) -> Claim:
    if claim.id in CLAIMS:
        raise ValueError(f"claim {claim.id!r} is registered twice")
    CLAIMS[claim.id] = claim
    return claim


def judges(cid: str, text: str, needs: str, regime: str | None = None):
    """Decorator: register the function as the judge of claim ``cid`` (:class:`Claim`); it is called as
    ``judge(ctx, rng, claim)``, so it builds its results with ``claim.result`` / ``claim.not_tested`` /
    ``claim.crashed``."""
    def decorate(judge: Callable) -> Callable:
        register(Claim(cid, text, needs, judge, regime))
        return judge
    return decorate
