"""Multiple-testing adjustments of p-values: Holm's step-down (family-wise error) and
Benjamini-Hochberg's step-up (false-discovery rate). Pure functions; an adjusted p-value at most alpha
is the hypothesis rejected by the procedure at level alpha."""

from __future__ import annotations

import numpy as np


def adjusted(p, method: str) -> np.ndarray:
    """Adjusted p-values of ``p`` by ``method`` "holm" or "bh", in the input order (each at most 1)."""
    p = np.asarray(p, dtype=float)
    m = p.size
    if m == 0:
        return p
    order = np.argsort(p, kind="stable")
    ranked = p[order]
    if method == "holm":  # max over j <= i of (m - j + 1) p_(j)
        adj = np.maximum.accumulate((m - np.arange(m)) * ranked)
    elif method == "bh":  # min over j >= i of m p_(j) / j
        adj = np.minimum.accumulate((ranked * m / np.arange(1, m + 1))[::-1])[::-1]
    else:
        raise ValueError(f"unknown adjustment {method!r} (holm, bh)")
    out = np.empty(m)
    out[order] = np.minimum(adj, 1.0)
    return out
