"""Courses: the built-in default course, Bailey's map files (JSON and .mat), and bad course files."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io

from datasets import Course, CourseFormatError, default_course, get_regime, load_course, simulate
from datasets.simulator import drive
from datasets.world import Vehicle


def _passes(path_xy, point, radius):
    """Number of separate passes of a path within ``radius`` of ``point`` (runs of consecutive poses)."""
    near = np.hypot(*(path_xy - point).T) < radius
    return int(near[0]) + int(np.count_nonzero(np.diff(near.astype(np.int8)) == 1))


# ---------------------------------------------------------------------------------- Bailey webmap


@pytest.fixture(scope="module")
def webmap(webmap_path):
    return load_course(webmap_path)


def test_webmap_loads(webmap, webmap_path):
    assert webmap.landmarks.shape == (35, 2)
    assert webmap.waypoints.shape == (17, 2)
    np.testing.assert_array_equal(webmap.landmark_ids, np.arange(35))
    assert np.all(np.isfinite(webmap.landmarks)) and np.all(np.isfinite(webmap.waypoints))
    raw = json.loads(webmap_path.read_text())
    np.testing.assert_array_equal(webmap.landmarks, np.asarray(raw["landmarks"]))
    assert webmap.name == "bailey_webmap"


def test_webmap_two_loops_visit_every_waypoint_twice_and_end_at_the_start(webmap):
    vehicle = Vehicle()
    _, poses = drive(webmap, 2, vehicle)
    xy = poses[:, :2]
    counts = [_passes(xy, w, vehicle.at_waypoint) for w in webmap.waypoints]
    assert counts == [2] * len(webmap.waypoints), f"passes within 1 m per waypoint: {counts}"
    end = np.hypot(*(xy[-1] - np.asarray(webmap.start[:2])))
    assert end < 3.0, f"ended {end:.2f} m from the start"
    # one loop ends at the start too, and visits each waypoint once
    _, poses1 = drive(webmap, 1, vehicle)
    assert [_passes(poses1[:, :2], w, 1.0) for w in webmap.waypoints] == [1] * 17
    assert np.hypot(*poses1[-1, :2]) < 3.0
    assert len(poses1) - 1 == 9504  # documented one-loop length


def test_passes_counter_negative_control(webmap):
    """A point off the route is never passed; the start is passed at the start and at each loop's end."""
    _, poses = drive(webmap, 2, Vehicle())
    assert _passes(poses[:, :2], np.array([500.0, 500.0]), 1.0) == 0
    assert _passes(poses[:, :2], np.zeros(2), 1.0) == 3


def test_webmap_log_sees_the_landmarks(webmap):
    log = simulate(webmap, get_regime("nominal"), loops=1, rng=np.random.default_rng(1), seed=1)
    assert log.n_steps == 9504
    assert log.header["course"] == "bailey_webmap"
    assert len(np.unique(log.obs_landmark)) >= 30


@pytest.mark.parametrize("name,n_lm,n_wp", [("webmap", 35, 17), ("densemap", 135, 17), ("linemap", 27, 4),
                                           ("smallmap", 15, 15)])
def test_every_bailey_course_loads_and_one_loop_closes(webmap_path, name, n_lm, n_wp):
    c = load_course(webmap_path.parent / f"bailey_{name}.json")
    assert c.landmarks.shape == (n_lm, 2) and c.waypoints.shape == (n_wp, 2)
    _, poses = drive(c, 1, Vehicle())
    counts = [_passes(poses[:, :2], w, 1.0) for w in c.waypoints]
    # linemap and smallmap start with a waypoint at the start (and smallmap's figure 8 crosses it)
    assert min(counts) >= 1, counts
    assert np.hypot(*poses[-1, :2]) < 1.0 + 1e-9  # stopped on reaching the start (within 1 m)


# --------------------------------------------------------------------------------- default course


