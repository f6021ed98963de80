"""The claim map: where does FastSLAM 2.0 beat 1.0?

For every cell of a sweep's grid (course x motion scale x sensor scale x particle count M) that holds
FS1 and FS2 (marginal weighting, else the FS2 configuration present) at the same M on the same logs,
the paired statistic of the claims: the median over trials of ``ln(ATE_a / ATE_b)`` with a = FS2,
b = FS1 and the exact 95 % sign-test interval of the median of the paired log ratios
(:func:`validation.stats.median_log_ratio`; it needs no resampling, and at least 6 trials to
exclude 0 at 95 %).

Three-way verdicts with false-cell control. Per cell, on the paired log ratios d_i (ties d_i = 0, e.g.
both runs diverged, dropped as in the sign test):

* the **difference** p-value: the exact two-sided sign test of median 0;
* the **equivalence** p-value within the claims' margin ``delta = ln 1.1`` (two one-sided sign tests,
  TOST): ``max(P(B1 >= #{d_i > -delta}), P(B2 >= #{d_i < delta}))``, B Binomial(n, 1/2) over the d_i
  not on the bound: small when the median lies inside (-delta, delta) (the (1 - 2 alpha) sign-test
  interval inside +-delta);
* **Benjamini-Hochberg** at ``alpha = 1 - level`` (5 %) over the 2 x (number of cells) p-values of one
  map; a hypothesis is decided when its BH q-value is at most alpha. A cell is "equivalent within
  x1.1" when its equivalence is decided (even if a difference is too: it is then smaller than x1.1
  either way), else "a better" (FS2) / "b better" (FS1) when its difference is decided (the side of
  the median), else "undecided" (equivalence first: a map of many truly equivalent cells lets BH
  admit a few false "better" cells within its rate, fewer this way; docs/measurements.md). Its
  ``q_value`` is the q-value of the verdict it states (of the smaller of the two when undecided).
  BH keeps the expected share of false verdicts among the decided cells at most alpha (for
  independent or positively dependent p-values; the cells of one map share logs across M, and a
  cell's two p-values are negatively dependent, so this is the usual assumption, measured on null
  maps in the tests), so the **expected number of false cells** is at most ``alpha x decided``:
  map.json's ``expected_false_cells``.

The interval (``ci_low``, ``ci_high``) is each cell's own exact sign-test interval at ``level``, not
adjusted for the map's multiplicity (the q-values are).

Each cell draws its own stream, ``default_rng([seed, crc32(cell key)])``, so a cell's interval does not
depend on which other cells the sweep holds (adding a course or a regime moves no other cell's
interval; its q-value and verdict do move, since BH judges the map as a whole).

``map.json`` (written by the report beside ``claims.json``, :func:`map_document`) holds the level,
alpha, margin, the counts of cells per verdict, ``expected_false_cells`` and ``cells``, the list of
:func:`cells` as ``{"course", "regime", "association", "motion_scale", "sensor_scale", "n_particles", "a",
"b", "statistic", "ci_low", "ci_high", "n_trials", "verdict", "p_difference", "p_equivalence",
"q_value"}`` (``association`` "ml" for a cell whose FastSLAM pair runs without known association, as in
the association regimes: such a cell can share its scales with a known-association one, and the
regime tells them apart). The excess
errors of each side against the smoother on the same logs (for the heat maps) are in the cells'
``excess_a`` and ``excess_b``.
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from validation.encoding import json_number
from validation.rundir.results import DEFAULT_WEIGHTING, known_association, paired, pick_label
from validation.stats import DEFAULT_BOOT, DEFAULT_LEVEL, DEFAULT_SEED, log_ratios, median_log_ratio

from .multiplicity import adjusted

A_BETTER, B_BETTER, EQUIVALENT, UNDECIDED = "a better", "b better", "equivalent within x1.1", "undecided"
VERDICTS = (A_BETTER, B_BETTER, EQUIVALENT, UNDECIDED)
MARGIN = float(np.log(1.1))  # the claims' margin: "equivalent" = the median ratio inside x1.1 either way
MAP_KEYS = ("course", "regime", "association", "motion_scale", "sensor_scale", "n_particles", "a", "b", "statistic",
            "ci_low", "ci_high", "n_trials", "verdict", "p_difference", "p_equivalence", "q_value")


@dataclass(frozen=True)
class Cell:
    course: str
    regime: str
    motion_scale: float
    sensor_scale: float
    n_particles: int
    a: str
    b: str
    statistic: float
    ci_low: float
    ci_high: float
    n_trials: int
    verdict: str
    excess_a: float = float("nan")  # median ln(ATE_a / ATE_smoother) on the same logs (heat maps only)
    excess_b: float = float("nan")
    p_difference: float = float("nan")
    p_equivalence: float = float("nan")
    q_value: float = float("nan")
    association: str = "known"  # the FastSLAM pair's ("ml": an association regime's cell)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in MAP_KEYS}
        for k in ("motion_scale", "sensor_scale", "statistic", "ci_low", "ci_high", "p_difference", "p_equivalence",
                  "q_value"):
            d[k] = json_number(d[k])
        d["n_particles"] = int(d["n_particles"])
        d["n_trials"] = int(d["n_trials"])
        return d


@functools.lru_cache(maxsize=1024)
def _upper_tail(n: int) -> np.ndarray:
    """(n + 2,) P(Binomial(n, 1/2) >= k) for k = 0..n+1 (exact)."""
    pmf = np.array([math.comb(n, k) for k in range(n + 1)], dtype=float) / 2.0**n
    return np.append(np.cumsum(pmf[::-1])[::-1], 0.0)


def sign_p_values(d, margin: float = MARGIN) -> tuple[float, float]:
    """(two-sided sign-test p of median 0, TOST sign-test p of the median inside (-margin, margin)) of
    paired log ratios ``d`` (module docstring)."""
    d = np.asarray(d, dtype=float)
    d = d[~np.isnan(d)]
    nz = d[d != 0]
    n, k = nz.size, int(np.sum(nz > 0))
    tail = _upper_tail(n)
    p_diff = min(1.0, 2 * min(1.0 - tail[k + 1], tail[k])) if n else 1.0  # P(B <= k), P(B >= k)
    lo, hi = d[d != -margin], d[d != margin]
    p1 = float(_upper_tail(lo.size)[int(np.sum(lo > -margin))]) if lo.size else 1.0
    p2 = float(_upper_tail(hi.size)[int(np.sum(hi < margin))]) if hi.size else 1.0
    return float(p_diff), max(p1, p2)


def bh_q_values(p) -> np.ndarray:
    """Benjamini-Hochberg q-values (adjusted p-values) of ``p``."""
    return adjusted(p, "bh")


def decide(cs: list[Cell], alpha: float) -> list[Cell]:
    """The cells with their BH q-values and three-way verdicts at false-discovery level ``alpha``."""
    import dataclasses

    if not cs:
        return []
    q = bh_q_values([c.p_difference for c in cs] + [c.p_equivalence for c in cs])
    qd, qe = q[: len(cs)], q[len(cs):]
    out = []
    for c, a, b in zip(cs, qd, qe, strict=True):
        if b <= alpha:  # first: a difference shown inside the margin is smaller than x1.1 either way
            v, qv = EQUIVALENT, b
        elif a <= alpha and c.statistic != 0:
            v, qv = (A_BETTER if c.statistic < 0 else B_BETTER), a
        else:
            v, qv = UNDECIDED, min(a, b)
        out.append(dataclasses.replace(c, verdict=v, q_value=float(qv)))
    return out


def decide_rows(d_rows, alpha: float) -> list[Cell]:
    """A map of bare cells, one per row of paired log ratios, decided as :func:`claim_map` decides its
    cells (sign-test p-values, BH across the map): for checks of the rule where the answer is known
    (null maps, planted effects; tests/validation/test_claim_map.py, benchmarks/claim_map_null.py)."""
    cs = []
    for i, d in enumerate(d_rows):
        p_diff, p_eq = sign_p_values(d)
        cs.append(Cell("c", f"r{i}", 1.0, 1.0, 1, "a", "b", float(np.median(d)), np.nan, np.nan, len(d), UNDECIDED,
                       p_difference=p_diff, p_equivalence=p_eq))
    return decide(cs, alpha)


def expected_false_cells(cs: list[Cell], alpha: float) -> float:
    """BH's bound on the expected number of false verdicts: alpha x the decided cells."""
    return float(alpha * sum(c.verdict != UNDECIDED for c in cs))


