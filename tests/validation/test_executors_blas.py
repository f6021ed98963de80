"""Every executor runs its tasks with one BLAS thread (a sweep's parallelism is its workers), and the
in-process executor gives the caller back its own BLAS threads."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from validation.sweep.executors import LocalExecutor, SerialExecutor


def blas_threads(_item) -> list[int]:
    """The thread counts of the BLAS pools loaded in the process this runs in."""
    import numpy as np

    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS is loaded
    return sorted({p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"})


def test_tasks_run_with_one_blas_thread_on_every_local_executor():
    if not blas_threads(None):
        pytest.skip("no BLAS pool that threadpoolctl can see")
    before = blas_threads(None)
    for ex in (SerialExecutor(), LocalExecutor(2)):
        try:
            out = [r for _, r, e in ex.run(blas_threads, range(4)) if e is None]
        finally:
            ex.close()
        assert out and all(r == [1] for r in out), (ex.describe(), out)
    assert blas_threads(None) == before  # the in-process executor restored the caller's setting
