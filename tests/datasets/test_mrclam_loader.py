"""The MRCLAM loader on small dataset directories the tests write themselves (never the real data).

The fixture robot follows a known zero-order-held (v, omega) command, integrated on a 1 ms grid; its
Vicon ground truth, odometry and range-bearing measurements are sampled from that exact motion, so
the loader's outputs can be compared with the truth they must reproduce.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from datasets import Log, UnicycleModel, load_log, observe, save_log, wrap_angle
from datasets.errors import BenchError, ConfigError, DataFormatError
from datasets.mrclam import (
    DATASET6_NOISE,
    DEFAULT_DT,
    control_residuals,
    controls_from_poses,
    estimate_noise,
    load_mrclam,
    measurement_residuals,
    noise_statistics,
    read_barcodes,
    read_landmarks,
    read_table,
    robust_sigma,
)
from validation.cli import main as cli_main

T0 = 1248444000.0  # absolute seconds, like the real files
FINE = 0.001  # s, integration grid of the fixture's true motion
LANDMARKS = {6: (2.0, 1.0), 7: (-1.5, 2.5), 8: (0.5, -2.0), 9: (3.0, -1.0), 10: (-2.5, -1.5), 11: (2.3, 0.6)}
BARCODES = {1: 5, 2: 14, 3: 41, 4: 32, 5: 23, 6: 63, 7: 81, 8: 7, 9: 70, 10: 45, 11: 27}
HEAD = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# fixture written by the tests\n"


def command(t):
    """The true (v, omega) at fixture time t (s after T0): piecewise constant, switching every 1.37 s."""
    t = np.asarray(t, float)
    k = np.floor(t / 1.37).astype(int)
    v = np.where(k % 4 == 3, 0.0, 0.06 + 0.02 * (k % 3))
    w = np.array([0.35, -0.25, 0.5, 0.0, -0.45])[k % 5]
    return np.column_stack([v, w])


def integrate(duration, start_pose=(0.5, -0.5, math.pi - 0.3)):
    """True poses on the FINE grid 0..duration (exact to ~1e-9 m), and their times."""
    n = int(round(duration / FINE))
    t = np.arange(n + 1) * FINE
    u = command(t[:-1] + 0.5 * FINE)  # commands switch on grid points, so midpoints pick the held one
    phi = start_pose[2] + np.concatenate([[0.0], np.cumsum(u[:, 1] * FINE)])
    a = phi[:-1] + 0.5 * u[:, 1] * FINE
    x = start_pose[0] + np.concatenate([[0.0], np.cumsum(u[:, 0] * FINE * np.cos(a))])
    y = start_pose[1] + np.concatenate([[0.0], np.cumsum(u[:, 0] * FINE * np.sin(a))])
    return t, np.column_stack([x, y, phi])


def _write(path, rows, fmt, header):
    lines = [HEAD + header]
    lines += [fmt.format(*r) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def write_dataset(root, duration=60.0, odo_start=1.0, odo_period=0.01, odo_jitter=True, meas_period=0.237,
                  odo_noise=0.0, meas_noise=(0.0, 0.0), seed=0, robots=(1,), name="MRCLAM_Fixture"):
    """Write a dataset directory; return (dir, truth) with the fine-grid truth and what was written."""
    rng = np.random.default_rng(seed)
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    _write(d / "Barcodes.dat", sorted(BARCODES.items()), "  {} \t  {}", "# Subject #    Barcode #")
    _write(d / "Landmark_Groundtruth.dat", [(s, x, y, 1e-4, 1e-4) for s, (x, y) in LANDMARKS.items()],
           "  {} \t {:.8f} \t {:.8f} \t {:.8f} \t {:.8f}", "# Subject #    x [m]    y [m]    x sd    y sd")
    t, poses = integrate(duration)
    truth = {"t": t, "poses": poses, "dir": d}
    for r in robots:
        # Vicon every 16 ms (on the fine grid), heading wrapped like the real files
        gi = np.arange(0, len(t), 16)
        gt = np.column_stack([T0 + t[gi], poses[gi, 0], poses[gi, 1], wrap_angle(poses[gi, 2])])
        _write(d / f"Robot{r}_Groundtruth.dat", gt, "{:.3f} \t {:.8f} \t {:.8f} \t {:.8f}",
               "# Time [s]    x [m]    y [m]    orientation [rad]")
        # odometry: records on the fine grid (period +- jitter), each giving the command held from then on
        step = int(round(odo_period / FINE))
        oi = [int(round(odo_start / FINE))]
        while oi[-1] + step < len(t) - 1:
            oi.append(oi[-1] + (step + (int(rng.integers(-4, 5)) if odo_jitter else 0)))
        oi = np.array(oi)
        # a record must hold the command of its whole interval: put records on every command switch too
        switch = np.flatnonzero(np.any(np.diff(command(t[:-1] + 0.5 * FINE), axis=0) != 0, axis=1)) + 1
        oi = np.unique(np.concatenate([oi, switch[switch > oi[0]]]))
        u = command(t[oi] + 0.5 * FINE) + odo_noise * rng.standard_normal((len(oi), 2))
        odo = np.column_stack([T0 + t[oi], u])
        _write(d / f"Robot{r}_Odometry.dat", odo, "{:.3f} \t {:.6f} \t {:.6f}",
               "# Time [s]    forward velocity [m/s]    angular velocity[rad/s]")
        # measurements: every meas_period, landmarks within 4 m and |bearing| < 0.6; plus one robot and
        # one unknown barcode now and then
        rows = []
        mstep = int(round(meas_period / FINE))
        for j, i in enumerate(range(int(round(2.0 / FINE)), len(t) - 1, mstep)):
            for s, lm in LANDMARKS.items():
                z = observe(poses[i], np.array(lm))
                if z[0] < 4.0 and abs(z[1]) < 0.6:
                    zr = z[0] + meas_noise[0] * rng.standard_normal()
                    zb = wrap_angle(z[1] + meas_noise[1] * rng.standard_normal())
                    rows.append((T0 + t[i], BARCODES[s], zr, zb))
                    if j % 5 == 0:  # the same landmark again 3 ms later (the real files have such pairs)
                        z2 = observe(poses[i + 3], np.array(lm))
                        rows.append((T0 + t[i + 3], BARCODES[s], z2[0] + meas_noise[0] * rng.standard_normal(),
                                     wrap_angle(z2[1] + meas_noise[1] * rng.standard_normal())))
            if j % 7 == 0:
                rows.append((T0 + t[i], BARCODES[2], 1.5, 0.1))  # another robot
            if j % 11 == 0:
                rows.append((T0 + t[i], 99, 2.0, -0.2))  # unknown barcode
        rows.sort(key=lambda row: row[0])  # stable: same-time rows keep their order
        _write(d / f"Robot{r}_Measurement.dat", rows, "{:.3f} \t  {} \t  {:.6f} \t {:.6f}",
               "# Time [s]    Subject #    range [m]    bearing [rad]")
        truth[f"odometry{r}"] = odo
        truth[f"measurement{r}"] = np.array(rows)
    return d, truth


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("mrclam"))


def truth_at(truth, times_rel):
    """Fine-grid true pose at times relative to T0 (nearest grid point: times are on the grid)."""
    i = np.round(np.asarray(times_rel) / FINE).astype(int)
    return truth["poses"][i]


# ------------------------------------------------------------------------------------ the log


def test_loads_an_ordinary_log_with_the_documented_header(fixture_dir, tmp_path):
    d, truth = fixture_dir
    log = load_mrclam(d, 1)
    assert isinstance(log, Log)
    h = log.header
    assert h["course"] == "MRCLAM_Fixture/Robot1"
    assert h["vehicle"] == {"model": "unicycle", "dt": DEFAULT_DT, "wheelbase": None, "speed": None,
                            "max_steer": None, "steer_rate": None}
    assert isinstance(log.motion_model, UnicycleModel)
    assert h["regime"]["name"] == "mrclam" and h["seed"] is None
    assert h["sensor"]["observe_every"] == 5
    # the whole record: odometry starts at 1 s, ground truth ends at 60 s; whole scans only
    scan = DEFAULT_DT * 5
    assert log.n_steps % 5 == 0
    assert 59.0 - scan - 0.02 <= log.n_steps * log.dt <= 59.0 + 1e-9
    assert h["mrclam"]["t0"] == pytest.approx(T0 + 1.0)
    np.testing.assert_array_equal(log.landmark_ids, sorted(LANDMARKS))
    np.testing.assert_allclose(log.landmarks, [LANDMARKS[i] for i in sorted(LANDMARKS)])
    # save / load round trip
    back = load_log(save_log(log, tmp_path / "f.npz"))
    assert back.sha256 == log.sha256


def test_counts_partition_the_measurement_file(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1, start=10.0, duration=30.0)
    m = log.header["mrclam"]
    rows = truth["measurement1"]
    assert m["measurements"] == len(rows)
    assert m["dropped_robot"] == int(np.sum(rows[:, 1] == BARCODES[2]))
    assert m["dropped_unknown_barcode"] == int(np.sum(rows[:, 1] == 99))
    assert m["dropped_robot"] > 0 and m["dropped_unknown_barcode"] > 0
    assert m["kept"] == len(log.obs_step) > 0
    assert m["measurements"] == m["kept"] + m["dropped_robot"] + m["dropped_unknown_barcode"] + m["outside_window"]
    t_rel = rows[:, 0] - (T0 + 11.0)
    lm = np.isin(rows[:, 1], [BARCODES[s] for s in LANDMARKS])
    assert m["kept"] == int(np.sum(lm & (t_rel >= -1e-6) & (t_rel <= 30.0 + 1e-6)))
    assert set(log.obs_landmark.tolist()) <= set(LANDMARKS)


def test_true_poses_are_the_interpolated_vicon_truth(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1)
    k = np.arange(log.n_steps + 1)
    exact = truth_at(truth, 1.0 + k * log.dt)
    err = log.true_poses - exact
    err[:, 2] = wrap_angle(err[:, 2])
    # linear interpolation of 16 ms samples: exact on straight stretches and arcs to ~1e-7; at a kink
    # (a command switch) off by at most |jump| x 16 ms / 4 (speed jumps <= 0.1 m/s, turn rate <= 0.95 rad/s)
    assert np.median(np.abs(err)) < 1e-6
    assert np.abs(err[:, :2]).max() < 0.1 * 0.016 / 4 * 1.1
    assert np.abs(err[:, 2]).max() < 0.95 * 0.016 / 4 * 1.1
    assert np.all(np.abs(log.true_poses[:, 2]) <= math.pi)
    # the path crosses heading +-pi: interpolation took the short arc there (no spurious 2 pi jumps)
    assert np.any(np.abs(np.diff(log.true_poses[:, 2])) > math.pi)
    assert np.abs(wrap_angle(np.diff(log.true_poses[:, 2]))).max() < 0.6 * log.dt * 1.01


def test_controls_are_the_time_average_of_the_held_odometry(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1)
    k = np.arange(log.n_steps)
    # the exact average of the command over each step, on the fine grid
    sub = 1.0 + (k[:, None] * log.dt + (np.arange(20)[None, :] + 0.5) * FINE)
    expected = command(sub.ravel()).reshape(log.n_steps, 20, 2).mean(axis=1)
    # (to the float resolution of absolute times near 1.2e9 s: 2.4e-7 s in a 0.02 s step)
    np.testing.assert_allclose(log.controls, expected, atol=2e-5)
    # some steps straddle a command switch (the average mixes two commands)
    mixed = np.any(np.abs(expected[:, None, :] - command(sub.ravel()).reshape(log.n_steps, 20, 2)) > 1e-3,
                   axis=(1, 2))
    assert mixed.sum() > 10
    # dead reckoning with the logged controls follows the truth (noise-free odometry)
    model = log.motion_model
    p = log.start_pose
    for u in log.controls:
        p = model.step(p, u)
    assert np.hypot(*(p[:2] - log.true_poses[-1, :2])) < 1e-3


def test_true_controls_are_differentiated_truth(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1)
    np.testing.assert_allclose(log.true_controls, controls_from_poses(log.true_poses, log.dt))
    # they equal the commands (to interpolation accuracy: away from the kinks of the 16 ms Vicon
    # samples at command switches) and reproduce the headings exactly
    close = np.all(np.abs(log.true_controls - log.controls) < 1e-4, axis=1)
    assert close.mean() > 0.9
    phi = log.true_poses[0, 2] + np.concatenate([[0.0], np.cumsum(log.true_controls[:, 1] * log.dt)])
    assert np.abs(wrap_angle(phi - log.true_poses[:, 2])).max() < 1e-9


def test_measurements_snap_to_the_nearest_scan_step(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1)
    rows = truth["measurement1"]
    lm = np.isin(rows[:, 1], [BARCODES[s] for s in LANDMARKS])
    t_rel = rows[lm, 0] - (T0 + 1.0)
    keep = (t_rel >= 0) & (t_rel <= log.n_steps * log.dt)
    scan = log.dt * log.observe_every
    expected = (log.observe_every * np.floor(t_rel[keep] / scan + 0.5)).astype(int)
    np.testing.assert_array_equal(log.obs_step, expected)  # the file is time-sorted: order kept
    assert np.all(log.obs_step % log.observe_every == 0)
    assert log.header["mrclam"]["max_snap_s"] <= scan / 2 + 1e-6
    np.testing.assert_allclose(log.obs_range, rows[lm][keep, 2], atol=1e-6)  # as written: 6 decimals
    np.testing.assert_allclose(log.obs_bearing, rows[lm][keep, 3], atol=1e-6)
    inv = {c: s for s, c in BARCODES.items()}
    np.testing.assert_array_equal(log.obs_landmark, [inv[int(c)] for c in rows[lm][keep, 1]])
    # several measurements share a step
    assert len(np.unique(log.obs_step)) < len(log.obs_step)
    # sensor limits cover every measurement
    assert log.header["sensor"]["max_range"] >= log.obs_range.max()
    assert log.header["sensor"]["max_range"] == math.ceil(log.header["sensor"]["max_range"])
    assert log.header["sensor"]["fov"] / 2 >= np.abs(log.obs_bearing).max()
    assert log.header["sensor"]["fov"] <= 2 * math.pi


def test_motion_compensation_moves_measurements_to_the_scan_time(fixture_dir):
    """Noise-free data: without compensation the residual against the scan-step truth is the motion
    during the snapping interval (up to 0.05 s); compensated with the (exact) odometry it vanishes."""
    d, truth = fixture_dir

    def residuals(log):  # against the exact (fine-grid) truth at the scan time
        pose = truth_at(truth, 1.0 + log.obs_step * log.dt)
        res = log.obs_z - observe(pose, log.landmarks[log.obs_landmark_index])
        res[:, 1] = wrap_angle(res[:, 1])
        return res

    raw = residuals(load_mrclam(d, 1))
    comp = residuals(load_mrclam(d, 1, compensate=True))
    assert np.abs(raw[:, 1]).max() > 5e-3  # 0.5 rad/s x up to 0.05 s
    assert np.abs(comp).max() < 1e-5
    # the log's own residual helper uses the interpolated truth: the same to interpolation accuracy
    np.testing.assert_allclose(measurement_residuals(load_mrclam(d, 1)), raw, atol=4e-3)


def test_start_and_duration_window(fixture_dir):
    d, truth = fixture_dir
    full = load_mrclam(d, 1)
    part = load_mrclam(d, 1, start=12.3, duration=20.0)
    assert part.n_steps == 1000  # 20 s of 0.02 s steps, a whole number of 0.1 s scans
    err = part.true_poses[0] - truth_at(truth, 13.3)
    assert np.abs(err[:2]).max() < 5e-4 and abs(wrap_angle(err[2])) < 5e-3
    assert part.header["mrclam"]["start"] == 12.3 and part.header["mrclam"]["duration"] == pytest.approx(20.0)
    odd = load_mrclam(d, 1, duration=20.07)
    assert odd.n_steps == 1000  # cut down to whole scans
    # a window is a slice of the full log (same step grid when start is a multiple of dt)
    shifted = load_mrclam(d, 1, start=10.0, duration=10.0)
    np.testing.assert_allclose(shifted.controls, full.controls[500:1000], atol=1e-12)
    np.testing.assert_allclose(shifted.true_poses, full.true_poses[500:1001], atol=1e-9)
    assert load_mrclam(d, 1, duration=1e6).n_steps == full.n_steps


def test_other_step_settings(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1, dt=0.05, observe_every=2, duration=30.0)
    assert log.dt == 0.05 and log.observe_every == 2 and log.n_steps == 600
    assert np.all(log.obs_step % 2 == 0)
    # the default assumed noise is per 0.02 s step: white-noise equivalent for another step
    f = math.sqrt(0.02 / 0.05)
    assert log.assumed_noise.sigma_v == pytest.approx(DATASET6_NOISE.sigma_v * f)
    assert log.assumed_noise.sigma_g == pytest.approx(DATASET6_NOISE.sigma_g * f)
    assert log.assumed_noise.sigma_r == DATASET6_NOISE.sigma_r


def test_assumed_noise_defaults_and_overrides(fixture_dir):
    d, truth = fixture_dir
    log = load_mrclam(d, 1, duration=20.0)
    assert log.assumed_noise == DATASET6_NOISE
    log = load_mrclam(d, 1, duration=20.0, sigma_r=0.3, sigma_b=0.02)
    assert (log.assumed_noise.sigma_r, log.assumed_noise.sigma_b) == (0.3, 0.02)
    assert log.assumed_noise.sigma_v == DATASET6_NOISE.sigma_v
    given = {"sigma_v": 0.1, "sigma_g": 0.2, "sigma_r": 0.3, "sigma_b": 0.04}
    log = load_mrclam(d, 1, duration=20.0, assumed_noise=given, inflation=2.0)
    assert log.assumed_noise.as_dict() == pytest.approx({k: 2 * v for k, v in given.items()})
    assert log.header["regime"]["inflation"] == 2.0
    with pytest.raises(ConfigError, match="sigma_r"):
        load_mrclam(d, 1, sigma_r=-1.0)
    with pytest.raises(ConfigError, match="assumed_noise"):
        load_mrclam(d, 1, assumed_noise={"sigma_v": 1.0})


def test_noise_estimates_recover_known_noise(tmp_path):
    """Seeded white noise on the odometry records (0.01 s apart) and on the measurements: the robust
    estimates come out within 4 standard errors (MAD's SE is about 1.167 sigma / sqrt(n)). The
    measurements are motion-compensated to their scan times, so snapping adds nothing (see above)."""
    s_odo, s_r, s_b = 0.02, 0.05, 0.01
    d, truth = write_dataset(tmp_path, duration=301.0, odo_jitter=False, odo_noise=s_odo, meas_noise=(s_r, s_b),
                             meas_period=0.037, seed=5)
    log = load_mrclam(d, 1, compensate=True)
    st = noise_statistics(log)
    n_z, n_w = st["n_measurements"], st["n_windows"]
    assert n_z > 2000 and n_w >= 290
    se = lambda s, n: 1.167 * s / math.sqrt(n)  # noqa: E731
    # (+ interpolation error of the truth at kinks and the odometry noise in the compensation: < 1e-3)
    assert abs(st["sigma_r"] - s_r) < 4 * se(s_r, n_z) + 1e-3
    assert abs(st["sigma_b"] - s_b) < 4 * se(s_b, n_z) + 1e-3 * s_b / s_r
    # per 0.02 s step (two records averaged): s_odo / sqrt(2), white-noise equivalent via 1 s windows
    s_step = s_odo / math.sqrt(2)
    assert abs(st["sigma_v"] - s_step) < 4 * se(s_step, n_w)
    assert abs(st["sigma_g"] - s_step) < 4 * se(s_step, n_w)
    # the log's true_noise is this estimate; the residual helpers agree
    assert log.true_noise.sigma_r == pytest.approx(st["sigma_r"])
    res, n = control_residuals(log)
    assert n == 50 and res.shape == (log.n_steps // 50, 2)
    assert robust_sigma(res[:, 0]) * math.sqrt(n) == pytest.approx(st["sigma_v"])
    # gross errors are kept and counted: Gaussian noise has none beyond 5 sigma; plant three
    out0 = log.header["mrclam"]["outliers_5sigma"]
    assert out0["range"] <= 1 and out0["bearing"] <= 1
    p = d / "Robot1_Measurement.dat"
    lines = p.read_text().splitlines()
    for n in (100, 200, 300):
        i = _data_line(lines, n)
        parts = lines[i].split()
        if int(parts[1]) in (BARCODES[2], 99):
            i = _data_line(lines, n + 1)
            parts = lines[i].split()
        parts[2] = f"{float(parts[2]) + 3.0:.6f}"
        parts[3] = f"{wrap_angle(float(parts[3]) + 2.0):.6f}"
        lines[i] = " \t ".join(parts)
    p.write_text("\n".join(lines) + "\n")
    bad = load_mrclam(d, 1, compensate=True)
    assert len(bad.obs_step) == len(log.obs_step)
    out1 = bad.header["mrclam"]["outliers_5sigma"]
    assert out1["range"] == out0["range"] + 3 and out1["bearing"] == out0["bearing"] + 3
    # negative control: noise-free data give estimates far below these
    clean = noise_statistics(load_mrclam(write_dataset(tmp_path / "clean", duration=61.0)[0], 1, compensate=True))
    for key in ("sigma_v", "sigma_g", "sigma_r", "sigma_b"):
        assert clean[key] < 0.1 * st[key], key


def test_estimate_noise_pools_the_robots(tmp_path):
    d, _ = write_dataset(tmp_path, duration=40.0, robots=(1, 2), odo_noise=0.01, meas_noise=(0.05, 0.01), seed=9)
    noise, stats = estimate_noise(d, robots=(1, 2))
    pooled = noise_statistics([load_mrclam(d, 1), load_mrclam(d, 2)])
    assert stats == pooled
    assert noise.sigma_r == pooled["sigma_r"] and noise.sigma_v == pooled["sigma_v"]
    assert stats["n_measurements"] == sum(len(load_mrclam(d, r).obs_step) for r in (1, 2))


# ------------------------------------------------------------------------------ refused input


def _corrupt(d, name, fn):
    p = d / name
    lines = p.read_text().splitlines()
    p.write_text("\n".join(fn(lines)) + "\n")
    return p


def _data_line(lines, n):
    """Index (0-based) of the n-th data line (0-based) of a file's lines."""
    idx = [i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")]
    return idx[n]


@pytest.fixture()
def small_dir(tmp_path):
    return write_dataset(tmp_path, duration=12.0)[0]


FILES = ["Barcodes.dat", "Landmark_Groundtruth.dat", "Robot1_Odometry.dat", "Robot1_Measurement.dat",
         "Robot1_Groundtruth.dat"]


@pytest.mark.parametrize("name", FILES)
def test_missing_file_is_named(small_dir, name):
    (small_dir / name).unlink()
    with pytest.raises(DataFormatError, match="missing file") as e:
        load_mrclam(small_dir, 1)
    assert e.value.path.endswith(name)


def _set_line(n, text):
    def fn(lines):
        lines[_data_line(lines, n)] = text
        return lines
    return fn


BAD_ROWS = [
    ("Robot1_Odometry.dat", 5, "{t} \t 0.1", "expected 3 columns"),
    ("Robot1_Odometry.dat", 5, "{t} \t 0.1 \t 0.2 \t 0.3", "expected 3 columns"),
    ("Robot1_Odometry.dat", 7, "{t} \t fast \t 0.2", "not a number: 'fast'"),
    ("Robot1_Odometry.dat", 7, "{t} \t nan \t 0.2", "not a finite number"),
    ("Robot1_Groundtruth.dat", 9, "{t} \t 1.0 \t 2.0", "expected 4 columns"),
    ("Robot1_Groundtruth.dat", 9, "{t} \t 1.0 \t 2.0 \t inf", "not a finite number"),
    ("Robot1_Measurement.dat", 3, "{t} \t 63 \t 2.0", "expected 4 columns"),
    ("Robot1_Measurement.dat", 3, "{t} \t 63.5 \t 2.0 \t 0.1", "barcode must be an integer"),
    ("Robot1_Measurement.dat", 3, "{t} \t 63 \t -2.0 \t 0.1", "negative range"),
    ("Robot1_Measurement.dat", 3, "{t} \t 63 \t 2,0 \t 0.1", "not a number"),
    ("Barcodes.dat", 2, "3 \t 41 \t 7", "expected 2 columns"),
    ("Barcodes.dat", 2, "3 \t 5", "duplicate barcode 5"),
    ("Barcodes.dat", 2, "1 \t 44", "duplicate subject 1"),
    ("Barcodes.dat", 2, "x \t 41", "not a number"),
    ("Landmark_Groundtruth.dat", 3, "6 \t 1.0 \t 2.0 \t 0.1 \t 0.1", "duplicate subject 6"),
    ("Landmark_Groundtruth.dat", 3, "9 \t 1.0 \t 2.0", "expected 5 columns"),
    ("Landmark_Groundtruth.dat", 3, "9.5 \t 1.0 \t 2.0 \t 0.1 \t 0.1", "subject must be an integer"),
]


@pytest.mark.parametrize(("name", "n", "text", "match"), BAD_ROWS)
def test_bad_row_is_refused_naming_file_and_line(small_dir, name, n, text, match):
    p = small_dir / name
    lines = p.read_text().splitlines()
    i = _data_line(lines, n)
    t = lines[i].split()[0]
    lines[i] = text.format(t=t)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=match) as e:
        load_mrclam(small_dir, 1)
    assert e.value.path.endswith(name)
    assert e.value.record == f"line {i + 1}"
    assert f"{name}, record line {i + 1}: " in str(e.value)


@pytest.mark.parametrize("name", ["Robot1_Odometry.dat", "Robot1_Measurement.dat", "Robot1_Groundtruth.dat"])
def test_time_going_backwards_is_refused_naming_the_line(small_dir, name):
    p = small_dir / name
    lines = p.read_text().splitlines()
    i = _data_line(lines, 20)
    parts = lines[i].split()
    parts[0] = f"{float(parts[0]) - 5.0:.3f}"
    lines[i] = " \t ".join(parts)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match="time goes backwards") as e:
        load_mrclam(small_dir, 1)
    assert e.value.path.endswith(name) and e.value.record == f"line {i + 1}"


