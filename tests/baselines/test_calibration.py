"""The variance-component calibration's pieces that need no data: the (weighted) hat-matrix traces."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from baselines.calibration import hat_traces


def test_weighted_hat_traces_match_the_exact_ones():
    """Hutchinson's estimate of sum_i w_i H_ii (probes +-sqrt(w_i)) agrees with the exact weighted
    trace of H = J (J^T J)^-1 J^T within 4 of its own standard errors, for plain (w = 1) and weighted
    groups; a group's unweighted trace is its share of the column count."""
    rng = np.random.default_rng(11)
    J = rng.standard_normal((300, 20))
    H = J @ np.linalg.solve(J.T @ J, J.T)
    h = np.diag(H)
    groups = {"a": np.arange(0, 150), "b": np.arange(150, 300)}
    w = {"b": rng.uniform(0.0, 1.0, 150)}
    got = hat_traces(sp.csr_matrix(J), {**groups, "b_w": groups["b"]}, np.random.default_rng(3), probes=400,
                     weights={"b_w": w["b"]})
    exact = {"a": h[:150].sum(), "b": h[150:].sum(), "b_w": float(np.sum(w["b"] * h[150:]))}
    for name, (trace, se) in got.items():
        assert abs(trace - exact[name]) < 4 * se + 1e-9, (name, trace, se, exact[name])
    assert abs(exact["a"] + exact["b"] - 20.0) < 1e-9  # tr H = the number of columns
