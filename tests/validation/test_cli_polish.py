"""The command line feels finished: --version, examples in every verb's --help, a --help that imports no
numerical library, shell completion, the profiles in sweep --help, the README's Python API example runs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from validation.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "pandas", "scipy", "gtsam", "matplotlib", "pyarrow", "duckdb", "dask")


def _env(**extra):
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra)


def _verbs():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


def test_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert re.match(r"fastslam-bench \S+", out)


def test_every_verb_help_has_an_example():
    verbs = _verbs()
    assert {"metrics", "export", "sweep", "gate", "collect", "report", "run", "simulate"} <= set(verbs)
    for name, p in verbs.items():
        text = p.format_help()
        assert "examples:" in text and f"fastslam-bench {name}" in text.split("examples:")[1], name


def test_sweep_help_lists_the_profiles():
    from validation.profiles import list_profiles

    text = _verbs()["sweep"].format_help()
    for name in list_profiles():
        assert re.search(rf"^  {name}\s", text, re.M), name


def test_help_imports_no_numerical_library():
    """The parser is built from every verb module: none may import a heavy library at its top (the time
    it takes is measured by benchmarks/bench_cli_startup.py, not here)."""
    code = ("import sys\nfrom validation.cli import main\nmain(['--help'])\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code], env=_env(), cwd=ROOT, capture_output=True, text=True,
                       check=True)
    assert "usage: fastslam-bench" in r.stdout
    assert r.stderr.strip().splitlines()[-1:] in ([], [""]), r.stderr


def test_constants_repeated_in_the_cli_agree():
    import datasets.mrclam as mrclam
    from validation.cli import export as cli_export
    from validation.cli import metrics as cli_metrics
    from validation.cli import mrclam as cli_mrclam
    from validation.metrics import DEFAULT_DIVERGENCE_THRESHOLD
    from validation.present.export import FORMATS

    assert cli_export.FORMATS == FORMATS
    from validation.profiles import load_profile

    # metrics' default divergence threshold is the demo's (and the default course's profiles'), so they agree
    assert cli_metrics.DEFAULT_DIVERGENCE_THRESHOLD_HELP == load_profile("demo").divergence_threshold
    assert DEFAULT_DIVERGENCE_THRESHOLD > 0
    assert (cli_mrclam.DEFAULT_DT, cli_mrclam.DEFAULT_OBSERVE_EVERY) == (mrclam.DEFAULT_DT,
                                                                         mrclam.DEFAULT_OBSERVE_EVERY)


def test_shell_completion(tmp_path):
    pytest.importorskip("argcomplete")
    out = tmp_path / "completions"
    line = "fastslam-bench sw"
    code = "import sys\nfrom validation.cli import main\nsys.exit(main())\n"
    env = _env(_ARGCOMPLETE="1", _ARGCOMPLETE_IFS="\n", COMP_LINE=line, COMP_POINT=str(len(line)),
               _ARGCOMPLETE_STDOUT_FILENAME=str(out), _ARGCOMPLETE_SUPPRESS_SPACE="0")
    subprocess.run([sys.executable, "-c", code, "x"], env=env, cwd=ROOT, capture_output=True, text=True)
    assert out.read_text().split() == ["sweep"]
    line = "fastslam-bench sweep --pro"
    env.update(COMP_LINE=line, COMP_POINT=str(len(line)))
    subprocess.run([sys.executable, "-c", code, "x"], env=env, cwd=ROOT, capture_output=True, text=True)
    assert "--profile" in out.read_text().split()


def test_readme_python_api_example_runs(tmp_path, monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md (Python API)", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert "ATE" in out and "RPE over 10 epochs" in out and "deadreckoning" in out
    assert (tmp_path / "out" / "smoke" / "runs.parquet").is_file()
