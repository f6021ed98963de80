"""evo's trajectory evaluation, in the plane: the APE with evo_ape's alignments, the result zip evo_res reads,
and a plot of the two trajectories and the error over time.

What ``evo_ape`` / ``evo_rpe`` do, and so what this module does with two trajectories (N, 3) of (x, y, phi):

* **association** by nearest timestamp within ``max_diff`` (:func:`associate`), the shorter trajectory
  matched into the longer, the estimate's stamps shifted by ``t_offset`` for the matching only;
* **alignment** of the estimate to the reference (:func:`align`): none; ``align`` = the least-squares
  rigid motion (evo's SE(3) Umeyama, in the plane SE(2): :func:`datasets.se2.align_se2`); ``align`` with
  ``correct_scale`` = Sim(3) Umeyama (:func:`datasets.se2.align_sim2`); ``correct_scale`` alone = the
  Umeyama scale applied to the positions about the origin, rotation and translation not applied;
  ``align_origin`` = the rigid motion taking the estimate's first pose onto the reference's. ``n_to_align``
  fits the alignment to the first n associated poses only (-1: all). The recorded transformation is
  evo's ``alignment_transformation_sim3`` (for the scale-only case the whole Umeyama Sim(3), as evo records);
* **APE** w.r.t. the translation part: the distance between the positions at each associated instant;
  evo's statistics rmse, mean, median, std (population), min, max, sse.

On planar trajectories (z = 0) these are evo's numbers; a trajectory with z != 0 is scored here on its
x-y projection (the caller warns). The zip layout is ``evo.tools.file_interface.save_res_file``'s:
``info.json`` (title, ref_name, est_name, label), ``stats.json``, one ``.npy`` per array (error_array,
timestamps, seconds_from_start, distances_from_start, distances, alignment_transformation_sim3) and
the two trajectories as TUM files.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.angles import wrap_angle
from datasets.se2 import align_se2, align_sim2, compose, inverse, rotation

EVO_STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def associate(ref_t, est_t, max_diff: float = 0.01, t_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (into ref, into est) as ``evo.core.sync.associate_trajectories(ref, est, max_diff=...,
    offset_2=t_offset)`` finds them (evo adds the offset to the longer list, subtracting it from the reference's
    stamps when the estimate is not the longer one; the same arithmetic here)."""
    from ..metrics import associate_stamps

    ref_t = np.asarray(ref_t, dtype=float)
    est_t = np.asarray(est_t, dtype=float)
    if len(est_t) > len(ref_t):
        return associate_stamps(ref_t, est_t + t_offset, max_diff)
    return associate_stamps(ref_t - t_offset, est_t, max_diff)


@dataclass
class Alignment:
    """How the estimate was moved onto the reference: ``kind`` one of none, se2, sim2, scale, origin."""

    kind: str
    theta: float = 0.0
    t: np.ndarray = field(default_factory=lambda: np.zeros(2))
    scale: float = 1.0
    n: int = -1

    def matrix(self) -> np.ndarray:
        """evo's 4x4 ``alignment_transformation_sim3`` (s R | t) of this alignment, about the z axis."""
        m = np.eye(4)
        m[:2, :2] = self.scale * rotation(self.theta)
        m[2, 2] = self.scale
        m[:2, 3] = self.t
        return m

    def title(self) -> str:
        base = {"none": "(not aligned)", "se2": "(with SE(3) Umeyama alignment)",
                "sim2": "(with Sim(3) Umeyama alignment)", "scale": "(scale corrected)",
                "origin": "(with origin alignment)"}[self.kind]
        if self.kind in ("se2", "sim2", "scale") and self.n != -1:
            base += f" (aligned poses: {self.n})"
        return base


def align(ref, est, *, align: bool = False, correct_scale: bool = False, n_to_align: int = -1,
          align_origin: bool = False) -> tuple[np.ndarray, Alignment]:
    """The estimate poses (N, 3) moved onto the reference as evo_ape's options say, and the alignment."""
    ref = np.asarray(ref, dtype=float)
    est = np.asarray(est, dtype=float)
    if align and align_origin:
        raise ValueError("align and align_origin can't be used together (as in evo)")
    if align or correct_scale:
        n = len(est) if n_to_align == -1 else n_to_align
        if correct_scale:
            theta, t, s = align_sim2(est[:n, :2], ref[:n, :2])
        else:
            (theta, t), s = align_se2(est[:n, :2], ref[:n, :2]), 1.0
        kind = "sim2" if (align and correct_scale) else "scale" if correct_scale else "se2"
        a = Alignment(kind, theta, np.asarray(t, dtype=float), s, n_to_align)
        if kind == "scale":
            out = est.copy()
            out[:, :2] *= s
            return out, a
        out = np.column_stack([s * (est[:, :2] @ rotation(theta).T) + t, wrap_angle(est[:, 2] + theta)])
        return out, a
    if align_origin:
        move = compose(ref[0], inverse(est[0]))
        out = compose(move, est)
        return out, Alignment("origin", float(move[2]), np.asarray(move[:2], dtype=float), 1.0)
    return est.copy(), Alignment("none")