def test_equal_times_are_allowed_and_comments_anywhere(small_dir):
    p = small_dir / "Robot1_Odometry.dat"
    lines = p.read_text().splitlines()
    i = _data_line(lines, 30)
    lines.insert(i + 1, lines[i])  # a repeated timestamp (the real files have them)
    lines.insert(i + 1, "# a comment in the middle")
    lines.insert(i + 1, "   ")
    p.write_text("\n".join(lines) + "\n")
    assert load_mrclam(small_dir, 1).n_steps > 0


def test_empty_or_header_only_file_is_refused(small_dir):
    _corrupt(small_dir, "Robot1_Groundtruth.dat", lambda ls: [s for s in ls if s.startswith("#")])
    with pytest.raises(DataFormatError, match="no data rows") as e:
        load_mrclam(small_dir, 1)
    assert e.value.path.endswith("Robot1_Groundtruth.dat")


def test_non_overlapping_odometry_and_truth_are_refused(small_dir):
    def shift(lines):
        out = []
        for s in lines:
            if s.startswith("#"):
                out.append(s)
            else:
                parts = s.split()
                out.append(" ".join([f"{float(parts[0]) + 1000:.3f}", *parts[1:]]))
        return out
    _corrupt(small_dir, "Robot1_Odometry.dat", shift)
    with pytest.raises(DataFormatError, match="do not overlap"):
        load_mrclam(small_dir, 1)


