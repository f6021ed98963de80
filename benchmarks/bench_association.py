"""Per-step cost of FastSLAM 1.0 / 2.0 with unknown ("ml") vs known data association.

    python benchmarks/bench_association.py [--regime nominal] [--steps 3000] [--repeat 2] [--json out.json]

One log of the default course (35 landmarks) in ``--regime`` (``nominal``, ``cluttered`` or
``ambiguous``, whose course is the doubled ``ambiguous`` one), cut to its first ``--steps`` control
steps; for each filter, association and M in 100, 1000 the best wall time of ``--repeat`` runs and
the cost per control step and per particle-step. "ml" also looks up every landmark any particle
holds at every scan (fastslam/association.py), so its cost grows with the map; the ratio ml/known
is printed.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from datasets import get_regime, load_course, simulate
from fastslam import FastSLAM1, FastSLAM2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regime", default="nominal")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--particles", default="100,1000")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    regime = get_regime(args.regime)
    course = load_course(regime.course or "default")
    log = simulate(course, regime, loops=1, rng=np.random.default_rng(1), seed=1).head(args.steps)
    T = log.n_steps
    print(f"course {course.name}, regime {regime.name}: {T} steps, {len(log.obs_step)} observations "
          f"({int(log.is_clutter.sum())} false returns)")
    rows = []
    for cls in (FastSLAM1, FastSLAM2):
        for M in (int(m) for m in args.particles.split(",")):
            t = {}
            for assoc in ("known", "ml"):
                best = np.inf
                for r in range(args.repeat):
                    t0 = time.perf_counter()
                    cls(n_particles=M, association=assoc).run(log, np.random.default_rng(r))
                    best = min(best, time.perf_counter() - t0)
                t[assoc] = best
                rows.append({"filter": cls.__name__, "M": M, "association": assoc, "wall_s": best,
                             "per_step_ms": 1e3 * best / T, "per_particle_step_us": 1e6 * best / (T * M)})
                print(f"{cls.__name__:10s} M={M:5d} {assoc:5s} {best:7.2f} s  {1e3 * best / T:7.3f} ms/step  "
                      f"{1e6 * best / (T * M):7.3f} us/particle-step")
            print(f"{'':10s} M={M:5d} ml/known {t['ml'] / t['known']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"regime": regime.name, "steps": T, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
