"""Resampling schemes and the effective sample size.

Every scheme is a pure function ``indices = scheme(weights, rng, m=None)``: ``weights`` (n,) are
non-negative (normalised here), ``rng`` a :class:`numpy.random.Generator`, ``m`` the number of
offspring (default n). The result is an int array (m,) of parent indices in ascending order, so
``particles[indices]`` is the resampled set (copy by fancy indexing). Every scheme is unbiased: the
expected number of offspring of parent i is m w_i.

Random draws per call (the filters' oracle tests rely on them being fixed):

* ``systematic``: one uniform; offspring at (u + j) / m, j = 0..m-1.
* ``stratified``: m uniforms; offspring j at (u_j + j) / m.
* ``multinomial``: m uniforms, each inverted through the cumulative weights.
* ``residual``: floor(m w_i) copies of each parent, then the remaining r offspring drawn by
  ``multinomial`` from the residual weights (r uniforms; none when r = 0).
"""

from __future__ import annotations

import numpy as np


def _normalised(weights) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights must be a non-empty 1-D array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be finite and non-negative")
    total = w.sum()
    if not total > 0:
        raise ValueError("weights sum to zero")
    return w / total


def _size(m, n) -> int:
    m = n if m is None else int(m)
    if m < 1:
        raise ValueError(f"m must be a positive integer, got {m}")
    return m


def _invert(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indices i with cumsum(w)[i-1] <= u < cumsum(w)[i] (the last bin closed at 1)."""
    c = np.cumsum(w)
    c[-1] = 1.0
    idx = np.searchsorted(c, u, side="right")
    return np.minimum(idx, w.size - 1)


def systematic(weights, rng: np.random.Generator, m: int | None = None) -> np.ndarray:
    w = _normalised(weights)
    m = _size(m, w.size)
    u = (rng.random() + np.arange(m)) / m
    return _invert(w, u)


def stratified(weights, rng: np.random.Generator, m: int | None = None) -> np.ndarray:
    w = _normalised(weights)
    m = _size(m, w.size)
    u = (rng.random(m) + np.arange(m)) / m
    return _invert(w, u)


def multinomial(weights, rng: np.random.Generator, m: int | None = None) -> np.ndarray:
    w = _normalised(weights)
    m = _size(m, w.size)
    return np.sort(_invert(w, rng.random(m)))


def residual(weights, rng: np.random.Generator, m: int | None = None) -> np.ndarray:
    w = _normalised(weights)
    m = _size(m, w.size)
    mw = m * w
    # tolerance so that exactly representable multiples (equal weights) are not lost to rounding
    counts = np.floor(mw * (1.0 + 1e-12)).astype(np.int64)
    counts = np.minimum(counts, m)
    excess = int(counts.sum()) - m
    if excess > 0:  # only possible through the tolerance: take the surplus from the largest counts
        for i in np.argsort(-counts)[:excess]:
            counts[i] -= 1
    idx = np.repeat(np.arange(w.size), counts)
    r = m - idx.size
    if r > 0:
        res = np.maximum(mw - counts, 0.0)
        if not res.sum() > 0:
            res = w
        idx = np.concatenate([idx, multinomial(res, rng, r)])
        idx.sort()
    return idx


RESAMPLERS = {
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
    "multinomial": multinomial,
}


def get_resampler(name: str):
    """The scheme called ``name`` (one of :data:`RESAMPLERS`)."""
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise ValueError(f"unknown resampler {name!r} (known: {', '.join(RESAMPLERS)})") from None


def effective_sample_size(weights) -> float:
    """Neff = 1 / sum(w_i^2) of the normalised weights (n for equal weights, 1 for one-hot)."""
    w = _normalised(weights)
    return float(1.0 / np.dot(w, w))


def effective_sample_size_log(log_weights) -> float:
    """Neff from (unnormalised) log weights, computed stably."""
    lw = np.asarray(log_weights, dtype=float)
    w = np.exp(lw - lw.max())
    return effective_sample_size(w)
