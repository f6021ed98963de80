"""Victoria Park in stretches of a fixed length: where FastSLAM's NIS tail lies, its heading error, gross residuals.

    nice -n 10 .venv/bin/python benchmarks/victoria_episodes.py --reference DIR [--noise floor] [--stretch 200]
        [--seed 1] [--filters fs1-100 fs2-100]

``DIR``: the output of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR --json DIR/rows.json``
on the same noise (its smoother is the reference). Whole run, one seed per filter (``--seed``, default
1, as ``victoria_seeds.py --breakdown``). Per stretch of ``--stretch`` steps (by the observation's
step): the filters' NIS values (count, mean, share beyond chi-square(2)'s 99.9 % point 13.8), the RMS
heading error of the filter's mean pose against the smoother's over the stretch's poses and the
median of the filter's own heading sigma (``pose_cov``) there; and the share of the stretch's
observations whose residual at the smoother (range, bearing predicted from the smoother's pose and
landmark, ``datasets.victoria.observation_residuals``) is gross: beyond ``--gross-range`` m or ``--gross-bearing`` rad.
The last lines: the whole run's gross share and the load.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from datasets import load_estimate, wrap_angle
from datasets.victoria import load_victoria, observation_residuals
from fastslam import FastSLAM1, FastSLAM2
from validation.metrics.functions import rmse

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import load_line  # noqa: E402  (the benchmarks' folder, just put on the path)
from victoria_seeds import TAIL  # noqa: E402


def smoother_residuals(log, ref) -> np.ndarray:
    """(O, 2) measured minus predicted (range, wrapped bearing) at the smoother's poses and landmarks
    (``datasets.victoria.observation_residuals``; NaN for an observation of a landmark the smoother has not)."""
    res, has = observation_residuals(log, ref)
    res[~has] = np.nan
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", required=True, metavar="DIR")
    ap.add_argument("--noise", default=None, help="the loader's noise (default: its default, conditional)")
    ap.add_argument("--stretch", type=int, default=200, help="steps per stretch (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--filters", nargs="*", default=["fs1-100", "fs2-100"])
    ap.add_argument("--gross-range", type=float, default=1.0, help="m (default %(default)s)")
    ap.add_argument("--gross-bearing", type=float, default=0.05, help="rad (default %(default)s)")
    args = ap.parse_args(argv)
    if args.stretch < 1:
        ap.error("--stretch: must be at least 1")
    log = load_victoria(**({} if args.noise is None else {"noise": args.noise}))
    ref = load_estimate(Path(args.reference) / "smoother.npz")
    if ref.pose_mean.shape[0] != log.n_steps + 1:
        ap.error(f"--reference: its smoother has {ref.pose_mean.shape[0]} poses, the log {log.n_steps + 1}")
    c0 = time.process_time()
    res = smoother_residuals(log, ref)
    gross = (np.abs(res[:, 0]) > args.gross_range) | (np.abs(res[:, 1]) > args.gross_bearing)  # NaN: not gross
    classes = {"fs1": FastSLAM1, "fs2": FastSLAM2}
    runs = {}
    for name in args.filters:
        kind, _, m = name.partition("-")
        est = classes[kind](n_particles=int(m)).run(log, np.random.default_rng(args.seed))
        runs[name] = (est, np.asarray(est.nis_step), np.asarray(est.nis_value))
        print(f"{name} seed {args.seed}: mean NIS {runs[name][2].mean():.2f}, beyond 13.8 "
              f"{np.mean(runs[name][2] > TAIL):.3f}", flush=True)
    print("| steps | " + " | ".join(f"{n} NIS n, mean, beyond 13.8 | {n} heading error RMS / own sigma (rad)"
                                    for n in args.filters) + " | smoother gross residuals |")
    print("|---" * (2 * len(args.filters) + 2) + "|")
    for a in range(0, log.n_steps + 1, args.stretch):
        b = min(a + args.stretch, log.n_steps + 1)
        cells = []
        for est, st, nis in runs.values():
            v = nis[(st >= a) & (st < b)]
            cells.append(f"{v.size}, {v.mean():.1f}, {np.mean(v > TAIL):.2f}" if v.size else "0")
            dh = wrap_angle(est.pose_mean[a:b, 2] - ref.pose_mean[a:b, 2])
            cells.append(f"{rmse(dh):.3f} / {np.median(np.sqrt(est.pose_cov[a:b, 2, 2])):.3f}")
        m = (log.obs_step >= a) & (log.obs_step < b)
        cells.append(f"{np.mean(gross[m]):.2f} of {m.sum()}" if m.any() else "-")
        print(f"| {a}-{b} | " + " | ".join(cells) + " |")
    print(f"smoother gross residuals (> {args.gross_range} m or > {args.gross_bearing} rad): {gross.sum()} of "
          f"{gross.size} ({gross.mean():.3f}); steps {np.percentile(log.obs_step[gross], [10, 50, 90]).astype(int)} "
          f"(10, 50, 90 %)")
    print(f"cpu {time.process_time() - c0:.1f} s; {load_line()}")


if __name__ == "__main__":
    main()
