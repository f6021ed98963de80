"""Trajectory and graph files for other tools: TUM and KITTI (evo), g2o (GTSAM, g2o); TUM/KITTI reading.

* **TUM**: one line per epoch ``timestamp tx ty tz qx qy qz qw`` with timestamp = control step x dt
  (seconds), ``tz = 0`` and the unit quaternion of a rotation by the heading about z:
  ``(qx, qy, qz, qw) = (0, 0, sin(phi/2), cos(phi/2))``.
* **KITTI**: one line per epoch, the first three rows of the 4x4 pose matrix ``r11 r12 r13 tx r21 r22
  r23 ty r31 r32 r33 tz`` (the rotation by phi about z, tz = 0); KITTI poses carry no time, so a
  ``times.txt`` (one timestamp per line, the KITTI odometry convention) is written beside them.
* **g2o** (``graph.g2o``): the log's factor graph as the GTSAM smoother builds it (odometry between
  consecutive epochs with its body-frame covariance, one range-bearing factor per usable observation),
  in the dialect of ``gtsam.readG2o``: ``VERTEX_SE2 i x y phi`` for epoch index i, ``VERTEX_XY id x y``
  for landmark ``id`` of the log (gtsam reads it as ``gtsam.symbol('l', id)``), ``EDGE_SE2 i j dx dy
  dphi I11 I12 I13 I22 I23 I33`` (upper triangle of the information matrix) and ``BR i id bearing range
  sigma_bearing sigma_range``. The prior on the start pose is not written (g2o has no prior edge):
  anchor vertex 0 when optimising. Initial values: the estimate's poses and map if one is given and
  reports every epoch of the log, else dead reckoning (the smoother's own start).

Numbers are written with 17 significant digits, so the files reproduce the poses exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets import Estimate, Log
from datasets.files import write_text_atomic

FORMATS = ("tum", "kitti", "g2o")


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


def export_tum(log: Log, est: Estimate, out_dir) -> tuple[Path | None, Path]:
    """Write ``true.tum`` (the true poses at the estimate's epochs) and ``estimate.tum`` into ``out_dir``; a log
    without ground truth (real data) gives only ``estimate.tum`` and ``None`` for the truth's path."""
    out = Path(out_dir)
    epochs = np.asarray(est.epochs)
    times = epochs * log.dt
    true_path = write_tum(out / "true.tum", times, log.true_poses[epochs]) if log.has_truth else None
    est_path = write_tum(out / "estimate.tum", times, est.pose_mean)
    return true_path, est_path


# --------------------------------------------------------------------------------------------- KITTI


def kitti_lines(poses) -> str:
    poses = np.asarray(poses, dtype=float)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    z, o = np.zeros(len(poses)), np.ones(len(poses))
    rows = np.column_stack([c, -s, z, poses[:, 0], s, c, z, poses[:, 1], z, z, o, z])
    return "".join(" ".join(f"{v:.17g}" for v in r) + "\n" for r in rows)


def export_kitti(log: Log, est: Estimate, out_dir) -> tuple[Path | None, Path, Path]:
    """Write ``true.kitti``, ``estimate.kitti`` and ``times.txt`` (seconds) into ``out_dir``; without ground
    truth only the last two (and ``None`` for the truth's path)."""
    out = Path(out_dir)
    epochs = np.asarray(est.epochs)
    paths = (out / "true.kitti" if log.has_truth else None, out / "estimate.kitti", out / "times.txt")
    if paths[0] is not None:
        write_text_atomic(paths[0], kitti_lines(log.true_poses[epochs]))
    write_text_atomic(paths[1], kitti_lines(est.pose_mean))
    write_text_atomic(paths[2], "".join(f"{t:.17g}\n" for t in epochs * log.dt))
    return paths


# ----------------------------------------------------------------------------------------------- g2o


def g2o_text(log: Log, est: Estimate | None = None) -> tuple[str, dict]:
    """The g2o text of the log's factor graph and counts (see the module docstring)."""
    import gtsam

    from baselines import Smoother

    _, graph, values = Smoother().graph(log)
    epochs = np.asarray(log.epochs)
    use_est = est is not None and np.array_equal(np.asarray(est.epochs), epochs)
    lm_ids = np.asarray(log.landmark_ids)
    est_lm = {}
    if use_est:
        est_lm = {int(i): m for i, m in zip(np.asarray(est.landmark_ids), np.asarray(est.landmark_mean), strict=True)}

    def g(v) -> str:
        return f"{float(v):.17g}"

    vertices, landmarks, edges = [], [], []
    for key in values.keys():
        sym = gtsam.Symbol(key)
        if chr(sym.chr()) == "x":
            i = int(sym.index())
            p = np.asarray(est.pose_mean[i], dtype=float) if use_est else values.atPose2(key)
            x, y, phi = (p[0], p[1], p[2]) if use_est else (p.x(), p.y(), p.theta())
            vertices.append((i, f"VERTEX_SE2 {i} {g(x)} {g(y)} {g(phi)}"))
        else:
            lid = int(lm_ids[int(sym.index())])
            m = est_lm.get(lid, values.atPoint2(key))
            landmarks.append((lid, f"VERTEX_XY {lid} {g(m[0])} {g(m[1])}"))
    for k in range(graph.size()):
        f = graph.at(k)
        name = type(f).__name__
        keys = [gtsam.Symbol(q) for q in f.keys()]
        if name == "BetweenFactorPose2":
            d = f.measured()
            info = np.linalg.inv(f.noiseModel().covariance())
            up = [info[0, 0], info[0, 1], info[0, 2], info[1, 1], info[1, 2], info[2, 2]]
            edges.append(f"EDGE_SE2 {keys[0].index()} {keys[1].index()} {g(d.x())} {g(d.y())} {g(d.theta())} "
                         + " ".join(g(v) for v in up))
        elif name == "BearingRangeFactor2D":
            z = f.measured()
            sig = np.sqrt(np.diag(f.noiseModel().covariance()))
            lid = int(lm_ids[int(keys[1].index())])
            edges.append(f"BR {keys[0].index()} {lid} {g(z.bearing().theta())} {g(z.range())} {g(sig[0])} {g(sig[1])}")
        # the prior on the start pose has no g2o edge (see the module docstring)
    lines = [t for _, t in sorted(vertices)] + [t for _, t in sorted(landmarks)] + edges
    counts = {"poses": len(vertices), "landmarks": len(landmarks),
              "odometry": sum(e.startswith("EDGE_SE2") for e in edges), "range_bearing": sum(e.startswith("BR")
                                                                                            for e in edges)}
    return "".join(t + "\n" for t in lines), counts


def export_g2o(log: Log, est: Estimate | None, out_dir) -> tuple[Path, dict]:
    """Write ``graph.g2o`` into ``out_dir``; returns its path and the vertex/edge counts."""
    text, counts = g2o_text(log, est)
    path = Path(out_dir) / "graph.g2o"
    write_text_atomic(path, text)
    return path, counts


# ------------------------------------------------------------------------------------------ reading


def _read_rows(path, ncols: int, fmt: str) -> np.ndarray:
    """The numeric rows of a trajectory text file, bounded (:func:`datasets.files.read_input_text`:
    a regular UTF-8 file of at most MAX_TRAJECTORY_BYTES, at most MAX_TRAJECTORY_ROWS rows); plain
    ASCII decimal numbers only (``1_0`` or non-ASCII digits, which Python's float() would take, are
    refused), every one finite and, but for times, within MAX_COORDINATE."""
    from datasets.errors import TrajectoryFormatError
    from datasets.files import read_input_text
    from datasets.limits import MAX_COORDINATE, MAX_TRAJECTORY_BYTES, MAX_TRAJECTORY_ROWS

    path = Path(path)
    text = read_input_text(path, limit=MAX_TRAJECTORY_BYTES, error_cls=TrajectoryFormatError,
                           what=f"{fmt} trajectory file")
    lines = text.splitlines()
    out = np.empty((min(len(lines), MAX_TRAJECTORY_ROWS + 1), ncols))
    n = 0
    for lineno, line in enumerate(lines, start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if n >= MAX_TRAJECTORY_ROWS:
            raise TrajectoryFormatError(f"more than {MAX_TRAJECTORY_ROWS} rows (the limit of a trajectory file)",
                                        path=path, record=f"line {lineno}")
        parts = line.replace(",", " ").split()
        if len(parts) != ncols:
            raise TrajectoryFormatError(f"{fmt} rows have {ncols} numbers, this one has {len(parts)}", path=path,
                                        record=f"line {lineno}")
        if not line.isascii() or "_" in line:
            raise TrajectoryFormatError(f"not a plain decimal number in {line[:60]!r}", path=path,
                                        record=f"line {lineno}")
        try:
            out[n] = [float(v) for v in parts]
        except ValueError:
            raise TrajectoryFormatError(f"not a number in {line[:60]!r}", path=path, record=f"line {lineno}") from None
        if not np.all(np.isfinite(out[n])):
            raise TrajectoryFormatError("non-finite number", path=path, record=f"line {lineno}")
        n += 1
    if not n:
        raise TrajectoryFormatError("no poses", path=path)
    out = out[:n]
    big = np.abs(out[:, 1:] if fmt == "TUM" else out) > MAX_COORDINATE
    if fmt != "times" and big.any():
        i = int(np.flatnonzero(big.any(axis=1))[0])
        raise TrajectoryFormatError(f"a number beyond the coordinate bound of {MAX_COORDINATE:g} m", path=path,
                                    record=f"row {i + 1}")
    return out


def _check_stamps(t, path, what: str) -> None:
    """Timestamps must increase strictly (equal or reversed stamps would be matched to the wrong poses)."""
    from datasets.errors import TrajectoryFormatError

    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryFormatError(f"{what} must increase strictly: {float(t[i])!r} follows {float(t[i - 1])!r}",
                                    path=path,
                                    record=f"row {i + 1}")


def read_tum(path, with_z: bool = False):
    """``(times (N,), poses (N, 3))`` of a TUM file; the heading is the yaw of the quaternion (a 3-D
    trajectory is projected on the x-y plane). Quaternions must be unit (within ROTATION_TOLERANCE),
    timestamps strictly increasing. ``with_z``: also the largest |z| (m), so that a caller can warn that
    a 3-D trajectory is scored in 2-D."""
    from datasets.errors import TrajectoryFormatError
    from datasets.limits import ROTATION_TOLERANCE

    r = _read_rows(path, 8, "TUM")
    _check_stamps(r[:, 0], path, "timestamps")
    qx, qy, qz, qw = r[:, 4], r[:, 5], r[:, 6], r[:, 7]
    bad = np.flatnonzero(np.abs(np.sqrt(qx**2 + qy**2 + qz**2 + qw**2) - 1.0) > ROTATION_TOLERANCE)
    if bad.size:
        raise TrajectoryFormatError("the quaternion is not a unit quaternion (a rotation)", path=path,
                                    record=f"row {int(bad[0]) + 1}")
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy**2 + qz**2))
    poses = np.column_stack([r[:, 1], r[:, 2], yaw])
    return (r[:, 0], poses, float(np.max(np.abs(r[:, 3])))) if with_z else (r[:, 0], poses)


def read_kitti(path, with_z: bool = False):
    """``poses (N, 3)`` of a KITTI pose file (x, y and the yaw of the rotation matrix, which must be a
    rotation: orthonormal within ROTATION_TOLERANCE, determinant +1); ``with_z``: also the largest |z| (m)."""
    from datasets.errors import TrajectoryFormatError
    from datasets.limits import ROTATION_TOLERANCE

    r = _read_rows(path, 12, "KITTI")
    rot = r.reshape(-1, 3, 4)[:, :, :3]
    err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > ROTATION_TOLERANCE) | (np.linalg.det(rot) <= 0))
    if bad.size:
        raise TrajectoryFormatError("the 3x3 part is not a rotation matrix", path=path, record=f"row {int(bad[0]) + 1}")
    poses = np.column_stack([r[:, 3], r[:, 7], np.arctan2(r[:, 4], r[:, 0])])
    return (poses, float(np.max(np.abs(r[:, 11])))) if with_z else poses


def read_times(path) -> np.ndarray:
    """The timestamps of a KITTI ``times.txt`` (one number a line, strictly increasing)."""
    t = _read_rows(path, 1, "times")[:, 0]
    _check_stamps(t, path, "times")
    return t
