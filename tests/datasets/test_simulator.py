"""The simulator: determinism for a seed, the noise it adds, and what the sensor sees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from datasets import (
    REGIMES,
    Sensor,
    default_course,
    get_regime,
    load_log,
    make_regime,
    observe,
    save_log,
    simulate,
    wrap_angle,
)
from datasets.logfile import V1_ARRAYS
from datasets.world import REGIME_WORLD

# ----------------------------------------------------------------------------------- determinism


def _sim(course, seed, regime="nominal", **kw):
    return simulate(course, get_regime(regime), loops=1, rng=np.random.default_rng(seed), seed=seed, **kw)


def test_same_seed_gives_identical_arrays_and_header(course_small, tmp_path):
    a = _sim(course_small, 42)
    b = _sim(course_small, 42)
    assert a.header == b.header
    for name in V1_ARRAYS[1:]:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs between two runs with the same seed"
    assert a.sha256 == b.sha256
    # and through the file: what is read back is bit-identical too
    back = load_log(save_log(a, tmp_path / "a.npz"))
    assert back.sha256 == a.sha256 and back.header == a.header


def test_different_seeds_give_different_noise_same_trajectory(course_small):
    a = _sim(course_small, 1)
    b = _sim(course_small, 2)
    assert a.sha256 != b.sha256
    assert not np.array_equal(a.controls, b.controls)
    assert not np.array_equal(a.obs_range, b.obs_range)
    assert not np.array_equal(a.obs_bearing, b.obs_bearing)
    # the trajectory is noise-free: it depends on the course and the settings only
    np.testing.assert_array_equal(a.true_poses, b.true_poses)
    np.testing.assert_array_equal(a.true_controls, b.true_controls)
    np.testing.assert_array_equal(a.obs_step, b.obs_step)
    np.testing.assert_array_equal(a.obs_landmark, b.obs_landmark)
    assert a.header["seed"] == 1 and b.header["seed"] == 2


def test_simulate_refuses_a_missing_generator(course_small):
    with pytest.raises(TypeError, match="Generator"):
        simulate(course_small, get_regime("nominal"), loops=1, rng=None)


def test_default_course_one_loop_matches_the_documented_numbers(log_default):
    """CONTEXT/README numbers: 10457 steps (261 s), 1308 scans, ~1.2 landmarks visible per scan."""
    assert log_default.n_steps == 10457
    assert log_default.n_steps * log_default.dt == pytest.approx(261.4, abs=0.1)
    assert len(log_default.scan_steps) == 1308
    assert 0.8 < len(log_default.obs_step) / len(log_default.scan_steps) < 2.0
    assert np.hypot(*log_default.true_poses[-1, :2]) < 1.5  # the loop closes at the start
    assert len(np.unique(log_default.obs_landmark)) == len(log_default.landmark_ids) == 35


# ----------------------------------------------------------------------- noise statistics


def _errors(log):
    """Control errors (T, 2) and measurement errors (O, 2) (bearing wrapped) of a log."""
    du = log.controls - log.true_controls
    z_true = observe(log.true_poses[log.obs_step], log.landmarks[log.obs_landmark_index])
    dz = np.stack([log.obs_range - z_true[:, 0], wrap_angle(log.obs_bearing - z_true[:, 1])], axis=1)
    return du, dz


def _check_moments(err, sigmas, names, k=3.0):
    """Each column's sample mean within k SE (sigma/sqrt(n)) of 0 and sample sd within k SE
    (sigma/sqrt(2n)) of sigma. Returns the list of failures (empty if consistent)."""
    n = err.shape[0]
    fails = []
    for col, (sigma, name) in enumerate(zip(sigmas, names, strict=True)):
        x = err[:, col]
        mean, sd = x.mean(), x.std(ddof=1)
        se_mean, se_sd = sigma / math.sqrt(n), sigma / math.sqrt(2 * n)
        if abs(mean) > k * se_mean:
            fails.append(f"{name}: mean {mean:.3e} beyond {k} SE ({se_mean:.3e}), n={n}")
        if abs(sd - sigma) > k * se_sd:
            fails.append(f"{name}: sd {sd:.5g} vs sigma {sigma:.5g} beyond {k} SE ({se_sd:.3e}), n={n}")
    return fails


@pytest.fixture(scope="module", params=sorted(set(REGIMES) - set(REGIME_WORLD)))  # the noise regimes
def long_log(request):
    """Three loops of the default course (~31 000 control steps, ~4 600 observations)."""
    return simulate(default_course(), get_regime(request.param), loops=3, rng=np.random.default_rng(2026),
                    seed=2026)


def test_noise_has_the_regimes_standard_deviations_and_zero_mean(long_log):
    n = long_log.true_noise
    du, dz = _errors(long_log)
    assert du.shape[0] > 30000 and dz.shape[0] > 4000
    fails = _check_moments(du, (n.sigma_v, n.sigma_g), ("speed V", "steer G"))
    fails += _check_moments(dz, (n.sigma_r, n.sigma_b), ("range", "bearing"))
    assert not fails, f"regime {long_log.header['regime']['name']}:\n" + "\n".join(fails)


def test_noise_is_independent_between_steps(long_log):
    """Lag-1 autocorrelation of the control noise within 3/sqrt(n) of 0 (white noise per step)."""
    du, _ = _errors(long_log)
    for col in range(2):
        x = du[:, col] - du[:, col].mean()
        r1 = np.dot(x[:-1], x[1:]) / np.dot(x, x)
        assert abs(r1) < 3 / math.sqrt(len(x)), f"column {col}: lag-1 autocorrelation {r1:.4f}"


def test_moment_check_rejects_the_wrong_regime(long_log):
    """Negative control: the same errors judged against another regime's sigmas are refused."""
    name = long_log.header["regime"]["name"]
    other = get_regime("very_high_motion" if name != "very_high_motion" else "nominal").true
    du, dz = _errors(long_log)
    assert _check_moments(du, (other.sigma_v, other.sigma_g), ("V", "G"))
    wrong_sensor = other.scaled(sensor=2.0)
    assert _check_moments(dz, (wrong_sensor.sigma_r, wrong_sensor.sigma_b), ("r", "b"))


