"""FastSLAM's restoration of the path uncertainty lost to resampling (the log header's ``coalescence``,
:mod:`fastslam.core`): the ancestry bookkeeping, the restored covariance against a numerical Jacobian
of the rigid motion, and that a log without the header entry (every simulated log) runs as before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from datasets import ConfigError, config_dict, default_course, get_regime, simulate
from datasets.se2 import integrate_segments
from datasets.simulator import as_se2_increment_log
from fastslam import FastSLAM1, FastSLAM2
from fastslam.fastslam1 import _FS1Run


@pytest.fixture(scope="module")
def se2_log():
    """One loop of the default course as an se2_increment log (Victoria Park's motion model); its landmarks
    stay in view, so a run restores one landmark (at the loop's end)."""
    log = simulate(default_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(2), seed=2)
    return as_se2_increment_log(log, np.diag([0.02, 0.01, 0.002]) ** 2, np.random.default_rng(4))


def with_header(log):
    return log.replace(header={**log.header, "coalescence": "odometry"})


def test_the_most_recent_common_ancestor_follows_the_resamplings(se2_log):
    """Four particles: after the copy (0, 0, 1, 2) at step 5 they still descend from the start only;
    after (0, 1, 0, 1) at step 9 every one descends from particle 0 of step 5."""
    run = _FS1Run(FastSLAM1(n_particles=4, backend="numpy"), with_header(se2_log), np.random.default_rng(0))
    assert run.coalescence and run.t_common == 0
    run.k_now = 5
    run.track_ancestry(np.array([0, 0, 1, 2]))
    assert run.t_common == 0 and run.ck_t == [0, 5]
    run.k_now = 9
    run.track_ancestry(np.array([0, 1, 0, 1]))
    assert run.t_common == 5 and run.ck_t == [5, 9]
    run.k_now = 12
    run.track_ancestry(np.array([3, 3, 3, 3]))  # one parent: the common ancestor is at this step
    assert run.t_common == 12 and run.ck_t == [12]


def test_the_restored_covariance_is_the_rigid_motions(se2_log):
    """A landmark last seen at step 40, the particles' common ancestor at step 304 (both scans): every
    particle's landmark covariance gains A P A^T, P the odometry covariance over [40, 304] rotated to the world by
    the heading at 40, A the Jacobian (taken numerically here) of the landmark under the inverse rigid
    motion about the pose at 304; landmarks seen after 304 keep theirs; every observed landmark's last
    step becomes the scan's."""
    run = _FS1Run(FastSLAM1(n_particles=3, backend="numpy"), with_header(se2_log), np.random.default_rng(0))
    pose = np.array([[1.0, 2.0, 0.3], [1.1, 2.0, 0.31], [0.9, 2.1, 0.29]])
    run.update_landmarks(pose, np.array([0, 1]), np.array([[8.0, 0.4], [5.0, -0.2]]))
    before = run.maps.ekf[run.maps.prepare(np.array([0, 1]))[1]].copy()  # (2, M, 5)
    run.last_seen[:2] = [40, 350]
    run.t_common = 304
    assert np.isin([40, 304], run.epoch_steps).all()  # scans, so epochs
    run.mean_pose = np.zeros((run.epoch_steps.size, 3))  # the mean pose at every epoch (execute's pose_mean)
    run.mean_pose[np.searchsorted(run.epoch_steps, [40, 304])] = [[0.0, 0.0, 0.7], [3.0, -1.0, -0.4]]
    run.restore_lost_path(400, np.array([0, 1]))
    after = run.maps.ekf[run.maps.prepare(np.array([0, 1]))[1]]
    assert np.array_equal(after[1], before[1]) and np.array_equal(after[0, :, :2], before[0, :, :2])
    assert list(run.last_seen[:2]) == [400, 400] and run.n_restored == 1
    _, sig = integrate_segments(run.model, se2_log.controls, np.array([[40, 304]]), run.Q)
    c, s = math.cos(0.7), math.sin(0.7)
    J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    P = J @ sig[0] @ J.T
    pc = np.array([3.0, -1.0, -0.4])

    def moved(m, d):  # the landmark under the inverse of: rotate by d[2] about p_c, then translate by d[:2]
        c, s = math.cos(-d[2]), math.sin(-d[2])
        v = m - d[:2] - pc[:2]
        return pc[:2] + np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])

    for i in range(3):
        m = before[0, i, :2]
        h = 1e-6
        A = np.stack([(moved(m, h * e) - moved(m, -h * e)) / (2 * h) for e in np.eye(3)], axis=1)
        add = A @ P @ A.T
        np.testing.assert_allclose(after[0, i, 2:] - before[0, i, 2:], [add[0, 0], add[0, 1], add[1, 1]], rtol=1e-7)


@pytest.mark.parametrize("cls", [FastSLAM1, FastSLAM2])
def test_without_the_header_entry_nothing_changes(se2_log, cls):
    """A log without ``coalescence`` (every simulated log) and ``coalescence = "none"`` with it give the
    same estimate (compiled); with it the run restores (numpy: the kernels do not implement it, so
    the numba backend hands the run to the numpy loop and both agree), and the option is recorded only
    when not the default."""
    plain = cls(n_particles=10).run(se2_log, np.random.default_rng(1))
    off = cls(n_particles=10, coalescence="none").run(with_header(se2_log), np.random.default_rng(1))
    assert plain.info["backend"] == "numba" and "n_landmarks_restored" not in plain.info
    np.testing.assert_array_equal(plain.pose_mean, off.pose_mean)
    np.testing.assert_array_equal(plain.nis_value, off.nis_value)
    on = cls(n_particles=10).run(with_header(se2_log), np.random.default_rng(1))
    on_np = cls(n_particles=10, backend="numpy").run(with_header(se2_log), np.random.default_rng(1))
    assert on.info["backend"] == "numpy" and on.info["n_landmarks_restored"] > 0
    np.testing.assert_array_equal(on.pose_mean, on_np.pose_mean)
    assert "coalescence" not in config_dict(cls(n_particles=10))
    assert config_dict(cls(n_particles=10, coalescence="none"))["coalescence"] == "none"


def test_the_option_is_validated():
    with pytest.raises(ConfigError, match="coalescence"):
        FastSLAM1(coalescence="always")


def test_restoration_makes_the_nis_consistent_over_loops_where_the_answer_is_known():
    """The known answer: a simulated log of three loops of the default course (true and told noise
    equal, so a consistent filter's NIS has mean 2, 2 dof). Without the restoration FS2-100's revisits
    after the particles have coalesced are overconfident (measured mean NIS 31.5, seed 0); with it the
    mean is 2.17 (measured; six seeds 1.97-2.17, FS1 2.00-2.77; docs/realdata.md). The band [1.6, 3]
    is wide against the mean's standard error (2 / sqrt(4594 sightings) = 0.03 for a chi-square(2)
    mean) to allow the restoration's stated upper-bound bias; the unrestored run is the negative
    control."""
    log = simulate(default_course(), get_regime("nominal"), loops=3, rng=np.random.default_rng(100))
    plain = FastSLAM2(n_particles=100).run(log, np.random.default_rng(0))
    restored = FastSLAM2(n_particles=100).run(with_header(log), np.random.default_rng(0))
    assert restored.info["n_landmarks_restored"] > 0
    assert 1.6 <= float(np.mean(restored.nis_value)) <= 3.0
    assert float(np.mean(plain.nis_value)) > 10.0
