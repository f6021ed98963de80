"""Association metrics that do not depend on where the map ended up: pure functions of the log's
true observation labels and the estimate's ``obs_assoc`` (inputs never mutated).

Notation: observation o of the log has true label ``t_o`` (``log.obs_landmark``: a true landmark id,
or -1 for a false return) and estimated label ``a_o`` (``est.obs_assoc``: an index 0..L-1 into the
estimate's landmarks, or -1 = treated as clutter).

* **truth of an estimated landmark** j: the true landmark most of the observations associated with j
  came from, ``T(j) = argmax_t #{o : a_o = j, t_o = t}`` over true ids t >= 0 (ties: the smallest id);
  none (``-2``) when every observation of j was a false return, or j has none.
* **association error rate** (drift-free): the share of observations o with a wrong label: a true
  observation (``t_o >= 0``) is right when ``a_o >= 0`` and ``T(a_o) = t_o`` (so one called clutter is
  wrong); a false return (``t_o = -1``) is right only when called clutter (``a_o = -1``). It reads no
  positions: a map that drifted by metres while every landmark's observations came from one true
  landmark scores 0.
* **split true landmarks**: the true landmarks t that are the truth of two or more estimated
  landmarks (``#{j : T(j) = t} >= 2``): one landmark mapped twice.
* **merged estimated landmarks**: the estimated landmarks j that are the main destination of two or
  more true landmarks, the destination of t being ``D(t) = argmax_j #{o : t_o = t, a_o = j}`` over
  j >= 0 (ties: the smallest j): two true landmarks mapped as one. Split and merged count the mapping's
  structure; a stray single mis-association moves neither (it is in the error rate).
* **clutter rejected share**: the share of false returns called clutter,
  ``#{o : t_o = -1, a_o = -1} / #{o : t_o = -1}`` (NaN without false returns).
* **map-assignment error rate** (the earlier measure, kept under this name): as the error rate, but
  with ``T(j)`` replaced by the true landmark paired with j by the optimal position assignment within
  a gate (:func:`validation.metrics.functions.map_assignment`); it mixes association with map drift (a
  landmark that drifted out of the gate makes all its observations wrong).

Every value is NaN (counts ``None``) for an estimate without ``obs_assoc`` (known association) or a
log without observations.
"""

from __future__ import annotations

import numpy as np

NO_TRUTH = -2  # an estimated landmark none of whose observations came from a true landmark
#: the scalar metrics of :func:`association_scores`, in the schema's order
KEYS = ("association_error_rate", "n_split_landmarks", "n_merged_landmarks", "clutter_rejected_share")


def _labels(obs_landmark, obs_assoc) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(obs_landmark, dtype=np.int64)
    a = np.asarray(obs_assoc, dtype=np.int64)
    if t.shape != a.shape:
        raise ValueError(f"{a.size} associations for {t.size} observations")
    return t, a


def _majority(keys: np.ndarray, vals: np.ndarray) -> dict[int, int]:
    """key -> the most frequent value among the pairs (ties: the smallest value)."""
    if keys.size == 0:
        return {}
    pairs, counts = np.unique(np.column_stack([keys, vals]), axis=0, return_counts=True)
    out: dict[int, tuple[int, int]] = {}
    for (k, v), c in zip(pairs.tolist(), counts.tolist(), strict=True):  # sorted by (key, value)
        if k not in out or c > out[k][1]:
            out[k] = (v, c)
    return {k: v for k, (v, _) in out.items()}


def landmark_truth(obs_landmark, obs_assoc, n_est: int) -> np.ndarray:
    """(n_est,) T(j) of each estimated landmark (module docstring), ``NO_TRUTH`` where none."""
    t, a = _labels(obs_landmark, obs_assoc)
    real = (a >= 0) & (t >= 0)
    truth = np.full(int(n_est), NO_TRUTH, dtype=np.int64)
    for j, tt in _majority(a[real], t[real]).items():
        if j < n_est:
            truth[j] = tt
    return truth


def error_rate_given(obs_landmark, obs_assoc, truth_of: np.ndarray) -> float:
    """Share of observations labelled wrong when estimated landmark j stands for true ``truth_of[j]``
    (a false return is right only when called clutter)."""
    t, a = _labels(obs_landmark, obs_assoc)
    if t.size == 0:
        return float("nan")
    lookup = np.append(np.asarray(truth_of, dtype=np.int64), -1)  # a_o = -1 reads the last entry: clutter
    return float(np.mean(lookup[a] != t))


def association_scores(obs_landmark, obs_assoc, n_est: int) -> dict:
    """:data:`KEYS` of one run (module docstring)."""
    t, a = _labels(obs_landmark, obs_assoc)
    if t.size == 0:
        return no_scores()
    truth = landmark_truth(t, a, n_est)
    held = truth[truth >= 0]
    real = (a >= 0) & (t >= 0)
    dest = np.array(list(_majority(t[real], a[real]).values()), dtype=np.int64)
    false = t < 0
    return {
        "association_error_rate": error_rate_given(t, a, truth),
        "n_split_landmarks": int(np.sum(np.unique(held, return_counts=True)[1] >= 2)) if held.size else 0,
        "n_merged_landmarks": int(np.sum(np.unique(dest, return_counts=True)[1] >= 2)) if dest.size else 0,
        "clutter_rejected_share": float(np.mean(a[false] < 0)) if false.any() else float("nan"),
    }


def no_scores() -> dict:
    """:data:`KEYS` of an estimate without ``obs_assoc`` (known association)."""
    return {"association_error_rate": float("nan"), "n_split_landmarks": None, "n_merged_landmarks": None,
            "clutter_rejected_share": float("nan")}
