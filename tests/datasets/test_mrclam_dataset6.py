"""The MRCLAM loader on the real Dataset 6 (read from ../shared/data; skipped when absent)."""

from __future__ import annotations

import numpy as np
import pytest

from datasets import wrap_angle
from datasets.mrclam import (
    DATASET6_NOISE,
    load_mrclam,
    measurement_residuals,
    noise_statistics,
    read_robot,
    robust_sigma,
)

pytestmark = pytest.mark.needs_data


@pytest.fixture(scope="module")
def data6(tools):
    if not tools.MRCLAM6.is_dir():
        pytest.skip(f"MRCLAM Dataset 6 not found at {tools.MRCLAM6}")
    return tools.MRCLAM6


@pytest.fixture(scope="module")
def logs6(data6):
    return {r: load_mrclam(data6, r) for r in range(1, 6)}


def test_default_noise_is_the_documented_estimate(logs6):
    """DATASET6_NOISE is what estimate_noise computes over the five robots (to its 4 digits)."""
    stats = noise_statistics(list(logs6.values()))
    for key in ("sigma_v", "sigma_g", "sigma_r", "sigma_b"):
        assert getattr(DATASET6_NOISE, key) == pytest.approx(stats[key], rel=1e-3), key
    assert logs6[1].assumed_noise == DATASET6_NOISE
    assert stats["n_measurements"] > 15000 and stats["n_windows"] > 4000


@pytest.mark.parametrize("robot", [1, 2, 3, 4, 5])
def test_every_robot_loads_whole(logs6, data6, robot):
    log = logs6[robot]
    m = log.header["mrclam"]
    assert log.header["course"] == f"MRCLAM_Dataset6/Robot{robot}"
    tables = read_robot(data6, robot)
    t_odo, t_gt = tables["odometry"].column(0), tables["groundtruth"].column(0)
    # the whole overlap of odometry and ground truth, to within one scan
    span = min(t_odo[-1], t_gt[-1]) - max(t_odo[0], t_gt[0])
    assert span - 0.1 - 1e-6 <= log.n_steps * log.dt <= span + 1e-6
    assert m["measurements"] == len(tables["measurement"].rows)
    assert m["measurements"] == m["kept"] + m["dropped_robot"] + m["dropped_unknown_barcode"] + m["outside_window"]
    assert m["kept"] > 1000 and m["dropped_robot"] > 100
    assert len(np.unique(log.obs_landmark)) >= 12
    assert 7.0 <= log.header["sensor"]["max_range"] <= 10.0
    assert 1.0 < log.header["sensor"]["fov"] < 1.3


@pytest.mark.parametrize("robot", [1, 2, 3, 4, 5])
def test_measurements_agree_with_vicon(logs6, robot):
    """Frames and times line up: residuals against Vicon + landmark truth are centred and small,
    with few gross outliers."""
    res = measurement_residuals(logs6[robot])
    assert abs(np.median(res[:, 0])) < 0.08 and abs(np.median(res[:, 1])) < 0.02
    assert robust_sigma(res[:, 0]) < 0.25 and robust_sigma(res[:, 1]) < 0.02
    assert np.mean(np.abs(res[:, 1]) > 0.1) < 0.02


@pytest.mark.parametrize("robot", [1, 2, 3, 4, 5])
def test_odometry_and_truth_line_up(logs6, robot):
    """Over 10 s stretches, dead reckoning from the true pose drifts centimetres, not metres; and the
    ground-truth controls re-integrate to the true headings exactly."""
    log = logs6[robot]
    model = log.motion_model
    n = 500
    drift = []
    for k0 in range(0, log.n_steps - n, 4000):
        p = log.true_poses[k0]
        for u in log.controls[k0:k0 + n]:
            p = model.step(p, u)
        drift.append(np.hypot(*(p[:2] - log.true_poses[k0 + n, :2])))
    assert np.median(drift) < 0.15
    phi = log.true_poses[0, 2] + np.cumsum(log.true_controls[:, 1] * log.dt)
    assert np.abs(wrap_angle(phi - log.true_poses[1:, 2])).max() < 1e-6


def test_truth_fit_noise_and_detection_probability(data6, logs6):
    """noise="truth-fit" fits the directory against its truth (for Dataset 6: the table, to its four
    digits); every log records its sensor's detection probability and where its noise came from."""
    from datasets.mrclam import load_mrclam

    fit = load_mrclam(data6, 2, duration=20.0, noise="truth-fit")
    for key in ("sigma_v", "sigma_g", "sigma_r", "sigma_b"):
        assert getattr(fit.assumed_noise, key) == pytest.approx(getattr(DATASET6_NOISE, key), rel=1e-3)
    assert fit.header["noise_calibration"]["kind"] == "truth-fit"
    assert logs6[1].header["noise_calibration"]["kind"] == "table"
    for r, log in logs6.items():
        # the camera sees a small share of the landmarks in its field of view at a 0.1 s scan
        assert 0.02 < log.detection_probability < 0.3, r
