"""The one output guard, walked through every writer of the command line, and tables as caches.

For each writer: a symlink where its output goes is refused (the link and its target untouched), a
foreign regular file is refused without --force, and running the writer again over its own output
works (the guard's record says the suite wrote it). Then: a report directory's foreign figure is
replaced with --force; the sweep tables are rebuilt when they do not match their results.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import hostile_cases as hc
import pandas as pd
import pytest

from datasets.files import RECORD_NAME, check_output, guarded_outputs, read_record, recorded


def _run(argv):
    status, err, tb = hc.run_inprocess([str(a) for a in argv])
    assert not tb, err[-2000:]
    return status, err


def _sweep(fx, tmp_path) -> Path:
    sw = tmp_path / "sw"
    shutil.copytree(fx.sweep, sw)
    return sw


# Each writer: (name, setup(fx, d) -> (argv, output path the argv writes)).
def _simulate(fx, d):
    return ["simulate", "--course", fx.course, "-o", d / "log.npz"], d / "log.npz"


def _run_est(fx, d):
    shutil.copy(fx.log, d / "in.npz")
    return ["run", "deadreckoning", d / "in.npz", "-o", d / "est.npz"], d / "est.npz"


def _mrclam(fx, d):
    return ["mrclam", fx.mrclam, "--robot", "1", "-o", d / "m.npz"], d / "m.npz"


def _export(fmt, name):
    def setup(fx, d):
        return ["export", fx.log, fx.est, "-o", d / "x", "--format", fmt], d / "x" / name
    return setup


def _report(fx, d):
    return ["report", _sweep(fx, d), "-o", d / "rep"], d / "rep" / "divergence.png"


def _trends(fx, d):
    db = d / "h.duckdb"
    shutil.copy(fx.history, db)
    return ["history", "report", "--db", db, "-o", d / "tr"], d / "tr" / "index.html"


def _gate_update(fx, d):
    return ["gate", _sweep(fx, d), "--reference", d / "ref.json", "--update"], d / "ref.json"


def _gate_md(fx, d):
    sw = _sweep(fx, d)
    assert _run(["gate", sw, "--reference", d / "ref.json", "--update"])[0] == 0
    return ["gate", sw, "--reference", d / "ref.json"], sw / "gate.md"


def _collect_csv(fx, d):
    sw = _sweep(fx, d)
    return ["collect", sw, "--csv"], sw / "runs.csv"


def _metrics_out(opt, name):
    def setup(fx, d):
        t, poses = hc.TRAJECTORY_TEXT["truth"](fx)
        (d / "x.tum").write_text(hc.TRAJECTORY_TEXT["tum"](t, poses))
        return ["metrics", fx.log, "--tum", d / "x.tum", opt, d / name], d / name
    return setup


WRITERS = {"simulate": _simulate, "run": _run_est, "mrclam": _mrclam, "export tum": _export("tum", "estimate.tum"),
           "export kitti": _export("kitti", "times.txt"), "export g2o": _export("g2o", "graph.g2o"),
           "report": _report, "history report": _trends, "gate --update": _gate_update, "gate (gate.md)": _gate_md,
           "collect --csv": _collect_csv, "metrics --plot": _metrics_out("--plot", "ape.png"),
           "metrics --save-results": _metrics_out("--save-results", "ape.zip")}


#: Files a sweep directory holds by name (its manifest is their record): replaced, but never through a link.
IN_SWEEP = {"gate (gate.md)", "collect --csv"}


@pytest.mark.parametrize("writer", list(WRITERS))
def test_every_writer_goes_through_the_guard(writer, fixtures, tmp_path):
    argv, out = WRITERS[writer](fixtures, tmp_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    target = tmp_path / "precious.txt"
    target.write_text("precious\n")
    out.unlink(missing_ok=True)
    out.symlink_to(target)
    status, err = _run(argv)
    assert status == 2 and "symbolic link" in err and len(err.strip().splitlines()) == 1, err
    assert out.is_symlink() and target.read_text() == "precious\n"
    out.unlink()
    if writer not in IN_SWEEP:
        out.write_text("somebody else's file\n")
        status, err = _run(argv)
        assert status == 2 and "--force" in err, err
        assert out.read_text() == "somebody else's file\n"
        out.unlink()
    assert _run(argv)[0] in (0, 1), writer  # gate exits 1 on a regression; here it passes
    assert recorded(out), writer
    assert _run(argv)[0] in (0, 1), writer  # again, over its own output


def test_force_replaces_a_foreign_figure_and_a_failed_report_changes_nothing(fixtures, tmp_path):
    sw = _sweep(fixtures, tmp_path)
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "distributions.png").write_bytes(b"not ours")
    (rep / "notes.txt").write_text("kept\n")
    assert _run(["report", sw, "-o", rep])[0] == 2
    assert sorted(p.name for p in rep.iterdir()) == ["distributions.png", "notes.txt"]
    assert _run(["report", sw, "-o", rep, "--force"])[0] == 0
    assert (rep / "distributions.png").read_bytes().startswith(b"\x89PNG") and (rep / "notes.txt").exists()
    assert set(read_record(rep)) >= {"index.html", "distributions.png", "claims.json"}


def test_a_refused_writer_leaves_no_new_directory(tmp_path):
    with pytest.raises(RuntimeError), guarded_outputs(tmp_path / "a" / "b") as st:
        (st / "x.txt").write_text("x")
        raise RuntimeError("the writer failed")
    assert not (tmp_path / "a").exists()


def test_an_edited_file_is_no_longer_ours(tmp_path):
    with guarded_outputs(tmp_path) as st:
        (st / "x.txt").write_text("ours\n")
    assert recorded(tmp_path / "x.txt")
    (tmp_path / "x.txt").write_text("edited\n")
    assert not recorded(tmp_path / "x.txt")
    with pytest.raises(ValueError, match="--force"):
        check_output(tmp_path / "x.txt")
    (tmp_path / RECORD_NAME).write_text("[1, 2]")  # a record that is not one: nothing is ours
    assert read_record(tmp_path) == {}


# ------------------------------------------------------------------------------ tables are caches


def test_edited_tables_are_rebuilt_before_they_are_trusted(fixtures, tmp_path):
    """Case 7: multiplying the ATE by 100 in runs.parquet would be a regression (dividing it, an
    improvement); the gate rebuilds the tables from the results and sees the sweep as it is."""
    sw = _sweep(fixtures, tmp_path)
    ref = tmp_path / "ref.json"
    assert _run(["gate", sw, "--reference", ref, "--update"])[0] == 0
    good = pd.read_parquet(sw / "runs.parquet")
    for factor in (100.0, 0.01):
        runs = good.copy()
        runs["ate_raw"] = runs["ate_raw"] * factor
        runs.to_parquet(sw / "runs.parquet", index=False)
        assert _run(["gate", sw, "--reference", ref])[0] == 0
        assert pd.read_parquet(sw / "runs.parquet")["ate_raw"].tolist() == good["ate_raw"].tolist()
    runs = good.copy()
    runs["ate_raw"] = runs["ate_raw"] * 100.0
    runs.to_parquet(sw / "runs.parquet", index=False)
    assert _run(["report", sw, "-o", tmp_path / "rep"])[0] == 0
    assert pd.read_parquet(sw / "runs.parquet")["ate_raw"].tolist() == good["ate_raw"].tolist()


def test_an_edited_result_is_noticed_while_the_tables_exist(fixtures, tmp_path):
    sw = _sweep(fixtures, tmp_path)
    p = sorted((sw / "results").glob("*.json"))[0]
    doc = json.loads(p.read_text())
    doc["row"]["ate_raw"] = 1e-6
    p.write_text(json.dumps(doc))
    for argv in (["gate", sw, "--reference", tmp_path / "ref.json", "--update"], ["report", sw, "-o", tmp_path / "r"]):
        status, err = _run(argv)
        assert status == 2 and "unreadable result file" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "ref.json").exists() and not (tmp_path / "r").exists()


def test_tables_without_results_are_checked_against_their_record(fixtures, tmp_path):
    sw = _sweep(fixtures, tmp_path)
    shutil.rmtree(sw / "results")
    assert _run(["gate", sw, "--reference", tmp_path / "ref.json", "--update"])[0] == 0
    runs = pd.read_parquet(sw / "runs.parquet")
    runs["ate_raw"] = runs["ate_raw"] / 100
    runs.to_parquet(sw / "runs.parquet", index=False)
    status, err = _run(["gate", sw, "--reference", tmp_path / "ref.json"])
    assert status == 2 and "tables.json" in err, err
