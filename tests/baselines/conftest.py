"""Fixtures of the baselines tests: a unicycle (odometry-style) log on the small course."""

import numpy as np
import pytest

from datasets import Noise, UnicycleModel, observe, validate_log, wrap_angle


def unicycle_log(log, rng, noise: Noise):
    """A log like ``log`` (same landmarks) driven by a unicycle (v, omega) with odometry noise, the
    shape of real-data logs: the estimators must run it through ``log.motion_model`` unchanged."""
    dt = 0.02
    model = UnicycleModel(dt=dt)
    T = 1500
    t = np.arange(T) * dt
    true_u = np.column_stack([np.full(T, 1.5), 0.25 * np.sin(0.2 * t) + 0.1])
    poses = np.empty((T + 1, 3))
    poses[0] = [20.0, 15.0, 0.5]
    for k in range(T):
        poses[k + 1] = model.step(poses[k], true_u[k])
    oe = 10
    steps, lms, zs = [], [], []
    for k in range(0, T + 1, oe):
        z = observe(poses[k], log.landmarks)
        vis = np.flatnonzero((z[:, 0] < 30.0) & (np.abs(z[:, 1]) < np.pi / 2))
        steps += [k] * len(vis)
        lms += list(log.landmark_ids[vis])
        zs += list(z[vis])
    zs = np.asarray(zs) + rng.standard_normal((len(zs), 2)) * [noise.sigma_r, noise.sigma_b]
    header = {**log.header, "vehicle": {"model": "unicycle", "dt": dt},
              "sensor": {**log.header["sensor"], "observe_every": oe},
              "true_noise": noise.as_dict(), "assumed_noise": noise.as_dict()}
    return validate_log(log.replace(
        header=header, controls=true_u + rng.standard_normal((T, 2)) * [noise.sigma_v, noise.sigma_g],
        true_controls=true_u, true_poses=poses, obs_step=np.asarray(steps, dtype=np.int64),
        obs_landmark=np.asarray(lms, dtype=np.int64), obs_range=np.abs(zs[:, 0]),
        obs_bearing=wrap_angle(zs[:, 1])))


@pytest.fixture(scope="session")
def log_unicycle(log_small_noise_free):
    return unicycle_log(log_small_noise_free, np.random.default_rng(3), Noise(1e-5, 1e-5, 1e-5, 1e-6))
