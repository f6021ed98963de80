"""Particle maps shared between particles: a copy-on-write radix tree of landmark EKFs.

Every particle holds a map from non-negative integer keys (its landmark slots) to landmark EKFs,
5 floats each (mean x, y and the packed covariance xx, xy, yy). All maps live in two pools:

* ``ekf`` (E, 5) float: the landmark EKFs; entry 0 is the "absent" sentinel;
* ``child`` (C * F,) int: the tree's nodes, F children each (node n's children at
  ``child[n * F:(n + 1) * F]``); node 0 is the empty node (all children 0).

A particle's map is the tree under ``root[p]``: ``depth`` levels of nodes, the last of which points
into ``ekf`` (key digits in base F, most significant first, select the child at each level;
capacity ``F ** depth`` keys, grown by adding a level on top when a larger key is written). A
missing landmark is a child 0 at some level. ``fanout=2`` is Montemerlo's balanced binary tree of
landmarks (log2 N levels); wider nodes give fewer levels, fewer numpy calls per operation and
slightly larger node copies.

Sharing and copy-on-write: resampling copies roots (M integers), so particles descending from one
ancestor share every node and EKF that neither has written since. Each particle carries an
ownership ``stamp``; a node or EKF created by a particle is tagged with its stamp and may be written
in place by that particle only. Writing through a node or EKF the particle does not own copies it
first (path copying: at most ``depth`` nodes, plus the new EKF), so a write never changes another
particle's map. After resampling, a particle drawn exactly once keeps its stamp (nobody else can
see its owned nodes); every other particle gets a fresh stamp, so all it holds is shared.

Memory: pools grow on demand; when one is full, a mark-and-sweep collection from the roots frees
what no particle can reach, and the pool grows if more than a quarter of it is still alive. Memory is thus
within a small factor of the distinct nodes and EKFs alive, whatever N and M; :meth:`stats` counts
them.

Operations are vectorised over (particle, key) pairs. Paths are walked level by level; pairs of one
particle that share a node are made unique by sorting the pairs by (particle, key) once, so each
shared node is copied once. Keys shared by every particle (known data association) take a cheaper
path (:meth:`prepare` with a 1-D key array).

API (``rows`` are particle indices, ``keys`` landmark keys; values (n, 5)):

* :meth:`get` / :meth:`lookup`: read EKFs (absent keys read as entry 0, ``exists`` False);
* :meth:`prepare` + :meth:`store`: make the paths of the pairs private, then write new EKFs
  (in place where owned); :meth:`set` does both; :meth:`delete` removes keys from particles;
* :meth:`append`: each given particle adds an EKF under its own next free key (per-particle
  landmark sets of different sizes); ``count`` is each particle's number of landmarks;
* :meth:`resample`: copy references by an index array;
* :meth:`assign_shared`: give every particle the same EKFs (one entry each, shared);
* :meth:`stats`: distinct nodes and EKFs reachable from the roots.
"""

from __future__ import annotations

import numpy as np

WIDTH = 5  # floats per landmark EKF: mean (x, y), packed covariance (xx, xy, yy)


