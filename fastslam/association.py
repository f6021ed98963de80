"""Per-particle maximum-likelihood data association for FastSLAM 1.0 and 2.0 (``association = "ml"``).

The log's landmark ids are never read: each particle keeps its own landmark set in the shared maps
(:class:`fastslam.maps.ParticleMaps`, keys handed out per particle by ``append``), and at every scan
each particle associates the scan's observations with its own landmarks:

* **likelihood**: for observation j and the particle's landmark k, ``l_jk = N(z_j - h(x, m_k); 0, S)``
  with ``S = H_l P_k H_l^T + R`` at the particle's pose (FastSLAM 1.0) or
  ``S = H_v P_v H_v^T + H_l P_k H_l^T + R`` at its predicted pose and pose covariance (FastSLAM
  2.0); a pair is a candidate when its Mahalanobis distance is inside the chi-square gate
  ``gate_probability`` (2 dof);
* **mutual exclusion** (no two observations of one scan on one landmark): each particle takes its
  candidate pairs greedily in order of decreasing likelihood, each time removing the observation and
  the landmark from the rest (vectorised over particles: one argmax over the scan's (observation,
  landmark) pairs per round, as many rounds as observations);
* **new landmark** (Montemerlo's p0): an observation left unpaired starts a new landmark when the
  likelihood of *every* existing landmark (gated or not) is below ``p0``, else it is treated as
  clutter. ``p0`` is the likelihood of a measurement at Mahalanobis distance
  ``chi2.ppf(new_landmark_probability, 2)`` from a landmark whose only uncertainty is the sensor's:
  ``log p0 = -log(2 pi sqrt(det R)) - chi2.ppf(q, 2) / 2``. A new landmark or a clutter observation
  contributes ``p0`` to the particle's weight, a paired one its likelihood;
* **existence** (Montemerlo et al.'s FastSLAM 2.0 paper, section "unknown data association": a
  counter per landmark): a new landmark starts at 1; every scan it is paired adds 1, every scan it
  is predicted inside the sensor's range and field of view (its 3-sigma predicted measurement
  inside both limits) and not paired subtracts ``existence_miss`` (1 by default: a real landmark
  gains on average while P_D > 1/2; a sensor that misses most landmarks in view, as MRCLAM's
  camera does, needs a small value, below P_D / (1 - P_D)); below 0 the
  landmark is removed from that particle. The counter is the sixth float of the map entry. A scan's
  writes (paired updates, existence changes, new landmarks under each particle's next free keys,
  ``maps.next_key``, in observation order as ``maps.append`` would hand them out) go to the maps in
  one ``maps.set``, then the removals in one ``maps.delete``.

Candidates (:class:`LandmarkIndex`, the run's pre-filter): a filter run keeps, per key, a box that
holds the mean of every particle's landmark under that key and the largest trace of their
covariances (widened at every write, made exact again when the key is a candidate at every 8th
scan). A scan evaluates, for all particles at once, only the keys whose box comes within ``r_k`` of
the box of the particles' positions, ``r_k = max(max_range, z_max + sqrt(T s_k))`` with ``z_max``
the scan's largest measured range, ``T = max(gate_d2, chi2.ppf(new_landmark_probability, 2))`` and
``s_k = tr P_k + max tr P_v[xy] + R_rr``, a bound on the range variance S_rr. A key left out is
exactly one that could not have mattered: since ``v^T S^-1 v >= v_r^2 / S_rr`` and ``det S >= det R``,
each of its (observation, particle) pairs is outside the gate and below p0, and it lies beyond the
sensor's range, so it is not expected in view (no existence change). The associations, weights
and maps are therefore those of evaluating every key held, bit for bit (the same element-wise
arithmetic on a subset, keys kept in ascending order, so even ties resolve alike;
``tests/fastslam/test_association.py`` checks it on seeded cluttered and ambiguous runs). Each
particle's held candidates are then packed into slots in ascending key order (:class:`Association`),
so the arithmetic runs on (n, C, M) arrays, C the most candidates any one particle holds, rather
than on the union of the particles' keys (C against K is measured in docs/measurements.md,
"FastSLAM"). The per-scan cost is O(n C M) plus a walk of the candidates' paths and a few vectorised
comparisons over the index's K keys, instead of O(n K M)
plus a walk of every particle's tree; ``benchmarks/bench_association.py`` measures it.
Without an index (``associate(..., index=None)``, the hand-made tests) every key held is a candidate.

The estimate (:func:`best_hypothesis`): the pose moments stay the weighted mixture's; the map is the
highest-weight particle's (its landmarks with an existence counter of at least 2, i.e. seen again
after their creation: a landmark seen once and then out of view, as most false returns are, keeps
its counter of 1 and is not reported; means and EKF covariances, ids = its keys) and
``obs_assoc`` is that particle's lineage's association of every observation (traced back through
the resampling ancestry; an observation on a landmark the lineage later removed is -1).
"""

