"""The estimate file (round trip, malformed files refused) and atomic writing of every file kind."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import refusals

from datasets import Estimate, EstimateFormatError, LogFormatError, load_estimate, load_log, save_estimate, save_log
from datasets.files import write_text_atomic


@pytest.fixture(scope="module")
def est(log_small):
    rng = np.random.default_rng(3)
    K, L = len(log_small.epochs), 7
    A = rng.normal(size=(K, 3, 3))
    B = rng.normal(size=(L, 2, 2))
    return Estimate(
        estimator="fastslam2",
        config={"n_particles": 100, "resampler": "systematic", "nested": {"a": [1, 2.5]}},
        log_sha256=log_small.sha256,
        epochs=log_small.epochs,
        pose_mean=rng.normal(size=(K, 3)),
        pose_cov=A @ A.transpose(0, 2, 1),
        landmark_ids=np.arange(100, 100 + L),
        landmark_mean=rng.normal(size=(L, 2)),
        landmark_cov=B @ B.transpose(0, 2, 1),
        ess=rng.uniform(1, 100, K),
        seed={"root": 7, "spawn_key": [3]},
        wall_time_s=1.25,
        n_resamples=12,
        nis_step=np.array([0, 8, 8, 16]),
        nis_value=np.array([0.5, 2.0, 1.1, 7.3]),
        info={"particles_depleted": 0, "note": "unit test"},
    )


ARRAY_FIELDS = ("epochs", "pose_mean", "pose_cov", "landmark_ids", "landmark_mean", "landmark_cov", "ess",
                "nis_step", "nis_value")


def _same(a: Estimate, b: Estimate):
    for f in ("estimator", "config", "log_sha256", "seed", "wall_time_s", "n_resamples", "info"):
        assert getattr(a, f) == getattr(b, f), f
    for f in ARRAY_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if x is None:
            assert y is None, f
            continue
        assert x.dtype == y.dtype and x.shape == y.shape, f
        assert x.tobytes() == y.tobytes(), f


def test_estimate_roundtrip(tmp_path, est):
    back = load_estimate(save_estimate(est, tmp_path / "e.npz"))
    _same(est, back)


def test_estimate_roundtrip_without_nis_and_with_divergence(tmp_path, est):
    """Optional NIS absent; non-finite numbers (a diverged run) are a valid record."""
    pm = est.pose_mean.copy()
    pm[-3:] = np.nan
    e = est.replace(nis_step=None, nis_value=None, pose_mean=pm, wall_time_s=float("inf"), info={})
    back = load_estimate(save_estimate(e, tmp_path / "e.npz"))
    assert back.nis_step is None and back.nis_value is None
    assert np.isnan(back.pose_mean[-1]).all() and back.wall_time_s == float("inf")
    _same(e, back)


def _arrays(est):
    return {k: np.array(v, copy=True) for k, v in est.arrays().items()}


def _header(a, **changes):
    h = json.loads(str(a["header"][()]))
    for k, v in changes.items():
        if v is None:
            del h[k]
        else:
            h[k] = v
    a["header"] = np.array(json.dumps(h))
    return a


def _refused(path, field, record=None):
    return refusals.refused(load_estimate, EstimateFormatError, path, field, record)


def _write(path, arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


@pytest.mark.parametrize("name", ["header", "epochs", "pose_mean", "pose_cov", "landmark_ids", "landmark_mean",
                                  "landmark_cov", "ess"])
def test_missing_array(tmp_path, est, name):
    a = _arrays(est)
    del a[name]
    _refused(_write(tmp_path / "e.npz", a), name)


def test_extra_array_and_half_of_nis(tmp_path, est):
    a = _arrays(est)
    a["bonus"] = np.zeros(2)
    _refused(_write(tmp_path / "e.npz", a), "bonus")
    a = _arrays(est)
    del a["nis_value"]
    _refused(_write(tmp_path / "e.npz", a), "nis_value")


@pytest.mark.parametrize(
    "name,make",
    [
        ("pose_mean", lambda a: a["pose_mean"][:, :2]),
        ("pose_mean", lambda a: a["pose_mean"][:-1]),
        ("pose_cov", lambda a: a["pose_cov"][:, :2, :2]),
        ("ess", lambda a: a["ess"][:, None]),
        ("landmark_mean", lambda a: a["landmark_mean"][:-1]),
        ("landmark_cov", lambda a: a["landmark_cov"][:, :, :1]),
        ("epochs", lambda a: a["epochs"][None, :]),
        ("epochs", lambda a: a["epochs"][:0]),
        ("landmark_ids", lambda a: a["landmark_ids"][None, :]),
        ("nis_value", lambda a: a["nis_value"][:-1]),
        # dtype
        ("epochs", lambda a: a["epochs"].astype(float)),
        ("pose_mean", lambda a: a["pose_mean"].astype(np.int64)),
        ("landmark_ids", lambda a: a["landmark_ids"].astype(str)),
    ],
)
def test_wrong_shape_or_dtype(tmp_path, est, name, make):
    a = _arrays(est)
    a[name] = make(a)
    _refused(_write(tmp_path / "e.npz", a), name)


def test_epochs_not_increasing_and_duplicate_landmarks(tmp_path, est):
    a = _arrays(est)
    a["epochs"][5] = a["epochs"][4]
    _refused(_write(tmp_path / "e.npz", a), "epochs", 5)
    a = _arrays(est)
    a["landmark_ids"][3] = a["landmark_ids"][1]
    _refused(_write(tmp_path / "e.npz", a), "landmark_ids")


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"schema": "fastslam-bench.log"}, "header.schema"),
        ({"schema": None}, "header.schema"),
        ({"version": 9}, "header.version"),
        ({"version": True}, "header.version"),
        ({"estimator": ""}, "header.estimator"),
        ({"estimator": None}, "header.estimator"),
        ({"config": [1, 2]}, "header.config"),
        ({"log_sha256": "abc"}, "header.log_sha256"),
        ({"seed": None}, "header.seed"),
        ({"wall_time_s": "soon"}, "header.wall_time_s"),  # used to escape as a bare ValueError
        ({"n_resamples": [1]}, "header.n_resamples"),  # used to escape as a TypeError
        ({"n_resamples": -1}, "header.n_resamples"),
        ({"info": "text"}, "header.info"),
    ],
)
def test_bad_header(tmp_path, est, changes, field):
    _refused(_write(tmp_path / "e.npz", _header(_arrays(est), **changes)), field)


def test_not_an_estimate_file(tmp_path):
    p = tmp_path / "e.npz"
    p.write_text("hello")
    _refused(p, None)
    _refused(tmp_path / "missing.npz", None)


def test_save_refuses_an_invalid_estimate(tmp_path, est):
    target = tmp_path / "bad.npz"
    with pytest.raises(EstimateFormatError) as e:
        save_estimate(est.replace(pose_cov=est.pose_cov[:, :2]), target)
    assert e.value.field == "pose_cov"
    assert not target.exists()


# -------------------------------------------------------------------------------- atomic writes


class _Boom(OSError):
    pass


def _half_written_savez(file, **arrays):
    """Stands in for np.savez: writes some bytes, then fails (disk full, killed, ...)."""
    file.write(b"PK\x03\x04 half a zip archive")
    file.flush()
    raise _Boom(28, "No space left on device")


def _listing(d):
    return sorted(os.listdir(d))


@pytest.mark.parametrize("kind", ["log", "estimate"])
def test_failed_write_leaves_target_unchanged_and_no_temp_file(tmp_path, monkeypatch, log_small, est, kind):
    save, load, obj = (save_log, load_log, log_small) if kind == "log" else (save_estimate, load_estimate, est)
    target = tmp_path / f"{kind}.npz"
    save(obj, target)
    before = target.read_bytes()
    listing = _listing(tmp_path)
    monkeypatch.setattr(np, "savez", _half_written_savez)
    with pytest.raises(_Boom):
        save(obj, target)
    assert target.read_bytes() == before
    assert _listing(tmp_path) == listing, "a temporary file was left behind"
    # and a new target is not created at all
    fresh = tmp_path / "new.npz"
    with pytest.raises(_Boom):
        save(obj, fresh)
    assert not fresh.exists() and _listing(tmp_path) == listing
    monkeypatch.undo()
    load(target)  # the old file is still a valid one


def test_interrupted_write_text_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "report.txt"
    write_text_atomic(target, "old\n")
    orig = type(target).write_text

    def boom(self, text, *a, **k):
        orig(self, text[:2], *a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(type(target), "write_text", boom)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(target, "new content\n")
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert _listing(tmp_path) == ["report.txt"]


def test_successful_write_replaces_and_leaves_no_temp(tmp_path, log_small):
    target = tmp_path / "sub" / "dir" / "log.npz"  # parents are created
    save_log(log_small, target)
    save_log(log_small.replace(obs_range=log_small.obs_range * 1.0001), target)
    assert _listing(target.parent) == ["log.npz"]
    assert load_log(target).sha256 != log_small.sha256


def test_a_log_is_not_an_estimate(tmp_path, log_small):
    """Loading a log as an estimate is refused (different contracts and schema)."""
    p = save_log(log_small, tmp_path / "log.npz")
    with pytest.raises(EstimateFormatError) as e:
        load_estimate(p)
    assert not isinstance(e.value, LogFormatError)


def test_obs_assoc_roundtrip_and_range_refused(tmp_path, est):
    oa = np.array([0, 6, -1, 3, -1], dtype=np.int64)
    e = est.replace(obs_assoc=oa)
    b = load_estimate(save_estimate(e, tmp_path / "a.npz"))
    np.testing.assert_array_equal(b.obs_assoc, oa)
    assert load_estimate(save_estimate(est, tmp_path / "b.npz")).obs_assoc is None
    for bad, record in ((np.array([0, 7]), 1), (np.array([-2, 0]), 0)):
        with pytest.raises(EstimateFormatError) as err:
            save_estimate(est.replace(obs_assoc=bad), tmp_path / "c.npz")
        assert err.value.field == "obs_assoc" and err.value.record == record
    with pytest.raises(EstimateFormatError, match="integer"):
        save_estimate(est.replace(obs_assoc=np.array([0.0])), tmp_path / "d.npz")