def until_decided_levels(root) -> dict | None:
    """What ``sweep --until-decided`` wrote (until_decided.json in the sweep directory): its per-look
    level, planned looks and seeds run; None when the sweep ran without it or the file is unreadable."""
    from pathlib import Path

    from datasets.errors import ConfigError
    from validation.rundir.results import read_json

    try:
        doc = read_json(Path(root) / "until_decided.json")
        lv = float(doc["look_level"])
    except (ConfigError, ValueError, KeyError, TypeError):
        return None
    if not 0 < lv < 1:
        return None
    return {"look_level": lv, "level": doc.get("level"), "planned_looks": doc.get("planned_looks"),
            "seeds_run": doc.get("seeds_run")}


def map_line(doc: dict) -> str:
    """One sentence of what the map claims (the report prints it)."""
    n = {v: doc[f"n_{v.replace(' ', '_')}"] for v in VERDICTS}
    looks = doc.get("until_decided")
    how = (f" (--until-decided: {looks['planned_looks']} planned looks, each at level {doc['level']:.4g})"
           if looks else "")
    return (f"{doc['n_cells']} cells: {n[A_BETTER]} FS2 better, {n[B_BETTER]} FS1 better, {n[EQUIVALENT]} "
            f"equivalent within x1.1, {n[UNDECIDED]} undecided; Benjamini-Hochberg at {doc['fdr_alpha']:.3g}"
            f"{how}: expected number of false cells at most {doc['expected_false_cells']:.2f}")


