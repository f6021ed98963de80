"""The paired regression test of the gate: a new sweep and its reference compared trial by trial on
the same logs.

A gate reference holds, per (regime, label) entry and gated metric, every trial's value with its trial
index (``values``, ``trials``), and the entry's log digests (``logs``: the first 16 hex digits of each
trial's ``log_sha256``). A trial is **shared** when both sides hold it with the same log digest (a
reference without digests: the same trial index of a sweep with the same config hash). On the shared
trials i = 1..n of one entry and metric:

* the paired difference ``d_i = ln(new_i / ref_i)`` of an error metric (ATE, map RMSE; a value capped
  at the tables' cap on both sides, e.g. two diverged runs, gives 0: a tie), or ``d_i = new_i - ref_i``
  of a NEES share; positive = worse for a metric that gets worse upwards (the sign is flipped for one
  that gets worse downwards, the share in band);
* the **Wilcoxon signed-rank test**: zeros dropped (Wilcoxon's rule), the |d_i| ranked with midranks
  for ties, ``W+`` the sum of the ranks of the positive d_i; its exact null distribution conditional on
  the ranks (each sign + or - with probability 1/2, independently: the 2^n sign flips, by dynamic
  programming over the doubled ranks, which are integers) gives the one-sided p-values
  ``P(W+ >= w)`` (regression) and ``P(W+ <= w)`` (improvement).

  Why signed-rank and not the sign test: under the gate's null, a change that alters only the filters'
  random draws, the new and the reference value of one trial are exchangeable (two draws of the same
  estimator on the same log), so ``d_i`` is symmetric about 0 exactly, which is the signed-rank test's
  one assumption; under it the signed-rank test uses the sizes of the differences, which the sign test
  throws away (asymptotic relative efficiency 1.5 for normal differences, and the study in
  ``docs/gate.md`` measured the power at n = 10 per label).
* **pooled per estimator**: the entries of one estimator (its labels and regimes) are the strata of a
  stratified signed-rank test: the statistic is the sum of the strata's ``W+`` (ranks within each
  stratum, so a noisy label does not swamp a quiet one), its null distribution the convolution of the
  strata's exact conditional null distributions.
* **per entry**: an entry's row fails only when every one of its shared trials (at least
  :func:`min_pairs`, so that ``2^-n <= paired_alpha``) is worse by more than the tolerance (the exact
  one-sided sign-test bound of the median at level ``1 - 2^-n``: a large change in one label); its
  signed-rank p-value is printed, unadjusted.
* **multiplicity**: Holm's step-down over the pooled rows (each estimator's metrics) at the
  family-wise level ``paired_alpha``: a pooled row fails when its Holm-adjusted regression p-value is
  below it, so under the null the probability that a pooled row fails is at most ``paired_alpha``
  whatever the correlation between rows. Improvements are adjusted the same way in their own family
  (reported, never failing).
* identical values on every shared trial: ``bit-identical`` (passes; the p-value is 1).

Without shared trials (a reference from before the trial lists, or other logs) the gate falls back to
its unpaired interval comparison and says so in the row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .multiplicity import adjusted

REGRESSED, IMPROVED, UNCHANGED, BIT_IDENTICAL = "REGRESSED", "improved", "unchanged", "bit-identical"
DEFAULT_PAIRED_ALPHA = 0.01
#: gated metric -> how a pair differs: "log" ratio (error magnitudes) or "diff" (shares)
PAIRED_METRICS = {"ate": "log", "map_rmse": "log", "nees_in_band": "diff", "nees_above": "diff"}
LOG_DIGITS = 16  # hex digits of a log's sha256 kept in a reference entry
_TINY = 1e-300


# ------------------------------------------------------------------------------ the signed-rank test


def _doubled_ranks(absd: np.ndarray) -> np.ndarray:
    """2 x the midranks of |d| (integers)."""
    from scipy.stats import rankdata

    return np.rint(2 * rankdata(absd, method="average")).astype(np.int64)


def null_distribution(r2: np.ndarray) -> np.ndarray:
    """P(sum of a random subset of the doubled ranks ``r2`` = s), s = 0..sum(r2): each rank in or out
    with probability 1/2 independently (exact, by dynamic programming)."""
    dist = np.zeros(int(np.sum(r2)) + 1)
    dist[0] = 1.0
    top = 0
    for r in np.asarray(r2, dtype=np.int64).tolist():
        new = 0.5 * dist
        new[r:top + r + 1] += 0.5 * dist[:top + 1]
        dist, top = new, top + r
    return dist


@dataclass(frozen=True)
class SignedRank:
    n: int  # non-zero differences
    n_zero: int
    w2: int  # 2 x W+ (the doubled ranks of the positive differences)
    null: np.ndarray  # P(2 W+ = s)
    median_d: float  # median of all paired differences (zeros included)

    @property
    def p_up(self) -> float:
        """P(W+ >= observed) under the null: small when the new values are larger."""
        return float(min(1.0, self.null[self.w2:].sum())) if self.n else 1.0

    @property
    def p_down(self) -> float:
        return float(min(1.0, self.null[: self.w2 + 1].sum())) if self.n else 1.0


def signed_rank(d) -> SignedRank:
    """The exact (conditional) Wilcoxon signed-rank test of paired differences ``d`` (module docstring)."""
    d = np.asarray(d, dtype=float)
    d = d[~np.isnan(d)]
    nz = d[d != 0]
    r2 = _doubled_ranks(np.abs(nz)) if nz.size else np.zeros(0, dtype=np.int64)
    return SignedRank(int(nz.size), int(d.size - nz.size), int(r2[nz > 0].sum()), null_distribution(r2),
                      float(np.median(d)) if d.size else float("nan"))


def stratified(tests: list[SignedRank]) -> SignedRank:
    """The stratified signed-rank test: the sum of the strata's W+, null = convolution of theirs."""
    null = np.ones(1)
    for t in tests:
        null = np.convolve(null, t.null)
    return SignedRank(sum(t.n for t in tests), sum(t.n_zero for t in tests), sum(t.w2 for t in tests), null,
                      float("nan"))


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control)."""
    return adjusted(p, "holm")


# ------------------------------------------------------------------------------------ pairing


def _float(x) -> float:
    if isinstance(x, str):
        return float(x)  # "inf" / "-inf"
    return float("nan") if x is None else float(x)


def shared_values(ref_entry: dict, new_entry: dict, name: str, same_config: bool = False):
    """(trials, reference values, new values) of metric ``name`` on the trials both entries hold with the
    same log (or, without log digests on a side, with ``same_config``: the same trial index); None when
    the reference holds no trial list for it."""
    r, c = ref_entry.get(name), new_entry.get(name)
    if not (isinstance(r, dict) and isinstance(c, dict)) or "trials" not in r or "trials" not in c:
        return None
    rl, cl = ref_entry.get("logs"), new_entry.get("logs")
    if rl is not None and cl is not None:
        rlog = dict(zip(ref_entry.get("trials", []), rl, strict=False))
        clog = dict(zip(new_entry.get("trials", []), cl, strict=False))
        ok = {t for t in rlog if t in clog and rlog[t] == clog[t]}
    elif same_config:
        ok = None
    else:
        return None
    rv = {int(t): _float(v) for t, v in zip(r["trials"], r["values"], strict=True)}
    cv = {int(t): _float(v) for t, v in zip(c["trials"], c["values"], strict=True)}
    trials = sorted(t for t in rv if t in cv and (ok is None or t in ok))
    return (np.asarray(trials, dtype=np.int64), np.array([rv[t] for t in trials]),
            np.array([cv[t] for t in trials]))


def differences(name: str, worse: str, ref: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Paired differences, positive = worse (module docstring)."""
    if PAIRED_METRICS[name] == "log":
        d = np.log(np.maximum(new, _TINY)) - np.log(np.maximum(ref, _TINY))
        d[new == ref] = 0.0  # (both capped, or both 0)
    else:
        d = new - ref
    return -d if worse == "down" else d


