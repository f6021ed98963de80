"""The simulator: (course, regime, loops, rng) -> Log, deterministic for a given generator state.

The true vehicle follows the noise-free steering of Bailey's waypoint follower at constant speed.
Scans happen at control steps k with ``k % observe_every == 0`` (integer arithmetic; Bailey's MATLAB
accumulates 0.025 s in floating point and so fires every 9 steps instead of 8: we do not copy that),
including k = 0 at the start pose. A scan sees every landmark within ``max_range`` whose true bearing
satisfies |b| < fov / 2. The log carries the controls corrupted with the regime's true control noise
(independent per step) and the measurements with its sensor noise (bearing wrapped).

Random draws, in this order, from the one generator: control noise (T, 2), then measurement noise
(O, 2). The trajectory itself is noise-free, so it depends on the course and settings only.
"""

from __future__ import annotations

import numpy as np

from .angles import wrap_angle
from .controller import WaypointFollower
from .courses import Course
from .logfile import CLUTTER, LOG_SCHEMA, LOG_VERSION, Log, make_log, validate_log
from .models import observe
from .se2 import between
from .version import package_version
from .world import Regime, Sensor, Vehicle, check_clutter

GENERATOR_VERSION = 1  # bump when the simulator's output for a given seed changes


def drive(course: Course, loops: int, vehicle: Vehicle, max_steps: int | None = None, truncate: bool = False):
    """Noise-free drive around the course: (true_controls (T, 2), true_poses (T+1, 3)).

    With ``truncate`` the drive simply ends after ``max_steps`` control steps, course finished or
    not (the first part of a long course); otherwise an unfinished course is an error."""
    model = vehicle.motion_model()
    follower = WaypointFollower(course.route(), loops, vehicle.max_steer, vehicle.steer_rate, vehicle.dt,
                                vehicle.at_waypoint)
    if max_steps is None:
        # generous bound: 3x the route length at the commanded speed
        max_steps = int(3 * loops * course.loop_length() / (vehicle.speed * vehicle.dt)) + 10000
    pose = np.array(course.start, dtype=float)
    poses = [pose]
    controls = []
    g = 0.0
    for _ in range(max_steps):
        g = follower.steer(pose, g)
        if follower.done:
            break
        u = (vehicle.speed, g)
        pose = model.step(pose, np.asarray(u))
        controls.append(u)
        poses.append(pose)
    else:
        if truncate:
            return np.asarray(controls, dtype=float).reshape(-1, 2), np.asarray(poses, dtype=float)
        raise RuntimeError(f"vehicle did not finish {loops} loop(s) of course {course.name!r} in {max_steps} steps")
    return np.asarray(controls, dtype=float).reshape(-1, 2), np.asarray(poses, dtype=float)


def visible(pose, landmarks, sensor: Sensor):
    """Boolean mask of landmarks the sensor sees from ``pose``, and their true (range, bearing)."""
    z = observe(pose, landmarks)
    mask = (z[:, 0] < sensor.max_range) & (np.abs(z[:, 1]) < 0.5 * sensor.fov)
    return mask, z


