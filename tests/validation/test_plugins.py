"""Bring your own estimator: plugins by entry point and module:Class, the external estimator and the
open log format (no truth reaches the program), failures that stay in their own rows, and the time
and memory of every run; the examples through a sweep, the report and the gate."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sweeps import write_course, write_sweep

from datasets import get_regime, simulate
from datasets.errors import ConfigError, EstimateFormatError
from validation.cli import main
from validation.external import read_estimate, write_open
from validation.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
OPEN_FILES = {"header.json", "controls.csv", "observations.csv", "epochs.csv"}


@pytest.fixture(scope="module")
def c_program(tmp_path_factory):
    """examples/external/dead_reckoning.c compiled (a C program), else a skip."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("cprog") / "dead_reckoning"
    subprocess.run([cc, "-O2", "-o", str(exe), str(EXAMPLES / "external" / "dead_reckoning.c"), "-lm"], check=True)
    return exe


@pytest.fixture
def small_log(tools):
    return simulate(tools.small_course(), get_regime("nominal", inflation=2.0), loops=1,
                    rng=np.random.default_rng(3), seed=3)


# ------------------------------------------------------------------------------ the open format


def test_open_export_holds_no_truth(tmp_path, small_log, capsys):
    from datasets import save_log

    log_path = save_log(small_log, tmp_path / "log.npz")
    assert main(["export", str(log_path), "-o", str(tmp_path / "open"), "--format", "open"]) == 0
    d = tmp_path / "open"
    assert {p.name for p in d.iterdir() if not p.name.startswith(".")} == OPEN_FILES  # + the guard's record
    header = json.loads((d / "header.json").read_text())
    assert set(header) == {"schema", "version", "course", "vehicle", "controls", "sensor", "assumed_noise",
                           "start_pose", "n_steps", "dt", "association"}
    text = "\n".join((d / f).read_text() for f in OPEN_FILES)
    assert "true" not in text.lower() and "seed" not in text and "regime" not in text
    # every number written, against every number of the truth (the assumed noise is twice the true one)
    tokens = {float(t) for t in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", text)}
    truth = {*small_log.true_noise.as_dict().values(), *small_log.true_poses[1:, :2].ravel(),
             *small_log.true_controls.ravel(), *small_log.landmarks.ravel()}
    known = {float(v) for v in (*header["vehicle"].values(), *header["sensor"].values())  # the vehicle's limits
             if isinstance(v, int | float)}
    assert not tokens & ({float(v) for v in truth} - known)
    assert (d / "controls.csv").read_text().splitlines()[0] == "step,speed,steering"
    assert (d / "observations.csv").read_text().splitlines()[0] == "step,range,bearing,landmark"
    controls = pd.read_csv(d / "controls.csv")
    assert np.array_equal(controls[["speed", "steering"]].to_numpy(), small_log.controls)  # exact round trip
    assert not np.allclose(controls[["speed", "steering"]].to_numpy(), small_log.true_controls)
    epochs = pd.read_csv(d / "epochs.csv")["step"].to_numpy()
    assert np.array_equal(epochs, small_log.epochs)
    hidden = write_open(small_log, tmp_path / "hidden", association="hidden")
    assert (pd.read_csv(hidden / "observations.csv")["landmark"] == -1).all()


def _poses(d: Path, log, text=None):
    d.mkdir(parents=True, exist_ok=True)
    if text is None:
        e = log.epochs
        rows = [",".join([str(k), *(repr(float(v)) for v in log.true_poses[k]), "1,0,0,1,0,1"]) for k in e]
        text = "step,x,y,theta,cxx,cxy,cxt,cyy,cyt,ctt\n" + "\n".join(rows) + "\n"
    (d / "poses.csv").write_text(text)
    return d


def test_read_estimate_is_an_ordinary_estimate(tmp_path, small_log):
    from validation.metrics import compute_metrics

    d = _poses(tmp_path / "o", small_log)
    (d / "landmarks.csv").write_text("id,x,y\n" + "".join(
        f"{i},{float(x)!r},{float(y)!r}\n" for i, (x, y) in zip(small_log.landmark_ids, small_log.landmarks,
                                                                strict=True)))
    est = read_estimate(d, small_log)
    m = compute_metrics(small_log, est).scalars
    assert m["ate_raw"] == pytest.approx(0.0, abs=1e-12) and m["map_rmse_raw"] == pytest.approx(0.0, abs=1e-12)
    assert est.pose_cov.shape == (len(small_log.epochs), 3, 3) and np.isnan(est.landmark_cov).all()


@pytest.mark.parametrize("text, named", [
    ("step,x,y\n0,0,0\n", "header must be step,x,y,theta"),
    ("step,x,y,theta\n0,zero,0,0\n", "field 'x', record 2: not a number"),
    ("step,x,y,theta\n0,0,0\n", "record 2: 3 values"),
    ("step,x,y,theta\n0.5,0,0,0\n", "field 'step', record 2: must be an integer"),
    ("step,x,y,theta\n0,0,0,0\n", "is missing"),
    ("", "empty"),
])
def test_a_bad_estimate_file_is_one_line_naming_it(tmp_path, small_log, text, named):
    d = _poses(tmp_path / "o", small_log, text)
    with pytest.raises(EstimateFormatError) as e:
        read_estimate(d, small_log)
    assert named in str(e.value) and "poses.csv" in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------------------ the external estimator in a sweep


def _cmd(exe, *extra):
    return [str(exe), "{log}", "{out}", *extra]


def test_external_program_beside_the_builtins_through_sweep_report_and_gate(tmp_path, tools, c_program):
    from validation.cli.gate import run_gate
    from validation.present.report import build_report

    course = write_course(tmp_path / "small.json", tools.small_course())
    sweep = write_sweep(tmp_path / "s.toml", "ext", course=course, seeds=3, root_seed=4, regimes=({"name": "nominal"},),
                        estimators=[{"name": "external", "label": "c_dr", "command": _cmd(c_program), "timeout_s": 60,
                                     "memory_mb": 512},
                                    {"name": "deadreckoning"}, {"name": "ekf"}, {"name": "smoother"}])
    cfg = load_sweep(sweep)
    assert cfg.estimators[0].estimator.command == tuple(_cmd(c_program))  # a list value, not a grid axis
    out = tmp_path / "out"
    summary = run_sweep(cfg, out, workers=1, progress=False)
    assert summary.failed == 0
    runs = pd.read_parquet(out / "runs.parquet")
    ext, dr = (runs[runs.label == lab].sort_values("trial").reset_index(drop=True) for lab in ("c_dr", "deadreckoning"))
    assert len(ext) == 3 and (ext.status == "ok").all()
    # the C program integrates the same model as the built-in dead reckoning
    assert np.allclose(ext.ate_raw, dr.ate_raw, rtol=1e-9) and np.allclose(ext.max_position_error,
                                                                           dr.max_position_error, rtol=1e-9)
    for col in ("wall_time_s", "cpu_time_s", "peak_rss_mb"):  # (the C program may end before it is sampled)
        assert ((runs[col] > 0) | ((runs.label == "c_dr") & runs[col].isna())).all(), col
    report = build_report(out, tmp_path / "report")
    md = Path(report).read_text()
    assert "c_dr" in md and "peak memory" in md
    assert run_gate(out, tmp_path / "ref.json", update=True) == 0
    assert run_gate(out, tmp_path / "ref.json") == 0


def test_crashing_hanging_and_lying_programs_are_failed_runs(tmp_path, tools, c_program, capsys):
    course = write_course(tmp_path / "small.json", tools.small_course())
    sweep = write_sweep(tmp_path / "s.toml", "bad", course=course, seeds=1, regimes=({"name": "nominal"},),
                        estimators=[{"name": "external", "label": "crash", "command": _cmd(c_program, "crash")},
                                    {"name": "external", "label": "hang", "command": _cmd(c_program, "hang"),
                                     "timeout_s": 1.0},
                                    {"name": "external", "label": "garbage", "command": _cmd(c_program, "garbage")},
                                    {"name": "deadreckoning"}])
    status = main(["sweep", str(sweep), "-o", str(tmp_path / "out"), "--workers", "1", "--no-progress"])
    assert status == 1  # failed tasks, the sweep went on
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet").set_index("label")
    assert runs.loc["deadreckoning", "status"] == "ok"
    first = {lab: runs.loc[lab, "error"].splitlines()[0] for lab in ("crash", "hang", "garbage")}
    assert (runs.loc[list(first), "status"] == "failed").all()
    assert first["crash"].endswith("exited with status 3: dead_reckoning: the filter diverged (crash requested)")
    assert "timed out after 1 s" in first["hang"]
    assert "does not parse: poses.csv, field 'x', record 2: not a number" in first["garbage"]
    assert runs.loc["hang", "wall_time_s"] >= 1.0


# ------------------------------------------------------------------------------ Python plugins


@pytest.fixture(scope="module")
def installed_plugin(tmp_path_factory):
    """examples/plugin installed (pip, no dependencies) into a directory put on sys.path."""
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                        str(EXAMPLES / "plugin")], capture_output=True, text=True)
    if r.returncode != 0:  # building needs setuptools from an index (build isolation)
        pytest.skip(f"cannot build examples/plugin here: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
    return target


def test_installed_plugin_is_listed_and_sweeps_by_its_entry_point_name(tmp_path, tools, installed_plugin,
                                                                       monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(installed_plugin))
    assert main(["info", "--estimators", "--json"]) == 0
    items = {i["name"]: i for i in json.loads(capsys.readouterr().out)}
    assert items["jittered_dr"]["source"] == "plugin" and items["jittered_dr"]["fields"] == {"jitter": 0.5}
    assert "external" in items and "fastslam1" in items
    course = write_course(tmp_path / "small.json", tools.small_course())
    sweep = write_sweep(tmp_path / "s.toml", "plug", course=course, seeds=2, regimes=({"name": "nominal"},),
                        estimators=[{"name": "jittered_dr", "jitter": [0.0, 1.0]}, {"name": "deadreckoning"}])
    cfg = load_sweep(sweep)
    assert [e.label for e in cfg.estimators] == ["jittered_dr-jitter0", "jittered_dr-jitter1", "deadreckoning"]
    run_sweep(cfg, tmp_path / "out", workers=1, progress=False)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet").sort_values(["label", "trial"])
    assert (runs.status == "ok").all()
    j0 = runs[runs.label == "jittered_dr-jitter0"].ate_raw.to_numpy()
    assert np.allclose(j0, runs[runs.label == "deadreckoning"].ate_raw.to_numpy(), rtol=1e-9)  # no jitter: DR
    from validation.cli.gate import run_gate
    from validation.present.report import build_report

    assert "jittered_dr-jitter1" in Path(build_report(tmp_path / "out", tmp_path / "report")).read_text()
    assert run_gate(tmp_path / "out", tmp_path / "ref.json", update=True) == 0
    assert run_gate(tmp_path / "out", tmp_path / "ref.json") == 0
    assert [e.name for e in load_sweep(EXAMPLES / "plugin" / "sweep.toml").estimators][:2] == ["jittered_dr"] * 2


def test_the_external_example_sweep_file_parses():
    cfg = load_sweep(EXAMPLES / "external" / "sweep.toml")
    assert cfg.estimators[0].label == "c_dead_reckoning" and cfg.estimators[0].estimator.memory_mb == 256


def test_module_class_spec_is_accepted_wherever_a_name_is(tmp_path, small_log, monkeypatch, capsys):
    from datasets import load_estimate, save_log

    monkeypatch.syspath_prepend(str(EXAMPLES / "plugin" / "src"))
    spec = "fsb_example_plugin.filters:JitteredDeadReckoning"
    log = save_log(small_log, tmp_path / "log.npz")
    assert main(["run", spec, str(log), "-o", str(tmp_path / "e.npz"), "--set", "jitter=0.25"]) == 0
    assert load_estimate(tmp_path / "e.npz").config == {"jitter": 0.25}
    cfg = write_sweep(tmp_path / "s.toml", "spec", seeds=1, regimes=({"name": "nominal"},),
                      estimators=[{"name": spec}])
    assert [e.label for e in load_sweep(cfg).estimators] == ["JitteredDeadReckoning"]


def test_a_broken_plugin_affects_only_its_own_entries(tmp_path, monkeypatch, capsys):
    site = tmp_path / "site"
    dist = site / "broken_plugin-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[fastslam_bench.estimators]\nbroken = no_such_module_xyz:Thing\n")
    monkeypatch.syspath_prepend(str(site))
    assert main(["info", "--estimators"]) == 0
    lines = capsys.readouterr().out.splitlines()
    bad = [ln for ln in lines if ln.startswith("broken ")]
    assert len(bad) == 1 and "NOT AVAILABLE" in bad[0] and "no_such_module_xyz" in bad[0]
    assert any(ln.startswith("deadreckoning") for ln in lines)
    ok = write_sweep(tmp_path / "ok.toml", "ok", seeds=1, regimes=({"name": "nominal"},),
                     estimators=[{"name": "deadreckoning"}])
    assert load_sweep(ok).estimators[0].name == "deadreckoning"
    broken = write_sweep(tmp_path / "b.toml", "b", seeds=1, regimes=({"name": "nominal"},),
                         estimators=[{"name": "deadreckoning"}, {"name": "broken"}])
    with pytest.raises(ConfigError) as e:
        load_sweep(broken)
    assert "estimators[1]" in str(e.value) and "no_such_module_xyz" in str(e.value)


