"""The claim map (issue 11, item 4): where does FastSLAM 2.0 beat 1.0?

For every cell of a sweep's grid (course x motion scale x sensor scale x particle count M) that holds
FS1 and FS2 (marginal weighting, else the FS2 configuration present) at the same M on the same logs,
the paired statistic of the claims: the median over trials of ``ln(ATE_a / ATE_b)`` with a = FS2,
b = FS1 and the exact 95 % sign-test interval of the median of the paired log ratios
(:func:`validation.stats.median_log_ratio`; it needs no resampling, and at least 6 trials to
exclude 0 at 95 %).
Verdict: "a better" if the interval lies below 0, "b better" if above, else "no difference shown".

Each cell draws its own stream, ``default_rng([seed, crc32(cell key)])``, so a cell's interval does not
depend on which other cells the sweep holds (adding a course or a regime moves no other cell).

``map.json`` (written by the report beside ``claims.json``) is the list of :func:`cells` as
``{"course", "motion_scale", "sensor_scale", "n_particles", "a", "b", "statistic", "ci_low", "ci_high",
"n_trials", "verdict"}``. The excess errors of each side against the smoother on the same logs (for the
heat maps) are in :func:`excess_cells`.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from validation.encoding import json_number
from validation.rundir.results import DEFAULT_WEIGHTING, paired, pick_label
from validation.stats import DEFAULT_BOOT, DEFAULT_LEVEL, DEFAULT_SEED, median_log_ratio

A_BETTER, B_BETTER, NO_DIFFERENCE = "a better", "b better", "no difference shown"
MAP_KEYS = ("course", "motion_scale", "sensor_scale", "n_particles", "a", "b", "statistic", "ci_low", "ci_high",
            "n_trials", "verdict")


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

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in MAP_KEYS}
        for k in ("motion_scale", "sensor_scale", "statistic", "ci_low", "ci_high"):
            d[k] = json_number(d[k])
        d["n_particles"] = int(d["n_particles"])
        d["n_trials"] = int(d["n_trials"])
        return d


def cell_verdict(lo: float, hi: float) -> str:
    if np.isfinite(hi) and hi < 0:
        return A_BETTER
    if np.isfinite(lo) and lo > 0:
        return B_BETTER
    return NO_DIFFERENCE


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
    """Every (course, regime, M) cell with FS1 and FS2 at M on common trials (prepared runs), in grid order."""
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
            ex = []
            for lab in (a, b):
                if sm is None:
                    ex.append(float("nan"))
                    continue
                u, v = paired(runs, reg, lab, sm)
                ex.append(median_log_ratio(u, v, _rng(seed, key + "\x00" + lab), n_boot, level).estimate
                          if u.size >= 2 else float("nan"))
            out.append(Cell(course, reg, ms, ss, int(m), a, b, ci.estimate, ci.lo, ci.hi, int(xa.size),
                            cell_verdict(ci.lo, ci.hi), ex[0], ex[1]))
    return sorted(out, key=lambda c: (c.course, c.n_particles, c.sensor_scale, c.motion_scale, c.regime))


def undecided(cs) -> list[Cell]:
    return [c for c in cs if c.verdict == NO_DIFFERENCE]
