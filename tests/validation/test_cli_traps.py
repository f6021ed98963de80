"""The command line without traps, each as a new user met it: export and info of a log without truth, shell
completion through argcomplete's own protocol, history add before and after the gate, history report of an unknown
profile, a closed pipe, a light `run --help`, report --help naming summary.md, the environment in --help."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets import save_estimate, save_log
from validation.cli import main
from validation.runner import run_estimator

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def no_truth(tmp_path_factory):
    """A log without ground truth (Victoria Park, converted from the file inside the gtsam wheel) and an estimate."""
    d = tmp_path_factory.mktemp("notruth")
    assert main(["victoria", "-o", str(d / "log.npz"), "--duration", "200"]) == 0
    assert main(["run", "fastslam2", str(d / "log.npz"), "-o", str(d / "est.npz"), "--particles", "5"]) == 0
    return d


def _victoria_or(no_truth):
    return no_truth / "log.npz", no_truth / "est.npz"


@pytest.mark.parametrize("fmt", ["tum", "kitti"])
def test_export_of_a_log_without_truth_writes_the_estimate(no_truth, tmp_path, capsys, fmt):
    log, est = _victoria_or(no_truth)
    assert main(["export", str(log), str(est), "-o", str(tmp_path / "out"), "--format", fmt]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "out" / f"estimate.{fmt}").is_file()
    assert not (tmp_path / "out" / f"true.{fmt}").exists()
    assert "no ground truth" in out and f"true.{fmt}" in out


def test_info_of_a_log_without_truth(no_truth, capsys):
    assert main(["info", str(no_truth / "log.npz")]) == 0
    out = capsys.readouterr().out
    assert "true noise" not in out and "seed None" not in out and "no ground truth" in out


# ------------------------------------------------------------------------------------------- completion


def complete(line: str, tmp_path) -> list[str]:
    """What the shell would offer for ``line``, through argcomplete's own protocol (the _ARGCOMPLETE environment
    and file descriptors 8/9 the shell hook sets up), running the installed entry point's main."""
    out = tmp_path / "completions"
    env = dict(os.environ, _ARGCOMPLETE="1", _ARGCOMPLETE_IFS="\n", COMP_LINE=line, COMP_POINT=str(len(line)),
               _ARGCOMPLETE_STDOUT_FILENAME=str(out), _ARGCOMPLETE_SUPPRESS_SPACE="0", COMP_TYPE="9")
    code = "import sys\nfrom validation.cli import main\nsys.exit(main())\n"
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=60, pass_fds=())
    assert "Traceback" not in proc.stderr, proc.stderr
    return out.read_text().split("\n") if out.exists() else []


@pytest.mark.parametrize(("line", "expected"), [
    ("fastslam-bench simulate --regime ", {"nominal", "very_high_motion", "precise_sensor", "cluttered"}),
    ("fastslam-bench sweep --profile ", {"ci", "nightly", "paper", "demo"}),
    ("fastslam-bench history report --db h.duckdb -o x --profile ", {"ci", "nightly"}),
    ("fastslam-bench data fetch ", {"bailey-webmap", "mrclam-6", "victoria-park"}),
    ("fastslam-bench data path mr", {"mrclam-1", "mrclam-9"}),
    ("fastslam-bench run ", {"fastslam1", "fastslam2", "ekf", "smoother", "isam2", "deadreckoning"}),
    ("fastslam-bench run fastslam2 --resampler ", {"systematic", "residual"}),
    ("fastslam-bench simulate --course ", {"default", "bailey-webmap"}),
    ("fastslam-bench run --", {"--particles", "--resampler", "--weighting"}),
    ("fastslam-bench victoria --", {"--output", "--duration"}),
])
def test_completion_offers_the_suites_names(tmp_path, line, expected):
    got = {c.strip() for c in complete(line, tmp_path)}
    assert expected <= got, (line, sorted(got))
    if "--regime" in line or "--profile" in line:
        assert not any(c.endswith(("/", ".npz")) for c in got)  # choices, not file names


# ----------------------------------------------------------------------------------------------- history


