"""Every generated hostile case is refused: exit 2, one stderr line, no traceback, nothing written,
inputs untouched. Resource cases run in a forked child under a memory limit (RLIMIT_AS) and a
timeout; the 3 GB deflate bombs take long to build and run only in the slow profile."""

from __future__ import annotations

import hostile_cases as hc
import pytest


def _param(c):
    return pytest.param(c, id=c.id, marks=[pytest.mark.slow] if c.slow else [])


@pytest.mark.parametrize("case", [_param(c) for c in hc.CASES if not c.resource])
def test_refused_in_process(case, fixtures, tmp_path):
    o = hc.run_case(case, fixtures, tmp_path)
    assert o.verdict() == "ok", (o.status, o.stderr[-2000:], o.changed)


@pytest.mark.parametrize("case", [_param(c) for c in hc.CASES if c.resource])
def test_refused_under_memory_limit(case, fixtures, tmp_path):
    o = hc.run_case(case, fixtures, tmp_path)
    assert o.verdict() == "ok", (o.status, o.stderr[-2000:], o.changed)


def test_the_memory_limit_bites(monkeypatch):
    """Negative control: the limit is real (an allocation of 4 GiB fails in the child)."""
    import numpy as np

    def hungry(argv):
        np.ones(1 << 29)
        return 0, "", False

    monkeypatch.setattr(hc, "run_inprocess", hungry)
    status, _, tb = hc.run_limited([])
    assert status == "memory" and tb


def test_the_timeout_bites(monkeypatch):
    """Negative control: a child that never finishes is killed and reported as a timeout."""
    import time

    monkeypatch.setattr(hc, "run_inprocess", lambda argv: time.sleep(60))
    assert hc.run_limited([], timeout=0.5)[0] == "timeout"


def test_the_command_lines_limits_restate_datasets_limits():
    """validation/cli/_limits.py restates datasets.limits (so that --help needs no numpy): they agree."""
    from datasets import limits
    from validation.cli import _limits

    for name in ("MAX_SIGMA", "DT_RANGE", "SCALE_RANGE", "MAX_SEED", "MAX_STEPS", "MAX_PARTICLES"):
        assert getattr(_limits, name) == getattr(limits, name), name
