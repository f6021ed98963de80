"""The calibration file of a sweep directory: reading it and the unit of normalised wall time.

``DIR/calibration.json`` records, for each sweep run that had tasks to do, the wall time of one fixed
workload (:mod:`validation.sweep.calibration`) on every worker::

    {"schema": "fastslam-bench.calibration", "version": 1, "workload": {...},
     "runs": [{"started": ISO time, "executor": "...", "workers": N, "repeat": R,
               "jobs": [{"time_s": t, "host": h, "pid": p}, ...]}, ...]}

A resumed sweep appends a run (:func:`append_calibration`). :func:`calibration_seconds` is the median
over every job of every run, scaled to ``DEFAULT_REPEAT`` repetitions: the unit of the gate's
normalised wall time (``wall_time_s / calibration_seconds``).
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

CALIBRATION_SCHEMA = "fastslam-bench.calibration"
CALIBRATION_VERSION = 1
CALIBRATION_FILE = "calibration.json"
#: the workload's default size (repetitions); times of other sizes are scaled to it
DEFAULT_REPEAT = 4


def read_calibration(root) -> dict | None:
    path = Path(root) / CALIBRATION_FILE
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("schema") == CALIBRATION_SCHEMA else None


def append_calibration(root, run: dict) -> None:
    from datasets.files import write_text_atomic

    doc = read_calibration(root) or {"schema": CALIBRATION_SCHEMA, "version": CALIBRATION_VERSION, "runs": []}
    doc["runs"].append(run)
    write_text_atomic(Path(root) / CALIBRATION_FILE, json.dumps(doc, indent=1) + "\n")


def calibration_seconds(root_or_doc, repeat: int = DEFAULT_REPEAT) -> float:
    """Median workload time over every recorded job, scaled to ``repeat`` repetitions (NaN if none)."""
    doc = root_or_doc if isinstance(root_or_doc, dict) or root_or_doc is None else read_calibration(root_or_doc)
    if not doc:
        return float("nan")
    times = [j["time_s"] * repeat / max(int(r.get("repeat", repeat)), 1) for r in doc.get("runs", [])
             for j in r.get("jobs", []) if isinstance(j.get("time_s"), int | float) and j["time_s"] > 0]
    return float(statistics.median(times)) if times else float("nan")
