"""Positive controls of the bounded readers: the valid files the hostile cases start from are read and
scored (so each case is refused for its own damage), a long sorted TUM file is scored, and the
timestamp association matches nearest-time semantics on unsorted stamps."""

from __future__ import annotations

import json

import hostile_cases as hc
import numpy as np


def _metrics(argv):
    status, err, tb = hc.run_inprocess([str(a) for a in argv])
    assert not tb and status == 0, err[-2000:]


def test_the_valid_trajectory_files_are_scored(fixtures, tmp_path, capsys):
    tx = hc.TRAJECTORY_TEXT
    t, poses = tx["truth"](fixtures)
    (tmp_path / "x.tum").write_text(tx["tum"](t, poses))
    from validation.cli import main

    assert main(["metrics", str(fixtures.log), "--tum", str(tmp_path / "x.tum"), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["ate_raw"] < 1e-9 and m["association"]["matched"] == len(t)
    (tmp_path / "p.txt").write_text(tx["kitti"](poses))
    (tmp_path / "t.txt").write_text("".join(f"{float(v)!r}\n" for v in t))
    assert main(["metrics", str(fixtures.log), "--kitti", str(tmp_path / "p.txt"), "--times",
                 str(tmp_path / "t.txt"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ate_raw"] < 1e-9


def test_a_long_sorted_tum_file_is_scored(fixtures, tmp_path):
    """The 200 000 lines of case 13, sorted: read and associated (O(n log n)) under the case runner's limits."""
    tx = hc.TRAJECTORY_TEXT
    _, poses = tx["truth"](fixtures)
    n = 200_000
    (tmp_path / "x.tum").write_text(tx["tum"](np.arange(n) * 1e-4, np.resize(poses, (n, 3))))
    status, err, tb = hc.run_limited(["metrics", str(fixtures.log), "--tum", str(tmp_path / "x.tum")])
    assert status == 0 and not tb, err[-2000:]


def test_association_of_unsorted_stamps_is_nearest_time():
    from validation.metrics import associate_stamps

    rng = np.random.default_rng(3)
    ref = np.arange(0.0, 50.0, 0.1)
    est = rng.permutation(ref[::3] + rng.uniform(-0.004, 0.004, len(ref[::3])))
    i_ref, i_est = associate_stamps(ref, est, 0.01)
    assert len(i_ref) == len(est)
    for a, b in zip(i_ref, i_est, strict=True):  # the brute-force nearest stamp
        assert a == int(np.argmin(np.abs(ref - est[b])))
    s_ref, s_est = associate_stamps(ref, np.sort(est), 0.01)
    assert sorted(zip(ref[i_ref], est[i_est], strict=True)) == sorted(zip(ref[s_ref], np.sort(est)[s_est], strict=True))


def test_the_unedited_victoria_file_is_within_the_bounds():
    from datasets.victoria import read_victoria

    assert len(read_victoria().odometry) > 6000


def test_the_course_check_uses_the_vehicles_switching_distance():
    from datasets import courses
    from datasets.world import Vehicle

    assert courses._SWITCH_DISTANCE == Vehicle().at_waypoint


def test_mrclam_messages_name_plain_numbers(fixtures, tmp_path):
    """A MRCLAM file whose time goes backwards: the message shows 1248444000.5, not np.float64(...)."""
    import shutil

    d = tmp_path / "MRCLAM_Tiny"
    shutil.copytree(fixtures.mrclam, d)
    p = d / "Robot1_Odometry.dat"
    lines = p.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    p.write_text("\n".join(lines) + "\n")
    status, err, tb = hc.run_inprocess(["mrclam", str(d), "--robot", "1", "-o", str(tmp_path / "o.npz")])
    assert status == 2 and not tb and "backwards" in err and "np.float64" not in err, err


def test_sweep_directory_json_is_read_bounded(tmp_path):
    """The report's readers of a sweep directory's JSON files (config, manifest, until_decided, gate)
    go through one bounded reader: a FIFO is refused without blocking, a file above the limit is refused
    before it is read, a missing one is {}; the lenient readers (until_decided, gate) then fall back."""
    import os

    import pytest

    from datasets.errors import ConfigError
    from validation.judge.claim_map import until_decided_levels
    from validation.rundir.results import read_json

    assert read_json(tmp_path / "absent.json") == {}
    (tmp_path / "ok.json").write_text('{"look_level": 0.99, "level": 0.95, "planned_looks": 2, "seeds_run": 4}')
    assert read_json(tmp_path / "ok.json")["look_level"] == 0.99
    os.mkfifo(tmp_path / "until_decided.json")
    with pytest.raises(ConfigError, match="not a regular"):
        read_json(tmp_path / "until_decided.json")
    assert until_decided_levels(tmp_path) is None  # refused, not blocked on
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate((64 << 20) + 1)
    with pytest.raises(ConfigError, match="above the limit"):
        read_json(big)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        read_json(tmp_path / "bad.json")
