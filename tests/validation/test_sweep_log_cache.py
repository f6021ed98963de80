"""A worker reads each log once while the file stays the same: the cached log is read-only, a log made
again is read again, and the cache holds at most LOG_CACHE logs."""

from __future__ import annotations

import numpy as np
import pytest

from datasets import get_regime, save_log, simulate
from validation.sweep import tasks


@pytest.fixture
def two_logs(tmp_path, tools, monkeypatch):
    monkeypatch.setattr(tasks, "_logs", type(tasks._logs)())
    paths = []
    for seed in (1, 2):
        log = simulate(tools.small_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(seed), seed=seed)
        paths.append(save_log(log, tmp_path / f"l{seed}.npz"))
    return paths


def test_same_file_same_object_read_only(two_logs):
    a = tasks.cached_log(two_logs[0])
    assert tasks.cached_log(two_logs[0]) is a
    with pytest.raises(ValueError, match="read-only"):
        a.controls[0, 0] = 1.0
    assert tasks.cached_log(two_logs[1]) is not a
    assert tasks.cached_log(two_logs[0]) is a  # two logs fit


def test_a_log_made_again_is_read_again(two_logs, tools):
    a = tasks.cached_log(two_logs[0])
    other = simulate(tools.small_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(9), seed=9)
    save_log(other, two_logs[0])  # atomic replace: a new inode
    b = tasks.cached_log(two_logs[0])
    assert b is not a and b.sha256 == other.sha256 != a.sha256


def test_at_most_log_cache_logs_are_kept(two_logs, tmp_path, tools, monkeypatch):
    monkeypatch.setattr(tasks, "LOG_CACHE", 1)
    a = tasks.cached_log(two_logs[0])
    tasks.cached_log(two_logs[1])
    assert len(tasks._logs) == 1 and tasks.cached_log(two_logs[0]) is not a
