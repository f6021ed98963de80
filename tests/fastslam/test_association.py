"""FastSLAM with unknown data association ("ml"): per-particle association on hand-made scans with two
candidates, mutual exclusion, a planted wrong association pruned by resampling, the true association
on a sparse course without clutter, false returns left out of the map, and bad configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from datasets import ConfigError, get_regime, load_course, make_regime, observe, simulate
from fastslam import FastSLAM1, FastSLAM2
from fastslam.association import ASSOC_WIDTH, CLUTTER, NEW, apply, associate, log_p0
from fastslam.maps import ParticleMaps
from fastslam.resampling import get_resampler
from tests.conftest import small_course
from validation.metrics import compute_metrics

R = np.diag([0.1**2, math.radians(1) ** 2])
GATE = 13.8  # chi2(2) at 0.999
LP0 = log_p0(R, 0.9999)
A_POS, B_POS = np.array([10.0, 1.0]), np.array([10.0, -1.0])


def _maps(M, landmarks, var=0.01):
    """M particles holding the same landmarks (keys 0, 1, ...), existence counter 3."""
    maps = ParticleMaps(M, capacity=4, width=ASSOC_WIDTH)
    for k, p in enumerate(landmarks):
        v = np.tile([p[0], p[1], var, 0.0, var, 3.0], (M, 1))
        maps.set(np.arange(M), np.full(M, k), v)
    return maps


def _scan(pose, points):
    return observe(pose, np.asarray(points, dtype=float))


class _Counts:
    """The counters a filter run keeps, and its maps."""

    def __init__(self, maps):
        self.maps = maps
        self.n_updates = self.n_inits = self.n_removed = 0


def test_each_particle_associates_with_its_own_likeliest_landmark():
    """Particle 0 at the origin, particle 1 shifted 2 m to the left: one observation, made from the
    origin towards A, is A for particle 0 and B for particle 1 (who sees B where particle 0 sees A)."""
    maps = _maps(2, [A_POS, B_POS])
    pose = np.array([[0.0, 0.0, 0.0], [0.0, -2.0, 0.0]])
    z = _scan(pose[0], [A_POS])
    a = associate(pose, None, maps, z, R, GATE, LP0, 30.0, math.pi)
    assert a.keys.T.tolist() == [[0, 1], [0, 1]]  # each particle's slots: its keys in ascending order
    assert a.pick[0].tolist() == [0, 1]
    assert not a.new.any()


def test_mutual_exclusion_and_new_landmark_and_clutter():
    """Two observations both nearest to A (0.0 and 0.3 m off): the nearer takes A, the other B if it
    is in B's gate (uncertain B) or else clutter (it is not below p0 for A); an observation far from
    both starts a new landmark."""
    pose = np.zeros((2, 3))
    z = _scan(pose[0], [A_POS, A_POS + [0.0, -0.3], [20.0, 8.0]])
    maps = _maps(2, [A_POS, B_POS], var=0.01)
    big = maps.get(np.array([1]), rows=np.array([1]))[0]
    big[:, 2] = big[:, 4] = 0.5  # particle 1's B is uncertain: the second observation is in its gate
    maps.set(np.array([1]), np.array([1]), big)
    a = associate(pose, None, maps, z, R, GATE, LP0, 30.0, math.pi)
    assert a.pick[:, 0].tolist() == [0, CLUTTER, NEW]
    assert a.pick[:, 1].tolist() == [0, 1, NEW]
    run = _Counts(maps)
    _, record = apply(run, pose, a, z, R)
    assert record[0].tolist() == [0, 0] and record[1].tolist() == [CLUTTER, 1]
    assert record[2].tolist() == [2, 2] and run.n_inits == 2 and run.n_updates == 3
    assert maps.count.tolist() == [3, 3]


def test_unseen_landmark_in_view_loses_existence_and_is_removed():
    maps = _maps(1, [A_POS])
    pose = np.zeros((1, 3))
    run = _Counts(maps)
    for _ in range(4):  # counter 3 -> 2 -> 1 -> 0 -> -1: removed at the fourth empty scan
        a = associate(pose, None, maps, np.zeros((0, 2)), R, GATE, LP0, 30.0, math.pi)
        apply(run, pose, a, np.zeros((0, 2)), R)
    assert maps.count.tolist() == [0] and run.n_removed == 1
    # behind the vehicle it is not expected: nothing is lost
    maps = _maps(1, [A_POS])
    run = _Counts(maps)
    back = np.array([[0.0, 0.0, math.pi]])
    for _ in range(5):
        apply(run, back, associate(back, None, maps, np.zeros((0, 2)), R, GATE, LP0, 30.0, math.pi),
              np.zeros((0, 2)), R)
    assert maps.count.tolist() == [1]


def test_planted_wrong_association_is_pruned_by_resampling():
    """Particle 0 once associated an observation of B with A: its A sits halfway to B. Three scans
    of A and B later its weight is negligible and systematic resampling drops its lineage."""
    M = 20
    maps = _maps(M, [A_POS, B_POS])
    wrong = maps.get(np.array([0]), rows=np.array([0]))[0]
    wrong[:, 1] = 0.0  # A of particle 0 halfway between A and B
    maps.set(np.array([0]), np.array([0]), wrong)
    pose = np.zeros((M, 3))
    rng = np.random.default_rng(0)
    logw = np.full(M, -math.log(M))
    run = _Counts(maps)
    for _ in range(3):
        z = _scan(pose[0], [A_POS, B_POS]) + rng.normal(size=(2, 2)) * [0.1, math.radians(1)]
        a = associate(pose, None, maps, z, R, GATE, LP0, 30.0, math.pi)
        ll, _ = apply(run, pose, a, z, R)
        logw += np.where(a.pick >= 0, ll, LP0).sum(axis=0)
    w = np.exp(logw - logw.max())
    w /= w.sum()
    assert w[0] < 1e-3 * w[1:].min()
    idx = get_resampler("systematic")(w, np.random.default_rng(1))
    assert 0 not in idx.tolist()


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
def test_ml_on_a_sparse_course_gives_the_true_association(cls):
    """No clutter, P = 1, the small course (12 landmarks), low motion noise: the best particle's
    association equals the truth on every observation and its map matches the landmarks."""
    log = simulate(small_course(), make_regime(0.3, 1.0, name="low_motion"), loops=1,
                   rng=np.random.default_rng(11), seed=11)
    est = cls(n_particles=50, association="ml").run(log, np.random.default_rng(1))
    s = compute_metrics(log, est).scalars
    assert s["association_error_rate"] == 0.0
    assert s["n_missed_landmarks"] == 0 and s["n_spurious_landmarks"] == 0
    assert np.all(est.obs_assoc >= 0) and est.nis_value.size == 0
    assert est.config["association"] == "ml"


def test_ml_leaves_false_returns_out_of_the_map():
    log = simulate(small_course(), get_regime("cluttered"), loops=1, rng=np.random.default_rng(11), seed=11)
    assert log.is_clutter.sum() > 300
    est = FastSLAM1(n_particles=50, association="ml").run(log, np.random.default_rng(1))
    s = compute_metrics(log, est).scalars
    assert s["n_spurious_landmarks"] == 0 and s["n_missed_landmarks"] == 0
    assert np.all(est.obs_assoc[log.is_clutter] == -1)
    assert s["association_error_rate"] < 0.01


def test_known_association_skips_false_returns_and_is_unchanged_without_them():
    clean = simulate(small_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(11), seed=11)
    a = FastSLAM1(n_particles=20).run(clean, np.random.default_rng(4))
    cl = simulate(small_course(), make_regime(clutter=1.0, name="c"), loops=1, rng=np.random.default_rng(11),
                  seed=11)
    b = FastSLAM1(n_particles=20).run(cl, np.random.default_rng(4))
    assert b.obs_assoc is None and len(b.landmark_ids) == len(a.landmark_ids)
    # the same true observations (clutter only added; the scans' order shuffled): the same numbers to
    # rounding (the weights are accumulated in another order)
    np.testing.assert_allclose(a.pose_mean, b.pose_mean, rtol=0, atol=1e-9)


def test_bad_association_config():
    for cls in (FastSLAM1, FastSLAM2):
        with pytest.raises(ConfigError) as e:
            cls(association="jcbb")
        assert e.value.field == "association"
        with pytest.raises(ConfigError):
            cls(association="ml", gate_probability=1.0)
    with pytest.raises(ConfigError, match="marginal"):
        FastSLAM2(association="ml", weighting="ratio")


@pytest.mark.parametrize(("cls", "regime"), [
    (FastSLAM1, "cluttered"), (FastSLAM2, "ambiguous"),
    pytest.param(FastSLAM2, "cluttered", marks=pytest.mark.slow),
    pytest.param(FastSLAM1, "ambiguous", marks=pytest.mark.slow)])
def test_candidate_prefilter_changes_nothing(cls, regime, monkeypatch):
    """The run's candidate pre-filter (LandmarkIndex) leaves out only keys that cannot matter: the
    estimate (poses, covariances, ESS, map, association) is bit for bit that of evaluating every key
    any particle holds at every scan, and the filter did leave keys out (the numpy implementation's
    index; the kernels' per-particle reach is checked against numpy in test_backends.py)."""
    import fastslam.association as fa

    reg = get_regime(regime)
    course = load_course(reg.course or "default")
    log = simulate(course, reg, loops=1, rng=np.random.default_rng(3), seed=3).head(1200)
    fast = cls(n_particles=10, association="ml", backend="numpy").run(log, np.random.default_rng(5))
    seen = []
    orig = fa.LandmarkIndex.candidates

    def every_key(self, *a, **k):  # the filter's choice, recorded; then every key held instead
        seen.append((orig(self, *a, **k).size, int(self.live.sum())))
        return np.flatnonzero(self.live)

    monkeypatch.setattr(fa.LandmarkIndex, "candidates", every_key)
    full = cls(n_particles=10, association="ml", backend="numpy").run(log, np.random.default_rng(5))
    assert sum(c for c, _ in seen) < 0.7 * sum(n for _, n in seen)  # it prunes
    for name in ("pose_mean", "pose_cov", "ess", "landmark_ids", "landmark_mean", "landmark_cov", "obs_assoc"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(full, name), err_msg=name)
    assert fast.info["n_landmark_updates"] == full.info["n_landmark_updates"]
    assert fast.info["n_landmarks_removed"] == full.info["n_landmarks_removed"]


def _reference_association(pose, maps, z, keys_held):
    """Per particle, written plainly: every held landmark's likelihood, the greedy gated pairing in
    order of decreasing likelihood (ties: first observation, then lowest key), p0 for the rest."""
    n, M = z.shape[0], pose.shape[0]
    picks = np.full((n, M), NEW, dtype=np.int64)
    lls = np.full((n, M), np.nan)
    for m in range(M):
        vals, held = maps.get(keys_held, rows=np.full(keys_held.size, m))
        ks = keys_held[held]
        L = vals[held]
        LL = np.full((n, ks.size), -np.inf)
        gated = np.zeros((n, ks.size), dtype=bool)
        for j in range(n):
            for i in range(ks.size):
                dx, dy = L[i, 0] - pose[m, 0], L[i, 1] - pose[m, 1]
                q = dx * dx + dy * dy
                H = np.array([[dx, dy], [-dy / math.sqrt(q), dx / math.sqrt(q)]]) / math.sqrt(q)
                P = np.array([[L[i, 2], L[i, 3]], [L[i, 3], L[i, 4]]])
                S = H @ P @ H.T + R
                v = np.array([z[j, 0] - math.sqrt(q),
                              (z[j, 1] - math.atan2(dy, dx) + pose[m, 2] + math.pi) % (2 * math.pi) - math.pi])
                d2 = float(v @ np.linalg.solve(S, v))
                LL[j, i] = -0.5 * (d2 + math.log(np.linalg.det(S))) - math.log(2 * math.pi)
                gated[j, i] = d2 <= GATE
        cand = np.where(gated, LL, -np.inf)
        while np.isfinite(cand).any():
            j, i = np.unravel_index(np.argmax(cand), cand.shape)
            picks[j, m], lls[j, m] = ks[i], cand[j, i]
            cand[j, :] = -np.inf
            cand[:, i] = -np.inf
        for j in range(n):
            if picks[j, m] == NEW and ks.size and LL[j].max() >= LP0:
                picks[j, m] = CLUTTER
    return picks, lls


@pytest.mark.parametrize("seed", range(4))
def test_association_matches_a_plain_per_particle_reference(seed):
    """Particles holding different subsets of the keys, at different poses, with close landmarks:
    the vectorised, slot-packed association equals the plain per-particle one."""
    rng = np.random.default_rng(seed)
    M, N = 6, 9
    centre = rng.uniform(-8, 8, (N, 2)) + [12.0, 0.0]
    maps = ParticleMaps(M, capacity=N, width=ASSOC_WIDTH)
    for m in range(M):
        ks = np.flatnonzero(rng.random(N) < 0.7)
        v = np.zeros((ks.size, ASSOC_WIDTH))
        v[:, :2] = centre[ks] + 0.3 * rng.standard_normal((ks.size, 2))
        var = rng.uniform(0.01, 0.3, ks.size)
        v[:, 2], v[:, 3], v[:, 4], v[:, 5] = var, 0.3 * var * rng.uniform(-1, 1, ks.size), var, 3.0
        maps.set(np.full(ks.size, m), ks, v)
    pose = np.zeros((M, 3)) + 0.2 * rng.standard_normal((M, 3)) * [1.0, 1.0, 0.1]
    seen = centre[rng.choice(N, 5, replace=False)] + 0.2 * rng.standard_normal((5, 2))
    z = np.vstack([_scan(np.zeros(3), seen), [[15.0, 0.3]]])  # and one far from everything
    a = associate(pose, None, maps, z, R, GATE, LP0, 30.0, 2 * math.pi)
    picks, lls = _reference_association(pose, maps, z, maps.keys_held())
    got = np.where(a.pick >= 0, np.take_along_axis(a.keys, np.maximum(a.pick, 0), axis=0), a.pick)
    np.testing.assert_array_equal(got, picks)
    np.testing.assert_allclose(a.ll, lls, rtol=0, atol=1e-9)
    assert (a.pick >= 0).any() and (a.pick == NEW).any()
