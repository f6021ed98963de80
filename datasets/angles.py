"""The one angle-wrapping function of the suite.

Every angle difference (heading errors, bearing innovations, ...) goes through :func:`wrap_angle`,
which maps to the half-open interval [-pi, pi).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(a):
    """Wrap angle(s) to [-pi, pi). Works on scalars and arrays; returns the same kind."""
    out = np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi
    if np.ndim(out) == 0:
        return float(out)
    return out


def circular_mean(angles, weights=None, axis=None):
    """Weighted mean of angles on the circle (atan2 of the mean sine and cosine)."""
    angles = np.asarray(angles, dtype=float)
    if weights is None:
        s = np.mean(np.sin(angles), axis=axis)
        c = np.mean(np.cos(angles), axis=axis)
    else:
        w = np.asarray(weights, dtype=float)
        s = np.sum(w * np.sin(angles), axis=axis) / np.sum(w, axis=axis)
        c = np.sum(w * np.cos(angles), axis=axis) / np.sum(w, axis=axis)
    return np.arctan2(s, c)
