"""Each estimator's maximum position error against the smoother's on the same log, from a sweep directory.

    python benchmarks/divergence_ratios.py DIR [--k 3 10] [--seeds N]

``DIR``: a finished sweep with a ``smoother`` label (e.g. ``fastslam-bench sweep --profile ci -o DIR``),
read with ``validation.rundir.results.load_sweep_dir``, paired by trial with its ``excess_error``.
Per regime and label: the runs, the median
maximum position error (``max_position_error``, m), and of the ratio of it to the smoother's on the
same trial its 90th percentile, its maximum and the share of runs above each ``--k`` (the relative
divergence criterion, ``relative_divergence``); ``--seeds N``: the first N seeds only. What the
default k = 10 and the 25 m threshold were chosen from (docs/sweeps.md, "Divergence").
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--k", type=float, nargs="+", default=[3.0, 10.0])
    ap.add_argument("--seeds", type=int, default=None, help="only the first N seeds (seed_index < N)")
    args = ap.parse_args(argv)
    from validation.rundir.results import excess_error, load_sweep_dir

    runs = load_sweep_dir(args.dir).runs
    ok = runs[runs["status"] == "ok"] if "status" in runs else runs
    if args.seeds is not None:
        ok = ok[ok["seed_index"] < args.seeds]
    if not (ok["label"] == "smoother").any():
        ap.error(f"{args.dir}: no smoother runs to compare with")
    print(f"{args.dir}: {len(ok)} runs, {ok['trial_id'].nunique()} logs")
    print("| regime | label | runs | median max error (m) | ratio to the smoother: p90 | max | "
          + " | ".join(f"share > {k:g}" for k in args.k) + " |")
    print("|---" * (6 + len(args.k)) + "|")
    for (regime, label), g in ok.groupby(["regime", "label"], sort=True):
        _, a, b = excess_error(ok, regime, label, "smoother", metric="max_position_error")  # paired by trial
        r = a / b
        cells = [f"{np.mean(r > k):.2f}" for k in args.k] if label != "smoother" else ["-"] * len(args.k)
        p90, mx = (f"{np.percentile(r, 90):.1f}", f"{r.max():.1f}") if label != "smoother" else ("-", "-")
        print(f"| {regime} | {label} | {len(g)} | {g['max_position_error'].median():.1f} | {p90} | {mx} | "
              + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
