"""FastSLAM with unknown ("ml") data association: the compiled backend against numpy, same runs.

    python benchmarks/bench_backends_ml.py [--particles 100] [--repeat 2] [--steps 3000] [--no-victoria]

Two logs: the association benchmark's cluttered log (``bench_association.py``: one loop of the
default course in the ``cluttered`` regime, its first ``--steps`` steps) and Victoria Park with its
landmark ids hidden (``victoria_unknown.py``'s ``hide_ids``; 6968 steps, 151 ids in the file, so
the numpy implementation's maps are the tree). For FastSLAM 1.0 and 2.0 with ``association="ml"``
and M = ``--particles``: the best CPU time (``time.process_time``) of ``--repeat`` runs of each
backend, interleaved, and whether the two backends made the same decisions (resamplings, the
association of every observation) and how far their pose estimates are apart. The load average is
printed: the machine is shared.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from datasets import get_regime, load_course, simulate
from fastslam import FastSLAM1, FastSLAM2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import load_line, timing_parser  # noqa: E402  (the benchmarks' folder, just put on the path)


def logs(steps: int, victoria: bool):
    reg = get_regime("cluttered")
    out = [("cluttered", simulate(load_course(reg.course or "default"), reg, loops=1, rng=np.random.default_rng(1),
                                  seed=1).head(steps))]
    if victoria:
        from victoria_unknown import hide_ids

        from datasets.victoria import load_victoria

        out.append(("victoria", hide_ids(load_victoria(), np.random.default_rng(2323))))
    return out


def main(argv=None) -> int:
    ap = timing_parser(__doc__, repeat=2)
    ap.add_argument("--particles", type=int, default=100, help="particles of each filter (default %(default)s)")
    ap.add_argument("--steps", type=int, default=3000, help="first steps of the cluttered log (default %(default)s)")
    ap.add_argument("--no-victoria", action="store_true", help="only the cluttered log")
    args = ap.parse_args(argv)
    from fastslam.core import compiled_kernels

    compiled_kernels()
    print(load_line())
    for name, log in logs(args.steps, not args.no_victoria):
        print(f"{name}: {log.n_steps} steps, {int(log.obs_step.size)} observations, "
              f"{len(log.landmark_ids)} landmark ids")
        for cls in (FastSLAM1, FastSLAM2):
            cfg = cls(n_particles=args.particles, association="ml")
            best, est = {"numba": np.inf, "numpy": np.inf}, {}
            for r in range(args.repeat):
                for b in best:
                    c0 = time.process_time()
                    est[b] = replace(cfg, backend=b).run(log, np.random.default_rng(r))
                    best[b] = min(best[b], time.process_time() - c0)
            a, n = est["numba"], est["numpy"]
            same = a.n_resamples == n.n_resamples and np.array_equal(a.obs_assoc, n.obs_assoc)
            print(f"  {cls.__name__}-ml-{args.particles}: numba {best['numba']:.2f} s ({a.info['backend']}), numpy "
                  f"{best['numpy']:.2f} s CPU, x{best['numpy'] / best['numba']:.1f}; same decisions {same}, "
                  f"{len(a.landmark_ids)} landmarks, largest |pose difference| "
                  f"{float(np.abs(a.pose_mean - n.pose_mean).max()):.1e}; load {os.getloadavg()[0]:.2f}", flush=True)
    print(load_line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