def evo_stats(err) -> dict:
    """evo's ``get_all_statistics`` of an error vector (rmse, mean, median, std, min, max, sse)."""
    e = np.asarray(err, dtype=float)
    if e.size == 0:
        return {k: float("nan") for k in EVO_STAT_KEYS}
    return {"rmse": float(np.sqrt(np.mean(e**2))), "mean": float(np.mean(e)), "median": float(np.median(e)),
            "std": float(np.std(e)), "min": float(np.min(e)), "max": float(np.max(e)), "sse": float(np.sum(e**2))}


def distances(poses) -> np.ndarray:
    """Path length from the start at each pose (evo's ``PosePath3D.distances``)."""
    xy = np.asarray(poses, dtype=float)[:, :2]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


@dataclass
class ApeResult:
    """The APE of an aligned estimate: per-pose errors (m), evo's statistics, what was done."""

    stamps: np.ndarray
    ref: np.ndarray
    est: np.ndarray  # aligned
    error: np.ndarray
    stats: dict
    alignment: Alignment
    ref_name: str = "reference"
    est_name: str = "estimate"

    @property
    def title(self) -> str:
        return "APE w.r.t. translation part (m)\n" + self.alignment.title()

    def as_dict(self) -> dict:
        a = self.alignment
        return {"title": self.title.replace("\n", " "), "alignment": a.kind, "n_to_align": a.n,
                "scale": a.scale, "rotation": a.theta, "translation": [float(v) for v in a.t],
                "poses": int(len(self.error)), "stats": self.stats}


def ape(stamps, ref, est, *, ref_name: str = "reference", est_name: str = "estimate", **options) -> ApeResult:
    """APE (translation part) of ``est`` against ``ref`` (associated, (N, 3) each) after :func:`align`."""
    ref = np.asarray(ref, dtype=float)
    moved, a = align(ref, est, **options)
    err = np.linalg.norm(moved[:, :2] - ref[:, :2], axis=1)
    return ApeResult(np.asarray(stamps, dtype=float), ref, moved, err, evo_stats(err), a, ref_name, est_name)


def _tum_text(stamps, poses) -> str:
    from .export import tum_lines

    return "# timestamp x y z q_x q_y q_z q_w\n" + tum_lines(stamps, poses)


def result_zip(r: ApeResult) -> bytes:
    """The bytes of an evo result zip (``evo.tools.file_interface.load_res_file`` reads it; ``evo_res`` too)."""
    info = {"title": r.title, "ref_name": r.ref_name, "est_name": r.est_name, "label": "APE (m)",
            "written_by": "fastslam-bench"}
    arrays = {"error_array": r.error, "timestamps": r.stamps, "seconds_from_start": r.stamps - r.stamps[0],
              "distances_from_start": distances(r.ref), "distances": distances(r.est)}
    if r.alignment.kind != "none":
        arrays["alignment_transformation_sim3"] = r.alignment.matrix()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("info.json", json.dumps(info))
        z.writestr("stats.json", json.dumps(r.stats))
        for name, arr in arrays.items():
            b = io.BytesIO()
            np.save(b, np.asarray(arr, dtype=float))
            z.writestr(f"{name}.npy", b.getvalue())
        z.writestr(f"{r.ref_name}.tum", _tum_text(r.stamps, r.ref))
        z.writestr(f"{r.est_name}.tum", _tum_text(r.stamps, r.est))
    return buf.getvalue()


def save_results(path, r: ApeResult) -> Path:
    from datasets.files import write_bytes_atomic

    write_bytes_atomic(path, result_zip(r))
    return Path(path)


def plot(path, r: ApeResult) -> Path:
    """A PNG: the reference and the aligned estimate in the plane (m), and the APE against time (s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from datasets.files import atomic_path

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1, 1.3]})
    ax1.plot(r.ref[:, 0], r.ref[:, 1], color="0.3", ls="--", lw=1.2, label=r.ref_name)
    ax1.plot(r.est[:, 0], r.est[:, 1], color="tab:blue", lw=1.2, label=f"{r.est_name} {r.alignment.title()}")
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(fontsize=9, loc="best")
    ax1.set_title("trajectories")
    t = r.stamps - r.stamps[0]
    ax2.plot(t, r.error, color="tab:blue", lw=1.0, label="APE")
    for key, style in (("rmse", "-"), ("median", ":"), ("mean", "--")):
        ax2.axhline(r.stats[key], color="tab:red", ls=style, lw=1.0, label=f"{key} {r.stats[key]:.3g} m")
    ax2.set_xlabel("time from start [s]")
    ax2.set_ylabel("APE, translation [m]")
    ax2.set_title(r.title.replace("\n", " "), fontsize=10)
    ax2.legend(fontsize=9, loc="upper left")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": "fastslam-bench metrics --plot"})
    plt.close(fig)
    return Path(path)