def test_default_course_is_deterministic_and_of_the_documented_size():
    a, b = default_course(), default_course()
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert a.landmarks.shape == (35, 2)
    span = np.ptp(np.vstack([a.waypoints, [[0.0, 0.0]]]), axis=0)
    assert 200 < span[0] < 300 and 160 < span[1] < 240, span
    assert load_course("default").name == "default"


# ------------------------------------------------------------------------------------ .mat loader


@pytest.mark.parametrize("orientation", ["2xN", "Nx2"])
def test_mat_loader_reads_bailey_style_files(tmp_path, webmap, orientation):
    lm, wp = webmap.landmarks, webmap.waypoints
    if orientation == "2xN":  # Bailey's layout
        lm, wp = lm.T, wp.T
    path = tmp_path / "example_webmap.mat"
    scipy.io.savemat(path, {"lm": lm, "wp": wp})
    c = load_course(path)
    np.testing.assert_allclose(c.landmarks, webmap.landmarks, rtol=0, atol=0)
    np.testing.assert_allclose(c.waypoints, webmap.waypoints, rtol=0, atol=0)
    assert c.name == "example_webmap"
    np.testing.assert_array_equal(c.landmark_ids, np.arange(35))


def test_mat_loader_refuses_missing_variable_and_garbage(tmp_path):
    p = tmp_path / "nowp.mat"
    scipy.io.savemat(p, {"lm": np.zeros((2, 3))})
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert e.value.field == "wp" and str(p) in str(e.value)
    p = tmp_path / "garbage.mat"
    p.write_bytes(b"MATLAB? no." * 10)
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert str(p) in str(e.value)
    p = tmp_path / "three.mat"
    scipy.io.savemat(p, {"lm": np.zeros((3, 3)), "wp": np.zeros((2, 4))})
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert e.value.field == "landmarks"


# ------------------------------------------------------------------------------ bad course files

GOOD = {"name": "t", "landmarks": [[1.0, 2.0], [3.0, 4.0]], "waypoints": [[10.0, 0.0], [10.0, 10.0]]}


