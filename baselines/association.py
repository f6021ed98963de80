"""Data association for a single-hypothesis Gaussian filter: individual compatibility, nearest
neighbour and Neira & Tardos's joint compatibility branch and bound (JCBB).

One scan of ``m`` observations against ``L`` mapped landmarks of a state ``x`` with covariance ``P``
(n x n). The measurement Jacobian of observation i on landmark j is zero except in the vehicle's 3
columns (``Hv[i, j]``, 2 x 3) and the landmark's 2 columns starting at ``cols[j]`` (``Hl[i, j]``,
2 x 2); ``v[i, j]`` is the innovation (bearing wrapped). With ``R`` the sensor covariance:

* **individual compatibility**: ``d2[i, j] = v^T S^-1 v`` with ``S = H P H^T + R`` at most
  ``chi2.ppf(gate_probability, 2)``;
* **joint compatibility** of a hypothesis ``{(i_1, j_1), ..., (i_k, j_k)}``: the stacked innovation
  ``nu`` and Jacobian ``H`` give ``D2 = nu^T (H P H^T + I_k (x) R)^-1 nu`` at most
  ``chi2.ppf(gate_probability, 2k)``; the off-diagonal 2 x 2 blocks ``H_a P H_b^T`` are built from
  the sparse blocks (vehicle-vehicle, vehicle-landmark and landmark-landmark parts of P).
* **nearest neighbour** (:func:`nearest_neighbour`): among the individually compatible pairs, the
  pair of smallest ``d2`` is taken first, then the next smallest whose observation and landmark are
  both free, and so on (greedy global nearest neighbour; mutual exclusion: no landmark takes two
  observations of one scan).
* **JCBB** (:func:`jcbb`; Neira & Tardos 2001, "Data association in stochastic mapping using the joint
  compatibility test"): a depth-first search over the observations in order; observation i is paired
  with each individually compatible, still free landmark (in order of ``d2``) whose addition keeps the
  hypothesis jointly compatible, or left unpaired. The best hypothesis has the most pairings, ties
  broken by the smaller joint ``D2``. Bound: a branch is cut when its pairings plus the observations
  still to come cannot beat the best (or can only tie it with a ``D2`` already no smaller: ``D2``
  never decreases when a pairing is added, it gains a Schur-complement term). Mutual exclusion holds
  by construction. ``max_nodes`` caps the search (the best hypothesis found so far is returned and
  ``JCBBResult.complete`` is False); the cap is never reached on the scans of the tests.

The search's definition of "jointly compatible" is the algorithm's: every hypothesis on the path to a
leaf (every prefix in observation order) passes its own joint test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from datasets import observe, observe_jacobians, wrap_angle


@dataclass(frozen=True)
class ScanCandidates:
    """Innovations and sparse Jacobians of every (observation, landmark) pair of one scan."""

    v: np.ndarray  # (m, L, 2)
    Hv: np.ndarray  # (m, L, 2, 3)
    Hl: np.ndarray  # (m, L, 2, 2)
    cols: np.ndarray  # (L,) state index of each landmark's x coordinate
    d2: np.ndarray  # (m, L) individual Mahalanobis distance squared

    @property
    def m(self) -> int:
        return int(self.v.shape[0])


def candidates(x, P, R, z, cols) -> ScanCandidates:
    """Pairs of the observations ``z`` (m, 2) with the landmarks at state indices ``cols`` (L,)."""
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    cols = np.asarray(cols, dtype=np.int64)
    m, L = len(z), len(cols)
    if L == 0:
        e = np.zeros((m, 0))
        return ScanCandidates(np.zeros((m, 0, 2)), np.zeros((m, 0, 2, 3)), np.zeros((m, 0, 2, 2)), cols, e)
    pose = x[:3]
    lm = np.stack([x[cols], x[cols + 1]], axis=1)  # (L, 2)
    zhat = observe(pose, lm)  # (L, 2)
    Hv1, Hl1 = observe_jacobians(pose, lm)  # (L, 2, 3), (L, 2, 2)
    Pvv = P[:3, :3]
    Pvm = np.stack([P[:3, c:c + 2] for c in cols])  # (L, 3, 2)
    Pmm = np.stack([P[c:c + 2, c:c + 2] for c in cols])  # (L, 2, 2)
    HvT, HlT = np.swapaxes(Hv1, -1, -2), np.swapaxes(Hl1, -1, -2)
    cross = Hv1 @ Pvm @ HlT
    S = Hv1 @ Pvv @ HvT + cross + np.swapaxes(cross, -1, -2) + Hl1 @ Pmm @ HlT + R  # (L, 2, 2)
    Si = np.linalg.inv(S)
    v = z[:, None, :] - zhat[None, :, :]
    v[..., 1] = wrap_angle(v[..., 1])
    d2 = np.einsum("mli,lij,mlj->ml", v, Si, v)
    return ScanCandidates(v, np.broadcast_to(Hv1, (m, L, 2, 3)), np.broadcast_to(Hl1, (m, L, 2, 2)), cols, d2)


def gate(gate_probability: float, dof: int = 2) -> float:
    return float(chi2.ppf(gate_probability, dof))


def nearest_neighbour(c: ScanCandidates, gate_probability: float) -> np.ndarray:
    """(m,) landmark index per observation (-1 = unpaired): greedy global nearest neighbour."""
    out = np.full(c.m, -1, dtype=np.int64)
    if c.d2.size == 0:
        return out
    g = gate(gate_probability)
    ii, jj = np.nonzero(c.d2 <= g)
    order = np.argsort(c.d2[ii, jj], kind="stable")
    used = set()
    for t in order:
        i, j = int(ii[t]), int(jj[t])
        if out[i] < 0 and j not in used:
            out[i] = j
            used.add(j)
    return out


def joint_nis(c: ScanCandidates, P, R, pairs) -> float:
    """Joint D2 of the hypothesis ``pairs`` = [(i, j), ...] (0 for the empty hypothesis)."""
    k = len(pairs)
    if k == 0:
        return 0.0
    nu = np.concatenate([c.v[i, j] for i, j in pairs])
    S = np.empty((2 * k, 2 * k))
    Pvv = P[:3, :3]
    for a, (ia, ja) in enumerate(pairs):
        Hva, Hla, ca = c.Hv[ia, ja], c.Hl[ia, ja], int(c.cols[ja])
        for b in range(a, k):
            ib, jb = pairs[b]
            Hvb, Hlb, cb = c.Hv[ib, jb], c.Hl[ib, jb], int(c.cols[jb])
            blk = (Hva @ Pvv @ Hvb.T + Hva @ P[:3, cb:cb + 2] @ Hlb.T + Hla @ P[ca:ca + 2, :3] @ Hvb.T
                   + Hla @ P[ca:ca + 2, cb:cb + 2] @ Hlb.T)
            if a == b:
                blk = blk + R
            S[2 * a:2 * a + 2, 2 * b:2 * b + 2] = blk
            S[2 * b:2 * b + 2, 2 * a:2 * a + 2] = blk.T
    return float(nu @ np.linalg.solve(S, nu))


@dataclass(frozen=True)
class JCBBResult:
    assoc: np.ndarray  # (m,) landmark index per observation, -1 = unpaired
    n_pairs: int
    d2: float  # joint D2 of the best hypothesis
    nodes: int  # hypotheses tested
    complete: bool  # False when max_nodes cut the search


def jcbb(c: ScanCandidates, P, R, gate_probability: float, max_nodes: int = 20000) -> JCBBResult:
    """Joint compatibility branch and bound (see the module docstring)."""
    m = c.m
    g1 = gate(gate_probability)
    thresholds = [0.0] + [gate(gate_probability, 2 * k) for k in range(1, m + 1)]
    options = [[int(j) for j in np.argsort(c.d2[i], kind="stable") if c.d2[i, j] <= g1] if c.d2.size else []
               for i in range(m)]
    best = {"pairs": [], "n": 0, "d2": 0.0}
    state = {"nodes": 0, "complete": True}

    def rec(i, pairs, d2, used):
        n = len(pairs)
        if n + (m - i) < best["n"] or (n + (m - i) == best["n"] and d2 >= best["d2"] and best["n"] > 0):
            return
        if i == m:
            if n > best["n"] or (n == best["n"] and d2 < best["d2"]):
                best.update(pairs=list(pairs), n=n, d2=d2)
            return
        for j in options[i]:
            if j in used:
                continue
            if state["nodes"] >= max_nodes:
                state["complete"] = False
                break
            state["nodes"] += 1
            cand = pairs + [(i, j)]
            d2c = joint_nis(c, P, R, cand)
            if d2c <= thresholds[n + 1]:
                rec(i + 1, cand, d2c, used | {j})
        rec(i + 1, pairs, d2, used)

    rec(0, [], 0.0, frozenset())
    assoc = np.full(m, -1, dtype=np.int64)
    for i, j in best["pairs"]:
        assoc[i] = j
    return JCBBResult(assoc, best["n"], float(best["d2"]), state["nodes"], state["complete"])
