"""The committed gate references hold what is gated: every gated metric of the registry in every entry,
and the calibration (without it the wall time is not gated). What a reference is known to lack is
listed in EXPECTED_MISSING; the test fails when the list is wrong either way, so a regenerated
reference makes it fail until its line is cleared."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from validation.judge.gate import load_reference
from validation.metrics import GATED

REFERENCES = Path(__file__).resolve().parents[2] / "validation" / "reference"
#: reference file -> what it lacks (gated metrics, "calibration_s"); a reference regenerated from a
#: sweep (``gate DIR --reference FILE --update``) lacks nothing
EXPECTED_MISSING: dict[str, set] = {}


def _missing(doc: dict) -> set:
    out = {name for name in GATED for e in doc["entries"] if name not in e}
    if not doc.get("calibration_s"):
        out.add("calibration_s")
    return out


@pytest.mark.parametrize("name", sorted(p.name for p in REFERENCES.glob("[!.]*.json")))  # not the guard's record
def test_committed_reference_covers_every_gated_metric(name):
    doc = load_reference(REFERENCES / name)
    assert doc["entries"]
    assert _missing(doc) == EXPECTED_MISSING.get(name, set()), (
        f"{name} lacks {sorted(_missing(doc))}; expected {sorted(EXPECTED_MISSING.get(name, set()))}")


def test_ci_reference_is_one_of_the_checked():
    assert (REFERENCES / "ci.json").is_file() and "ci.json" not in EXPECTED_MISSING
    assert set(EXPECTED_MISSING) <= {p.name for p in REFERENCES.glob("[!.]*.json")}
    assert json.loads((REFERENCES / "ci.json").read_text())["sweep"] == "ci"
