"""Map metrics for differing landmark sets: OSPA by hand and its metric properties (hypothesis), the
optimal assignment within a gate, missed/spurious counts, the association error rate, and estimates
with internal landmark ids (obs_assoc) accepted by check_pair."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines import EKFSLAM
from datasets.errors import EstimateFormatError
from validation import metrics as M
from validation.metrics import CLI_METRICS, COMPUTED


def test_ospa_by_hand():
    assert M.ospa(np.zeros((0, 2)), np.zeros((0, 2))) == 0.0
    assert M.ospa(np.zeros((0, 2)), [[1.0, 2.0]]) == 5.0  # one set empty: the cut-off
    assert M.ospa([[1.0, 2.0]], np.zeros((0, 2)), c=3.0) == 3.0
    # one point against two: the nearer is matched (1 m), the other is a cardinality error (c)
    assert M.ospa([[0.0, 0.0]], [[1.0, 0.0], [0.0, 2.0]]) == pytest.approx(math.sqrt((1 + 25) / 2))
    assert M.ospa([[0.0, 0.0]], [[1.0, 0.0], [0.0, 2.0]], p=1) == pytest.approx((1 + 5) / 2)
    # two against two: the assignment that crosses is worse; distances 1 and 2
    assert M.ospa([[0.0, 0.0], [10.0, 0.0]], [[10.0, 2.0], [0.0, 1.0]]) == pytest.approx(math.sqrt(2.5))
    # a distance beyond the cut-off counts as c
    assert M.ospa([[0.0, 0.0]], [[30.0, 40.0]]) == pytest.approx(5.0)
    assert M.ospa([[0.0, 0.0]], [[30.0, 40.0]], c=100.0) == pytest.approx(50.0)
    with pytest.raises(ValueError):
        M.ospa([[0.0, 0.0]], [[1.0, 0.0]], p=0.5)


points = st.lists(st.tuples(st.integers(-20, 20), st.integers(-20, 20)), max_size=5).map(
    lambda p: np.array(p, dtype=float).reshape(-1, 2) / 2)


@settings(max_examples=150, deadline=None)
@given(points, points, points, st.sampled_from([1.0, 2.0, 3.0]), st.sampled_from([1.0, 5.0]))
def test_ospa_is_a_metric(X, Y, Z, p, c):
    dxy = M.ospa(X, Y, c, p)
    assert M.ospa(X, X, c, p) == 0.0
    assert dxy == pytest.approx(M.ospa(Y, X, c, p), abs=1e-12)
    assert 0.0 <= dxy <= c + 1e-12
    assert dxy <= M.ospa(X, Z, c, p) + M.ospa(Z, Y, c, p) + 1e-9
    same = sorted(map(tuple, X)) == sorted(map(tuple, Y))  # equal as multisets
    assert (dxy == 0.0) == same
    assert M.ospa(X[::-1], Y, c, p) == pytest.approx(dxy, abs=1e-12)  # a set: order does not matter


def test_assignment_within_gate_maximises_pairs_then_distance():
    # est 0 is 1 m from true 0 and 4 m from true 1; est 1 is 4.5 m from true 0 only. Nearest-first
    # would pair (0, 0) and leave est 1 out; the optimum pairs (0, 1) and (1, 0): two pairs.
    X = np.array([[0.0, 0.0], [5.5, 0.0]])
    Y = np.array([[1.0, 0.0], [0.0, 4.0]])
    i, j = M.assign_landmarks(X, Y, gate=5.0)
    assert sorted(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 1), (1, 0)]
    i, j = M.assign_landmarks(X, Y, gate=2.0)
    assert sorted(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 0)]
    i, j = M.assign_landmarks(np.zeros((0, 2)), Y)
    assert len(i) == len(j) == 0


@pytest.fixture(scope="module")
def known_and_internal(log_small):
    """The known-association EKF and the same estimate relabelled with internal ids and obs_assoc."""
    est = EKFSLAM().run(log_small)
    L = len(est.landmark_ids)
    perm = np.random.default_rng(1).permutation(L)  # internal landmark j = known landmark perm[j]
    inv = np.argsort(perm)
    pos_of_id = {int(i): k for k, i in enumerate(est.landmark_ids)}
    obs_assoc = np.array([inv[pos_of_id[int(t)]] for t in log_small.obs_landmark], dtype=np.int64)
    internal = est.replace(landmark_ids=np.arange(L, dtype=np.int64) + 1000, landmark_mean=est.landmark_mean[perm],
                           landmark_cov=est.landmark_cov[perm], obs_assoc=obs_assoc)
    return est, internal


def test_internal_ids_with_obs_assoc_are_scored_like_the_known_ids(log_small, known_and_internal):
    est, internal = known_and_internal
    with pytest.raises(EstimateFormatError, match="not in the log"):
        M.check_pair(log_small, internal.replace(obs_assoc=None))
    a = M.compute_metrics(log_small, est).scalars
    b = M.compute_metrics(log_small, internal).scalars
    assert list(a) == list(COMPUTED) == list(b)
    assert a["association_error_rate"] != a["association_error_rate"]  # NaN: known association
    assert b["association_error_rate"] == 0.0
    for k in ("map_rmse_raw", "map_rmse_aligned", "mean_landmark_nees", "map_ospa", "map_rmse_assigned",
              "ate_raw", "n_missed_landmarks", "n_spurious_landmarks"):
        assert b[k] == pytest.approx(a[k], rel=1e-12), k
    assert a["n_missed_landmarks"] == a["n_spurious_landmarks"] == 0  # the EKF's map is within 5 m here
    assert a["map_rmse_assigned"] == pytest.approx(a["map_rmse_raw"], rel=1e-12)
    with pytest.raises(EstimateFormatError, match="obs_assoc"):
        M.check_pair(log_small, internal.replace(obs_assoc=internal.obs_assoc[:-1]))
    cli = M.cli_metrics(log_small, est)
    assert cli["association_error_rate"] is None and set(cli) == set(CLI_METRICS)
    assert {"map_ospa", "n_missed_landmarks", "n_spurious_landmarks", "association_error_rate"} <= set(cli)


def test_association_error_rate_counts_wrong_and_clutter(log_small, known_and_internal):
    _, internal = known_and_internal
    oa = internal.obs_assoc.copy()
    n = len(oa)
    oa[:3] = -1  # three true observations treated as clutter: wrong
    oa[3] = (oa[3] + 1) % len(internal.landmark_ids)  # one on another landmark: wrong
    r = M.compute_metrics(log_small, internal.replace(obs_assoc=oa)).scalars["association_error_rate"]
    assert r == pytest.approx(4 / n)


def test_missed_and_spurious_landmarks(log_small, known_and_internal):
    _, internal = known_and_internal
    lm = internal.landmark_mean.copy()
    lm[0] += [50.0, 0.0]  # moved far from every true landmark: one spurious and its true one missed
    keep = np.arange(1, len(lm))
    oa = internal.obs_assoc.copy()
    s = M.compute_metrics(log_small, internal.replace(landmark_mean=lm)).scalars
    assert s["n_spurious_landmarks"] == 1 and s["n_missed_landmarks"] == 1
    n0 = int(np.sum(oa == 0))
    assert s["map_assignment_error_rate"] == pytest.approx(n0 / len(oa))  # moved out of the gate: all wrong
    assert s["association_error_rate"] == 0.0  # drift-free: its observations still come from one landmark
    # a landmark dropped from the map: one missed, none spurious; its observations become clutter
    oa2 = np.where(oa == 0, -1, oa - 1)
    s = M.compute_metrics(log_small, internal.replace(
        landmark_ids=internal.landmark_ids[keep], landmark_mean=internal.landmark_mean[keep],
        landmark_cov=internal.landmark_cov[keep], obs_assoc=oa2)).scalars
    assert s["n_spurious_landmarks"] == 0 and s["n_missed_landmarks"] == 1
    assert s["map_ospa"] > 0 and s["association_error_rate"] == pytest.approx(n0 / len(oa))
