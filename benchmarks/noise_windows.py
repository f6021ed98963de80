"""MRCLAM's loader figures per robot and its noise estimate against the averaging window.

    nice -n 10 .venv/bin/python benchmarks/noise_windows.py [--data DIR] [--robots 1 2 3 4 5]
        [--windows 0.02 0.2 0.5 1 2 5] [--compensate]

Each robot's full log (``datasets.mrclam.load_mrclam``, defaults; ``--compensate`` its
motion-compensated measurements). Per robot: the measurements kept, those of other robots and of
unknown barcodes that were dropped (the header's ``mrclam`` counts) and the log's length. Then the
noise of the robots pooled (``datasets.mrclam.noise_statistics``: robust sigmas, per 0.02 s control
step for v and omega, and medians of the residuals against the Vicon truth) with the control
residuals averaged over each of ``--windows`` seconds (1 s is the loader's, ``NOISE_WINDOW_S``; one
control step, 0.02 s, is per-step differencing). A few seconds; no estimator runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--windows", type=float, nargs="+", default=[0.02, 0.2, 0.5, 1.0, 2.0, 5.0])
    ap.add_argument("--compensate", action="store_true")
    args = ap.parse_args(argv)
    if any(not w > 0 for w in args.windows):
        ap.error("--windows: every window must be positive (seconds)")
    from datasets.mrclam import load_mrclam, noise_statistics

    c0 = time.process_time()
    logs = [load_mrclam(args.data, r, compensate=args.compensate) for r in args.robots]
    for r, log in zip(args.robots, logs, strict=True):
        h = log.header["mrclam"]
        print(f"robot {r}: {h['kept']} measurements kept, {h['dropped_robot']} of other robots, "
              f"{h['dropped_unknown_barcode']} unknown barcodes; {log.n_steps * log.dt:.1f} s", flush=True)
    for w in args.windows:
        s = noise_statistics(logs, window_s=w)
        print(f"window {w:g} s: sigma_v {s['sigma_v']:.4f} m/s, sigma_omega {s['sigma_g']:.4f} rad/s per step, "
              f"sigma_r {s['sigma_r']:.4f} m, sigma_b {s['sigma_b']:.5f} rad; medians v {s['bias_v']:+.5f}, "
              f"omega {s['bias_g']:+.5f}, r {s['bias_r']:+.4f}, b {s['bias_b']:+.5f}; "
              f"{s['n_measurements']} measurements, {s['n_windows']} windows")
    print(f"cpu {time.process_time() - c0:.1f} s")


if __name__ == "__main__":
    main()
