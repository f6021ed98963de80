"""Victoria Park: put the path uncertainty lost to resampling back into the landmarks, with variants
(the prototype of FastSLAM's ``coalescence = "header"``, fastslam.core, which gives the same numbers
at ``--scale 1``; this script adds ``--scale`` and ``--anchored`` and reports the bookkeeping).

    nice -n 10 .venv/bin/python benchmarks/victoria_coalescence.py --reference DIR [--seeds 8]
        [--first 0] [--duration STEPS] [--filters fs1 fs2] [--scale F]

``DIR``: the output of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR --json DIR/rows.json``
(default noise). Default settings otherwise (100 particles, the outlier model), the filters' own
restoration off (``coalescence="none"``); the numpy backend.

The method. After many resamplings every particle descends from one ancestor: the stretch of path
before that ancestor is the same in every particle, so its uncertainty is gone from the filter, not
from the truth (path coalescence; Bailey, Nieto and Nebot 2006). Ancestry is kept as checkpoints: at
each resampling (step k, indices idx) every checkpoint's ancestors are mapped through idx and
(k, idx) is added; the most recent common ancestor is at the latest checkpoint whose entries are all
equal (step t_c; older checkpoints are dropped). A landmark last observed at t_l < t_c sits on the
shared stretch [t_l, t_c]. Before it is used again, the covariance P the told odometry accumulates over
[t_l, t_c] (``datasets.se2.integrate_segments`` of the log's per-step covariances, in the frame of t_l,
rotated to the world by the mean heading at t_l), times ``--scale``, is taken as a rigid perturbation
(dx, dy, dphi) of the path after t_c, i.e. an inverse rigid motion of the landmark about the mean pose
p_c at t_c: every particle's landmark covariance gains A P A^T, A = -[I, perp(m - p_c)], perp(v) =
(-v_y, v_x). Exact for a stretch that only the odometry constrains (dead reckoning); where landmarks
seen along the stretch constrain it, an upper bound. Deterministic (no draws): ``--scale 0`` gives the
unrestored filters' numbers bit for bit. ``--anchored``: only the steps of [t_l, t_c] whose pose saw no
landmark first seen at or before t_l count (the stretches out of contact with the map of t_l).

Per filter: ATE relative to the smoother, mean NIS (2 dof) per seed, ESS < 2, the landmarks restored and
the median lag between now and t_c; the CPU time.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from datasets import load_estimate
from datasets.se2 import integrate_segments
from datasets.victoria import load_victoria
from fastslam import FastSLAM1, FastSLAM2
from fastslam.fastslam1 import _FS1Run
from fastslam.fastslam2 import _FS2Run


def restoring(base):
    """The run class ``base`` with the lost path restored before every scan (the module docstring)."""

    class Run(base):
        scale = 1.0
        anchored = False  # count only the steps of [t_l, t_c] that saw no landmark of the map at t_l

        def __init__(self, cfg, log, rng):
            super().__init__(cfg, log, rng)
            self.ck_t, self.ck_a, self.t_common = [0], np.zeros((1, self.M), dtype=np.int64), 0
            self.last_seen = np.full(self.N, -1, dtype=np.int64)
            self.mean_at, self.k_now, self.n_restored, self.lags = {}, 0, 0, []
            self.first_seen = np.full(self.N, -1, dtype=np.int64)
            # per step: the earliest first sighting among the landmarks observed there (T + 1 = none)
            self.oldest = np.full(log.n_steps + 1, log.n_steps + 1, dtype=np.int64)

        def report_cov(self, k, is_scan):  # called at every epoch: keep the mean pose
            w, p = self.w, self.pose
            self.mean_at[k] = np.array([w @ p[:, 0], w @ p[:, 1], math.atan2(w @ np.sin(p[:, 2]), w @ np.cos(p[:, 2]))])
            return super().report_cov(k, is_scan)

        def resample(self):
            state = self.resample_rng.bit_generator.state
            idx = self.resampler(self.w, self.resample_rng)  # the draw the base class makes next
            self.resample_rng.bit_generator.state = state
            super().resample()
            self.ck_a = np.vstack([self.ck_a[:, idx], idx[None]])
            self.ck_t.append(self.k_now)
            j = int(np.flatnonzero(np.all(self.ck_a == self.ck_a[:, :1], axis=1))[-1])
            self.t_common, self.ck_t, self.ck_a = self.ck_t[j], self.ck_t[j:], self.ck_a[j:]

        def scan(self, k, lm_idx, z):
            self.k_now = k
            if lm_idx.size:
                keys = np.unique(lm_idx)
                tl = self.last_seen[keys]
                lost = (tl >= 0) & (tl < self.t_common)
                if lost.any():
                    self.restore(keys[lost], tl[lost])
                self.last_seen[keys] = k
                new = self.first_seen[keys] < 0
                self.first_seen[keys[new]] = k
                self.oldest[k] = int(self.first_seen[keys].min())
            super().scan(k, lm_idx, z)

        def restore(self, keys, tl):
            tc = self.t_common
            pc = self.mean_at[tc]
            if self.anchored:  # step j counts when pose j + 1 saw no landmark first seen at or before t_l
                sig = np.empty((keys.size, 3, 3))
                for i in range(keys.size):
                    a = int(tl[i])
                    q = self.Q[a:tc] * (self.oldest[a + 1:tc + 1] > a)[:, None, None]
                    sig[i] = integrate_segments(self.model, self.log.controls[a:tc], np.array([[0, tc - a]]), q)[1][0]
            else:
                bounds = np.stack([tl, np.full(tl.size, tc)], 1)
                _, sig = integrate_segments(self.model, self.log.controls, bounds, self.Q)
            slot, ent = self.maps.prepare(keys)
            vals = self.maps.ekf[ent]  # (K, M, 5)
            for i in range(keys.size):
                c, s = math.cos(self.mean_at[int(tl[i])][2]), math.sin(self.mean_at[int(tl[i])][2])
                J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                P = self.scale * (J @ sig[i] @ J.T)
                rx, ry = vals[i, :, 0] - pc[0], vals[i, :, 1] - pc[1]
                vals[i, :, 2] += P[0, 0] - 2.0 * ry * P[0, 2] + ry * ry * P[2, 2]
                vals[i, :, 3] += P[0, 1] + rx * P[0, 2] - ry * P[1, 2] - rx * ry * P[2, 2]
                vals[i, :, 4] += P[1, 1] + 2.0 * rx * P[1, 2] + rx * rx * P[2, 2]
            self.maps.store(slot, ent, vals)
            self.n_restored += int(keys.size)
            self.lags.append(self.k_now - tc)

    return Run


RUNS = {"fs1": (FastSLAM1, restoring(_FS1Run)), "fs2": (FastSLAM2, restoring(_FS2Run))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", required=True, metavar="DIR")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first", type=int, default=0, help="first seed")
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--filters", nargs="*", default=["fs1", "fs2"], choices=sorted(RUNS))
    ap.add_argument("--scale", type=float, default=1.0,
                    help="factor on the restored covariance (0: the filters as they are)")
    ap.add_argument("--anchored", action="store_true",
                    help="count only the steps of [t_l, t_c] whose pose saw no landmark first seen at or before t_l")
    args = ap.parse_args(argv)
    log = load_victoria(duration=args.duration)
    ref = load_estimate(Path(args.reference) / "smoother.npz").pose_mean[:log.n_steps + 1]
    rows = json.loads((Path(args.reference) / "rows.json").read_text())["rows"]
    ekf = next((r["ate_vs_smoother"] for r in rows if r["estimator"] == "ekf"), float("nan"))
    if args.duration is not None:
        ekf = float("nan")  # the saved EKF is of another window
    seeds = range(args.first, args.first + args.seeds)
    for name in args.filters:
        cls, run_cls = RUNS[name]
        t0 = time.process_time()
        ate, nis, ess2, restored, lag = [], [], [], [], []
        for s in seeds:
            cfg = cls(n_particles=100, backend="numpy", coalescence="none")
            run = run_cls(cfg, log, np.random.default_rng(s))
            run.scale, run.anchored = args.scale, args.anchored
            est = run.execute()
            ate.append(float(np.sqrt(np.mean(np.sum((est.pose_mean[:, :2] - ref[:, :2]) ** 2, 1)))))
            nis.append(float(np.mean(est.nis_value)))
            ess2.append(float(np.mean(est.ess < 2.0)))
            restored.append(run.n_restored)
            lag.append(float(np.median(run.lags)) if run.lags else 0.0)
        a, v = np.asarray(ate), np.asarray(nis)
        how = "anchored" if args.anchored else "every step"
        print(f"{cls.__name__}-100 restored ({how}, scale {args.scale:g}), seeds {seeds.start}-{seeds.stop - 1}:"
              f" ATE {a.mean():.2f} m"
              f" (se {a.std(ddof=1) / np.sqrt(a.size) if a.size > 1 else 0:.2f}; {a.mean() / ekf:.2f}x EKF) per seed"
              f" {' '.join(f'{x:.1f}' for x in a)}; mean NIS {v.mean():.2f} median {np.median(v):.2f}, inside [0.5, 4]"
              f" {int(np.sum((v >= 0.5) & (v <= 4)))}/{v.size}, per seed {' '.join(f'{x:.2f}' for x in v)}; ESS < 2"
              f" {np.mean(ess2):.5f}; landmarks restored per run {np.mean(restored):.0f}, median lag now - t_c"
              f" {np.median(lag):.0f} steps; cpu {time.process_time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
