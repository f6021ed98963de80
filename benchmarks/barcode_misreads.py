"""MRCLAM's gross landmark measurements per robot, and how many of them are misread barcodes.

    nice -n 10 .venv/bin/python benchmarks/barcode_misreads.py [--data DIR] [--robots 1 2 3 4 5] [--sigmas 5]

Each robot's full log (``datasets.mrclam.load_mrclam``, defaults). A measurement is **gross** when its
residual against the Vicon pose and the surveyed landmark its barcode names
(``datasets.mrclam.measurement_residuals``) is beyond ``--sigmas`` of the log's robust sigmas
(``header["true_noise"]``) in range or in bearing; a gross one is a **misread barcode** ("another
landmark") when, seen from the true pose (``datasets.models.observe``), some other landmark is within
``--sigmas`` of it in both range and bearing. One line per robot: measurements, gross, misread, their
shares. (The header's ``outliers_5sigma`` counts range and bearing separately and about the residuals'
medians, so it differs slightly.) A few seconds of loading; no estimator runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"


def misreads(log, k: float = 5.0) -> dict:
    """Counts of the module docstring for one MRCLAM log, ``k`` robust sigmas."""
    from datasets import wrap_angle
    from datasets.models import observe
    from datasets.mrclam import measurement_residuals

    sr, sb = log.header["true_noise"]["sigma_r"], log.header["true_noise"]["sigma_b"]
    res = measurement_residuals(log)
    gross = (np.abs(res[:, 0]) > k * sr) | (np.abs(res[:, 1]) > k * sb)
    i = np.flatnonzero(gross)
    # every landmark seen from the true pose of each gross measurement: (G, L, 2)
    pred = observe(log.true_poses[log.obs_step[i]][:, None, :], np.asarray(log.landmarks)[None, :, :])
    z = log.obs_z.reshape(-1, 2)[i][:, None, :]
    near = (np.abs(pred[..., 0] - z[..., 0]) < k * sr) & (np.abs(wrap_angle(pred[..., 1] - z[..., 1])) < k * sb)
    near[np.arange(i.size), log.obs_landmark_index[i]] = False  # the landmark the barcode names
    return {"measurements": int(res.shape[0]), "gross": int(i.size), "misread": int(near.any(axis=1).sum())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--sigmas", type=float, default=5.0, help="the gross threshold, robust sigmas (default 5)")
    args = ap.parse_args(argv)
    from datasets.mrclam import load_mrclam

    c0 = time.process_time()
    for r in args.robots:
        c = misreads(load_mrclam(args.data, r), args.sigmas)
        print(f"robot {r}: {c['gross']} of {c['measurements']} gross ({c['gross'] / c['measurements']:.1%}), "
              f"{c['misread']} of them another landmark (misread barcode)", flush=True)
    print(f"cpu {time.process_time() - c0:.1f} s")


if __name__ == "__main__":
    main()