@dataclass
class PairedRow:
    key: str  # "regime|label", or "estimator:NAME" for a pooled row
    regime: str
    label: str
    metric: str
    test: SignedRank
    n_pairs: int
    identical: bool
    ratio: float  # the typical new / reference (exp of the median difference; a difference for a share)
    kind: str
    tol: float = 0.0  # the per-entry rule's tolerance on d (ln(1 + rel_tol), or abs_tol for a share)
    d_min: float = float("nan")  # the smallest and largest paired difference (positive = worse)
    d_max: float = float("nan")
    p_adj_up: float = float("nan")  # Holm-adjusted (pooled rows)
    p_adj_down: float = float("nan")
    status: str = UNCHANGED

    @property
    def pooled(self) -> bool:
        return self.key.startswith("estimator:")

    def change(self) -> str:
        if not np.isfinite(self.ratio):
            return ""
        if self.kind == "log":
            return f"x{self.ratio:.3f} ({100 * (self.ratio - 1):+.0f}%, median paired)"
        return f"{self.ratio:+.3f} (median paired)"

    def detail(self, alpha: float) -> str:
        if self.identical:
            return f"paired, {self.n_pairs} shared trials, every value identical"
        if self.pooled:
            return (f"paired stratified signed-rank over {self.n_pairs} shared trials ({self.test.n_zero} ties): "
                    f"one-sided p = {self.test.p_up:.3g} worse / {self.test.p_down:.3g} better, Holm-adjusted "
                    f"{self.p_adj_up:.3g} / {self.p_adj_down:.3g} (family-wise alpha {alpha:g})")
        bound = f"x{math.exp(self.tol):.3g}" if self.kind == "log" else f"{self.tol:+.3g}"
        return (f"paired, {self.n_pairs} shared trials: regression if every one is worse than {bound} "
                f"(sign-test bound, level 1 - 2^-{self.n_pairs}); signed-rank p = {self.test.p_up:.3g} worse / "
                f"{self.test.p_down:.3g} better (not adjusted; the pooled row decides small shifts)")


