"""Compare two sweeps of the same plan run with the numpy and the numba FastSLAM backend.

    python benchmarks/compare_backends.py NUMPY_SWEEP_DIR NUMBA_SWEEP_DIR

Both sweeps must have the same sweep hash (the backend is not recorded, so a sweep file with
``backend = "numpy"`` added to its FastSLAM estimators plans the same tasks and seeds). Prints
whether every run resampled as often, and per (configuration, regime) the median aligned ATE of
both, their ratio, a paired bootstrap 95 % interval of the median log ratio (2000 resamples,
seed 0) and the largest |ln ratio| of any run; then both sweeps' summed estimator time.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    a = pd.read_parquet(Path(args[0]) / "runs.parquet").set_index("task_id")
    b = pd.read_parquet(Path(args[1]) / "runs.parquet").set_index("task_id")
    if a.sweep_hash.iloc[0] != b.sweep_hash.iloc[0] or set(a.index) != set(b.index):
        print("the two sweeps plan different tasks (sweep hashes differ)", file=sys.stderr)
        return 2
    b = b.loc[a.index]
    print(f"runs {len(a)}, same resampling count in every run: {bool((a.n_resamples == b.n_resamples).all())}")
    rows = []
    rng = np.random.default_rng(0)
    for (label, regime), g in a.groupby(["label", "regime"]):
        h = b.loc[g.index]
        r = np.log(h.ate_aligned / g.ate_aligned).to_numpy()
        boots = np.median(r[rng.integers(0, r.size, (2000, r.size))], axis=1)
        rows.append((label, regime, r.size, g.ate_aligned.median(), h.ate_aligned.median(),
                     h.ate_aligned.median() / g.ate_aligned.median(), np.exp(np.percentile(boots, 2.5)),
                     np.exp(np.percentile(boots, 97.5)), float(np.abs(r).max())))
    cols = ["label", "regime", "n", "median_ate_numpy", "median_ate_numba", "ratio", "ci95_lo", "ci95_hi",
            "max_abs_ln_ratio"]
    print(pd.DataFrame(rows, columns=cols).to_string(index=False))
    print(f"estimator time (sum of run wall times): numpy {a.wall_time_s.sum():.1f} s, "
          f"numba {b.wall_time_s.sum():.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
