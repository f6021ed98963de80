"""Test helpers for sweeps: a course file, a sweep file written from Python values, and the FS1/FS2
swap (a negative control: the claims that compare them must flip)."""

from __future__ import annotations

import json
from pathlib import Path

#: the two regimes most sweep tests use: the nominal one and an inline one with 3x motion noise
NOMINAL_AND_SHAKY = ({"name": "nominal"}, {"name": "shaky", "motion_scale": 3.0})


def write_course(path, course) -> Path:
    """``course`` (a datasets.Course) as a course JSON file at ``path``."""
    path = Path(path)
    path.write_text(json.dumps({"name": course.name, "landmarks": course.landmarks.tolist(),
                                "waypoints": course.waypoints.tolist(),
                                "landmark_ids": course.landmark_ids.tolist()}))
    return path


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str | Path):
        return json.dumps(str(v))
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def _table(d: dict) -> str:
    return "".join(f"{k} = {_value(v)}\n" for k, v in d.items())


def sweep_toml(name: str, *, estimators, regimes=NOMINAL_AND_SHAKY, source: dict | None = None, **top) -> str:
    """A sweep file: top-level keys ``name`` and ``top`` (e.g. course, seeds, root_seed), the
    ``[source]`` table if given, then ``[[regimes]]`` (none when ``regimes`` is empty) and
    ``[[estimators]]`` (dicts of keys; a list value is a grid axis)."""
    text = _table({"name": name, **top})
    if source is not None:
        text += "[source]\n" + _table(source)
    for r in regimes:
        text += "[[regimes]]\n" + _table(r)
    for e in estimators:
        text += "[[estimators]]\n" + _table(e)
    return text


def write_sweep(path, name: str, **kw) -> Path:
    path = Path(path)
    path.write_text(sweep_toml(name, **kw))
    return path


def swap_fs(runs, metrics, fs2_weightings=None):
    """A copy of ``runs`` with FS1's ``metrics`` given to FS2 and FS2's (marginal weighting) to FS1,
    trial by trial and particle count by particle count; ``fs2_weightings``: the FS2 rows that receive
    FS1's values (default every weighting)."""
    r = runs.copy()
    key = ["trial", "n_particles"]
    fs1 = runs[runs.estimator == "fastslam1"].set_index(key)[metrics]
    fs2 = runs[(runs.estimator == "fastslam2") & (runs.weighting == "marginal")].set_index(key)[metrics]
    for i, row in r.iterrows():
        k = (row.trial, row.n_particles)
        if row.estimator == "fastslam1" and k in fs2.index:
            r.loc[i, metrics] = fs2.loc[k].to_numpy()
        elif (row.estimator == "fastslam2" and (fs2_weightings is None or row.weighting in fs2_weightings)
              and k in fs1.index):
            r.loc[i, metrics] = fs1.loc[k].to_numpy()
    return r
