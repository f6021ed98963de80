"""The needs_data marker: a missing dataset skips, or fails with FASTSLAM_BENCH_REQUIRE_DATA=1."""

from __future__ import annotations

import pytest

pytest_plugins = ["pytester"]

CONFTEST = (__import__("pathlib").Path(__file__).parent / "conftest.py").read_text()

TEST = """
import pytest

@pytest.mark.needs_data
def test_wants_data():
    pytest.skip("dataset X not found at /nowhere")

def test_ordinary_skip():
    pytest.skip("not applicable")

def test_webmap(webmap_path):
    pass
"""


@pytest.mark.parametrize("required", [False, True])
def test_missing_data_skips_or_fails(pytester, monkeypatch, required):
    pytester.makeconftest(CONFTEST.replace('Path(__file__).resolve().parents[1] / ".." / "shared" / "data"',
                                           'Path("/nonexistent-shared-data")'))
    pytester.makeini("[pytest]\nmarkers =\n    needs_data: x\n    slow: y\n")
    pytester.makepyfile(test_it=TEST)
    if required:
        monkeypatch.setenv("FASTSLAM_BENCH_REQUIRE_DATA", "1")
    else:
        monkeypatch.delenv("FASTSLAM_BENCH_REQUIRE_DATA", raising=False)
    res = pytester.runpytest("-p", "no:cacheprovider")
    if required:
        # the skip in a fixture fails at setup (an error), the ordinary skip stays a skip
        res.assert_outcomes(failed=1, errors=1, skipped=1)
        res.stdout.fnmatch_lines(["*FASTSLAM_BENCH_REQUIRE_DATA=1 and a needs_data test skipped*"])
    else:
        res.assert_outcomes(skipped=3)