from __future__ import annotations

import math

import numpy as np

from datasets import wrap_angle

from .landmark import LOG2PI, ekf_init, ekf_update, innovation_cov, predict_observation

ASSOC_WIDTH = 6  # map entry: EKF (mean x, y, packed covariance xx, xy, yy) and the existence counter
MIN_REPORTED = 2.0  # existence counter a landmark needs to be in the estimate (seen at least twice)
CLUTTER = -1
NEW = -2


def log_p0(R, new_landmark_probability: float) -> float:
    """log of Montemerlo's new-landmark likelihood p0 (module docstring)."""
    det = float(R[0, 0] * R[1, 1] - R[0, 1] ** 2)
    from scipy.stats import chi2  # here: importing fastslam (e.g. for `run --help`'s defaults) stays light

    return -LOG2PI - 0.5 * math.log(det) - 0.5 * float(chi2.ppf(new_landmark_probability, 2))


class LandmarkIndex:
    """The candidate pre-filter of a filter run (module docstring): per key a box ``lo``, ``hi``
    (K, 2) over the means of every particle's landmark under that key, ``tr`` (K,) the largest trace
    of their covariances, ``live`` (K,) whether some particle may hold the key. Conservative: every
    write widens the box (:meth:`include`), :meth:`refresh` (every ``refresh_every`` scans) makes the
    candidates' boxes exact again."""

    def __init__(self, capacity: int = 64, refresh_every: int = 8):
        cap = max(1, int(capacity))
        self.scans = 0
        self.refresh_every = max(1, int(refresh_every))  # exact boxes for the candidates every this many scans
        self.lo = np.full((cap, 2), np.inf)
        self.hi = np.full((cap, 2), -np.inf)
        self.tr = np.zeros(cap)
        self.live = np.zeros(cap, dtype=bool)

    def _reserve(self, top: int) -> None:
        cap = self.live.size
        if top < cap:
            return
        new = max(2 * cap, top + 1)
        self.lo = np.concatenate([self.lo, np.full((new - cap, 2), np.inf)])
        self.hi = np.concatenate([self.hi, np.full((new - cap, 2), -np.inf)])
        self.tr = np.concatenate([self.tr, np.zeros(new - cap)])
        self.live = np.concatenate([self.live, np.zeros(new - cap, dtype=bool)])

    def include(self, keys, vals) -> None:
        """Widen the boxes of ``keys`` (t,) (repeats allowed) by the landmark EKFs ``vals`` (t, >= 5)."""
        keys = np.asarray(keys, dtype=np.int64)
        if keys.size == 0:
            return
        self._reserve(int(keys.max()))
        np.minimum.at(self.lo, keys, vals[:, :2])
        np.maximum.at(self.hi, keys, vals[:, :2])
        np.maximum.at(self.tr, keys, vals[:, 2] + vals[:, 4])
        self.live[keys] = True

    def refresh(self, keys, held, vals) -> None:
        """Exact boxes of the candidate ``keys`` (K,) from every particle's entries, ``held`` (K, M)
        and ``vals`` (K, M, >= 5); a key no particle holds leaves the index (until written again)."""
        any_held = held.any(axis=1)
        h = held[..., None]
        self.lo[keys] = np.where(h, vals[..., :2], np.inf).min(axis=1)
        self.hi[keys] = np.where(h, vals[..., :2], -np.inf).max(axis=1)
        self.tr[keys] = np.where(held, vals[..., 2] + vals[..., 4], 0.0).max(axis=1)
        self.live[keys] = any_held

    def candidates(self, pose, Pv, z, R, gate_d2: float, lp0: float, max_range: float) -> np.ndarray:
        """Sorted keys that may pair with, start a new landmark against, or be expected in view of
        the scan ``z`` from the particle poses ``pose`` (module docstring); the rest cannot."""
        live = np.flatnonzero(self.live)
        if live.size == 0:
            return live
        det = float(R[0, 0] * R[1, 1] - R[0, 1] ** 2)
        t_new = -2.0 * (lp0 + LOG2PI) - math.log(det)  # chi2.ppf(new_landmark_probability, 2)
        T = 1.01 * max(gate_d2, t_new)  # 1 % and 1 mm of slack against rounding
        s_pose = 0.0 if Pv is None else float(np.max(Pv[:, 0, 0] + Pv[:, 1, 1]))
        x, y = pose[:, 0], pose[:, 1]
        lo, hi = self.lo[live], self.hi[live]
        gx = np.maximum(np.maximum(lo[:, 0] - x.max(), x.min() - hi[:, 0]), 0.0)
        gy = np.maximum(np.maximum(lo[:, 1] - y.max(), y.min() - hi[:, 1]), 0.0)
        gap2 = gx * gx + gy * gy  # squared distance between the key's box and the poses' box
        r = np.full(live.size, float(max_range))
        if z.shape[0]:
            reach = float(z[:, 0].max()) + np.sqrt(T * (self.tr[live] + s_pose + float(R[0, 0])))
            np.maximum(r, reach, out=r)
        r += 1e-3
        return live[gap2 <= r * r]


