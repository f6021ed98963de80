"""The Victoria Park loader: fixture files written here, and the real file of the gtsam wheel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from datasets import DataFormatError, load_log, save_log
from datasets.errors import ConfigError
from datasets.se2 import body_to_world, compose
from datasets.victoria import dead_reckoning, load_victoria, read_victoria
from validation.cli import main

ODO_COV = "0.0001 0 0 4e-06 0 4e-06"
LM_COV = "0.4 0 0.4"


def fixture_text():
    """Poses 0, 1, 2, 4, 6 (ids 3 and 5 are landmarks, as in the real file), landmarks 3, 5."""
    return "\n".join([
        f"ODOMETRY 0 1 1.0 0.0 0.1 {ODO_COV}",
        f"LANDMARK 1 3 10.0 2.0 {LM_COV}",
        f"ODOMETRY 1 2 1.5 0.1 -0.2 {ODO_COV}",
        f"LANDMARK 2 3 9.0 1.0 {LM_COV}",
        f"LANDMARK 2 5 -3.0 4.0 {LM_COV}",
        f"LANDMARK 2 5 -3.0 4.0 {LM_COV}",  # repeated lines are kept (gtsam.load2D keeps them)
        f"ODOMETRY 2 4 0.5 0.0 0.3 {ODO_COV}",
        "",
        "# a comment",
        f"ODOMETRY 4 6 2.0 -0.5 0.0 {ODO_COV}",
        f"LANDMARK 6 5 1.0 1.0 {LM_COV}",
    ]) + "\n"


@pytest.fixture()
def vfile(tmp_path):
    p = tmp_path / "victoria.txt"
    p.write_text(fixture_text())
    return p


def test_fixture_file_converts(vfile, tmp_path):
    log = load_victoria(vfile, noise="file")
    assert log.n_steps == 4 and log.motion_model.name == "se2_increment" and not log.has_truth
    np.testing.assert_array_equal(log.obs_step, [1, 2, 2, 2, 4])
    np.testing.assert_array_equal(log.obs_landmark, [3, 3, 5, 5, 5])
    np.testing.assert_array_equal(log.landmark_ids, [3, 5])
    np.testing.assert_allclose(log.obs_range[0], math.hypot(10, 2))
    np.testing.assert_allclose(log.obs_bearing[2], math.atan2(4, -3))
    np.testing.assert_allclose(log.controls[1], [1.5, 0.1, -0.2])
    C = np.diag([1e-4, 4e-6, 4e-6])
    np.testing.assert_allclose(log.control_cov[1], body_to_world(C, -0.2), rtol=1e-12)
    h = log.header
    assert h["assumed_noise"]["sigma_r"] == pytest.approx(math.sqrt(0.4))
    assert h["assumed_noise"]["sigma_b"] == pytest.approx(math.sqrt(0.04))
    assert h["victoria"]["file_odometry"] == 4 and h["victoria"]["file_observations"] == 5
    assert h["start_pose"] == [0.0, 0.0, 0.0] and h["sensor"]["observe_every"] == 1
    back = load_log(save_log(log, tmp_path / "v.npz"))
    assert back.sha256 == log.sha256


def test_window_keeps_the_frame(vfile):
    full = load_victoria(vfile)
    part = load_victoria(vfile, start=2, duration=2)
    assert part.n_steps == 2
    p = compose(compose(np.zeros(3), full.controls[0]), full.controls[1])
    np.testing.assert_allclose(part.start_pose, p, atol=1e-12)
    np.testing.assert_array_equal(part.obs_step, [0, 0, 0, 2])
    np.testing.assert_array_equal(part.landmark_ids, [3, 5])
    for bad in (dict(start=4), dict(start=-1), dict(duration=0), dict(start=1, duration=4), dict(start=1.5)):
        with pytest.raises(ConfigError):
            load_victoria(vfile, **bad)


def test_propagated_observation_noise(vfile):
    log = load_victoria(vfile, observation_noise="propagated", noise="floor")
    r_med = np.median(log.obs_range)
    assert log.header["assumed_noise"]["sigma_r"] == pytest.approx(math.sqrt(0.4))
    assert log.header["assumed_noise"]["sigma_b"] == pytest.approx(math.sqrt(0.4) / r_med)
    with pytest.raises(ConfigError):
        load_victoria(vfile, observation_noise="magic")


@pytest.mark.parametrize("noise", ["conditional", "calibrated"])
def test_observation_noise_where_it_has_no_effect_is_refused(vfile, noise):
    """conditional and calibrated set their own observation sigmas: an observation_noise given with them
    would be ignored, so it is refused, naming the field; without it the log loads."""
    for obs in ("gtsam", "propagated"):
        with pytest.raises(ConfigError) as e:
            load_victoria(vfile, observation_noise=obs, noise=noise)
        assert e.value.field == "observation_noise" and noise in str(e.value)
    assert load_victoria(vfile, noise=noise).header["assumed_noise"] == \
        load_victoria(vfile, noise=noise, observation_noise=None).header["assumed_noise"]


@pytest.mark.parametrize("line,lineno,words", [
    ("SCAN 1 2 3", 2, "unknown record"),
    (f"ODOMETRY 1 2 1.0 0.0 {ODO_COV}", 2, "expected 12 fields"),
    (f"ODOMETRY 1 2 1.0 zero 0.1 {ODO_COV}", 2, "not a number"),
    (f"ODOMETRY 1 2 1.0 nan 0.1 {ODO_COV}", 2, "not a finite"),
    (f"ODOMETRY 1 2.5 1.0 0.0 0.1 {ODO_COV}", 2, "integer"),
    (f"ODOMETRY 7 8 1.0 0.0 0.1 {ODO_COV}", 2, "chain"),
    ("ODOMETRY 1 2 1.0 0.0 0.1 0.0001 0 0 -4e-06 0 4e-06", 2, "positive definite"),
    (f"LANDMARK 9 3 1.0 1.0 {LM_COV}", 2, "not on the odometry chain"),
    ("LANDMARK 1 3 1.0 1.0 0.4 0.5 0.4", 2, "positive definite"),
    ("LANDMARK 1 3 1.0 1.0 0.4 0", 2, "expected 8 fields"),
])
def test_malformed_line(tmp_path, line, lineno, words, capsys):
    p = tmp_path / "bad.txt"
    p.write_text(f"ODOMETRY 0 1 1.0 0.0 0.1 {ODO_COV}\n{line}\n")
    with pytest.raises(DataFormatError) as e:
        load_victoria(p)
    msg = str(e.value)
    assert str(p) in msg and f"line {lineno}" in msg and words in msg and "\n" not in msg
    assert main(["victoria", "--file", str(p), "-o", str(tmp_path / "out.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0] and f"line {lineno}" in err[0]
    assert not (tmp_path / "out.npz").exists()


def test_missing_and_empty_file(tmp_path):
    with pytest.raises(DataFormatError):
        load_victoria(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(DataFormatError, match="no ODOMETRY"):
        load_victoria(tmp_path / "empty.txt")


def test_cli_writes_a_log(vfile, tmp_path, capsys):
    out = tmp_path / "v.npz"
    assert main(["victoria", "--file", str(vfile), "-o", str(out), "--odometry-inflation", "2"]) == 0
    log = load_log(out)
    np.testing.assert_allclose(log.control_cov, load_victoria(vfile).control_cov * 4)
    assert "no ground truth" in capsys.readouterr().out


# ------------------------------------------------------------------------------ the real file

@pytest.fixture(scope="module")
def real():
    gtsam = pytest.importorskip("gtsam")
    path = gtsam.findExampleDataFile("victoria_park.txt")
    return gtsam, path


@pytest.mark.needs_data
def test_real_file_counts(real):
    log = load_victoria()
    assert log.n_steps == 6968 and log.obs_step.size == 3640 and log.landmark_ids.size == 151
    assert log.header["victoria"]["pose_ids"] == [0, 7119]


@pytest.mark.needs_data
def test_real_file_dead_reckoning_matches_gtsam(real):
    """The odometry integrated end to end equals GTSAM's own composition of the file's relative poses
    (gtsam.load2D's initial values), at every pose."""
    gtsam, path = real
    vf = read_victoria(path)
    _, initial = gtsam.load2D(path)
    ours = dead_reckoning(vf)
    theirs = np.array([[initial.atPose2(int(p)).x(), initial.atPose2(int(p)).y(), initial.atPose2(int(p)).theta()]
                       for p in vf.pose_ids])
    d = ours - theirs
    d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(d).max() < 1e-9
    # and the log's controls integrated with the motion model from its start pose
    log = load_victoria(path)
    p = log.start_pose
    for u in log.controls:
        p = log.motion_model.step(p, u)
    np.testing.assert_allclose(p, theirs[-1], atol=1e-8)


@pytest.mark.needs_data
def test_real_file_factors_are_gtsams(real):
    """The smoother's between factors and bearing-range noise equal gtsam.load2D's for this file."""
    from baselines.smoother import Smoother

    gtsam, path = real
    log = load_victoria(path, duration=50, noise="file")
    prob = Smoother()._problem(log)
    graph, _ = gtsam.load2D(path)
    between = [graph.at(i) for i in range(graph.size()) if isinstance(graph.at(i), gtsam.BetweenFactorPose2)][:50]
    for i, f in enumerate(between):
        m = f.measured()
        np.testing.assert_allclose(prob.delta[i], [m.x(), m.y(), m.theta()], atol=1e-12)
        np.testing.assert_allclose(prob.odo_noise[i].covariance(), f.noiseModel().covariance(), rtol=1e-9,
                                   atol=1e-15)
    br = next(graph.at(i) for i in range(graph.size()) if isinstance(graph.at(i), gtsam.BearingRangeFactor2D))
    np.testing.assert_allclose(prob.rb_noise.covariance(), br.noiseModel().covariance(), rtol=1e-9)


@pytest.mark.needs_data
def test_estimators_on_a_short_prefix(real):
    """The first 300 poses: every estimator finishes; the filters report NIS (the first 2000 poses: slow test)."""
    _run_prefix(300)


@pytest.mark.slow
@pytest.mark.needs_data
def test_estimators_on_the_first_2000_poses(real):
    _run_prefix(2000)


def _run_prefix(n):
    from baselines.ekf_slam import EKFSLAM
    from baselines.smoother import Smoother
    from fastslam import FastSLAM1, FastSLAM2

    log = load_victoria(duration=n)
    ref = Smoother().run(log)
    assert np.all(np.isfinite(ref.pose_mean)) and np.isfinite(ref.info["chi2_per_dof"])
    for est in (FastSLAM1(n_particles=100).run(log, np.random.default_rng(1)),
                FastSLAM2(n_particles=100).run(log, np.random.default_rng(1)), EKFSLAM().run(log)):
        assert est.pose_mean.shape == ref.pose_mean.shape and np.all(np.isfinite(est.pose_mean))
        assert est.nis_value.size > 0.5 * log.obs_step.size
        assert np.isfinite(np.mean(est.nis_value))


# ------------------------------------------------------------------------------ noise: file or calibrated

def test_noise_sources_and_header(vfile, tmp_path):
    """"file" keeps the file's covariances, "calibrated" the recorded sigmas, explicit sigmas replace
    either; the header says which (noise_calibration), and the log round-trips."""
    from datasets.victoria import CALIBRATED_NOISE

    f = load_victoria(vfile, noise="file")
    assert f.header["noise_calibration"]["kind"] == "file"
    d = load_victoria(vfile, noise="floor")  # the odometry floor, the file's sigmas x 3
    assert d.header["noise_calibration"]["kind"] == "floor"
    np.testing.assert_allclose(d.control_cov, 9.0 * f.control_cov, rtol=1e-12)
    assert d.assumed_noise == f.assumed_noise
    from datasets.victoria import ODOMETRY_TURN_SIGMA

    t = load_victoria(vfile, noise="turn")  # the floor + (sigma_turn dtheta)^2 on every step's heading
    extra = t.control_cov - d.control_cov
    np.testing.assert_allclose(extra[:, 2, 2], (ODOMETRY_TURN_SIGMA * t.controls[:, 2]) ** 2, rtol=1e-12)
    extra[:, 2, 2] = 0.0
    assert np.all(extra == 0.0)
    assert t.header["noise_calibration"]["kind"] == "turn"
    assert t.header["noise_calibration"]["sigmas"]["odometry_turn"] == ODOMETRY_TURN_SIGMA
    assert "odometry_turn" not in d.header["noise_calibration"]["sigmas"]
    z = load_victoria(vfile, noise="turn", odometry_turn_sigma=0.0)
    np.testing.assert_array_equal(z.control_cov, d.control_cov)
    from datasets.victoria import CONDITIONAL_OBSERVATION_SIGMAS

    dflt = load_victoria(vfile)  # the default: "conditional" = turn + the observation noise estimated given it
    assert dflt.header["noise_calibration"]["kind"] == "conditional"
    np.testing.assert_array_equal(dflt.control_cov, t.control_cov)
    assert (dflt.assumed_noise.sigma_r, dflt.assumed_noise.sigma_b) == CONDITIONAL_OBSERVATION_SIGMAS
    assert f.header["noise_calibration"]["sigmas"]["odometry_x"] == pytest.approx(0.01)
    c = load_victoria(vfile, noise="calibrated")
    sx, sy, sp = CALIBRATED_NOISE["odometry_sigmas"]
    np.testing.assert_allclose(c.control_cov[1], body_to_world(np.diag([sx**2, sy**2, sp**2]), -0.2), rtol=1e-12)
    assert c.assumed_noise.sigma_r == CALIBRATED_NOISE["observation_sigmas"][0]
    assert c.assumed_noise.sigma_b == CALIBRATED_NOISE["observation_sigmas"][1]
    nc = c.header["noise_calibration"]
    assert nc["kind"] == "calibrated" and "variance component" in nc["method"]
    assert nc["sigmas"]["odometry_y"] == pytest.approx(sy)
    g = load_victoria(vfile, odometry_sigmas=(0.1, 0.2, 0.3), observation_sigmas=(0.5, 0.05))
    assert g.header["noise_calibration"]["kind"] == "given" and g.assumed_noise.sigma_b == 0.05
    np.testing.assert_allclose(g.control_cov[0], body_to_world(np.diag([0.01, 0.04, 0.09]), 0.1), rtol=1e-12)
    assert load_log(save_log(c, tmp_path / "c.npz")).header["noise_calibration"] == nc
    for bad in (dict(noise="guess"), dict(odometry_sigmas=(1.0, 2.0)), dict(observation_sigmas=(0.1, -1.0)),
                dict(odometry_sigmas=(1.0, float("nan"), 1.0)), dict(odometry_turn_sigma=-0.1),
                dict(odometry_turn_sigma=float("inf")), dict(odometry_turn_sigma=True)):
        with pytest.raises(ConfigError):
            load_victoria(vfile, **bad)


def test_cli_noise_option(vfile, tmp_path, capsys):
    out = tmp_path / "cal.npz"
    assert main(["victoria", "--file", str(vfile), "-o", str(out), "--noise", "calibrated"]) == 0
    assert load_log(out).header["noise_calibration"]["kind"] == "calibrated"


@pytest.mark.needs_data
def test_calibration_reaches_its_fixed_point_on_a_window(real):
    """On the first 400 poses the variance-component iteration settles: at its last iteration every
    determined axis's chi-square equals its redundancy (within the trace estimate's error and 10 %),
    and the laser's bearing sigma is far below gtsam's 0.2 rad reading of the file."""
    from baselines.calibration import calibrate

    def load(odo, obs):
        return load_victoria(duration=400, noise="file", odometry_sigmas=odo, observation_sigmas=obs)

    cal = calibrate(load, (0.01, 0.002, 0.002), (0.632, 0.2), np.random.default_rng(5), max_iterations=15,
                    tol=0.01, probes=32)
    last = cal.history[-1]
    for axis in ("phi", "bearing", "range"):
        r = last[axis]
        assert r["determined"]
        assert r["chi2"] / r["redundancy"] == pytest.approx(1.0, abs=0.1 + 4 * r["trace_se"] / r["redundancy"])
    assert cal.observation_sigmas[1] < 0.05


@pytest.mark.needs_data
def test_fastslam_works_on_the_first_2000_poses_with_the_odometry_floor(real):
    """Item 2's criteria on a window (docs/realdata.md): with noise = "floor" (the file's odometry
    sigmas x 3) FS1-100 and FS2-100 reach an ATE relative to the smoother within 1.5x of the EKF's,
    a mean NIS (2 dof) in [0.5, 4], and ESS < 2 at under 5 % of the epochs (seed 1; measured 3.07 and
    3.37 m vs the EKF's 4.33 m, NIS 1.90 and 2.55, ESS < 2 never). With the file's own noise FS2-100
    is far off on the same window (a negative control)."""
    from baselines import EKFSLAM, Smoother
    from fastslam import FastSLAM1, FastSLAM2

    def ate(est, ref):
        return float(np.sqrt(np.mean(np.sum((est.pose_mean[:, :2] - ref.pose_mean[:, :2]) ** 2, 1))))

    log = load_victoria(duration=2000, noise="floor")
    ref = Smoother().run(log)
    ekf = ate(EKFSLAM().run(log), ref)
    for cls in (FastSLAM1, FastSLAM2):
        est = cls(n_particles=100).run(log, np.random.default_rng(1))
        assert ate(est, ref) < 1.5 * ekf, cls.__name__
        assert 0.5 <= float(np.mean(est.nis_value)) <= 4.0, cls.__name__
        assert float(np.mean(est.ess < 2.0)) < 0.05, cls.__name__
    plain = load_victoria(duration=2000, noise="file")
    assert ate(FastSLAM2(n_particles=100).run(plain, np.random.default_rng(1)), Smoother().run(plain)) > 3 * ekf


@pytest.mark.slow
@pytest.mark.needs_data
def test_unknown_association_on_the_first_2000_poses(real):
    """FS2-100-ml with the file's ids hidden (docs/realdata.md, "Unknown association on Victoria
    Park"): with the default noise (the turn component, the observation noise estimated given it:
    range 0.1565 m, bearing 0.0204 rad) and the existence rule from the laser's detection probability,
    at most 20 % of the observations go to a landmark standing for another tree (measured 0.092 and
    0.107 on two seeds); with the floor (gtsam's reading of the observation noise) and the default
    existence rule about half do (0.49: a negative control)."""
    from fastslam import FastSLAM2
    from validation.metrics.association import association_scores

    def error(log, **cfg):
        ids = np.asarray(log.landmark_ids)
        hidden = log.replace(obs_landmark=ids[np.random.default_rng(2323).integers(0, ids.size, log.obs_landmark.size)])
        est = FastSLAM2(n_particles=100, association="ml", **cfg).run(hidden, np.random.default_rng([23, 0]))
        return association_scores(log.obs_landmark, est.obs_assoc, len(est.landmark_ids))["association_error_rate"]

    good = load_victoria(duration=2000)  # the default noise, "conditional"
    assert good.assumed_noise.sigma_b == 0.0204 and good.detection_probability == pytest.approx(0.168)
    assert error(good, existence_miss="detection") < 0.2
    assert error(load_victoria(duration=2000, noise="floor")) > 0.4


@pytest.mark.needs_data
def test_default_fastslam_is_consistent_on_the_first_2000_poses(real):
    """Item 2's NIS criterion on a window, default settings (noise "conditional": the turn component and
    the observation noise estimated given it; the restoration of the path lost to coalescence; no outlier
    model, the header carries no outlier_share): FS1-100 and FS2-100 have a mean NIS (2 dof) in [0.5, 4],
    fewer than 2 % of the values beyond chi-square(2)'s 99.9 % point and ESS < 2 at under 1 % of the
    epochs (seed 1; measured 1.27 and 1.38, beyond 0.55 and 0.74 %; 8 seeds: docs/realdata.md, "The
    outlier model off by default"). Item 2's ATE criterion is not met on this window (FS 2-5 m against
    the EKF's 0.67 m; docs/realdata.md says why) and is not asserted. Negative controls: the outlier model
    on top of these sigmas (the header's outlier_share, the default before 17 Dec 13:00 UTC) pulls the
    accepted values' mean below 0.5 (measured 0.32 and 0.43: the REML sigmas already hold the tails the
    model rejects), with a rejected share within 3x its expectation; the odometry told x 0.1 gives a
    mean NIS in the hundreds (measured 569 and 567); the file's own noise above 10. Not every window
    is inside: steps 2000-4000 and 4000-6000 put every estimator, the smoother included, below 0.5 and
    above 4 under the run's one noise (docs/realdata.md, "Windows that start later")."""
    from scipy import stats

    from datasets.victoria import OUTLIER_SHARE
    from fastslam import FastSLAM1, FastSLAM2

    log = load_victoria(duration=2000)
    assert "outlier_share" not in log.header and log.header["coalescence"] == "odometry"
    shared = log.replace(header={**log.header, "outlier_share": OUTLIER_SHARE})
    told = log.replace(control_cov=log.control_cov * 0.01)
    for cls in (FastSLAM1, FastSLAM2):
        est = cls(n_particles=100).run(log, np.random.default_rng(1))
        nis = np.asarray(est.nis_value)
        assert est.info["n_landmarks_restored"] > 0 and "outlier_share" not in est.info, cls.__name__
        assert 0.5 <= float(nis.mean()) <= 4.0, cls.__name__
        assert float(np.mean(nis > stats.chi2.ppf(0.999, 2))) < 0.02, cls.__name__
        assert float(np.mean(est.ess < 2.0)) < 0.01, cls.__name__
        both = cls(n_particles=100).run(shared, np.random.default_rng(1))
        assert float(np.mean(both.nis_value)) < 0.5, cls.__name__
        assert both.info["nis_rejected_share"] < 3 * both.info["nis_rejected_expected"], cls.__name__
        assert float(np.mean(cls(n_particles=100).run(told, np.random.default_rng(1)).nis_value)) > 100.0, cls.__name__
    plain = FastSLAM2(n_particles=100).run(load_victoria(duration=2000, noise="file"), np.random.default_rng(1))
    assert float(np.mean(plain.nis_value)) > 10.0


@pytest.mark.needs_data
def test_default_fastslam_nis_on_the_whole_run(real):
    """Issue item 2's NIS criterion on the whole run (6 968 steps), default settings (the restoration of
    the path lost to coalescence; no outlier model): FS1-100 and FS2-100 have a mean NIS (2 dof) in
    [0.5, 4] and ESS < 2 at under 1 % of the epochs (seed 1; measured 2.33 and 2.36; 24 seeds and the ATE:
    docs/realdata.md). Negative control: without the restoration FS1-100's mean NIS is far outside
    (measured 6.55: the loop closures' NIS in the thousands)."""
    from fastslam import FastSLAM1, FastSLAM2

    log = load_victoria()
    for cls in (FastSLAM1, FastSLAM2):
        est = cls(n_particles=100).run(log, np.random.default_rng(1))
        assert 0.5 <= float(np.mean(est.nis_value)) <= 4.0, cls.__name__
        assert float(np.mean(est.ess < 2.0)) < 0.01, cls.__name__
    plain = FastSLAM1(n_particles=100, coalescence="none").run(log, np.random.default_rng(1))
    assert float(np.mean(plain.nis_value)) > 4.0


@pytest.mark.slow
@pytest.mark.needs_data
def test_default_fastslam_ate_on_the_whole_run(real):
    """Issue item 2's ATE criterion on the whole run, default settings: FS1-100 and FS2-100 within 1.5x
    of the EKF's ATE relative to the smoother (seed 1; measured 9.3 and 4.0 m against the EKF's 9.69 m;
    24 seeds 7.98 and 8.55 m: docs/realdata.md, "The outlier model off by default"). Not asserted on a
    window: on the first 2000 steps the EKF is within 0.67 m of the smoother and FastSLAM 2.7-3.6 m (8
    seeds); the ratio falls below 1.5 only from about 5000 steps (FS2) or 6000 (FS1)."""
    from baselines import EKFSLAM, Smoother
    from fastslam import FastSLAM1, FastSLAM2
    from validation.metrics.compute import reference_view
    from validation.metrics.functions import ate as ate_of

    log = load_victoria()
    ref = Smoother().run(log)

    def ate(est):  # the suite's ATE with the smoother as the truth (the realdata profile's)
        return ate_of(*reference_view(log, est, ref))

    ekf = ate(EKFSLAM().run(log))
    assert 5.0 < ekf < 15.0
    for cls in (FastSLAM1, FastSLAM2):
        assert ate(cls(n_particles=100).run(log, np.random.default_rng(1))) < 1.5 * ekf, cls.__name__
