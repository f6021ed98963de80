"""The one home of how numbers are written: in text (tables, reports, the gate) and in JSON.

* :func:`fmt`: a number for people: 3 significant digits, "n/a" for NaN (undefined), "inf" / "-inf"
  for infinities (an infinite NEES is overconfidence, not missing data).
* :func:`json_number`: a float for JSON documents the suite writes (``claims.json``, gate references,
  ``gate.json``): NaN -> ``null``, +-inf -> the strings ``"inf"`` / ``"-inf"``; :func:`from_json_number`
  reads them back.
* :func:`plain`: numpy values to plain Python, recursively (floats kept exactly; non-finite floats
  left as floats, for the store's result files, which use JSON's ``NaN``/``Infinity`` tokens).
"""

from __future__ import annotations

import math

import numpy as np

from datasets.logfile import json_tree


def fmt(x, digits: int = 3) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


def json_number(x):
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def from_json_number(x) -> float:
    if x is None:
        return math.nan
    return float(x)


def plain(obj):
    """Numpy values to plain Python for JSON (floats kept exactly, NaN/inf as floats)."""
    return json_tree(obj, _plain_leaf)


def _plain_leaf(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