class Association:
    """One scan's per-particle association (all particles at once), in slots: slot s of particle m
    is its s-th candidate landmark in ascending key order (``keys[s, m]``, -1 for an empty slot)."""

    def __init__(self, keys, ent, vals, pick, ll, new, visible, index=None):
        self.index = index  # the run's LandmarkIndex (apply widens it by the writes), or None
        self.keys = keys  # (K, M) the key in each particle's slot, -1 where empty
        self.ent = ent  # (K, M) entries (0 = empty slot)
        self.vals = vals  # (K, M, 6)
        self.pick = pick  # (n, M) the slot chosen, or CLUTTER / NEW
        self.ll = ll  # (n, M) log likelihood of the chosen pair (association stage), NaN if none
        self.new = new  # (n, M) bool
        self.visible = visible  # (K, M) held and predicted inside the sensor's view


def associate(pose, Pv, maps, z, R, gate_d2: float, lp0: float, max_range: float, fov: float,
              index: LandmarkIndex | None = None) -> Association:
    """Associate the scan's observations ``z`` (n, 2) in every particle (module docstring).

    ``Pv``: per-particle pose covariances (M, 3, 3) (FastSLAM 2.0's predicted pose) or None.
    ``index``: the run's candidate pre-filter (every write to ``maps`` must have gone through
    :func:`apply` with it), or None to evaluate every key any particle holds."""
    M = pose.shape[0]
    n = z.shape[0]
    keys = maps.keys_held() if index is None else index.candidates(pose, Pv, z, R, gate_d2, lp0, max_range)
    K = keys.size
    pick = np.full((n, M), NEW, dtype=np.int64)
    ll_pick = np.full((n, M), np.nan)
    if K == 0:
        return Association(np.zeros((0, M), dtype=np.int64), np.zeros((0, M), dtype=np.int64),
                           np.zeros((0, M, maps.width)), pick, ll_pick, np.ones((n, M), dtype=bool),
                           np.zeros((0, M), dtype=bool), index)
    ent_k = maps.lookup(keys)  # (K, M)
    held_k = ent_k != 0
    if index is not None:
        index.scans += 1
        if index.scans % index.refresh_every == 0:
            index.refresh(keys, held_k, maps.ekf[ent_k])
    # each particle's held candidates packed into slots 0..C-1 in ascending key order (empty slots:
    # entry 0, not held), so the arithmetic below runs on (C, M) for C = the most any particle holds
    # rather than (K, M); ascending order keeps the greedy argmax's tie order that of the keys
    kk, mk = np.nonzero(held_k)
    rank = (np.cumsum(held_k, axis=0) - 1)[kk, mk]
    K = int(rank.max()) + 1 if rank.size else 1
    slot_key = np.full((K, M), -1, dtype=np.int64)
    slot_key[rank, mk] = keys[kk]
    ent = np.zeros((K, M), dtype=np.int64)
    ent[rank, mk] = ent_k[kk, mk]
    keys = slot_key
    vals = maps.ekf[ent]  # (K, M, 6)
    held = ent != 0
    x, y, phi = pose[:, 0], pose[:, 1], pose[:, 2]
    mx = np.where(held, vals[..., 0], x + 1e3)  # absent: a harmless far point, masked below
    my = np.where(held, vals[..., 1], y)
    d, bearing, a, b, c, e = predict_observation(x, y, phi, mx, my)
    bearing = wrap_angle(bearing)
    s00, s01, s11 = innovation_cov(a, b, c, e, vals[..., 2], vals[..., 3], vals[..., 4], R)[:3]
    if Pv is not None:  # + H_v P_v H_v^T, h0 = (-a, -b, 0), h1 = (-c, -e, -1)
        p = Pv[None]  # (1, M, 3, 3)
        u0 = -(p[..., 0] * a[..., None] + p[..., 1] * b[..., None])  # P_v h0^T (K, M, 3)
        u1 = -(p[..., 0] * c[..., None] + p[..., 1] * e[..., None] + p[..., 2])
        s00 = s00 - (a * u0[..., 0] + b * u0[..., 1])
        s01 = s01 - (a * u1[..., 0] + b * u1[..., 1])
        s11 = s11 - (c * u1[..., 0] + e * u1[..., 1] + u1[..., 2])
    det = s00 * s11 - s01 * s01
    # gauss_loglik's arithmetic, with S^-1 and log det S taken once for all observations
    i00 = s11 / det
    i01 = -s01 / det
    i11 = s00 / det
    with np.errstate(invalid="ignore", divide="ignore"):
        logdet = np.log(det)
    ok = held & (det > 0)
    LL = np.empty((n, K, M))
    gated = np.empty((n, K, M), dtype=bool)
    for j in range(n):
        vr = z[j, 0] - d
        vb = wrap_angle(z[j, 1] - bearing)
        d2 = vr * vr * i00 + 2.0 * vr * vb * i01 + vb * vb * i11
        LL[j] = np.where(held, -0.5 * (d2 + logdet) - LOG2PI, -np.inf)
        gated[j] = ok & (d2 <= gate_d2)
    best_any = LL.max(axis=1)  # (n, M): the likeliest landmark of each observation, gated or not
    cand = np.where(gated, LL, -np.inf).reshape(n * K, M)
    cols = np.arange(M)
    for _ in range(min(n, K)):
        flat = np.argmax(cand, axis=0)  # (M,)
        val = cand[flat, cols]
        ok = np.isfinite(val)
        if not ok.any():
            break
        j, k = np.divmod(flat, K)
        m = cols[ok]
        pick[j[ok], m] = k[ok]
        ll_pick[j[ok], m] = val[ok]
        c3 = cand.reshape(n, K, M)
        c3[j[ok], :, m] = -np.inf
        c3[:, k[ok], m] = -np.inf
    unpaired = pick == NEW
    new = unpaired & (best_any < lp0)
    pick[unpaired & ~new] = CLUTTER
    # expected in view: the 3-sigma predicted measurement lies inside the range and field of view (a
    # landmark at the edge, which the sensor may or may not report, loses no existence evidence)
    with np.errstate(invalid="ignore"):
        visible = (held & (d + 3.0 * np.sqrt(s00) < max_range)
                   & (np.abs(bearing) + 3.0 * np.sqrt(s11) < 0.5 * fov))
    return Association(keys, ent, vals, pick, ll_pick, new, visible, index)