def test_not_a_directory(tmp_path):
    with pytest.raises(DataFormatError, match="not a directory"):
        load_mrclam(tmp_path / "nowhere", 1)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"robot": 0}, "robot"), ({"robot": 6}, "robot"), ({"robot": "1"}, "robot"), ({"robot": True}, "robot"),
    ({"start": -1.0}, "start"), ({"start": 500.0}, "start"), ({"start": float("nan")}, "start"),
    ({"duration": 0.0}, "duration"), ({"duration": -3.0}, "duration"), ({"duration": 0.05}, "duration"),
    ({"dt": 0.0}, "dt"), ({"observe_every": 0}, "observe_every"), ({"observe_every": 2.5}, "observe_every"),
    ({"inflation": 0.0}, "inflation"),
])
def test_bad_arguments_are_config_errors(small_dir, kwargs, field):
    args = {"robot": 1, **kwargs}
    robot = args.pop("robot")
    with pytest.raises(ConfigError) as e:
        load_mrclam(small_dir, robot, **args)
    assert e.value.field == field


def test_a_robot_file_set_is_per_robot(small_dir):
    with pytest.raises(DataFormatError, match="Robot2_Odometry.dat.*missing file"):
        load_mrclam(small_dir, 2)


def test_read_table_names_the_line(tmp_path):
    p = tmp_path / "t.dat"
    p.write_text("# head\n1 2\n\n3 4\n5\n")
    with pytest.raises(DataFormatError) as e:
        read_table(p, 2, "a, b")
    assert e.value.record == "line 5"
    p.write_text("# head\n1 2\n\n3 4\n")
    t = read_table(p, 2)
    np.testing.assert_array_equal(t.lines, [2, 4])
    np.testing.assert_array_equal(t.rows, [[1, 2], [3, 4]])


