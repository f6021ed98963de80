"""EKF data association: JCBB against brute-force joint compatibility on small random scans, nearest
neighbour and JCBB on hand-made scans with two candidates, and the EKF with unknown association on a
sparse log (it must find the true association) and with a false return (treated as clutter)."""

import itertools
import math

import numpy as np
import pytest
from scipy.stats import chi2

from baselines import EKFSLAM
from baselines.association import ScanCandidates, candidates, jcbb, joint_nis, nearest_neighbour
from baselines.ekf_slam import SlamEKF
from datasets import BicycleModel, ConfigError, inverse_observe, validate_estimate


def _random_scan(rng, m, L):
    """Random sparse Jacobians, a random SPD covariance and innovations of the right size."""
    n = 3 + 2 * L
    A = rng.standard_normal((n, n)) * 0.3
    P = A @ A.T + 0.05 * np.eye(n)
    R = np.diag([0.1, 0.05]) ** 2 + 0.01 * np.eye(2)
    Hv = rng.standard_normal((m, L, 2, 3))
    Hl = rng.standard_normal((m, L, 2, 2))
    cols = 3 + 2 * rng.permutation(L)
    v = rng.standard_normal((m, L, 2)) * rng.choice([0.3, 1.0, 3.0], size=(m, L, 1))
    c0 = ScanCandidates(v, Hv, Hl, cols, np.zeros((m, L)))
    d2 = np.array([[joint_nis(c0, P, R, [(i, j)]) for j in range(L)] for i in range(m)])
    return ScanCandidates(v, Hv, Hl, cols, d2), P, R


def _dense_nis(c, P, R, pairs):
    """Joint NIS from dense stacked Jacobians (independent of the block arithmetic)."""
    if not pairs:
        return 0.0
    n = P.shape[0]
    H = np.zeros((2 * len(pairs), n))
    for a, (i, j) in enumerate(pairs):
        H[2 * a:2 * a + 2, :3] = c.Hv[i, j]
        H[2 * a:2 * a + 2, c.cols[j]:c.cols[j] + 2] = c.Hl[i, j]
    nu = np.concatenate([c.v[i, j] for i, j in pairs])
    S = H @ P @ H.T + np.kron(np.eye(len(pairs)), R)
    return float(nu @ np.linalg.solve(S, nu))


def _brute_force(c, P, R, p):
    """Every hypothesis of individually compatible pairs with mutual exclusion whose every prefix (in
    observation order) is jointly compatible; the best has the most pairings, then the smallest NIS."""
    m, L = c.d2.shape
    g1 = chi2.ppf(p, 2)
    best = (0, 0.0, ())
    for choice in itertools.product(*[[-1] + [j for j in range(L) if c.d2[i, j] <= g1] for i in range(m)]):
        used = [j for j in choice if j >= 0]
        if len(used) != len(set(used)):
            continue
        pairs = [(i, j) for i, j in enumerate(choice) if j >= 0]
        ok = all(_dense_nis(c, P, R, pairs[:k]) <= chi2.ppf(p, 2 * k) for k in range(1, len(pairs) + 1))
        if not ok:
            continue
        d2 = _dense_nis(c, P, R, pairs)
        if len(pairs) > best[0] or (len(pairs) == best[0] and d2 < best[1]):
            best = (len(pairs), d2, tuple(choice))
    return best


@pytest.mark.parametrize("seed", range(25))
def test_jcbb_equals_brute_force_joint_compatibility(seed):
    rng = np.random.default_rng(seed)
    m, L = int(rng.integers(1, 5)), int(rng.integers(1, 5))
    c, P, R = _random_scan(rng, m, L)
    p = 0.99
    n_best, d2_best, choice = _brute_force(c, P, R, p)
    res = jcbb(c, P, R, p)
    assert res.complete
    assert res.n_pairs == n_best
    assert res.d2 == pytest.approx(d2_best, rel=1e-9, abs=1e-12)
    if n_best:
        assert tuple(res.assoc) == choice
    pairs = [(i, int(j)) for i, j in enumerate(res.assoc) if j >= 0]
    assert res.d2 == pytest.approx(_dense_nis(c, P, R, pairs), rel=1e-9, abs=1e-12)


def test_random_scans_exercise_the_search():
    """A negative control on the test itself: the random scans have compatible pairs and conflicts."""
    n_pairs, n_conflict = 0, 0
    for seed in range(25):
        rng = np.random.default_rng(seed)
        m, L = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        c, P, R = _random_scan(rng, m, L)
        comp = c.d2 <= chi2.ppf(0.99, 2)
        n_pairs += jcbb(c, P, R, 0.99).n_pairs
        n_conflict += int(np.any(comp.sum(axis=0) > 1))
    assert n_pairs >= 15 and n_conflict >= 5


