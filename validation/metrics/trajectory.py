"""Trajectory statistics as evo computes them: error statistics, nearest-time association of stamps,
relative pose error (RPE) pairs and errors, and the metrics of a trajectory written by another tool
(formulas: :mod:`validation.metrics.functions`)."""

from __future__ import annotations

import numpy as np

from datasets import wrap_angle
from datasets.se2 import align_se2, apply_se2, between

from .functions import DEFAULT_DIVERGENCE_THRESHOLD, rmse

STAT_KEYS = ("rmse", "mean", "median", "std", "max", "min")
RPE_UNITS = ("frames", "m")


def error_stats(x) -> dict:
    """evo's statistics of an error vector: rmse, mean, median, std (population), max, min (NaN if empty)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return dict.fromkeys(STAT_KEYS, float("nan"))
    return {"rmse": float(np.sqrt(np.mean(x**2))), "mean": float(np.mean(x)), "median": float(np.median(x)),
            "std": float(np.std(x)), "max": float(np.max(x)), "min": float(np.min(x))}


def associate_stamps(stamps_ref, stamps_est, max_diff: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (into ``stamps_ref``, into ``stamps_est``) matched by nearest time within ``max_diff``,
    exactly as ``evo.core.sync.associate_trajectories`` (the shorter list is matched into the longer)."""
    a = np.asarray(stamps_ref, dtype=float)
    b = np.asarray(stamps_est, dtype=float)
    ref_short = len(b) > len(a)  # evo: the second trajectory is the short one unless it is longer
    short, long_ = (a, b) if ref_short else (b, a)
    if not len(long_) or not len(short):
        e = np.zeros(0, dtype=np.int64)
        return e, e
    # O(n log n) on any order: unsorted stamps are matched in sorted order (stable, so equal stamps
    # keep their order) and the indices mapped back
    order = None if np.all(np.diff(long_) >= 0) else np.argsort(long_, kind="stable")
    srt = long_ if order is None else long_[order]
    j = np.minimum(np.searchsorted(srt, short, side="right"), len(srt) - 1)
    ub = srt[j] - short
    lb = np.where(j > 0, short - srt[np.maximum(j - 1, 0)], np.inf)
    inside = (short >= srt[0] - max_diff) & (short <= srt[-1] + max_diff)
    up = inside & (ub <= max_diff) & (ub < lb)
    down = inside & ~up & (lb <= max_diff) & (lb <= ub)
    i_s = np.flatnonzero(up | down).astype(np.int64)
    i_l = np.where(up, j, j - 1)[i_s].astype(np.int64)
    if order is not None:
        i_l = order[i_l].astype(np.int64)
    return (i_s, i_l) if ref_short else (i_l, i_s)


def rpe_pairs(poses, delta: float = 1, unit: str = "frames", all_pairs: bool = False,
              rel_tol: float = 0.1) -> np.ndarray:
    """(n, 2) index pairs as evo's ``id_pairs_from_delta`` picks them from ``poses`` (N, 3)."""
    poses = np.asarray(poses, dtype=float)
    n = len(poses)
    if unit == "frames":
        d = int(delta)
        if d < 1 or d != delta:
            raise ValueError(f"a frame delta must be a positive integer, got {delta!r}")
        if all_pairs:
            i = np.arange(max(n - d, 0))
            return np.column_stack([i, i + d]).astype(np.int64)
        ids = np.arange(0, n, d)
        return np.column_stack([ids[:-1], ids[1:]]).astype(np.int64)
    if unit != "m":
        raise ValueError(f"unit must be one of {RPE_UNITS}, got {unit!r}")
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T) if n > 1 else np.zeros(0)
    tol = delta * rel_tol  # all pairs by path: accept |path - delta| <= rel_tol x delta (evo's rel_delta_tol)
    if all_pairs:
        dist = np.concatenate([[0.0], np.cumsum(steps)])
        out = []
        for i in range(n - 1):
            rest = dist[i + 1:] - dist[i]
            c = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[c] - delta) <= tol:
                out.append((i, c + i + 1))
        return np.asarray(out, dtype=np.int64).reshape(-1, 2)
    ids, path = [0], 0.0
    for i in range(1, n):
        path += float(steps[i - 1])
        if path >= delta:
            ids.append(i)
            path = 0.0
    ids = np.asarray(ids, dtype=np.int64)
    return np.column_stack([ids[:-1], ids[1:]])


def rpe(true_poses, est_poses, delta: float = 1, unit: str = "frames", all_pairs: bool = False,
        pairs_from_reference: bool = False, rel_tol: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(translation errors (n,), rotation errors (n,) rad, pairs (n, 2))`` of the relative pose error."""
    q = np.asarray(true_poses, dtype=float)
    p = np.asarray(est_poses, dtype=float)
    pairs = rpe_pairs(q if pairs_from_reference else p, delta, unit, all_pairs, rel_tol)
    if len(pairs) == 0:
        return np.zeros(0), np.zeros(0), pairs
    q_rel = between(q[pairs[:, 0]], q[pairs[:, 1]])
    p_rel = between(p[pairs[:, 0]], p[pairs[:, 1]])
    e = between(q_rel, p_rel)
    return np.hypot(e[:, 0], e[:, 1]), np.abs(wrap_angle(e[:, 2])), pairs


def trajectory_metrics(true_poses, est_poses, divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD,
                       rpe_delta: float = 1, rpe_unit: str = "frames", all_pairs: bool = False) -> dict:
    """ATE (raw, aligned), final errors, divergence by the error threshold, and ATE/RPE statistics of
    a trajectory ``est_poses`` (N, 3) against ``true_poses`` (N, 3) at the same instants."""
    q = np.asarray(true_poses, dtype=float)
    p = np.asarray(est_poses, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        err = np.hypot(*(p[:, :2] - q[:, :2]).T)
        theta, t = align_se2(p[:, :2], q[:, :2])
        err_al = np.hypot(*(apply_se2(theta, t, p[:, :2]) - q[:, :2]).T)
        tr, rot, pairs = rpe(q, p, rpe_delta, rpe_unit, all_pairs)
    finite = bool(np.all(np.isfinite(p)))
    max_err = float(np.max(err)) if finite and len(err) else float("inf")
    return {
        "ate_raw": rmse(err),
        "ate_aligned": rmse(err_al),
        "final_position_error": float(err[-1]),
        "final_heading_error": float(abs(wrap_angle(p[-1, 2] - q[-1, 2]))),
        "max_position_error": max_err,
        "diverged": (not finite) or max_err > divergence_threshold,
        "n_poses": int(len(p)),
        "stats": {"ate_raw": error_stats(err), "ate_aligned": error_stats(err_al), "rpe_trans": error_stats(tr),
                  "rpe_rot": error_stats(rot)},
        "rpe": {"delta": rpe_delta, "unit": rpe_unit, "all_pairs": all_pairs, "pairs": int(len(pairs))},
    }
