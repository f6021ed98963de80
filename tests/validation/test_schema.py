"""The one schema: compute_metrics returns exactly its metrics in its order, the failed row carries
every metric at its failure value, and the tables' columns are the schema's; the claims registry picks
up a new entry without any other change."""

from __future__ import annotations

import numpy as np
import pandas as pd

from validation import metrics as schema
from validation.judge import claims as C
from validation.metrics import compute_metrics
from validation.rundir.store import runs_frame
from validation.runner import run_estimator


def test_compute_metrics_returns_the_schema_in_order(log_small):
    est = run_estimator("deadreckoning", {}, log_small.head(200), np.random.default_rng(0))
    scalars = compute_metrics(log_small.head(200), est).scalars
    assert list(scalars) == list(schema.COMPUTED)


def test_failed_row_and_table_columns():
    base = {"task_id": "t", "trial": 0, "seed_index": 0, "root_seed": 1, "estimator": "x", "label": "x"}
    row = schema.failed_row(base, "boom")
    assert row["status"] == "failed" and row["error"] == "boom"
    for k, m in schema.METRICS.items():
        assert row[k] is m.failed or (row[k] != row[k] and m.failed != m.failed)  # NaN is NaN
    df = runs_frame([row])
    assert list(df.columns[: len(schema.RUN_COLUMNS)]) == list(schema.RUN_COLUMNS)
    assert set(schema.CLI_METRICS) <= set(schema.METRICS)
    assert all(schema.METRICS[k].error for k in schema.ERROR_METRICS)


def test_a_registered_claim_is_evaluated_and_appending_keeps_the_others(monkeypatch):
    from bench_synthetic import synthetic_tables

    runs, series = synthetic_tables(np.random.default_rng(3), n_seeds=6, n_epochs=10,
                                    regimes=["nominal", "very_high_motion"])
    before = C.evaluate(runs, series, seed=5)
    extra = C.Claim("99", "a test claim", "nothing",
                    lambda ctx, rng, claim: [claim.result(C.HOLDS, estimate=float(rng.random()))])
    monkeypatch.setitem(C.CLAIMS, "99", extra)
    after = C.evaluate(runs, series, seed=5)
    assert [r.id for r in after][:-1] == [r.id for r in before] and after[-1].id == "99"
    for a, b in zip(before, after, strict=False):
        assert a.as_dict() == b.as_dict()
    empty = C.evaluate(pd.DataFrame(columns=runs.columns), None)
    assert [r.id for r in empty] == list(C.CLAIMS) and all(r.verdict == C.NOT_TESTED for r in empty)