def _two_landmark_filter(P_a, P_b):
    """A filter at the origin (pose certain) with landmark A at (10, 1) and B at (10, -1)."""
    f = SlamEKF(np.zeros(3), BicycleModel(wheelbase=4.0, dt=0.025), Q=np.diag([0.09, 0.003]),
                R=np.diag([0.1**2, math.radians(1) ** 2]))
    for lid, p in ((0, (10.0, 1.0)), (1, (10.0, -1.0))):
        f.augment(np.array([math.hypot(*p), math.atan2(p[1], p[0])]), lid)
    f.x[3:7] = [10.0, 1.0, 10.0, -1.0]
    f.P = np.zeros((7, 7))
    f.P[3:5, 3:5] = np.eye(2) * P_a
    f.P[5:7, 5:7] = np.eye(2) * P_b
    return f


def _z(p):
    return np.array([math.hypot(*p), math.atan2(p[1], p[0])])


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_two_candidates_the_mahalanobis_nearer_wins(method):
    """The observation lies 0.8 m from the uncertain landmark A and 0.6 m from the precise B: A is the
    right landmark (B's gate is a few centimetres wide), though B is nearer in metres."""
    f = _two_landmark_filter(P_a=1.0, P_b=1e-4)
    z = _z((10.0, 0.2))[None]  # 0.8 m from A, 1.2 m from B
    c = candidates(f.x, f.P, f.R, z, [3, 5])
    assert c.d2[0, 0] < chi2.ppf(0.99, 2) < c.d2[0, 1]
    z = _z((10.0, -0.4))[None]  # 1.4 m from A, 0.6 m from B
    c = candidates(f.x, f.P, f.R, z, [3, 5])
    a = nearest_neighbour(c, 0.99) if method == "nn" else jcbb(c, f.P, f.R, 0.99).assoc
    assert list(a) == [0]


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_two_candidates_two_observations_mutual_exclusion(method):
    """Both landmarks uncertain (1 m); observation 0 at A, observation 1 between them nearer to A: the
    association is 0 -> A, 1 -> B (never both on A)."""
    f = _two_landmark_filter(P_a=1.0, P_b=1.0)
    z = np.stack([_z((10.0, 1.0)), _z((10.0, 0.2))])
    c = candidates(f.x, f.P, f.R, z, [3, 5])
    assert c.d2[1, 0] < c.d2[1, 1] < chi2.ppf(0.99, 2)
    a = nearest_neighbour(c, 0.99) if method == "nn" else jcbb(c, f.P, f.R, 0.99).assoc
    assert list(a) == [0, 1]


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_ekf_unknown_association_finds_the_truth_on_a_sparse_log(log_small, method):
    est = EKFSLAM(association=method).run(log_small)
    validate_estimate(est)
    assert est.obs_assoc is not None and len(est.obs_assoc) == len(log_small.obs_step)
    # the estimated landmarks correspond one to one with the true ones, through the observations
    paired = est.obs_assoc >= 0
    pairs = set(zip(est.obs_assoc[paired].tolist(), log_small.obs_landmark[paired].tolist(), strict=True))
    assert len(pairs) == len(est.landmark_ids) == len(np.unique(log_small.obs_landmark))
    # the rest fell outside the 99 % gate (1 % of the right pairs do): binomial, 1 % of ~630, < 4 sd
    n = len(paired)
    assert (~paired).sum() <= 0.01 * n + 4 * math.sqrt(0.01 * 0.99 * n)


def test_ekf_treats_an_isolated_false_return_as_clutter(log_small):
    """A false return far from every landmark becomes a provisional landmark and is removed (never
    confirmed): its observation is -1 and the map has the true landmarks only."""
    sl = log_small.obs_slices()
    k = sorted(sl)[10]
    i = sl[k].stop
    pose = log_small.true_poses[k]
    far = np.array([25.0, 0.3])  # a point that is no landmark
    assert np.min(np.hypot(*(log_small.landmarks - inverse_observe(pose, far)).T)) > 5
    log = log_small.replace(obs_step=np.insert(log_small.obs_step, i, k),
                            obs_landmark=np.insert(log_small.obs_landmark, i, 100),  # scored later; unread
                            obs_range=np.insert(log_small.obs_range, i, far[0]),
                            obs_bearing=np.insert(log_small.obs_bearing, i, far[1]))
    for method in ("nn", "jcbb"):
        est = EKFSLAM(association=method).run(log)
        assert est.obs_assoc[i] == -1
        assert len(est.landmark_ids) == len(np.unique(log_small.obs_landmark))
        assert est.info["n_provisional_removed"] == 1


def test_association_config_is_checked_and_known_config_unchanged():
    with pytest.raises(ConfigError, match="association"):
        EKFSLAM(association="ml")
    with pytest.raises(ConfigError, match="gate_probability"):
        EKFSLAM(association="nn", gate_probability=1.0)
    from datasets import config_dict
    assert config_dict(EKFSLAM()) == {"sensor_noise_scale": 1.0, "motion_noise_scale": 1.0,
                                      "composed_prediction": True}
    assert config_dict(EKFSLAM(association="jcbb"))["association"] == "jcbb"
