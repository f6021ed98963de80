"""The drift-free association metrics: known answers on hand-made labels, a clean webmap log where the
rate equals an independent count while the map-assignment rate (which reads positions) is mostly
wrong, planted swaps, merges and splits seen exactly, and a drifted map that changes nothing."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from baselines import EKFSLAM
from datasets import get_regime, load_course, simulate
from validation import metrics as M
from validation.metrics import association as A


def independent_wrong(t, a) -> int:
    """Wrong labels counted by a different route: per estimated landmark, all but its most common true
    landmark's observations; plus every observation called clutter that was a true one, plus every
    false return given a landmark."""
    t, a = np.asarray(t), np.asarray(a)
    wrong = int(np.sum((a < 0) & (t >= 0)))
    for j in np.unique(a[a >= 0]):
        c = Counter(t[a == j].tolist())
        best = max((v for k, v in c.items() if k >= 0), default=0)
        wrong += sum(c.values()) - best
    return wrong


def test_known_answers_by_hand():
    # true ids 7, 8, 9 and false returns (-1); estimated landmarks 0..3, -1 = clutter
    t = np.array([7, 7, 7, 8, 8, 8, 9, 9, -1, -1, -1, 7])
    a = np.array([0, 0, 1, 2, 2, 2, 2, 2, -1, -1, 3, -1])
    # T(0) = 7, T(1) = 7 (7 split over 0 and 1), T(2) = 8 (holds 8 x3 and 9 x2: 9's destination is 2
    # too, so 2 merges 8 and 9), T(3): only a false return -> no truth
    assert A.landmark_truth(t, a, 4).tolist() == [7, 7, 8, A.NO_TRUTH]
    s = A.association_scores(t, a, 4)
    # wrong: 9, 9 on landmark 2; the false return on landmark 3; the 7 called clutter -> 4 of 12
    assert s["association_error_rate"] == pytest.approx(4 / 12)
    assert independent_wrong(t, a) == 4
    assert s["n_split_landmarks"] == 1 and s["n_merged_landmarks"] == 1
    assert s["clutter_rejected_share"] == pytest.approx(2 / 3)
    # relabelling the estimated landmarks changes nothing (ids are internal)
    perm = np.array([3, 0, 2, 1])
    s2 = A.association_scores(t, np.where(a >= 0, perm[np.maximum(a, 0)], -1), 4)
    assert s2 == s
    assert A.association_scores(t[:0], a[:0], 0)["association_error_rate"] != 0  # NaN without observations
    with pytest.raises(ValueError):
        A.association_scores(t, a[:-1], 4)


@pytest.fixture(scope="module")
def internal_ekf(log_small):
    """The known-association EKF relabelled with internal ids and obs_assoc (a perfect association)."""
    est = EKFSLAM().run(log_small)
    pos_of_id = {int(i): k for k, i in enumerate(est.landmark_ids)}
    oa = np.array([pos_of_id[int(t)] for t in log_small.obs_landmark], dtype=np.int64)
    return est.replace(landmark_ids=np.arange(len(est.landmark_ids), dtype=np.int64) + 1000, obs_assoc=oa)


def test_a_drifted_map_is_not_an_association_error(log_small, internal_ekf):
    s = M.compute_metrics(log_small, internal_ekf).scalars
    assert s["association_error_rate"] == 0.0 and s["map_assignment_error_rate"] == 0.0
    assert s["n_split_landmarks"] == s["n_merged_landmarks"] == 0
    drifted = internal_ekf.replace(landmark_mean=internal_ekf.landmark_mean + [8.0, 0.0])  # beyond the 5 m gate
    s = M.compute_metrics(log_small, drifted).scalars
    assert s["association_error_rate"] == 0.0
    assert s["map_assignment_error_rate"] == 1.0  # the old measure calls every observation wrong
    assert s["clutter_rejected_share"] != s["clutter_rejected_share"]  # NaN: no false returns
    assert np.isnan(M.compute_metrics(log_small, internal_ekf.replace(
        landmark_ids=np.asarray(log_small.landmark_ids)[:len(internal_ekf.landmark_ids)],
        obs_assoc=None)).scalars["association_error_rate"])


@pytest.fixture(scope="module")
def clean_webmap(webmap_path):
    """The clean webmap log (no clutter, detection probability 1, seed 21) and FastSLAM 2.0 with
    maximum-likelihood association (100 particles, seed 4): the map drifts out of the 5 m gate."""
    from fastslam import FastSLAM2

    log = simulate(load_course(webmap_path), get_regime("nominal"), loops=1, rng=np.random.default_rng(21), seed=21)
    assert log.header["clutter"] == 0.0 and log.header["detection_probability"] == 1.0
    est = FastSLAM2(n_particles=100, association="ml").run(log, np.random.default_rng(4))
    return log, est


def test_clean_log_rate_equals_an_independent_count(clean_webmap):
    log, est = clean_webmap
    s = M.compute_metrics(log, est).scalars
    n = len(log.obs_step)
    wrong = independent_wrong(log.obs_landmark, est.obs_assoc)
    assert s["association_error_rate"] == pytest.approx(wrong / n, abs=1e-15)
    assert s["association_error_rate"] < 0.02  # the observations called clutter, nearly nothing else
    assert s["map_assignment_error_rate"] > 0.5  # the measure that reads positions sees the drift


def _busiest(a, k=2):
    j, c = np.unique(a[a >= 0], return_counts=True)
    return j[np.argsort(-c, kind="stable")[:k]]


def test_a_planted_swap_merge_and_split_are_seen(clean_webmap):
    log, est = clean_webmap
    t, a = np.asarray(log.obs_landmark), np.asarray(est.obs_assoc)
    n, L = len(a), len(est.landmark_ids)
    base = A.association_scores(t, a, L)
    j1, j2 = _busiest(a)
    # swap: from some time on, the observations of j1 go to j2 and the other way round (the last
    # third of each, a minority, so each landmark keeps its truth and the swapped ones are wrong)
    sw = a.copy()
    i1, i2 = np.flatnonzero(a == j1), np.flatnonzero(a == j2)
    late1, late2 = i1[len(i1) * 2 // 3:], i2[len(i2) * 2 // 3:]
    sw[late1], sw[late2] = j2, j1
    planted = int(np.sum(t[late1] >= 0) + np.sum(t[late2] >= 0))
    s = A.association_scores(t, sw, L)
    assert s["association_error_rate"] == pytest.approx(base["association_error_rate"] + planted / n)
    assert s["association_error_rate"] == pytest.approx(independent_wrong(t, sw) / n)
    # merge: every observation of j2 given to j1
    mg = np.where(a == j2, j1, a)
    s = A.association_scores(t, mg, L)
    assert s["n_merged_landmarks"] == base["n_merged_landmarks"] + 1
    assert s["association_error_rate"] == pytest.approx(independent_wrong(t, mg) / n)
    assert s["association_error_rate"] > base["association_error_rate"]
    # split: the last half of j1's observations given to a new landmark L
    sp = a.copy()
    sp[i1[len(i1) // 2:]] = L
    s = A.association_scores(t, sp, L + 1)
    assert s["n_split_landmarks"] == base["n_split_landmarks"] + 1
    assert s["association_error_rate"] == pytest.approx(base["association_error_rate"])  # split is not wrong
