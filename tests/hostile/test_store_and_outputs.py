"""Issue 14 parts 3, 4 and 7 beyond plain refusals: what a resume does with an untrustworthy store,
byte-flipped result files, the output rules' allowed cases, and an infinite NEES in the output."""

from __future__ import annotations

import json
import shutil

import hostile_cases as hc
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from validation.cli import main
from validation.rundir.store import Store, check_result_file, result_digest


def _cli(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def _resume(capsys, fixtures, sw):
    return _cli(capsys, "sweep", fixtures.sweep_toml, "--workers", 1, "--no-progress", "-o", sw)


@pytest.fixture()
def sweep_copy(fixtures, tmp_path):
    sw = tmp_path / "sw"
    shutil.copytree(fixtures.sweep, sw)
    return sw


def test_unreadable_results_are_named_and_recomputed(capsys, fixtures, sweep_copy):
    files = sorted((sweep_copy / "results").glob("*.json"))
    files[0].write_text(files[0].read_text()[:100])  # torn
    doc = json.loads(files[1].read_text())
    doc["row"]["ate_raw"] = 1e-6  # edited values: the digest no longer matches
    files[1].write_text(json.dumps(doc))
    status, _, err = _cli(capsys, "collect", sweep_copy)
    assert status == 2 and "2 unreadable result file(s)" in err and len(err.strip().splitlines()) == 1
    status, out, err = _resume(capsys, fixtures, sweep_copy)
    assert status == 0
    assert files[0].name in err and files[1].name in err and "unreadable result file (recomputed)" in err
    assert "2 done" in out and "2 unreadable result files recomputed" in out
    for f in files[:2]:
        assert check_result_file(f)[0] is not None and (f.parent / f".unreadable.{f.name}").exists()
    assert _cli(capsys, "collect", sweep_copy)[0] == 0


def test_a_corrupt_log_is_made_again(capsys, fixtures, sweep_copy):
    store = Store(sweep_copy)
    log = sorted((sweep_copy / "logs").glob("*.npz"))[0]
    good = log.read_bytes()
    log.write_bytes(good[: len(good) // 3])
    # the tasks of that log: drop their results so that the resume needs the log
    for p in (sweep_copy / "results").glob("*.json"):
        doc = json.loads(p.read_text())
        if doc["row"]["trial_id"] == log.stem or log.stem in p.stem:
            p.unlink()
    status, out, err = _resume(capsys, fixtures, sweep_copy)
    assert status == 0 and "made again" in out and " 0 failed" in out, (out, err)
    assert log.read_bytes() == good  # deterministic: the same log again
    assert (log.with_suffix(".sha256")).read_text().strip() == __import__("datasets").load_log(log).sha256
    del store


def test_stored_failures_are_reported_on_every_resume(capsys, fixtures, sweep_copy):
    p = sorted((sweep_copy / "results").glob("*.json"))[0]
    doc = json.loads(p.read_text())
    doc["row"].update(status="failed", error="LinAlgError: Singular matrix")
    doc["digest"] = result_digest(doc)
    p.write_text(json.dumps(doc))
    for _ in range(2):  # a stored failure is a failure of the sweep (exit 1, issue 16) and named every time
        status, out, err = _resume(capsys, fixtures, sweep_copy)
        assert status == 1 and "+1 failed in earlier runs" in out
        assert "failed earlier (kept)" in err and "Singular matrix" in err
    status, out, _ = _cli(capsys, "sweep", fixtures.sweep_toml, "--workers", 1, "--no-progress", "--allow-failures",
                          "-o", sweep_copy)
    assert status == 0 and "+1 failed in earlier runs" in out
    status, out, _ = _cli(capsys, "sweep", fixtures.sweep_toml, "--workers", 1, "--no-progress", "--retry-failed",
                          "-o", sweep_copy)
    assert status == 0 and "1 done" in out and "earlier" not in out


_FLIPS = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4)


def _flip_result(fixtures, tmp_path_factory, flips, which):
    sw = tmp_path_factory.mktemp("rf") / "sw"
    shutil.copytree(fixtures.sweep, sw)
    files = sorted((sw / "results").glob("*.json")) + [sw / "manifest.json"]
    p = files[which % len(files)]
    b = bytearray(p.read_bytes())
    for frac, mask in flips:
        b[int(frac * len(b))] ^= mask
    p.write_bytes(bytes(b))
    before = hc.snapshot(sw)
    status, err, tb = hc.run_inprocess(["collect", str(sw)])
    assert not tb, err[-2000:]
    if status != 0:
        assert status == 2 and len(err.strip().splitlines()) == 1, err
        assert hc.snapshot(sw) == before


@settings(max_examples=50, deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(flips=_FLIPS, which=st.integers(0, 20))
def test_result_file_byte_flips(fixtures, tmp_path_factory, flips, which):
    _flip_result(fixtures, tmp_path_factory, flips, which)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(flips=_FLIPS, which=st.integers(0, 20))
def test_result_file_byte_flips_many(fixtures, tmp_path_factory, flips, which):
    _flip_result(fixtures, tmp_path_factory, flips, which)


# ---------------------------------------------------------------------------------- output rules


def test_outputs_this_suite_wrote_are_replaced(capsys, fixtures, tmp_path):
    out = tmp_path / "log.npz"
    args = ["simulate", "--course", fixtures.course, "-o", out]
    assert _cli(capsys, *args)[0] == 0
    assert _cli(capsys, *args)[0] == 0  # our own log: replaced
    est = tmp_path / "est.npz"
    assert _cli(capsys, "run", "deadreckoning", out, "-o", est)[0] == 0
    assert _cli(capsys, "run", "deadreckoning", out, "-o", est)[0] == 0
    assert _cli(capsys, "export", out, est, "-o", tmp_path / "x")[0] == 0
    assert _cli(capsys, "export", out, est, "-o", tmp_path / "x")[0] == 0


def test_force_replaces_a_foreign_file_but_never_an_input_a_link_or_a_device(capsys, fixtures, tmp_path):
    foreign = tmp_path / "notes.npz"
    foreign.write_text("mine\n")
    base = ["simulate", "--course", fixtures.course]
    status, _, err = _cli(capsys, *base, "-o", foreign)
    assert status == 2 and "--force" in err and foreign.read_text() == "mine\n"
    assert _cli(capsys, *base, "-o", foreign, "--force")[0] == 0
    link = tmp_path / "link.npz"
    link.symlink_to(foreign)
    assert _cli(capsys, *base, "-o", link, "--force")[0] == 2 and link.is_symlink()
    assert _cli(capsys, *base, "-o", "/dev/null", "--force")[0] == 2
    log = tmp_path / "in.npz"
    shutil.copy(fixtures.log, log)
    status, _, err = _cli(capsys, "run", "deadreckoning", log, "-o", log, "--force")
    assert status == 2 and "is an input" in err


# ------------------------------------------------------------------------------------ NEES output


def test_infinite_mean_nees_prints_inf_and_json_string_inf(capsys, fixtures, tmp_path):
    a = dict(fixtures.est_arrays)
    a["pose_cov"] = np.zeros_like(a["pose_cov"])  # certainty...
    a["pose_mean"] = a["pose_mean"] + np.array([0.5, 0.0, 0.0])  # ...while wrong
    est = hc.write_arrays(tmp_path / "overconfident.npz", a)
    status, out, _ = _cli(capsys, "metrics", fixtures.log, est)
    assert status == 0
    line = next(ln for ln in out.splitlines() if ln.startswith("mean_pose_nees"))
    assert line.split()[1] == "inf"
    status, out, _ = _cli(capsys, "metrics", fixtures.log, est, "--json")
    assert status == 0 and json.loads(out)["mean_pose_nees"] == "inf"
