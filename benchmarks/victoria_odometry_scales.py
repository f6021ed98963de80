"""Is Victoria Park's told odometry noise right at every time scale? A multi-scale (Allan-variance-like)
check of the logged odometry against the smoother.

    .venv/bin/python benchmarks/victoria_odometry_scales.py --reference DIR [--windows 1 10 50 200 1000]
        [--correct length dtheta]

``DIR``: the output of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR --json DIR/rows.json``
(default noise). For windows of n steps (starts every n/4 steps), the relative pose the logged odometry
composes over the window (``datasets.se2.integrate_segments``, from the window's first pose) is compared
with the smoother's relative pose over the same window (``between``, the smoother as truth), and the
error e (x, y in the frame of the window's first pose, heading wrapped) with the covariance Sigma the
told white model accumulates over the window: the mean of e^T Sigma^-1 e (3 when the model is right at
that scale), per axis the ratio of the error's mean square to the model's variance, and the error's mean
(a systematic part). A white model that is right at one step and too narrow at many has an error that is
correlated in time (a slow or systematic odometry error).

``--correct F...`` first removes from every step's heading the least-squares fit of the smoother's
per-step heading residual (between(smoother_k, smoother_k+1) - u_k) on the features F (``const``,
``length`` = hypot(dx, dy), ``dtheta``), prints the coefficients, and checks the corrected odometry.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from datasets import load_estimate
from datasets.se2 import between, integrate_segments, wrap_angle
from datasets.victoria import load_victoria


def heading_fit(log, ref, features):
    """Coefficients of the least-squares fit of the per-step heading residuals on ``features``, and the
    fitted correction per step."""
    u = log.controls
    e = between(ref[:-1], ref[1:]) - u
    e[:, 2] = wrap_angle(e[:, 2])
    cols = {"const": np.ones(u.shape[0]), "length": np.hypot(u[:, 0], u[:, 1]), "dtheta": u[:, 2]}
    A = np.stack([cols[f] for f in features], axis=1)
    c, *_ = np.linalg.lstsq(A, e[:, 2], rcond=None)
    return c, A @ c


def scales(log, ref, windows):
    rows = []
    T = log.n_steps
    for n in windows:
        starts = np.arange(0, T - n + 1, max(1, n // 4))
        d, sig = integrate_segments(log.motion_model, log.controls, np.stack([starts, starts + n], 1), log.control_cov)
        e = between(ref[starts], ref[starts + n]) - d
        e[:, 2] = wrap_angle(e[:, 2])
        m2 = np.einsum("si,sij,sj->s", e, np.linalg.inv(sig), e)
        ratio = np.mean(e**2, 0) / np.mean(np.diagonal(sig, axis1=1, axis2=2), 0)
        rows.append((n, starts.size, m2.mean(), np.median(m2), *ratio, *e.mean(0)))
        print(f"n {n:5d} ({starts.size:5d} windows): mean e'S^-1e {m2.mean():7.2f} (3 if right),"
              f" median {np.median(m2):6.2f}; mean square / model variance x {ratio[0]:5.2f} y {ratio[1]:5.2f}"
              f" phi {ratio[2]:5.2f}; mean error x {e[:, 0].mean():+.3f} m y {e[:, 1].mean():+.3f} m"
              f" phi {e[:, 2].mean():+.4f} rad", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", required=True, metavar="DIR")
    ap.add_argument("--windows", type=int, nargs="*", default=[1, 3, 10, 30, 50, 100, 200, 500, 1000])
    ap.add_argument("--correct", nargs="*", default=None, choices=["const", "length", "dtheta"])
    args = ap.parse_args(argv)
    log = load_victoria()
    ref = load_estimate(Path(args.reference) / "smoother.npz").pose_mean[:log.n_steps + 1]
    print(f"{log.n_steps} steps, noise {log.header['noise_calibration']['kind']}", flush=True)
    if args.correct:
        c, corr = heading_fit(log, ref, args.correct)
        print("heading residual ~ " + " + ".join(f"{v:.5g} {f}" for v, f in zip(c, args.correct, strict=True)))
        u = log.controls.copy()
        u[:, 2] += corr
        log = log.replace(controls=u)
    scales(log, ref, args.windows)


if __name__ == "__main__":
    main()
