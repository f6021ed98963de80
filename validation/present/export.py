"""Trajectories in the TUM format, for evo and other trajectory tools.

One line per epoch: ``timestamp tx ty tz qx qy qz qw`` with timestamp = control step x dt (seconds),
``tz = 0`` and the unit quaternion of a rotation by the heading about z:
``(qx, qy, qz, qw) = (0, 0, sin(phi/2), cos(phi/2))``. Numbers are written with 17 significant digits,
so the files reproduce the poses exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets import Estimate, Log
from datasets.files import write_text_atomic

FORMATS = ("tum",)


def tum_lines(times, poses) -> str:
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    half = 0.5 * poses[:, 2]
    rows = np.column_stack([times, poses[:, 0], poses[:, 1], np.zeros(len(times)), np.zeros(len(times)),
                            np.zeros(len(times)), np.sin(half), np.cos(half)])
    return "".join(" ".join(f"{v:.17g}" for v in r) + "\n" for r in rows)


def write_tum(path, times, poses) -> Path:
    write_text_atomic(path, "# timestamp tx ty tz qx qy qz qw\n" + tum_lines(times, poses))
    return Path(path)


def export_tum(log: Log, est: Estimate, out_dir) -> tuple[Path, Path]:
    """Write ``true.tum`` (the true poses at the estimate's epochs) and ``estimate.tum`` into ``out_dir``."""
    out = Path(out_dir)
    epochs = np.asarray(est.epochs)
    times = epochs * log.dt
    true_path = write_tum(out / "true.tum", times, log.true_poses[epochs])
    est_path = write_tum(out / "estimate.tum", times, est.pose_mean)
    return true_path, est_path