def min_pairs(alpha: float) -> int:
    """The fewest shared trials for the per-entry rule: 2^-n at most ``alpha``."""
    return max(1, math.ceil(math.log2(1.0 / alpha) - 1e-12))


def paired_rows(reference: dict, current: dict, worse: dict, alpha: float = DEFAULT_PAIRED_ALPHA,
                same_config: bool = False, tol: dict | None = None) -> list[PairedRow]:
    """Every paired row (entries' metrics, then each estimator's pooled metrics) with its verdict.
    ``reference`` and ``current``: key "regime|label" -> entry (as the gate's distributions); ``worse``:
    gated metric -> "up"/"down"; ``tol``: gated metric -> the per-entry rule's tolerance on d.

    An entry's row is REGRESSED when every one of its (at least :func:`min_pairs`) shared trials is
    worse by more than the tolerance (the exact one-sided sign-test bound of the median at level
    1 - 2^-n lies above it: a large change in one label); a pooled row when its Holm-adjusted
    stratified signed-rank p-value is below ``alpha`` (a small change shared by an estimator's
    labels). Mirror images are "improved"."""
    tol = tol or {}
    rows: list[PairedRow] = []
    strata: dict[tuple[str, str], list[tuple[SignedRank, np.ndarray, bool]]] = {}
    n_min = min_pairs(alpha)
    for key in sorted(set(reference) & set(current)):
        r, c = reference[key], current[key]
        for name in PAIRED_METRICS:
            sv = shared_values(r, c, name, same_config)
            if sv is None or len(sv[0]) == 0:
                continue
            _, rv, cv = sv
            d = differences(name, worse.get(name, "up"), rv, cv)
            t = signed_rank(d)
            ident = bool(np.array_equal(rv, cv, equal_nan=True))
            md = t.median_d if worse.get(name, "up") == "up" else -t.median_d
            row = PairedRow(key, r["regime"], r["label"], name, t, len(d), ident,
                            math.exp(md) if PAIRED_METRICS[name] == "log" else md, PAIRED_METRICS[name],
                            float(tol.get(name, 0.0)), float(np.min(d)), float(np.max(d)))
            if not ident and len(d) >= n_min:
                row.status = REGRESSED if row.d_min > row.tol else IMPROVED if row.d_max < -row.tol else UNCHANGED
            rows.append(row)
            est = str(r.get("estimator") or c.get("estimator") or r["label"])
            strata.setdefault((est, name), []).append((t, d, ident))
    pooled = []
    for (est, name), parts in sorted(strata.items()):
        if len(parts) < 2:
            continue  # one stratum: the entry's own row says it
        dd = np.concatenate([p[1] for p in parts])
        md = float(np.median(dd)) if worse.get(name, "up") == "up" else -float(np.median(dd))
        pooled.append(PairedRow(f"estimator:{est}", "(all)", f"{est} (pooled, {len(parts)} entries)", name,
                                stratified([p[0] for p in parts]), int(dd.size), all(p[2] for p in parts),
                                math.exp(md) if PAIRED_METRICS[name] == "log" else md, PAIRED_METRICS[name]))
    live = [row for row in pooled if not row.identical]
    up = holm([row.test.p_up for row in live])
    down = holm([row.test.p_down for row in live])
    for row, pu, pd_ in zip(live, up, down, strict=True):
        row.p_adj_up, row.p_adj_down = float(pu), float(pd_)
        row.status = REGRESSED if pu < alpha else IMPROVED if pd_ < alpha else UNCHANGED
    for row in rows + pooled:
        if row.identical:
            row.status = BIT_IDENTICAL
    return rows + pooled


def trial_lists(g) -> dict:
    """``trials`` and ``logs`` (the first :data:`LOG_DIGITS` hex digits of each log digest) of one
    entry's runs, sorted by trial, for the reference."""
    g = g.sort_values("trial")
    out = {"trials": [int(t) for t in g["trial"]]}
    if "log_sha256" in g:
        out["logs"] = [str(s)[:LOG_DIGITS] if isinstance(s, str) else None for s in g["log_sha256"]]
    return out


def check_trials(e: dict) -> str | None:
    """What is wrong with an entry's trial lists (None if nothing): integer trials, one per value."""
    def ints(x):
        return isinstance(x, list) and all(isinstance(t, int) and not isinstance(t, bool) for t in x)

    if "trials" in e and not ints(e["trials"]):
        return "trials: must be a list of integers"
    if "logs" in e and not (isinstance(e["logs"], list) and len(e["logs"]) == len(e.get("trials", []))
                            and all(x is None or isinstance(x, str) for x in e["logs"])):
        return "logs: must be a list of strings, one per trial"
    for name in PAIRED_METRICS:
        d = e.get(name)
        if isinstance(d, dict) and "trials" in d:
            if not ints(d["trials"]) or not isinstance(d.get("values"), list) or len(d["trials"]) != len(d["values"]):
                return f"{name}.trials: must be a list of integers, one per value"
    return None
