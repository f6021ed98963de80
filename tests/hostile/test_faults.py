"""A fault is not a result: a full disk (ENOSPC) during a sweep or a report stops the command with one
line and exit 2, stores nothing as a task failure, and the same command completes once space is back.

The disk is a small tmpfs mounted for the test (root only); elsewhere these tests are skipped with the
reason. A failure an older version stored for a full disk is computed again on resume.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import hostile_cases as hc
import pandas as pd
import pytest

from validation.rundir.store import Store, result_digest


@pytest.fixture()
def small_disk(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(mnt, leave_kib: int):
    """Leave about ``leave_kib`` KiB free on the tmpfs; returns the filler file."""
    st = os.statvfs(mnt)
    free = st.f_bavail * st.f_frsize
    filler = mnt / "filler"
    with open(filler, "ab") as f:
        f.write(b"\0" * max(0, free - leave_kib * 1024))
    return filler


def _run(argv):
    status, err, tb = hc.run_inprocess([str(a) for a in argv])
    assert not tb, err[-3000:]
    return status, err


def _sweep_argv(fx, out):
    return ["sweep", fx.sweep_toml, "--workers", 1, "--no-progress", "-o", out]


@pytest.mark.parametrize("leave_kib", [4, 16, 100, 250, 330, 400])
def test_a_full_disk_stops_the_sweep_and_the_same_command_resumes(fixtures, small_disk, leave_kib):
    _ = fixtures.sweep  # the uninterrupted run to compare with (and the sweep file)
    out = small_disk / "sw"
    filler = fill(small_disk, leave_kib)  # the sweep needs about 0.5 MB
    status, err = _run(_sweep_argv(fixtures, out))
    assert status == 2 and "No space left on device" in err and len(err.strip().splitlines()) == 1, err
    if (out / "results").is_dir():  # nothing stored as a task failure
        rows = Store(out).scan()[0]
        assert all(r.get("status") == "ok" for r in rows.values()), rows
    filler.unlink()
    status, err = _run(_sweep_argv(fixtures, out))
    assert status == 0, err
    got = pd.read_parquet(out / "runs.parquet").sort_values("task_id")
    want = pd.read_parquet(fixtures.sweep / "runs.parquet").sort_values("task_id")
    assert got["ate_raw"].tolist() == want["ate_raw"].tolist()
    assert (got["status"] == "ok").all()


def test_a_full_disk_during_a_report_changes_nothing_and_the_rerun_works(fixtures, small_disk):
    sw = small_disk / "sw"
    shutil.copytree(fixtures.sweep, sw)
    rep = small_disk / "rep"
    assert _run(["report", sw, "-o", rep])[0] == 0
    before = hc.snapshot(rep)
    filler = fill(small_disk, 150)  # less than the report's ~400 KB
    status, err = _run(["report", sw, "-o", rep])
    assert status == 2 and "No space left on device" in err and len(err.strip().splitlines()) == 1, err
    assert hc.snapshot(rep) == before  # the old report, whole
    filler.unlink()
    assert _run(["report", sw, "-o", rep])[0] == 0


def test_a_stored_full_disk_failure_is_computed_again(capsys, fixtures, tmp_path):
    sw = tmp_path / "sw"
    shutil.copytree(fixtures.sweep, sw)
    p = sorted((sw / "results").glob("*.json"))[0]
    doc = json.loads(p.read_text())
    doc["row"].update(status="failed", error="OSError: [Errno 28] No space left on device")
    doc["digest"] = result_digest(doc)
    p.write_text(json.dumps(doc))
    status, err = _run(_sweep_argv(fixtures, sw))
    assert status == 0, err
    assert json.loads(p.read_text())["row"]["status"] == "ok"


def test_a_full_disk_during_a_fetch_is_one_line_and_leaves_nothing(small_disk, tmp_path, monkeypatch, capsys):
    """Was "not a readable zip archive": the cache on a full disk is named as a full disk."""
    import importlib.util
    from pathlib import Path

    from datasets import catalog
    from validation.cli import main

    spec = importlib.util.spec_from_file_location("catalog_tests", Path(__file__).parents[1] / "datasets"
                                                  / "test_catalog.py")
    ct = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ct)
    server = ct.Server()
    try:
        cache = small_disk / "cache"
        cache.mkdir()
        monkeypatch.setenv(catalog.CACHE_ENV, str(cache))
        ct.add_entry(monkeypatch, server)
        filler = fill(small_disk, 0)
        assert main(["data", "fetch", "test-set"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "No space left on device" in err[0], err
        assert sorted(p.name for p in cache.iterdir()) == []
        filler.unlink()
        assert main(["data", "fetch", "test-set"]) == 0
    finally:
        server.close()