def test_assumed_noise_defaults_to_true_and_inflation_scales_it(course_small):
    log = _sim(course_small, 3)
    assert log.assumed_noise == log.true_noise
    infl = simulate(course_small, get_regime("nominal", inflation=2.0), rng=np.random.default_rng(3))
    assert infl.true_noise == log.true_noise
    assert infl.assumed_noise.sigma_v == pytest.approx(2 * log.true_noise.sigma_v)
    assert infl.assumed_noise.sigma_b == pytest.approx(2 * log.true_noise.sigma_b)
    np.testing.assert_array_equal(infl.controls, log.controls)  # same world, told differently


def test_named_regimes_scale_the_nominal_noise():
    nom = get_regime("nominal").true
    assert set(REGIMES) == {"nominal", "high_motion", "very_high_motion", "precise_sensor", "cluttered",
                            "ambiguous"}
    assert nom.sigma_v == pytest.approx(0.3) and nom.sigma_g == pytest.approx(math.radians(3))
    assert nom.sigma_r == pytest.approx(0.1) and nom.sigma_b == pytest.approx(math.radians(1))
    for name, (m, s) in {"high_motion": (3, 1), "very_high_motion": (6, 1), "precise_sensor": (1, 0.2)}.items():
        r = get_regime(name).true
        assert (r.sigma_v, r.sigma_g) == pytest.approx((m * nom.sigma_v, m * nom.sigma_g)), name
        assert (r.sigma_r, r.sigma_b) == pytest.approx((s * nom.sigma_r, s * nom.sigma_b)), name


# ------------------------------------------------------------------------------------- visibility


def _true_z(log):
    """True (range, bearing) of every landmark from every pose: (T+1, N, 2), written independently
    of the models module (hypot / atan2 directly)."""
    d = log.landmarks[None, :, :] - log.true_poses[:, None, :2]
    r = np.hypot(d[..., 0], d[..., 1])
    b = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - log.true_poses[:, None, 2])
    return np.stack([r, b], axis=-1)