def test_run_external_on_one_log(tmp_path, small_log, c_program, capsys):
    from datasets import load_estimate, save_log

    log = save_log(small_log, tmp_path / "log.npz")
    cmd = json.dumps(_cmd(c_program))
    assert main(["run", "external", str(log), "-o", str(tmp_path / "e.npz"), "--set", f"command={cmd}"]) == 0
    est = load_estimate(tmp_path / "e.npz")
    assert est.estimator == "external" and est.info["resources"]["wall_time_s"] > 0
    capsys.readouterr()
    bad = json.dumps(_cmd(c_program, "crash"))
    assert main(["run", "external", str(log), "-o", str(tmp_path / "f.npz"), "--set", f"command={bad}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exited with status 3" in err[0] and not (tmp_path / "f.npz").exists()


def test_memory_limit_stops_a_program_that_takes_too_much(tmp_path, small_log, capsys):
    from datasets import save_log

    log = save_log(small_log, tmp_path / "log.npz")
    hog = json.dumps([sys.executable, "-S", "-c", "bytearray(2 << 30)"])
    assert main(["run", "external", str(log), "-o", str(tmp_path / "e.npz"), "--set", f"command={hog}",
                 "--set", "memory_mb=300"]) == 2
    assert "MemoryError" in capsys.readouterr().err


ALLOC = ("import sys, time\nb = bytearray({mb} << 20)\nb[::4096] = bytes(len(b[::4096]))\n"
         "b[::4096] = b'x' * len(b[::4096])\ntime.sleep(0.6)\n")


def test_peak_memory_is_that_of_the_program_tree(tmp_path, small_log):
    """A program of 60 MB that starts a child of 60 MB: the tree's peak, not the suite's own memory."""
    from validation.external import External
    from validation.runner import run_configured

    (tmp_path / "child.py").write_text(ALLOC.format(mb=60))
    (tmp_path / "parent.py").write_text(
        "import subprocess, sys\n"
        f"c = subprocess.Popen([sys.executable, '-S', {str(tmp_path / 'child.py')!r}])\n"
        + ALLOC.format(mb=60) + "c.wait()\nopen(sys.argv[2] + '/poses.csv', 'w').write('step,x,y,theta\\n')\n")
    est = External((sys.executable, "-S", str(tmp_path / "parent.py"), "{log}", "{out}"))
    with pytest.raises(Exception, match="step 0 of epochs.csv is missing") as e:
        run_configured("external", est, small_log, np.random.default_rng(0))
    peak = e.value.resources["peak_rss_mb"]
    assert 120 <= peak < 400, peak
