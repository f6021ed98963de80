"""The foundation verbs of the command line (simulate, info), called in-process.

Bad input of every kind must give exit status 2, exactly one line on stderr and no traceback.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sweeps import write_course

from datasets import load_log
from validation.cli import main


@pytest.fixture(scope="module")
def small_course_json(tools, tmp_path_factory):
    return write_course(tmp_path_factory.mktemp("course") / "small.json", tools.small_course())


def run_cli(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_simulate_then_info(capsys, tmp_path, small_course_json):
    log_path = tmp_path / "a.npz"
    status, out, err = run_cli(capsys, "simulate", "--course", small_course_json, "--regime", "high_motion",
                               "--loops", 2, "--seed", 5, "-o", log_path)
    assert status == 0, err
    assert err == ""
    log = load_log(log_path)
    assert f"{log.n_steps} steps" in out and "regime high_motion" in out and "seed 5" in out
    assert log.header["seed"] == 5 and log.header["loops"] == 2 and log.header["course"] == "small_test"
    assert log.header["regime"]["name"] == "high_motion"

    status, out, err = run_cli(capsys, "info", log_path)
    assert status == 0 and err == ""
    scans = len(log.scan_steps)
    per_scan = np.bincount(np.searchsorted(log.scan_steps, log.obs_step), minlength=scans)
    expected_lines = {
        "course": "small_test",
        "steps": f"{log.n_steps}  ({log.n_steps * log.dt:.1f} s",
        "scans": f"{scans}  (every 8 steps)",
        "observations": f"{len(log.obs_step)}",
        "landmarks": f"{len(np.unique(log.obs_landmark))} seen of 12",
        "visible/scan": f"mean {per_scan.mean():.2f}, max {per_scan.max()}",
        "regime": "high_motion, seed 5",
        "true noise": "sigma_v 0.9 m/s, sigma_g 9 deg, sigma_r 0.1 m, sigma_b 1 deg",
        "assumed": "sigma_v 0.9 m/s, sigma_g 9 deg",
    }
    lines = out.splitlines()
    for key, text in expected_lines.items():
        matching = [ln for ln in lines if ln.startswith(key)]
        assert matching and text in matching[0], f"{key!r}: expected {text!r} in {matching}\n{out}"

    status, out, _ = run_cli(capsys, "info", "--json", log_path)
    s = json.loads(out)
    assert status == 0
    assert s["steps"] == log.n_steps and s["scans"] == scans and s["observations"] == len(log.obs_step)
    assert s["visible_per_scan_mean"] == pytest.approx(per_scan.mean())
    assert s["visible_per_scan_max"] == per_scan.max()
    assert s["landmarks"] == 12 and s["course"] == "small_test"
    assert s["true_noise"]["sigma_g"] == pytest.approx(math.radians(9))


def test_simulate_is_reproducible_and_inflation_reaches_the_header(capsys, tmp_path, small_course_json):
    paths = []
    for name, extra in (("a", []), ("b", []), ("c", ["--inflation", "2"])):
        p = tmp_path / f"{name}.npz"
        status, _, err = run_cli(capsys, "simulate", "--course", small_course_json, "--seed", 3, "-o", p, *extra)
        assert status == 0, err
        paths.append(p)
    a, b, c = (load_log(p) for p in paths)
    assert a.sha256 == b.sha256
    np.testing.assert_array_equal(a.controls, c.controls)
    assert c.assumed_noise.sigma_r == pytest.approx(2 * a.true_noise.sigma_r)


def test_default_course_is_the_default(capsys, tmp_path):
    p = tmp_path / "d.npz"
    status, out, err = run_cli(capsys, "simulate", "-o", p)
    assert status == 0, err
    log = load_log(p)
    assert log.header["course"] == "default" and log.n_steps == 10457 and log.header["seed"] == 0


def _corrupt_files(tmp_path):
    text = tmp_path / "text.npz"
    text.write_text("not a log\n")
    npy = tmp_path / "array.npy"
    np.save(npy, np.zeros(3))
    bad_course = tmp_path / "course.json"
    bad_course.write_text('{"landmarks": [[1, 2]]}')
    nan_course = tmp_path / "nan.json"
    nan_course.write_text('{"landmarks": [[1, NaN]], "waypoints": [[5, 5]]}')
    binary_course = tmp_path / "bin.json"
    binary_course.write_bytes(b"\xff\xfe\x00")
    txt_course = tmp_path / "course.txt"
    txt_course.write_text("x")
    return {"text": text, "npy": npy, "bad_course": bad_course, "nan_course": nan_course,
            "binary_course": binary_course, "txt_course": txt_course}


#: case | command line (split at spaces; each word formatted with the files of ``bad_files``) | what the
#: one error line must name
BAD = [tuple(cell.strip() for cell in row.split("|")) for row in """
missing log           | info {d}/missing.npz                           | no such file
text log              | info {text}                                    | text.npz
npy log               | info {npy}                                     | array.npy
directory log         | info {d}                                       | {d}
truncated log         | info {cut}                                     | cut.npz
nan in log            | info {nan_log}                                 | field 'obs_range'
unknown regime        | simulate --regime stormy -o {d}/x.npz          | stormy
unknown course        | simulate --course atlantis -o {d}/x.npz        | atlantis
course missing key    | simulate --course {bad_course} -o {d}/x.npz    | field 'waypoints'
course non-finite     | simulate --course {nan_course} -o {d}/x.npz    | field 'landmarks'
course binary         | simulate --course {binary_course} -o {d}/x.npz | bin.json
course wrong type     | simulate --course {txt_course} -o {d}/x.npz    | course.txt
loops zero            | simulate --loops 0 -o {d}/x.npz                | --loops
loops negative        | simulate --loops -3 -o {d}/x.npz               | --loops
loops not int         | simulate --loops two -o {d}/x.npz              | --loops
seed not int          | simulate --seed 1.5 -o {d}/x.npz               | --seed
inflation nan         | simulate --inflation nan -o {d}/x.npz          | inflation
inflation negative    | simulate --inflation -1 -o {d}/x.npz           | inflation
output is a directory | simulate -o {d}                                | is a directory
missing output        | simulate                                       | -o
unknown option        | simulate --speed 3 -o {d}/x.npz                | --speed
unknown info option   | info --verbose {d}/x.npz                       | --verbose
unknown verb          | teleport                                       | teleport
no verb               |                                                | VERB
info without log      | info                                           | log
""".strip().splitlines()]


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory, log_small):
    from datasets import save_log

    d = tmp_path_factory.mktemp("bad")
    files = _corrupt_files(d)
    good = save_log(log_small, d / "good.npz")
    cut = d / "cut.npz"
    cut.write_bytes(good.read_bytes()[:5000])
    a = log_small.arrays()
    a["obs_range"] = a["obs_range"].copy()
    a["obs_range"][2] = np.nan
    nan_log = d / "nan_log.npz"
    with open(nan_log, "wb") as f:
        np.savez(f, **a)
    return {"d": d, "cut": cut, "nan_log": nan_log, **files}


@pytest.mark.parametrize("what,argv,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_status_2_and_one_line(capsys, bad_files, what, argv, needle):
    argv = [a.format(**bad_files) for a in argv.split()]
    status, out, err = run_cli(capsys, *argv)
    assert status == 2, f"{what}: status {status}, stderr {err!r}"
    assert out == "", out
    lines = err.splitlines()
    assert len(lines) == 1, f"{what}: expected one stderr line, got {len(lines)}:\n{err}"
    assert "Traceback" not in err
    assert lines[0].startswith("fastslam-bench")
    assert "error:" in lines[0]
    assert needle.format(**bad_files) in lines[0], f"{what}: {needle!r} not in {lines[0]!r}"
    assert not (bad_files["d"] / "x.npz").exists()
    assert not [p for p in bad_files["d"].iterdir() if p.name.endswith(".tmp")], "temporary file left behind"


def test_help_is_status_0(capsys):
    status, out, _ = run_cli(capsys, "--help")
    assert status == 0 and "simulate" in out and "info" in out