VIS_SENSORS = [Sensor(), Sensor(max_range=20.0, fov=math.radians(120), observe_every=5)]


@pytest.fixture(scope="module", params=VIS_SENSORS, ids=["bailey", "narrow_every5"])
def vis_log(request, tools):
    # high sensor noise: visibility must follow the true geometry, not the noisy measurement
    return simulate(tools.small_course(), make_regime(6.0, 5.0, name="noisy"), loops=2, rng=np.random.default_rng(8),
                    sensor=request.param)


def test_every_observation_is_in_range_and_in_view(vis_log):
    sen = vis_log.header["sensor"]
    z = _true_z(vis_log)[vis_log.obs_step, vis_log.obs_landmark_index]
    bad_r = np.flatnonzero(z[:, 0] >= sen["max_range"])
    bad_b = np.flatnonzero(np.abs(z[:, 1]) >= sen["fov"] / 2)
    assert bad_r.size == 0, f"observation {bad_r[0]} at true range {z[bad_r[0], 0]}"
    assert bad_b.size == 0, f"observation {bad_b[0]} at true bearing {z[bad_b[0], 1]}"
    # measured bearing matches the true one within noise (the id / landmark association is right)
    assert np.all(np.abs(wrap_angle(vis_log.obs_bearing - z[:, 1])) < 6 * vis_log.true_noise.sigma_b)


def test_every_visible_landmark_is_observed_at_every_scan_and_only_then(vis_log):
    sen = vis_log.header["sensor"]
    oe = sen["observe_every"]
    z = _true_z(vis_log)
    vis = (z[..., 0] < sen["max_range"]) & (np.abs(z[..., 1]) < sen["fov"] / 2)  # (T+1, N)
    steps = np.arange(vis_log.n_steps + 1)
    vis[steps % oe != 0] = False
    k, j = np.nonzero(vis)
    expected = set(zip(k.tolist(), vis_log.landmark_ids[j].tolist(), strict=True))
    got = list(zip(vis_log.obs_step.tolist(), vis_log.obs_landmark.tolist(), strict=True))
    assert len(got) == len(set(got)), "a landmark observed twice in one scan"
    missing = sorted(expected - set(got))
    extra = sorted(set(got) - expected)
    assert not missing, f"{len(missing)} visible (step, landmark) pairs not observed, first {missing[:3]}"
    assert not extra, f"{len(extra)} observations of invisible landmarks, first {extra[:3]}"
    assert np.all(vis_log.obs_step % oe == 0)
    assert vis_log.obs_step[0] == 0, "the scan at the start (k = 0) is missing"
    assert np.all(np.diff(vis_log.obs_step) >= 0)
    np.testing.assert_array_equal(vis_log.scan_steps, np.arange(0, vis_log.n_steps + 1, oe))
    assert vis_log.epochs[-1] == vis_log.n_steps



@pytest.mark.slow
def test_noise_moments_over_many_seeds_are_standard_normal():
    """Nightly: over 24 seeds, the standardised sample means and sds of all four noise channels are
    N(0, 1) draws (Kolmogorov-Smirnov), i.e. the per-log 3-SE checks above are calibrated."""
    from scipy import stats

    course, regime = default_course(), get_regime("high_motion")
    zs_mean, zs_sd = [], []
    for seed in range(24):
        log = simulate(course, regime, loops=1, rng=np.random.default_rng(seed), seed=seed)
        n = log.true_noise
        du, dz = _errors(log)
        for x, sigma in ((du[:, 0], n.sigma_v), (du[:, 1], n.sigma_g), (dz[:, 0], n.sigma_r),
                         (dz[:, 1], n.sigma_b)):
            zs_mean.append(x.mean() / (sigma / math.sqrt(len(x))))
            zs_sd.append((x.std(ddof=1) - sigma) / (sigma / math.sqrt(2 * len(x))))
    for name, z in (("means", zs_mean), ("sds", zs_sd)):
        p = stats.kstest(z, "norm").pvalue
        assert p > 1e-3, f"standardised {name} not N(0, 1): KS p = {p:.2e}"