def apply(run, pose, A: Association, z, R):
    """Update the paired landmarks from ``pose`` (M, 3), count existence, remove, add the new ones.

    Returns (ll (n, M) of the paired updates at ``pose``, record (n, M): the key each observation
    went to in each particle, -1 for clutter)."""
    maps = run.maps
    n, M = A.pick.shape
    K = A.ent.shape[0]
    record = np.full((n, M), CLUTTER, dtype=np.int64)
    ll_out = np.full((n, M), np.nan)
    paired = A.pick >= 0
    miss = float(getattr(run, "existence_miss", 1.0))
    rows_w, keys_w, vals_w = [], [], []  # the writes (particle, key, EKF), made at once
    delta = -miss * A.visible  # (K, M): -miss where expected and (so far) not paired
    jj, mm = np.nonzero(paired)
    kk = A.pick[jj, mm]
    if K:
        delta[kk, mm] = 1
        touched = (delta != 0) & (A.ent != 0)
        tk, tm = np.nonzero(touched)
        vals = A.vals[tk, tm].copy()  # (t, 6)
        vals[:, 5] += delta[tk, tm]
        # the paired ones get their EKF update
        pos = np.full((K, M), -1, dtype=np.int64)
        pos[tk, tm] = np.arange(tk.size)
        u = pos[kk, mm]
        if u.size:
            out = np.empty((u.size, 5))
            res = ekf_update(pose[mm, 0], pose[mm, 1], pose[mm, 2], vals[u, :5], z[jj, 0], z[jj, 1], R, out)
            vals[u, :5] = out
            ll_out[jj, mm] = res[0]
            record[jj, mm] = A.keys[kk, mm]
            run.n_updates += int(u.size)
        gone = vals[:, 5] < 0
        keep = ~gone
        if keep.any():
            rows_w.append(tm[keep])
            keys_w.append(A.keys[tk[keep], tm[keep]])
            vals_w.append(vals[keep])
    # new landmarks: each particle's under its next free keys, in observation order (as one append per
    # observation would hand them out), written with the updates in one call
    jn, mn = np.nonzero(A.new)
    if jn.size:
        v = np.empty((jn.size, ASSOC_WIDTH))
        ekf_init(pose[mn, 0], pose[mn, 1], pose[mn, 2], z[jn, 0], z[jn, 1], R, v[:, :5])
        v[:, 5] = 1.0
        rank = (np.cumsum(A.new, axis=0) - 1)[jn, mn]
        new_keys = maps.next_key[mn] + rank
        record[jn, mn] = new_keys
        rows_w.append(mn)
        keys_w.append(new_keys)
        vals_w.append(v)
        run.n_inits += int(jn.size)
    if rows_w:
        keys_all, vals_all = np.concatenate(keys_w), np.concatenate(vals_w)
        maps.set(np.concatenate(rows_w), keys_all, vals_all)
        if A.index is not None:
            A.index.include(keys_all, vals_all)
    if K and gone.any():
        maps.delete(tm[gone], A.keys[tk[gone], tm[gone]])
        run.n_removed += int(gone.sum())
    return ll_out, record