def test_history_add_before_the_gate_warns_and_after_it_records_the_gate(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("history_tests", ROOT / "tests" / "validation" / "test_history.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from validation.cli.gate import run_gate
    from validation.history import load

    ref_dir = mod.synthetic_sweep(tmp_path / "ref", 0)
    ref = tmp_path / "ref.json"
    assert run_gate(ref_dir, ref, update=True) == 0
    d = mod.synthetic_sweep(tmp_path / "s1", 1)
    db = tmp_path / "h.duckdb"
    assert main(["history", "add", str(d), "--db", str(db)]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "not been gated" in err and "fastslam-bench gate" in err
    assert load(db)[0]["gate_passed"].isna().all()
    assert run_gate(d, ref) == 0
    capsys.readouterr()
    assert main(["history", "add", str(d), "--db", str(db)]) == 0
    out, err = capsys.readouterr()
    assert "recorded the gate's result" in out and "warning" not in err
    assert bool(load(db)[0]["gate_passed"].iloc[0]) is True
    assert len(load(db)[0]) == 1
    # unknown profile: exit 2, one line naming what the history holds, nothing written
    assert main(["history", "report", "--db", str(db), "-o", str(tmp_path / "trends"), "--profile", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nosuch" in err and "ci" in err
    assert not (tmp_path / "trends").exists()


# -------------------------------------------------------------------------------------- pipes and help


def test_a_closed_pipe_is_not_an_error(tmp_path, log_small):
    save_log(log_small, tmp_path / "log.npz")
    est = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    save_estimate(est, tmp_path / "est.npz")
    cmd = [sys.executable, "-m", "validation.cli", "metrics", str(tmp_path / "log.npz"), str(tmp_path / "est.npz"),
           "--json", "--stats"]
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written (`| head` after its lines, at worst)
    proc = subprocess.run(cmd, stdout=w, stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=120)
    os.close(w)
    assert "Broken pipe" not in proc.stderr and "Traceback" not in proc.stderr and proc.stderr == ""
    assert proc.returncode == 141


def test_run_help_imports_no_scipy():
    code = ("import sys\nfrom validation.cli import main\n"
            "import contextlib, io\nwith contextlib.redirect_stdout(io.StringIO()) as f:\n"
            "    code = main(['run', '--help'])\n"
            "assert code == 0 and 'particles' in f.getvalue()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'gtsam', 'matplotlib', 'pandas')))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_report_help_names_summary_md(capsys):
    assert main(["report", "--help"]) == 0
    out = capsys.readouterr().out
    assert "summary.md" in out and "report.md" not in out


def test_environment_variables_are_in_the_help(capsys):
    from datasets import catalog

    assert main(["data", "--help"]) == 0
    out = capsys.readouterr().out
    for var in (catalog.CACHE_ENV, catalog.PATH_ENV, catalog.MIRROR_ENV, "FASTSLAM_BENCH_REQUIRE_DATA"):
        assert var in out
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "environment:" in out and catalog.PATH_ENV in out and "DASK_SCHEDULER_ADDRESS" in out


def test_metrics_default_divergence_threshold_is_the_demos(capsys):
    from validation.cli import metrics as cli_metrics
    from validation.profiles import load_profile

    assert cli_metrics.DEFAULT_DIVERGENCE_THRESHOLD_HELP == load_profile("demo").divergence_threshold
    assert main(["metrics", "--help"]) == 0
    assert f"default {load_profile('demo').divergence_threshold:g}" in capsys.readouterr().out


def test_json_of_the_completion_free_parser_is_unchanged():
    """Building the parser (no _ARGCOMPLETE) attaches no completer: ordinary commands import nothing for it."""
    from validation.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "verb")
    assert all(getattr(a, "completer", None) is None for a in sub.choices["simulate"]._actions)
    json.dumps([a.dest for a in sub.choices["simulate"]._actions])


def test_threshold_dependent_text_names_a_single_threshold_once():
    """Not "does not hold at 12.5-12.5 m" nor "holds in [50, 50] m"."""
    from validation.judge.claims.verdicts import Robust

    r = Robust("threshold-dependent", 25.0, ((12.5, "does not hold"), (25.0, "inconclusive"), (50.0, "holds")),
               (50.0, 50.0))
    text = r.text("threshold", " m")
    assert "12.5-12.5" not in text and "[50, 50]" not in text
    assert "does not hold at 12.5 m" in text and "threshold = 50 m" in text
