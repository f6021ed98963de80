"""The GitHub workflow runs the same commands as the README and .ci/after-tests."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WORKFLOW = ROOT / ".github" / "workflows" / "fastslam-bench.yml"
AFTER = ROOT / ".ci" / "after-tests"


def readme_block(marker: str) -> str:
    """The bash block that follows ``<!-- marker -->`` in the README (as .ci/run extracts it)."""
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {marker} -->\s*```bash\n(.*?)\n```", text, re.S)
    assert m, f"README.md has no bash block after <!-- {marker} -->"
    return m.group(1).strip()


def _load_yaml(text: str):
    try:
        import yaml
    except ImportError:  # pragma: no cover - PyYAML comes with the test extra (dask, evo)
        return None
    return yaml.safe_load(text)


def run_lines(text: str) -> dict[str, list[str]]:
    """job name -> the ``run:`` commands of its steps (PyYAML if present, else a small regex parser)."""
    doc = _load_yaml(text)
    if doc is not None:
        return {name: [s["run"].strip() for s in job.get("steps", []) if "run" in s]
                for name, job in doc["jobs"].items()}
    jobs, current = {}, None
    for line in text.splitlines():
        m = re.match(r"^  ([A-Za-z0-9_-]+):\s*$", line)
        if m:
            current = m.group(1)
            jobs[current] = []
            continue
        m = re.match(r"^\s+(?:- )?run:\s*(.+)$", line)
        if m and current:
            jobs[current].append(m.group(1).strip())
    return jobs


def steps(text: str, job: str) -> list[dict]:
    doc = _load_yaml(text)
    return doc["jobs"][job]["steps"] if doc is not None else []


@pytest.fixture(scope="module")
def workflow():
    return WORKFLOW.read_text()


def test_workflow_triggers(workflow):
    doc = _load_yaml(workflow)
    if doc is None:
        assert re.search(r"^on:", workflow, re.M) and "schedule:" in workflow and "cron:" in workflow
        return
    on = doc.get("on", doc.get(True))  # YAML 1.1 reads a bare `on` key as True
    assert "push" in on and "schedule" in on and on["schedule"][0]["cron"]


def test_push_job_runs_the_readme_test_command_then_after_tests(workflow):
    runs = run_lines(workflow)["test"]
    test_cmd = readme_block("test-command")
    assert test_cmd in runs, f"workflow test job does not run the README's test command {test_cmd!r}"
    assert ".ci/after-tests" in runs
    assert runs.index(test_cmd) < runs.index(".ci/after-tests")


def test_after_tests_runs_the_ci_sweep_and_gate():
    assert AFTER.is_file() and os.access(AFTER, os.X_OK), ".ci/after-tests must be an executable script"
    text = AFTER.read_text()
    assert text.startswith("#!")
    assert re.search(r"\.venv/bin/fastslam-bench sweep --profile ci -o \S+", text)
    assert re.search(r"\.venv/bin/fastslam-bench gate \S+ --reference validation/reference/ci\.json", text)
    assert (ROOT / "validation" / "reference" / "ci.json").is_file()
    assert ".ci/after-tests" in (ROOT / ".ci" / "run").read_text()


def test_nightly_job_runs_the_nightly_sweep_report_artifact_and_gate(workflow):
    runs = run_lines(workflow)["nightly"]
    joined = "\n".join(runs)
    sweep = re.search(r"fastslam-bench sweep --profile nightly -o (\S+)", joined)
    assert sweep, "nightly job does not run the nightly profile"
    out = sweep.group(1)
    assert re.search(rf"fastslam-bench report {re.escape(out)} -o {re.escape(out)}/report", joined)
    assert re.search(rf"fastslam-bench gate {re.escape(out)} --reference \S+", joined)
    uploads = [s for s in steps(workflow, "nightly") if "upload-artifact" in str(s.get("uses", ""))]
    if _load_yaml(workflow) is not None:
        assert uploads and uploads[0]["with"]["path"] == f"{out}/report"
    else:
        assert "upload-artifact" in workflow
    install = readme_block("test-command").split(" && .venv/bin/python -m pytest")[0]
    assert install in runs, "the nightly job installs the suite as the README does"


def test_main_job_matches_the_readme_main_command(workflow):
    main_cmd = readme_block("main-command")
    if "fastslam-bench demo" not in main_cmd:
        pytest.xfail("the README's main command is not yet the demo (the lead switches it)")
    assert main_cmd in run_lines(workflow)["test"], "the workflow does not run the README's main command"