def map_document(cs: list[Cell], level: float = DEFAULT_LEVEL, looks: dict | None = None) -> dict:
    """map.json: the cells and what the map as a whole claims (``looks``: until-decided's levels)."""
    alpha = 1 - level
    doc = {"level": level, "fdr_alpha": alpha, "margin": f"x1.1 (ln ratio within +-{MARGIN:.4f})",
           "rule": "Benjamini-Hochberg over the difference and equivalence sign-test p-values of every cell",
           "n_cells": len(cs), **{f"n_{v.replace(' ', '_')}": sum(c.verdict == v for c in cs) for v in VERDICTS},
           "expected_false_cells": expected_false_cells(cs, alpha)}
    if looks:
        doc["until_decided"] = looks
    doc["cells"] = [c.as_dict() for c in cs]
    return doc


def _course_of(runs, regime, default: str) -> str:
    if "course" in runs:
        c = runs.loc[runs.regime == regime, "course"].dropna()
        if len(c):
            return str(c.iloc[0])
    return default


def _rng(seed, key: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(key.encode())])


def cells(runs: pd.DataFrame, seed: int = DEFAULT_SEED, level: float = DEFAULT_LEVEL, n_boot: int = DEFAULT_BOOT,
          default_course: str = "") -> list[Cell]:
    """Every (course, regime, M) cell with FS1 and FS2 at M on common trials (prepared runs), in grid order,
    judged three ways with BH at ``1 - level`` over the map (module docstring)."""
    out = []
    for reg in sorted(set(runs["regime"])):
        r = runs[runs.regime == reg]
        m1 = set(r.loc[r.estimator == "fastslam1", "n_particles"].dropna().astype(int))
        m2 = set(r.loc[r.estimator == "fastslam2", "n_particles"].dropna().astype(int))
        course = _course_of(runs, reg, default_course)
        ms = float(r["motion_scale"].iloc[0]) if "motion_scale" in r else float("nan")
        ss = float(r["sensor_scale"].iloc[0]) if "sensor_scale" in r else float("nan")
        sm = pick_label(runs, "smoother", regime=reg)
        for m in sorted(m1 & m2):
            b = pick_label(runs, "fastslam1", m, regime=reg)
            a = pick_label(runs, "fastslam2", m, DEFAULT_WEIGHTING, reg) or pick_label(runs, "fastslam2", m,
                                                                                       regime=reg)
            if a is None or b is None:
                continue
            xa, xb = paired(runs, reg, a, b)
            if xa.size < 2:
                continue
            key = f"{course}\x00{reg}\x00{m}"
            ci = median_log_ratio(xa, xb, _rng(seed, key), n_boot, level)
            p_diff, p_eq = sign_p_values(log_ratios(xa, xb))
            ex = []
            for lab in (a, b):
                if sm is None:
                    ex.append(float("nan"))
                    continue
                u, v = paired(runs, reg, lab, sm)
                ex.append(median_log_ratio(u, v, _rng(seed, key + "\x00" + lab), n_boot, level).estimate
                          if u.size >= 2 else float("nan"))
            known = r.loc[r["label"].isin([a, b]), "params"].map(known_association).all() if "params" in r else True
            out.append(Cell(course, reg, ms, ss, int(m), a, b, ci.estimate, ci.lo, ci.hi, int(xa.size),
                            UNDECIDED, ex[0], ex[1], p_diff, p_eq, association="known" if known else "ml"))
    out = decide(out, 1 - level)
    return sorted(out, key=lambda c: (c.course, c.n_particles, c.sensor_scale, c.motion_scale, c.regime))


def undecided(cs) -> list[Cell]:
    return [c for c in cs if c.verdict == UNDECIDED]
