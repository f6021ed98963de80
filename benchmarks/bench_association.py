"""Per-step cost of FastSLAM 1.0 / 2.0 with unknown ("ml") vs known data association, and how the
"ml" cost per scan behaves as the map grows.

    python benchmarks/bench_association.py [--regime cluttered] [--steps 3000] [--repeat 2] [--backends numba,numpy]
                                           [--particles 100,1000] [--json out.json]
    python benchmarks/bench_association.py --growth [--course lawnmower:4:1200] [--growth-steps 12000]

Table (default): one log of the default course (35 landmarks) in ``--regime`` (``nominal``,
``cluttered`` or ``ambiguous``, whose course is the doubled ``ambiguous`` one), cut to its first
``--steps`` control steps; for each filter, association and M in ``--particles`` (100, 1000) the
best CPU time (``time.process_time``) of ``--repeat`` runs, interleaved (also across ``--backends``),
and the cost per control step and per particle-step, with the ratio ml/known. The growth mode
times the numpy implementation's scans (the pre-filter it measures is numpy's).

Growth (``--growth``): FastSLAM 1.0 "ml" at M = 100 on a cluttered lawnmower course (2 false returns
per scan, P = 0.9: every particle's map keeps growing, with the landmarks left behind and the false
returns seen once) for ``--growth-steps`` steps, in two variants run one after the other on the same
log and stream: ``prefilter`` (the filter as it is: only candidates near the particles,
fastslam/association.py's LandmarkIndex) and ``all keys`` (every key any particle holds evaluated
at every scan, the cost before the pre-filter; the same estimate bit for bit, checked). Printed:
CPU ms per scan in consecutive windows against the keys held.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from datasets import get_regime, load_course, make_regime, simulate
from fastslam import FastSLAM1, FastSLAM2


def table(args) -> list[dict]:
    regime = get_regime(args.regime)
    course = load_course(regime.course or "default")
    log = simulate(course, regime, loops=1, rng=np.random.default_rng(1), seed=1).head(args.steps)
    T = log.n_steps
    print(f"course {course.name}, regime {regime.name}: {T} steps, {len(log.obs_step)} observations "
          f"({int(log.is_clutter.sum())} false returns); CPU seconds, best of {args.repeat}")
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    rows = []
    for cls in (FastSLAM1, FastSLAM2):
        for M in (int(m) for m in args.particles.split(",")):
            cases = [(assoc, b) for b in backends for assoc in ("known", "ml")]
            best = dict.fromkeys(cases, np.inf)
            for r in range(args.repeat):
                for assoc, b in cases:  # interleaved: the machine's load falls on all alike
                    c0 = time.process_time()
                    cls(n_particles=M, association=assoc, backend=b).run(log, np.random.default_rng(r))
                    best[assoc, b] = min(best[assoc, b], time.process_time() - c0)
            for (assoc, b), t in best.items():
                rows.append({"filter": cls.__name__, "M": M, "association": assoc, "backend": b, "cpu_s": t,
                             "per_step_ms": 1e3 * t / T, "per_particle_step_us": 1e6 * t / (T * M),
                             "load_1min": os.getloadavg()[0]})
                print(f"{cls.__name__:10s} M={M:5d} {assoc:5s} {b:5s} {t:7.2f} s  {1e3 * t / T:7.3f} ms/step  "
                      f"{1e6 * t / (T * M):7.3f} us/particle-step")
            for b in backends:
                print(f"{'':10s} M={M:5d} {b} ml/known {best['ml', b] / best['known', b]:.2f}")
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return rows


def growth(args) -> list[dict]:
    import fastslam.association as fa
    from fastslam.fastslam1 import _FS1Run

    course = load_course(args.course)
    regime = make_regime(name="cluttered", clutter=2.0, detection_probability=0.9)
    log = simulate(course, regime, loops=1, rng=np.random.default_rng(1), seed=1)
    log = log.head(min(args.growth_steps, log.n_steps))
    print(f"course {course.name} ({course.landmarks.shape[0]} landmarks), 2 false returns per scan, P = 0.9: "
          f"{log.n_steps} steps; FastSLAM 1.0 ml, M = 100")
    orig_scan, orig_cand = _FS1Run.scan_ml, fa.LandmarkIndex.candidates
    rows, digests = [], {}
    for variant in ("prefilter", "all keys"):
        per_scan: list[tuple[float, int]] = []

        def timed_scan(self, k, sl, z, per_scan=per_scan):
            c0 = time.process_time()
            orig_scan(self, k, sl, z)
            per_scan.append((time.process_time() - c0, int(self.lm_index.live.sum())))

        _FS1Run.scan_ml = timed_scan
        if variant == "all keys":
            fa.LandmarkIndex.candidates = lambda self, *a, **k: np.flatnonzero(self.live)
        try:
            est = FastSLAM1(n_particles=100, association="ml", backend="numpy").run(log, np.random.default_rng(0))
        finally:
            _FS1Run.scan_ml, fa.LandmarkIndex.candidates = orig_scan, orig_cand
        digests[variant] = (est.pose_mean.tobytes(), est.landmark_mean.tobytes(), est.obs_assoc.tobytes())
        t = np.array([p[0] for p in per_scan])
        keys = np.array([p[1] for p in per_scan])
        w = max(1, t.size // args.windows)
        print(f"  {variant}: {t.sum():.1f} s CPU in all")
        for a in range(0, t.size - w + 1, w):
            row = {"variant": variant, "scans": [a, a + w], "keys_held": int(keys[a + w - 1]),
                   "ms_per_scan": 1e3 * float(t[a:a + w].mean())}
            rows.append(row)
            print(f"    scans {a:5d}-{a + w:5d}  keys {row['keys_held']:6d}  {row['ms_per_scan']:7.2f} ms/scan")
    same = digests["prefilter"] == digests["all keys"]
    print(f"  the same estimate bit for bit: {same}")
    if not same:
        raise SystemExit("the pre-filter changed the estimate")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regime", default="cluttered")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--particles", default="100,1000")
    ap.add_argument("--backends", default="numba", help="comma-separated FastSLAM backends (numba, numpy)")
    ap.add_argument("--growth", action="store_true", help="the per-scan cost as the map grows instead of the table")
    ap.add_argument("--course", default="lawnmower:4:1200")
    ap.add_argument("--growth-steps", type=int, default=12000)
    ap.add_argument("--windows", type=int, default=6)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if args.growth:
        out = {"mode": "growth", "course": args.course, "rows": growth(args)}
    else:
        out = {"mode": "table", "regime": args.regime, "steps": args.steps, "rows": table(args)}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