class ParticleMaps:
    """Per-particle landmark maps with copy-on-write sharing (see the module docstring)."""

    def __init__(self, n_particles: int, capacity: int = 1, fanout: int = 16, reserve: int | None = None,
                 width: int = WIDTH):
        if fanout < 2:
            raise ValueError("fanout must be at least 2")
        self.M = M = int(n_particles)
        self.F = int(fanout)
        self.depth = 1
        while self.F ** self.depth < max(1, int(capacity)):
            self.depth += 1
        if reserve is None:  # room for the map and many scans' copies before the first collection
            reserve = 2 * int(capacity) + 32 * M
        n_nodes = max(16, int(reserve))
        n_ekf = max(16, int(reserve))
        self.child = np.zeros(n_nodes * self.F, dtype=np.int64)
        self.node_owner = np.full(n_nodes, -1, dtype=np.int64)
        self.width = int(width)  # floats per entry: 5, or more for a filter's own per-landmark extras
        self.ekf = np.zeros((n_ekf, self.width))
        self.ekf_owner = np.full(n_ekf, -1, dtype=np.int64)
        self._free_nodes = np.arange(n_nodes - 1, 0, -1, dtype=np.int64)  # a stack: pop from the end
        self._n_free_nodes = n_nodes - 1
        self._free_ekf = np.arange(n_ekf - 1, 0, -1, dtype=np.int64)
        self._n_free_ekf = n_ekf - 1
        self.root = np.zeros(M, dtype=np.int64)
        self.stamp = np.arange(M, dtype=np.int64)
        self._next_stamp = M
        self.count = np.zeros(M, dtype=np.int64)  # landmarks held by each particle
        self.next_key = np.zeros(M, dtype=np.int64)  # append() hands out keys from here
        self._shared_next = 0  # a lower bound of next_key (shared keys below it need no update)
        self.n_collections = 0
        self.peak_alive_ekf = 0

    # ----------------------------------------------------------------------------- allocation
    def _alloc_nodes(self, n: int) -> np.ndarray:
        if n > self._n_free_nodes:
            self._collect(need_nodes=n)
        top = self._n_free_nodes
        self._n_free_nodes = top - n
        return self._free_nodes[top - n:top][::-1].copy()

    def _alloc_ekf(self, n: int) -> np.ndarray:
        if n > self._n_free_ekf:
            self._collect(need_ekf=n)
        top = self._n_free_ekf
        self._n_free_ekf = top - n
        return self._free_ekf[top - n:top][::-1].copy()

    def _mark(self):
        """Reachability from the roots: (node mask, EKF mask)."""
        F = self.F
        mark_n = np.zeros(self.node_owner.size, dtype=bool)
        mark_e = np.zeros(self.ekf_owner.size, dtype=bool)
        mark_n[0] = True
        mark_e[0] = True
        nodes = np.unique(self.root)
        for level in range(self.depth):
            mark_n[nodes] = True
            ch = self.child.reshape(-1, F)[nodes].ravel()
            if level == self.depth - 1:
                mark_e[ch] = True
            else:
                nxt = np.zeros(self.node_owner.size, dtype=bool)
                nxt[ch] = True
                nxt[0] = False
                nodes = np.flatnonzero(nxt)
        return mark_n, mark_e

    def _collect(self, need_nodes: int = 0, need_ekf: int = 0) -> None:
        """Mark and sweep; grow a pool that is still short or more than a quarter full (so a
        collection, O(pool), comes at most every 3/4 pool of allocations: amortised O(1))."""
        self.n_collections += 1
        mark_n, mark_e = self._mark()
        alive_n = int(mark_n.sum())
        alive_e = int(mark_e.sum())
        self.peak_alive_ekf = max(self.peak_alive_ekf, alive_e - 1)
        cap_n, cap_e = mark_n.size, mark_e.size
        if cap_n - alive_n < max(need_nodes, 3 * cap_n // 4):
            new = max(2 * cap_n, 4 * (alive_n + need_nodes))
            self.child = np.concatenate([self.child, np.zeros((new - cap_n) * self.F, dtype=np.int64)])
            self.node_owner = np.concatenate([self.node_owner, np.full(new - cap_n, -1, dtype=np.int64)])
            mark_n = np.concatenate([mark_n, np.zeros(new - cap_n, dtype=bool)])
        if cap_e - alive_e < max(need_ekf, 3 * cap_e // 4):
            new = max(2 * cap_e, 4 * (alive_e + need_ekf))
            self.ekf = np.concatenate([self.ekf, np.zeros((new - cap_e, self.width))])
            self.ekf_owner = np.concatenate([self.ekf_owner, np.full(new - cap_e, -1, dtype=np.int64)])
            mark_e = np.concatenate([mark_e, np.zeros(new - cap_e, dtype=bool)])
        free_n = np.flatnonzero(~mark_n)[::-1]
        free_e = np.flatnonzero(~mark_e)[::-1]
        self.node_owner[free_n] = -1
        self.ekf_owner[free_e] = -1
        self._free_nodes, self._n_free_nodes = free_n.copy(), free_n.size
        self._free_ekf, self._n_free_ekf = free_e.copy(), free_e.size

    def stats(self) -> dict:
        """Distinct nodes and landmark EKFs reachable from the roots (sentinels excluded), pool sizes."""
        mark_n, mark_e = self._mark()
        alive_e = int(mark_e.sum()) - 1
        self.peak_alive_ekf = max(self.peak_alive_ekf, alive_e)
        return {
            "ekf_alive": alive_e,
            "nodes_alive": int(mark_n.sum()) - 1,
            "ekf_capacity": int(self.ekf_owner.size),
            "node_capacity": int(self.node_owner.size),
            "depth": self.depth,
            "fanout": self.F,
            "landmarks_held": int(self.count.sum()),
            "collections": self.n_collections,
            "peak_ekf_alive": self.peak_alive_ekf,
        }

    def nbytes(self) -> int:
        return int(self.child.nbytes + self.node_owner.nbytes + self.ekf.nbytes + self.ekf_owner.nbytes)

    # ------------------------------------------------------------------------------ structure
    def _grow(self, max_key: int) -> None:
        """Add levels on top until ``max_key`` fits (old roots become child 0 of new roots)."""
        F = self.F
        while max_key >= F ** self.depth:
            roots, inv = np.unique(self.root, return_inverse=True)
            nz = roots != 0
            new = np.zeros(roots.size, dtype=np.int64)
            if nz.any():
                ids = self._alloc_nodes(int(nz.sum()))
                new[nz] = ids
                child = self.child.reshape(-1, F)
                child[ids] = 0
                child[ids, 0] = roots[nz]
                self.node_owner[ids] = self.node_owner[roots[nz]]
            self.root = new[inv.reshape(-1)]
            self.depth += 1

    def _digit(self, keys, level):
        return (keys // self.F ** (self.depth - 1 - level)) % self.F

    def lookup(self, keys, rows=None) -> np.ndarray:
        """EKF entry ids (0 = absent): of ``keys`` (K,) in every particle, shaped (K, M), when
        ``rows`` is None; else of the pairs (rows (n,), keys (n,)), shaped (n,)."""
        keys = np.asarray(keys, dtype=np.int64)
        F, D = self.F, self.depth
        outside = keys >= F ** D
        k = np.where(outside, 0, keys) if outside.any() else keys
        if rows is None:
            node = np.broadcast_to(self.root, (k.size, self.M))
            k = k[:, None]
        else:
            node = self.root[np.asarray(rows, dtype=np.int64)]
        child = self.child
        for level in range(D):
            node = child[node * F + self._digit(k, level)]
        if outside.any():
            node = np.where(outside[:, None] if rows is None else outside, 0, node)
        return node

    def get(self, keys, rows=None):
        """(values (..., 5), exists (...)) as :meth:`lookup` shapes them; absent keys read zeros."""
        ent = self.lookup(keys, rows)
        return self.ekf[ent], ent != 0

    # ------------------------------------------------------------------------------- writing
    def _own_roots(self, rows: np.ndarray) -> None:
        """Make the roots of the (unique) particles ``rows`` owned by them."""
        r = self.root[rows]
        need = self.node_owner[r] != self.stamp[rows]
        if need.any():
            rn = rows[need]
            new = self._alloc_nodes(rn.size)
            child = self.child.reshape(-1, self.F)
            child[new] = child[self.root[rn]]
            self.node_owner[new] = self.stamp[rn]
            self.root[rn] = new

    def _own_level(self, slot, stamp_of):
        """One level of path copying: ``slot`` (positions in ``child``, in owned parents, no
        position repeated) and the owner stamps (broadcast against ``slot``). Children there that
        the owner does not own are replaced by owned copies; returns the children (now owned)."""
        c = self.child[slot]
        need = self.node_owner[c] != stamp_of
        if need.any():
            sn = slot[need]
            st = np.broadcast_to(stamp_of, slot.shape)[need]
            new = self._alloc_nodes(sn.size)
            child = self.child.reshape(-1, self.F)
            child[new] = child[c[need]]
            self.node_owner[new] = st
            self.child[sn] = new
            c = self.child[slot]
        return c

    def prepare(self, keys, rows=None):
        """Make the paths to ``keys`` private to their particles, ready for :meth:`store`.

        ``keys`` (K,) distinct keys shared by all particles (``rows`` None), or flat pairs ``rows``
        (n,), ``keys`` (n,) with no pair repeated. Returns (slot, ent): the flat position of each
        pair's EKF pointer in ``child`` and the current EKF id (0 = absent), shaped (K, M) for shared
        keys and (n,) for pairs. Nothing else may write to the maps between prepare and store."""
        keys = np.asarray(keys, dtype=np.int64)
        if keys.size:
            top = int(keys.max())
            if top >= self.F ** self.depth:
                self._grow(top)
            if rows is None:
                if top >= self._shared_next:  # every particle's next_key is at least _shared_next
                    np.maximum(self.next_key, top + 1, out=self.next_key)
                    self._shared_next = top + 1
            else:
                np.maximum.at(self.next_key, np.asarray(rows, dtype=np.int64), keys + 1)
        F, D = self.F, self.depth
        if rows is None:
            stamp = self.stamp
            if (self.node_owner[self.root] != stamp).any():
                self._own_roots(np.arange(self.M))
            if D == 1:  # the roots hold the EKF pointers
                slot = self.root * F + keys[:, None]
                return slot, self.child[slot]
            K = keys.size
            if K > 1 and (keys[1:] < keys[:-1]).any():
                order = np.argsort(keys, kind="stable")
                sk = keys[order]
            else:
                order, sk = None, keys
            powers = F ** np.arange(D - 1, -1, -1, dtype=np.int64)
            digits = (sk[:, None] // powers) % F  # (K, D), most significant first
            par = self.root[None, :]  # (u, M): owned nodes of the unique prefixes so far
            group = np.zeros(K, dtype=np.int64)  # sorted key -> its prefix's row in par
            for level in range(D - 1):
                pre = sk // powers[level]  # prefix through this level's digit
                first = np.empty(K, dtype=bool)
                first[0] = True
                np.not_equal(pre[1:], pre[:-1], out=first[1:])
                if first.all():
                    slot = par[group] * F + digits[:, level, None]
                    group = np.arange(K)
                else:
                    u = np.flatnonzero(first)
                    slot = par[group[u]] * F + digits[u, level, None]
                    group = np.cumsum(first) - 1
                par = self._own_level(slot, stamp)
            slot = par[group] * F + digits[:, D - 1, None]
            if order is not None:
                out = np.empty_like(slot)
                out[order] = slot
                slot = out
            return slot, self.child[slot]
        rows = np.asarray(rows, dtype=np.int64)
        n = rows.size
        if n == 0:
            e = np.empty(0, dtype=np.int64)
            return e, e
        self._own_roots(np.unique(rows))
        order = np.lexsort((keys, rows))
        sr, sk = rows[order], keys[order]
        stamp = self.stamp[sr]
        par = self.root[sr]  # per pair (sorted), its owned node at the current level
        for level in range(D - 1):
            pre = sk // F ** (D - 1 - level)
            first = np.ones(n, dtype=bool)
            first[1:] = (pre[1:] != pre[:-1]) | (sr[1:] != sr[:-1])
            u = np.flatnonzero(first)
            c = self._own_level(par[u] * F + self._digit(sk[u], level), stamp[u])
            par = c[np.cumsum(first) - 1]
        slot = np.empty(n, dtype=np.int64)
        slot[order] = par * F + self._digit(sk, D - 1)
        return slot, self.child[slot]

    def store(self, slot, ent, values, rows=None) -> None:
        """Write EKF ``values`` (..., 5) at prepared positions (see :meth:`prepare`; ``rows`` as
        given there); in place where the particle owns the EKF, else into a new entry."""
        values = np.asarray(values, dtype=float)
        stamp = self.stamp if rows is None else self.stamp[np.asarray(rows, dtype=np.int64)]
        owned = self.ekf_owner[ent] == stamp  # never true at the sentinel 0 (owner -1)
        if owned.all():
            self.ekf[ent] = values
            return
        absent = ent == 0
        if absent.any():
            if rows is None:  # shared keys: slot, ent (K, M)
                self.count += absent.sum(axis=0)
            else:
                np.add.at(self.count, np.asarray(rows, dtype=np.int64)[absent], 1)
        if owned.any():
            self.ekf[ent[owned]] = values[owned]
        fresh = ~owned
        sl = slot[fresh]
        new = self._alloc_ekf(sl.size)
        self.ekf[new] = values[fresh]
        self.ekf_owner[new] = np.broadcast_to(stamp, slot.shape)[fresh]
        self.child[sl] = new

    def set(self, rows, keys, values) -> None:
        """Write EKFs for pairs (rows (n,), keys (n,), distinct pairs), adding absent keys."""
        slot, ent = self.prepare(keys, rows=rows)
        self.store(slot, ent, values, rows=rows)

    def append(self, rows, values) -> np.ndarray:
        """Each particle in ``rows`` (distinct) adds one landmark under its next free key; returns the keys."""
        rows = np.asarray(rows, dtype=np.int64)
        keys = self.next_key[rows].copy()
        self.set(rows, keys, values)
        return keys

    def delete(self, rows, keys) -> None:
        """Remove keys from particles (distinct pairs; absent keys are ignored)."""
        rows = np.asarray(rows, dtype=np.int64)
        keys = np.asarray(keys, dtype=np.int64)
        inside = keys < self.F ** self.depth
        rows, keys = rows[inside], keys[inside]
        present = self.lookup(keys, rows) != 0
        rows, keys = rows[present], keys[present]
        if rows.size == 0:
            return
        slot, _ = self.prepare(keys, rows=rows)
        self.child[slot] = 0
        np.subtract.at(self.count, rows, 1)

    def assign_shared(self, keys, values) -> None:
        """Give every particle the EKFs ``values`` (K, 5) under ``keys`` (K,), one shared entry each
        (particles then own none of them: the first write copies)."""
        keys = np.asarray(keys, dtype=np.int64)
        values = np.asarray(values, dtype=float).reshape(-1, self.width)
        # build the tree in particle 0 with a stamp no particle holds, then share its root
        saved = self.stamp[0]
        self.stamp[0] = self._next_stamp
        self._next_stamp += 1
        slot, ent = self.prepare(keys, rows=np.zeros(keys.size, dtype=np.int64))
        self.store(slot, ent, values, rows=np.zeros(keys.size, dtype=np.int64))
        self.stamp[0] = saved
        self.root[:] = self.root[0]
        self.count[:] = self.count[0]
        self.next_key[:] = max(int(self.next_key[0]), int(keys.max()) + 1 if keys.size else 0)

    # ------------------------------------------------------------------------------ resampling
    def resample(self, idx) -> None:
        """Particle i becomes a copy of particle idx[i] (references only)."""
        idx = np.asarray(idx, dtype=np.int64)
        times = np.bincount(idx, minlength=self.M)
        keep = times[idx] == 1
        stamp = np.empty(self.M, dtype=np.int64)
        stamp[keep] = self.stamp[idx[keep]]
        n_new = self.M - int(keep.sum())
        stamp[~keep] = self._next_stamp + np.arange(n_new)
        self._next_stamp += n_new
        self.stamp = stamp
        self.root = self.root[idx]
        self.count = self.count[idx]
        self.next_key = self.next_key[idx]

    # ------------------------------------------------------------------------------ reading all
    def keys_held(self) -> np.ndarray:
        """Sorted keys held by at least one particle."""
        F = self.F
        child = self.child.reshape(-1, F)
        nodes = np.unique(self.root)
        nodes = nodes[nodes != 0]
        prefix = np.zeros(nodes.size, dtype=np.int64)
        for level in range(self.depth):
            ch = child[nodes]  # (u, F)
            keys = prefix[:, None] * F + np.arange(F)
            nz = ch != 0
            nodes, prefix = ch[nz], keys[nz]
            if level < self.depth - 1:  # a node sits at one key prefix only: dedupe by id
                nodes, first = np.unique(nodes, return_index=True)
                prefix = prefix[first]
        return np.unique(prefix)
