"""The log file contract: every malformed kind is refused with LogFormatError naming file, field, record.

Corrupt files are written by saving raw dicts of arrays with ``np.savez`` (bypassing ``save_log``,
which validates). Hypothesis generates some corruptions (where to put a NaN, where to cut a file).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import refusals
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from datasets import LogFormatError, load_log, save_log, validate_log
from datasets.logfile import FLOAT_ARRAYS, REQUIRED_ARRAYS, V1_ARRAYS, canonical_json

BASE_FLOATS = [n for n in FLOAT_ARRAYS if n != "control_cov"]  # the float arrays of a bicycle log

HYPO = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def base(log_small):
    """The raw arrays of a valid log (a fresh copy per use via ``raw()``)."""
    return log_small.arrays()


def raw(base, header_changes=None, **changes):
    """A copy of the valid arrays with some replaced (value None deletes the array)."""
    a = {k: np.array(v, copy=True) for k, v in base.items()}
    if header_changes is not None:
        h = json.loads(str(a["header"][()]))
        for key, val in header_changes.items():
            node, *path = key.split(".")
            target = h
            for p in [node, *path][:-1]:
                target = target[p]
            if val is _DELETE:
                del target[key.split(".")[-1]]
            else:
                target[key.split(".")[-1]] = val
        a["header"] = np.array(json.dumps(h))
    for k, v in changes.items():
        if v is None:
            del a[k]
        else:
            a[k] = v
    return a


_DELETE = object()


def write(path, arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def refused(path, field, record=None):
    """load_log(path) raises LogFormatError with this field (and record); return the error."""
    return refusals.refused(load_log, LogFormatError, path, field, record)


def test_valid_log_roundtrips(tmp_path, log_small):
    p = save_log(log_small, tmp_path / "ok.npz")
    back = load_log(p)
    assert back.sha256 == log_small.sha256
    assert back.header == log_small.header
    with np.load(p) as z:
        assert sorted(z.files) == sorted(V1_ARRAYS)  # a simulated bicycle log: every v1 array
    # a file written by raw np.savez of the same arrays is accepted just the same
    assert load_log(write(tmp_path / "raw.npz", raw(log_small.arrays()))).sha256 == log_small.sha256


def test_log_views(log_small):
    log = log_small
    assert log.epochs[-1] == log.n_steps and np.all(np.isin(log.scan_steps, log.epochs))
    np.testing.assert_array_equal(log.landmark_ids[log.obs_landmark_index], log.obs_landmark)
    for k, sl in log.obs_slices().items():
        assert np.all(log.obs_step[sl] == k)
    assert sum(sl.stop - sl.start for sl in log.obs_slices().values()) == len(log.obs_step)
    np.testing.assert_array_equal(log.start_pose, log.true_poses[0])
    h = log.head(100)
    assert h.n_steps == 100 and h.true_poses.shape == (101, 3) and h.obs_step.max() <= 100
    validate_log(h)


# ------------------------------------------------------------------------------ arrays present


@pytest.mark.parametrize("name", V1_ARRAYS)
def test_missing_array_version1(tmp_path, base, name):
    """A version 1 log holds every one of its arrays."""
    refused(write(tmp_path / "m.npz", raw(base, header_changes={"version": 1}, **{name: None})), name)


@pytest.mark.parametrize("name", REQUIRED_ARRAYS)
def test_missing_array(tmp_path, base, name):
    refused(write(tmp_path / "m.npz", raw(base, **{name: None})), name)


def test_extra_array(tmp_path, base):
    refused(write(tmp_path / "x.npz", raw(base, notes=np.arange(3))), "notes")


# ------------------------------------------------------------------------------- shape and dtype


@pytest.mark.parametrize(
    "name,make",
    [
        ("controls", lambda a: a["controls"][:, :1]),
        ("controls", lambda a: a["controls"].ravel()),
        ("true_controls", lambda a: a["true_controls"][:-1]),
        ("true_poses", lambda a: a["true_poses"][:-1]),
        ("true_poses", lambda a: a["true_poses"][:, :2]),
        ("landmarks", lambda a: a["landmarks"][:-1]),
        ("obs_landmark", lambda a: a["obs_landmark"][:-1]),
        ("obs_range", lambda a: a["obs_range"][1:]),
        ("obs_bearing", lambda a: np.append(a["obs_bearing"], 0.0)),
        ("obs_step", lambda a: a["obs_step"][:, None]),
        ("landmark_ids", lambda a: a["landmark_ids"][None, :]),
    ],
)
def test_wrong_shape(tmp_path, base, name, make):
    refused(write(tmp_path / "s.npz", raw(base, **{name: make(base)})), name)


@pytest.mark.parametrize(
    "name,make",
    [
        ("controls", lambda a: a["controls"].astype(np.int64)),
        ("true_poses", lambda a: a["true_poses"].astype(np.complex128)),
        ("obs_range", lambda a: a["obs_range"].astype("U8")),
        ("obs_step", lambda a: a["obs_step"].astype(float)),
        ("obs_landmark", lambda a: a["obs_landmark"].astype(bool)),
        ("landmark_ids", lambda a: a["landmark_ids"].astype(np.float32)),
        ("header", lambda a: np.array([1, 2, 3])),
        ("header", lambda a: np.array([str(a["header"][()])])),  # 1-d, not 0-d
    ],
)
def test_wrong_dtype(tmp_path, base, name, make):
    refused(write(tmp_path / "d.npz", raw(base, **{name: make(base)})), name)


def test_object_array_names_the_field(tmp_path, base):
    """Regression: an object (pickled) array used to give an error without the field."""
    refused(write(tmp_path / "o.npz", raw(base, landmarks=np.array([{"x": 1}], dtype=object))), "landmarks")


# ------------------------------------------------------------------------------------ values


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("name", BASE_FLOATS)
def test_non_finite(tmp_path, base, name, value):
    a = raw(base)
    i = len(a[name]) // 3
    a[name][(i, 0) if a[name].ndim == 2 else i] = value
    refused(write(tmp_path / "n.npz", a), name, i)


@HYPO
@given(data=st.data())
def test_non_finite_anywhere_generated(tmp_path_factory, base, data):
    name = data.draw(st.sampled_from(sorted(BASE_FLOATS)), label="array")
    a = raw(base)
    arr = a[name]
    i = data.draw(st.integers(0, arr.shape[0] - 1), label="row")
    j = data.draw(st.integers(0, arr.shape[1] - 1), label="col") if arr.ndim == 2 else None
    # a second, later bad value must not change which record is reported
    later = data.draw(st.one_of(st.none(), st.integers(i, arr.shape[0] - 1)), label="later")
    bad = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]), label="value")
    for row in [i] + ([] if later is None else [later]):
        arr[(row, j) if j is not None else row] = bad
    refused(write(tmp_path_factory.mktemp("nf") / "n.npz", a), name, i)


def test_negative_range(tmp_path, base):
    a = raw(base)
    a["obs_range"][5] = -0.01
    refused(write(tmp_path / "r.npz", a), "obs_range", 5)


def test_range_beyond_max_range(tmp_path, base):
    a = raw(base)
    h = json.loads(str(a["header"][()]))
    limit = h["sensor"]["max_range"] + 5 * h["true_noise"]["sigma_r"]
    a["obs_range"][7] = limit - 1e-6  # noise can push a range slightly past max_range: allowed
    load_log(write(tmp_path / "ok.npz", a))
    a["obs_range"][7] = limit + 0.01
    refused(write(tmp_path / "r.npz", a), "obs_range", 7)


@pytest.mark.parametrize("value", [np.pi + 1e-6, -np.pi - 1e-6, 4.0, -7.0])
def test_bearing_outside_pi(tmp_path, base, value):
    a = raw(base)
    a["obs_bearing"][3] = value
    refused(write(tmp_path / "b.npz", a), "obs_bearing", 3)


def test_bearing_at_plus_and_minus_pi_accepted(tmp_path, base):
    a = raw(base)
    a["obs_bearing"][3] = np.pi
    a["obs_bearing"][4] = -np.pi
    load_log(write(tmp_path / "b.npz", a))


def test_heading_outside_pi(tmp_path, base):
    a = raw(base)
    a["true_poses"][10, 2] = 3.5
    refused(write(tmp_path / "h.npz", a), "true_poses", 10)


def test_unknown_landmark_id(tmp_path, base):
    a = raw(base)
    a["obs_landmark"][9] = 99999
    refused(write(tmp_path / "l.npz", a), "obs_landmark", 9)


def test_duplicate_landmark_id(tmp_path, base):
    a = raw(base)
    a["landmark_ids"][4] = a["landmark_ids"][2]
    refused(write(tmp_path / "l.npz", a), "landmark_ids", 4)


def _group_starts(step):
    return np.flatnonzero(np.r_[True, np.diff(step) > 0])


@HYPO
@given(data=st.data())
def test_obs_step_unsorted(tmp_path_factory, base, data):
    a = raw(base)
    step = a["obs_step"]
    i = data.draw(st.integers(1, len(step) - 1), label="index")
    step[i] = step[i - 1] - data.draw(st.integers(1, 50), label="drop")  # first descent is at i
    refused(write(tmp_path_factory.mktemp("us") / "u.npz", a), "obs_step", i)


def a_oe(a):
    return json.loads(str(a["header"][()]))["sensor"]["observe_every"]


def test_obs_step_reversed(tmp_path, base):
    a = raw(base)
    a["obs_step"] = a["obs_step"][::-1].copy()
    refused(write(tmp_path / "u.npz", a), "obs_step", int(np.flatnonzero(np.diff(a["obs_step"]) < 0)[0] + 1))


def test_obs_step_beyond_T_or_negative(tmp_path, base):
    T = base["controls"].shape[0]
    oe = a_oe(base)
    a = raw(base)
    a["obs_step"][-1] = (T // oe + 1) * oe  # a scan step, sorted, but after the last pose
    refused(write(tmp_path / "t.npz", a), "obs_step", len(a["obs_step"]) - 1)
    a = raw(base)
    a["obs_step"][0] = -oe
    refused(write(tmp_path / "t.npz", a), "obs_step", 0)


@HYPO
@given(data=st.data())
def test_obs_step_not_a_scan_step(tmp_path_factory, base, data):
    a = raw(base)
    starts = _group_starts(a["obs_step"])
    i = int(starts[data.draw(st.integers(1, len(starts) - 1), label="group")])
    shift = data.draw(st.integers(1, a_oe(a) - 1), label="shift")
    a["obs_step"][i] -= shift  # still sorted (scans are observe_every apart), no longer a scan step
    refused(write(tmp_path_factory.mktemp("ns") / "s.npz", a), "obs_step", i)


# ------------------------------------------------------------------------------------ header


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"schema": "fastslam-bench.estimate"}, "header.schema"),
        ({"schema": _DELETE}, "header.schema"),
        ({"version": 3}, "header.version"),
        ({"version": "1"}, "header.version"),
        ({"version": True}, "header.version"),  # JSON true == 1 in Python: must still be refused
        ({"version": 1.0}, "header.version"),
        ({"course": _DELETE}, "header.course"),
        ({"seed": _DELETE}, "header.seed"),
        ({"generator": _DELETE}, "header.generator"),
        ({"vehicle.model": "hovercraft"}, "header.vehicle.model"),
        ({"vehicle.dt": 0}, "header.vehicle.dt"),
        ({"vehicle.wheelbase": -4.0}, "header.vehicle.wheelbase"),
        ({"sensor.max_range": "far"}, "header.sensor.max_range"),
        ({"sensor.fov": 7.0}, "header.sensor.fov"),
        ({"sensor.observe_every": 0}, "header.sensor.observe_every"),
        ({"sensor.observe_every": 8.0}, "header.sensor.observe_every"),
        ({"true_noise.sigma_r": -0.1}, "header.true_noise.sigma_r"),
        ({"assumed_noise.sigma_b": 0.0}, "header.assumed_noise.sigma_b"),
        ({"assumed_noise.sigma_v": _DELETE}, "header.assumed_noise.sigma_v"),
    ],
)
def test_bad_header(tmp_path, base, changes, field):
    refused(write(tmp_path / "h.npz", raw(base, header_changes=changes)), field)


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", '"a string"'])
def test_header_not_a_json_object(tmp_path, base, text):
    refused(write(tmp_path / "h.npz", raw(base, header=np.array(text))), "header")


def test_observe_every_change_makes_scan_steps_invalid(tmp_path, base):
    """The header and the arrays are checked together: observe_every 7 breaks the steps of 8."""
    a = raw(base, header_changes={"sensor.observe_every": 7})
    err = refused(write(tmp_path / "h.npz", a), "obs_step", int(np.flatnonzero(base["obs_step"] % 7)[0]))
    assert "scan step" in str(err)


def test_extra_header_keys_are_kept(tmp_path, base):
    p = write(tmp_path / "h.npz", raw(base, header_changes={"provenance": {"source": "unit test"}}))
    assert load_log(p).header["provenance"] == {"source": "unit test"}


# ---------------------------------------------------------------------------------- not a log


def _valid_bytes(tmp_path, base):
    return write(tmp_path / "valid.npz", raw(base)).read_bytes()


@HYPO
@given(data=st.data())
def test_truncated_file(tmp_path_factory, base, data):
    d = tmp_path_factory.mktemp("tr")
    blob = _valid_bytes(d, base)
    n = data.draw(st.integers(0, len(blob) - 1), label="kept bytes")
    p = d / "cut.npz"
    p.write_bytes(blob[:n])
    refused(p, None)


def test_truncated_file_edges(tmp_path, base):
    blob = _valid_bytes(tmp_path, base)
    for n in (0, 1, 30, len(blob) // 2, len(blob) - 22, len(blob) - 1):
        p = tmp_path / f"cut{n}.npz"
        p.write_bytes(blob[:n])
        refused(p, None)


@pytest.mark.parametrize(
    "content",
    [b"step,x,y\n0,1.0,2.0\n", b"", b"PK\x03\x04 not really a zip", "é ünicode text\n".encode()],
    ids=["csv", "empty", "fake_zip", "unicode"],
)
def test_non_npz_file(tmp_path, content):
    p = tmp_path / "log.npz"
    p.write_bytes(content)
    err = refused(p, None)
    assert "npz" in str(err)


def test_npy_file_is_not_a_log(tmp_path):
    """Regression: a bare .npy array used to escape as TypeError."""
    p = tmp_path / "a.npy"
    np.save(p, np.zeros(3))
    refused(p, None)


def test_missing_file_and_directory(tmp_path):
    refused(tmp_path / "nope.npz", None)
    refused(tmp_path, None)


def test_in_memory_validation_and_save_refuse_bad_logs(tmp_path, log_small):
    bad = log_small.replace(obs_bearing=log_small.obs_bearing + 4.0)
    with pytest.raises(LogFormatError) as e:
        validate_log(bad)
    assert e.value.field == "obs_bearing"
    target = tmp_path / "bad.npz"
    with pytest.raises(LogFormatError):
        save_log(bad, target)
    assert not target.exists()


def test_header_json_is_canonical(base):
    text = str(base["header"][()])
    assert text == canonical_json(json.loads(text))
