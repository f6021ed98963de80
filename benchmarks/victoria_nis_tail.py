"""How much of Victoria Park's mean NIS its largest values carry: FastSLAM's seeds, the EKF, the smoother's residuals.

    nice -n 10 .venv/bin/python benchmarks/victoria_nis_tail.py --reference DIR [--seeds 8] [--duration STEPS]
        [--noise NOISE] [--filters fs1-100 fs2-100] [--coalescence header|none] [--top 20] [--threshold 24]

``DIR``: the output of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR --json DIR/rows.json``
on the same noise and window (``--duration``). Per filter, seeds 0..N-1 (``victoria_seeds.py``'s
runs, the filters' defaults but ``--coalescence``): per seed the mean NIS, the share of its sum the
``--top`` largest values carry, the mean without them and their steps (largest first); then the
means over the seeds. For the EKF of DIR (its NIS as saved): mean, median, the top values' share,
the mean without them, the share above ``--threshold`` (24: about the outlier model's clutter
threshold on this log) and the mean below it. For the smoother of DIR: the chi-square of every
sighting's residual at its solution (``victoria_episodes.smoother_residuals``) under the told
observation sigmas: mean, median and the mean without its top 1 %.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from datasets import load_estimate
from datasets.victoria import load_victoria
from fastslam import FastSLAM1, FastSLAM2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import load_line, victoria_parser  # noqa: E402  (the benchmarks' folder, just put on the path)
from victoria_episodes import smoother_residuals  # noqa: E402


def top_share(nis: np.ndarray, k: int) -> tuple[float, float]:
    """(share of the sum the k largest values carry, mean of the others)."""
    s = np.sort(nis)[::-1]
    return float(s[:k].sum() / s.sum()), float(s[k:].mean())


def main(argv=None):
    ap = victoria_parser(__doc__)
    ap.add_argument("--filters", nargs="*", default=["fs1-100", "fs2-100"])
    ap.add_argument("--coalescence", default="header")
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument("--threshold", type=float, default=24.0)
    args = ap.parse_args(argv)
    log = load_victoria(start=args.start, duration=args.duration,
                        **({} if args.noise is None else {"noise": args.noise}))
    ref = Path(args.reference)
    sm, ekf = load_estimate(ref / "smoother.npz"), load_estimate(ref / "ekf.npz")
    if sm.pose_mean.shape[0] != log.n_steps + 1:
        ap.error(f"--reference: its smoother has {sm.pose_mean.shape[0]} poses, the log {log.n_steps + 1}")
    c0 = time.process_time()
    classes = {"fs1": FastSLAM1, "fs2": FastSLAM2}
    for name in args.filters:
        kind, _, m = name.partition("-")
        means, shares, rest = [], [], []
        for s in range(args.seeds):
            est = classes[kind](n_particles=int(m), coalescence=args.coalescence).run(log, np.random.default_rng(s))
            nis, st = np.asarray(est.nis_value), np.asarray(est.nis_step)
            sh, r = top_share(nis, args.top)
            means.append(float(nis.mean()))
            shares.append(sh)
            rest.append(r)
            print(f"{name} seed {s}: mean NIS {nis.mean():.2f}, top {args.top} carry {sh:.0%}, the rest {r:.2f}; "
                  f"at steps {' '.join(str(int(k)) for k in st[np.argsort(nis)[::-1][:args.top]])}", flush=True)
        print(f"{name}, {args.seeds} seeds: mean NIS {np.mean(means):.2f}, top {args.top} carry {np.mean(shares):.0%}"
              f" of the sum, without them {np.mean(rest):.2f}")
    nis = np.asarray(ekf.nis_value)
    sh, r = top_share(nis, args.top)
    above = nis > args.threshold
    print(f"ekf: mean NIS {nis.mean():.2f}, median {np.median(nis):.3f}, top {args.top} carry {sh:.0%}, "
          f"without them {r:.2f}; above {args.threshold:g}: {above.mean():.1%}, mean below {nis[~above].mean():.2f}")
    res = smoother_residuals(log, sm)
    ok = ~np.isnan(res[:, 0])
    n = log.assumed_noise
    chi2 = (res[ok, 0] / n.sigma_r) ** 2 + (res[ok, 1] / n.sigma_b) ** 2
    cut = np.sort(chi2)[: int(np.floor(0.99 * chi2.size))]
    print(f"smoother residuals under the told sigmas ({n.sigma_r:g} m, {n.sigma_b:g} rad), {chi2.size} sightings: "
          f"mean {chi2.mean():.2f}, median {np.median(chi2):.3f}, without the top 1 % {cut.mean():.2f}")
    print(f"cpu {time.process_time() - c0:.1f} s; {load_line()}")


if __name__ == "__main__":
    main()