# --------------------------------------------------------------------------------------- CLI


def test_cli_writes_the_log(small_dir, tmp_path, capsys):
    out = tmp_path / "r1.npz"
    status = cli_main(["mrclam", str(small_dir), "--robot", "1", "-o", str(out), "--start", "1", "--duration", "5",
                       "--sigma-r", "0.2", "--sigma-omega", "0.3", "--inflation", "1.5"])
    assert status == 0
    log = load_log(out)
    assert log.n_steps == 250 and log.header["course"] == "MRCLAM_Fixture/Robot1"
    assert log.assumed_noise.sigma_r == pytest.approx(0.3) and log.assumed_noise.sigma_g == pytest.approx(0.45)
    assert "MRCLAM_Fixture/Robot1" in capsys.readouterr().out
    assert log.sha256 == load_mrclam(small_dir, 1, start=1, duration=5, sigma_r=0.2, sigma_g=0.3,
                                     inflation=1.5).sha256


@pytest.mark.parametrize("argv", [
    ["--robot", "9"], ["--robot", "1", "--duration", "-1"], ["--robot", "1", "--observe-every", "0"],
])
def test_cli_bad_input_is_one_line_and_status_2(small_dir, tmp_path, capsys, argv):
    status = cli_main(["mrclam", str(small_dir), *argv, "-o", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "error" in err
    assert not (tmp_path / "x.npz").exists()


def test_cli_missing_file_names_it(small_dir, tmp_path, capsys):
    (small_dir / "Robot1_Measurement.dat").unlink()
    status = cli_main(["mrclam", str(small_dir), "--robot", "1", "-o", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert status == 2 and "Robot1_Measurement.dat" in err and "missing file" in err


def test_errors_are_bench_errors():
    assert issubclass(DataFormatError, BenchError) and issubclass(ConfigError, BenchError)


# ------------------------------------------------------------------- datasets 1-9: data-driven


def test_robots_and_noise_default_come_from_the_directory(tmp_path):
    """Another dataset number and other robots: read from the files, the noise default recorded."""
    from datasets.mrclam import DATASET6_NOISE, dataset_number, default_noise, robot_subjects, robots_in

    d, _ = write_dataset(tmp_path, duration=10.0, robots=(2, 3), name="MRCLAM_Dataset3")
    assert robots_in(d) == (2, 3) and dataset_number(d) == 3
    noise, how = default_noise(d)
    assert noise == DATASET6_NOISE and "Dataset 6" in how and "Dataset 3" in how
    log = load_mrclam(d, 3)
    assert log.header["mrclam"]["robots"] == [2, 3]
    assert "none estimated for Dataset 3" in log.header["mrclam"]["noise_default"]
    assert log.header["course"] == "MRCLAM_Dataset3/Robot3"
    assert list(robot_subjects(read_barcodes(d), read_landmarks(d)[0])) == [1, 2, 3, 4, 5]
    d6, _ = write_dataset(tmp_path / "six", duration=10.0, name="MRCLAM_Dataset6")
    assert load_mrclam(d6, 1).header["mrclam"]["noise_default"] == "estimated on MRCLAM Dataset 6"