def _write(tmp_path, text, name="c.json"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_json_course_roundtrip(tmp_path):
    c = load_course(_write(tmp_path, json.dumps({**GOOD, "landmark_ids": [7, 9]})))
    assert c.name == "t"
    np.testing.assert_array_equal(c.landmark_ids, [7, 9])
    np.testing.assert_array_equal(c.landmarks, GOOD["landmarks"])
    np.testing.assert_array_equal(c.route()[-1], [0.0, 0.0])  # a loop ends back at the start


@pytest.mark.parametrize(
    "change,field,record",
    [
        ({"landmarks": None}, "landmarks", None),  # missing key (None = delete)
        ({"waypoints": None}, "waypoints", None),
        ({"landmarks": [[1.0, float("nan")], [3.0, 4.0]]}, "landmarks", 0),
        ({"waypoints": [[10.0, 0.0], [float("inf"), 10.0]]}, "waypoints", 1),
        ({"landmarks": [[1.0, None]]}, "landmarks", 0),  # null coordinate -> non-finite
        ({"landmarks": [[1.0, 2.0, 3.0]]}, "landmarks", None),  # not pairs
        ({"waypoints": []}, "waypoints", None),
        ({"landmark_ids": [1, 1]}, "landmark_ids", None),
        ({"landmark_ids": [1, 2, 3]}, "landmark_ids", None),
    ],
)
def test_bad_json_course_names_the_field(tmp_path, change, field, record):
    d = dict(GOOD)
    for k, v in change.items():
        if v is None and k in ("landmarks", "waypoints"):
            del d[k]
        else:
            d[k] = v
    p = _write(tmp_path, json.dumps(d))
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert e.value.field == field, str(e.value)
    assert e.value.record == record, str(e.value)
    assert str(p) in str(e.value) and repr(field) in str(e.value)


@pytest.mark.parametrize("text", ['{"landmarks": [[1, 2]], ', "not json at all", "[1, 2, 3]", ""])
def test_unparsable_json_course(tmp_path, text):
    p = _write(tmp_path, text)
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert str(p) in str(e.value)


def test_unknown_course_name_and_file_type(tmp_path):
    with pytest.raises(CourseFormatError, match="not a built-in name"):
        load_course("no_such_course")
    p = _write(tmp_path, "x", name="c.txt")
    with pytest.raises(CourseFormatError, match="unknown course file type"):
        load_course(p)


def test_course_object_checks_its_arrays():
    with pytest.raises(CourseFormatError) as e:
        Course(name="x", landmarks=np.zeros((2, 2)), waypoints=np.array([[1.0, np.nan]]))
    assert e.value.field == "waypoints" and e.value.record == 0


def test_non_text_json_and_non_numeric_mat_are_course_errors(tmp_path):
    """Regression: these used to escape as UnicodeDecodeError / ValueError (a traceback in the CLI)."""
    p = tmp_path / "binary.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CourseFormatError, match="UTF-8"):
        load_course(p)
    p = tmp_path / "strings.mat"
    scipy.io.savemat(p, {"lm": "hello", "wp": np.zeros((2, 3))})
    with pytest.raises(CourseFormatError) as e:
        load_course(p)
    assert e.value.field == "landmarks"


def test_lawnmower_course_keeps_density_fixed_while_the_map_grows():
    from datasets import ConfigError, get_regime, is_builtin_course, load_course, simulate

    small, large = load_course("lawnmower:2:300"), load_course("lawnmower:8:1200")
    assert small.name == "lawnmower:2:300" and is_builtin_course("lawnmower:8:1200")
    assert not is_builtin_course("lawnmower.json")
    np.testing.assert_array_equal(load_course("lawnmower:2:300").landmarks, small.landmarks)  # deterministic
    assert len(large.landmarks) > 5 * len(small.landmarks)

    def per_scan(log):
        return np.bincount(log.obs_step // log.observe_every, minlength=log.n_steps // log.observe_every + 1)

    log = simulate(small, get_regime("nominal"), loops=1, rng=np.random.default_rng(0), seed=0)
    assert 4.0 < per_scan(log).mean() < 6.5  # about 5 landmarks in view at every scan
    assert np.hypot(*log.true_poses[-1, :2]) < 2.0  # the loop ends at the start
    short = simulate(large, get_regime("nominal"), rng=np.random.default_rng(0), max_steps=3000, truncate=True)
    assert short.n_steps == 3000 and short.header["truncated_steps"] == 3000
    assert 4.0 < per_scan(short).mean() < 6.5  # the same in the large field
    for bad in ("lawnmower:0:100", "lawnmower:2", "lawnmower:2.5:100", "lawnmower:2:-1", "lawnmower:2:nan"):
        with pytest.raises(ConfigError):
            load_course(bad)


def test_text_map_form_of_bailey_maps(tmp_path):
    """The text form of Bailey's maps (public copies under the .mat name) loads; a bad row names its line."""
    from datasets.courses import load_course
    from datasets.errors import CourseFormatError

    p = tmp_path / "m.mat"
    p.write_text("#type columns rows\nlm 2 2\n1 2\n3 4\n\nwp 2 2\n0 10\n10 10\n")
    c = load_course(p)
    assert c.landmarks.tolist() == [[1.0, 2.0], [3.0, 4.0]] and c.waypoints.shape == (2, 2)
    p.write_text("#type columns rows\nlm 2 2\n1 2\n3 x\n\nwp 2 1\n0 10\n")
    with pytest.raises(CourseFormatError, match="line 4"):
        load_course(p)
    p.write_text("#type columns rows\nlm 2 1\n1 2\n")
    with pytest.raises(CourseFormatError, match="wp"):
        load_course(p)