# ------------------------------------------------------------------ clutter and missed detections


def test_clutter_and_detection_probability(course_small):
    """Detections thinned with probability P (binomial, 4 SE), false returns Poisson per scan (4 SE)
    and uniform over the field of view; a log without them is the log this seed always gave."""
    base = simulate(course_small, get_regime("nominal"), loops=2, rng=np.random.default_rng(5), seed=5)
    log = simulate(course_small, get_regime("nominal"), loops=2, rng=np.random.default_rng(5), seed=5,
                   clutter=2.0, detection_probability=0.8)
    assert log.header["clutter"] == 2.0 and log.header["detection_probability"] == 0.8
    assert base.header["clutter"] == 0.0 and base.header["detection_probability"] == 1.0
    np.testing.assert_array_equal(log.controls, base.controls)
    n = len(base.obs_step)
    real = ~log.is_clutter
    assert abs(real.sum() - 0.8 * n) < 4 * math.sqrt(n * 0.8 * 0.2)
    scans = len(log.scan_steps)
    nc = int(log.is_clutter.sum())
    assert abs(nc - 2.0 * scans) < 4 * math.sqrt(2.0 * scans)
    r, b = log.obs_range[log.is_clutter], log.obs_bearing[log.is_clutter]
    assert r.min() >= 0 and r.max() < 30.0 and np.abs(b).max() < math.pi / 2
    assert abs(r.mean() - 15.0) < 4 * 30 / math.sqrt(12 * nc) and abs(b.mean()) < 4 * math.pi / math.sqrt(12 * nc)
    assert np.all(np.diff(log.obs_step) >= 0)
    # the detected ones are a subset of the base log's observations, with the same noise
    key = set(zip(base.obs_step.tolist(), base.obs_landmark.tolist(), base.obs_range.tolist(), strict=True))
    assert set(zip(log.obs_step[real].tolist(), log.obs_landmark[real].tolist(), log.obs_range[real].tolist(),
                   strict=True)) <= key
    # the false returns are not all at the end of their scans
    last = np.r_[log.obs_step[1:] != log.obs_step[:-1], True]
    assert (log.is_clutter & ~last).sum() > 0.2 * nc


def test_named_association_regimes(course_small):
    r = get_regime("cluttered")
    assert (r.clutter, r.detection_probability, r.course) == (2.0, 0.9, None)
    assert r.true == get_regime("nominal").true
    a = get_regime("ambiguous")
    assert a.course == "ambiguous" and a.clutter == 0.0 and a.true == get_regime("nominal").true
    log = simulate(course_small, r, loops=1, rng=np.random.default_rng(1))
    assert log.header["regime"]["clutter"] == 2.0 and log.clutter == 2.0 and log.detection_probability == 0.9
    assert "clutter" not in get_regime("nominal").header()


def test_ambiguous_course_pairs_lie_inside_the_sensor_footprint():
    from datasets import load_course
    c = load_course("ambiguous")
    d = default_course()
    assert len(c.landmarks) == 2 * len(d.landmarks)
    np.testing.assert_array_equal(c.landmarks[0::2], d.landmarks)
    gap = np.hypot(*(c.landmarks[1::2] - c.landmarks[0::2]).T)
    assert gap.min() >= 0.99 and gap.max() <= 2.01
    # the 3-sigma cross-range footprint of the nominal sensor at 20 m is 3 x 1 deg x 20 m ~ 1.05 m
    assert gap.min() < 3 * math.radians(1) * 30


@pytest.mark.parametrize("kw, field", [({"clutter": -1.0}, "clutter"), ({"detection_probability": 0.0},
                                        "detection_probability"), ({"detection_probability": 1.5},
                                                                   "detection_probability")])
def test_bad_clutter_or_detection_probability(course_small, kw, field):
    from datasets import ConfigError
    with pytest.raises(ConfigError) as err:
        simulate(course_small, get_regime("nominal"), rng=np.random.default_rng(1), **kw)
    assert err.value.field == field