def simulate(
    course: Course,
    regime: Regime,
    loops: int = 1,
    rng: np.random.Generator | None = None,
    *,
    vehicle: Vehicle | None = None,
    sensor: Sensor | None = None,
    seed=None,
    max_steps: int | None = None,
    trajectory: tuple[np.ndarray, np.ndarray] | None = None,
    clutter: float | None = None,
    detection_probability: float | None = None,
    truncate: bool = False,
) -> Log:
    """Simulate one trial's log. ``seed`` is recorded in the header (the caller's description of how
    ``rng`` was made: an int, or e.g. ``{"root": 7, "spawn_key": [3]}``).

    ``clutter`` (false returns per scan, Poisson) and ``detection_probability`` default to the
    regime's. Each visible landmark is measured with probability P; a false return has
    ``obs_landmark = -1`` and a range and bearing uniform over the field of view (range in
    [0, max_range), bearing in (-fov/2, fov/2)). Their draws come after the noise's, and only when
    clutter > 0 or P < 1, so a log without them is the one this seed always gave; with clutter the
    observations of a scan are in random order (their order must not tell the false returns apart).

    ``trajectory``: optionally the result of ``drive(course, loops, vehicle, max_steps)``, which does
    not depend on the noise; a sweep computes it once and reuses it for every trial (same output).
    ``truncate``: the log covers only the first ``max_steps`` control steps of the course (the
    map-scaling benchmark's long courses); the header then records ``"truncated_steps"``."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("simulate needs a numpy.random.Generator (rng=np.random.default_rng(seed))")
    vehicle = vehicle or Vehicle()
    sensor = sensor or Sensor()
    if trajectory is None:
        true_controls, true_poses = drive(course, loops, vehicle, max_steps, truncate=truncate)
    else:
        true_controls, true_poses = trajectory
    T = len(true_controls)

    steps, lms, zs = [], [], []
    for k in range(0, T + 1, sensor.observe_every):
        mask, z = visible(true_poses[k], course.landmarks, sensor)
        idx = np.flatnonzero(mask)
        steps.append(np.full(idx.size, k, dtype=np.int64))
        lms.append(course.landmark_ids[idx])
        zs.append(z[idx])
    obs_step = np.concatenate(steps)
    obs_landmark = np.concatenate(lms).astype(np.int64)
    z_true = np.concatenate(zs).reshape(-1, 2)

    n = regime.true
    controls = true_controls + rng.standard_normal((T, 2)) * np.array([n.sigma_v, n.sigma_g])
    z_noise = rng.standard_normal(z_true.shape) * np.array([n.sigma_r, n.sigma_b])
    obs_range = z_true[:, 0] + z_noise[:, 0]
    obs_bearing = wrap_angle(z_true[:, 1] + z_noise[:, 1]).reshape(-1)
    clutter = regime.clutter if clutter is None else clutter
    pd = regime.detection_probability if detection_probability is None else detection_probability
    check_clutter(clutter, pd)
    if pd < 1.0:
        keep = rng.random(len(obs_step)) < pd
        obs_step, obs_landmark, obs_range, obs_bearing = (a[keep] for a in (obs_step, obs_landmark, obs_range,
                                                                            obs_bearing))
    if clutter > 0.0:
        scans = np.arange(0, T + 1, sensor.observe_every, dtype=np.int64)
        counts = rng.poisson(clutter, len(scans))
        nc = int(counts.sum())
        c_range = rng.uniform(0.0, sensor.max_range, nc)
        c_bearing = rng.uniform(-0.5 * sensor.fov, 0.5 * sensor.fov, nc)
        obs_step = np.concatenate([obs_step, np.repeat(scans, counts)])
        obs_landmark = np.concatenate([obs_landmark, np.full(nc, CLUTTER, dtype=np.int64)])
        obs_range = np.concatenate([obs_range, c_range])
        obs_bearing = np.concatenate([obs_bearing, c_bearing])
        order = np.lexsort((rng.random(len(obs_step)), obs_step))  # by step, random within a scan
        obs_step, obs_landmark, obs_range, obs_bearing = (a[order] for a in (obs_step, obs_landmark, obs_range,
                                                                             obs_bearing))

    header = {
        "schema": LOG_SCHEMA,
        "version": LOG_VERSION,
        "course": course.name,
        "vehicle": vehicle.header(),
        "sensor": sensor.header(),
        "regime": regime.header(),
        "true_noise": regime.true.as_dict(),
        "assumed_noise": regime.assumed.as_dict(),
        "seed": seed,
        "generator": {"package": "fastslam-bench", "version": package_version(), "simulator": GENERATOR_VERSION},
        "loops": int(loops),
        "clutter": float(clutter),
        "detection_probability": float(pd),
    }
    if truncate:
        header["truncated_steps"] = int(max_steps)
    # a landmark within centimetres could get a negative range; reflect it
    observations = (obs_step, obs_landmark, np.abs(obs_range), np.asarray(obs_bearing, dtype=float))
    log = make_log(header, controls, (true_controls, true_poses), observations,
                   (course.landmark_ids.copy(), course.landmarks.copy()))
    return validate_log(log)



def as_se2_increment_log(log: Log, cov, rng: np.random.Generator) -> Log:
    """The same trial with its odometry given as noisy body-frame SE(2) increments (``se2_increment``).

    The true increments are ``between(true_poses[k], true_poses[k+1])`` (so the true poses are kept
    exactly); the logged ones are ``u_k + w_k``, ``w_k ~ N(0, cov_k)``, with ``cov`` one (3, 3)
    covariance for every step or one per step (T, 3, 3), recorded as ``control_cov`` (what the
    estimators assume). The observations, landmarks and sensor noise are those of ``log``. The
    header's noise entries keep only the sensor sigmas. Draws: T x 3 standard normals, step-major."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("as_se2_increment_log needs a numpy.random.Generator")
    T = log.n_steps
    cov = np.asarray(cov, dtype=float)
    cov = np.broadcast_to(cov, (T, 3, 3)).copy() if cov.ndim == 2 else cov.copy()
    true_u = between(log.true_poses[:-1], log.true_poses[1:])
    L = np.linalg.cholesky(cov)
    w = (L @ rng.standard_normal((T, 3, 1)))[..., 0]
    u = true_u + w
    header = {**log.header, "version": LOG_VERSION,
              "vehicle": {"model": "se2_increment", "dt": float(log.header["vehicle"]["dt"])},
              "true_noise": {k: log.header["true_noise"][k] for k in ("sigma_r", "sigma_b")},
              "assumed_noise": {k: log.header["assumed_noise"][k] for k in ("sigma_r", "sigma_b")},
              "converted_from": {"model": log.header["vehicle"]["model"], "log_sha256": log.sha256}}
    out = log.replace(header=header, controls=u, true_controls=true_u, control_cov=cov)
    return validate_log(out)