def best_hypothesis(w, maps, history, n_obs: int):
    """(landmark keys (L,), means (L, 2), covariances (L, 2, 2), obs_assoc (n_obs,)) of the
    highest-weight particle and its lineage (module docstring). ``history``: the run's events in
    time order, ("scan", obs_slice, record (n, M)) and ("resample", idx)."""
    p = int(np.argmax(w))
    keys_all = maps.keys_held()
    ent = maps.lookup(keys_all, rows=np.full(keys_all.size, p, dtype=np.int64)) if keys_all.size else \
        np.zeros(0, dtype=np.int64)
    held = ent != 0
    held[held] = maps.ekf[ent[held], 5] >= MIN_REPORTED  # seen once only: provisional, not reported
    keys = keys_all[held]
    vals = maps.ekf[ent[held]]
    mean = vals[:, :2].copy()
    cov = np.empty((keys.size, 2, 2))
    cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0], cov[:, 1, 1] = vals[:, 2], vals[:, 3], vals[:, 3], vals[:, 4]
    index = {int(k): i for i, k in enumerate(keys)}
    obs_assoc = np.full(n_obs, -1, dtype=np.int64)
    for ev in reversed(history):
        if ev[0] == "resample":
            p = int(ev[1][p])
        else:
            _, sl, record = ev
            for o, key in zip(range(sl.start, sl.stop), record[:, p].tolist(), strict=True):
                obs_assoc[o] = index.get(key, -1) if key >= 0 else -1
    return keys.astype(np.int64), mean, cov, obs_assoc
