"""Time ``fastslam-bench --help`` (and a few verbs' ``--help``) as a fresh subprocess.

    python benchmarks/bench_cli_startup.py [--runs 7] [--verb sweep --verb metrics] [--compare /work/main]
                                           [--json out.json]

Each measurement is a new interpreter running ``validation.cli.main([... '--help'])`` with this
checkout first on ``PYTHONPATH`` (the ``fastslam-bench`` console script does the same import). The
median of ``--runs`` runs is reported, with the minimum and maximum: the machine is shared, so the
median is the fair number. ``--compare DIR`` times another checkout (e.g. the code before a change)
interleaved run by run with this one, so that both see the same machine load. It also lists which
heavy libraries (numpy, pandas, scipy, gtsam, matplotlib, pyarrow, duckdb, dask) each ``--help``
imported. Target: well under a second.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "pandas", "scipy", "gtsam", "matplotlib", "pyarrow", "duckdb", "dask")
PROBE = ("import sys\nfrom validation.cli import main\ntry:\n    main(sys.argv[1:])\nfinally:\n"
         "    print(' '.join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n")


def time_help(argv: list[str], runs: int, roots=(ROOT,)) -> list[dict]:
    code = PROBE.format(heavy=HEAVY)
    times = {r: [] for r in roots}
    imported = dict.fromkeys(roots, "")
    for _ in range(runs):
        for root in roots:  # interleaved: every checkout sees the same load
            env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", code, *argv], env=env, cwd=root, capture_output=True,
                               text=True)
            times[root].append(time.perf_counter() - t0)
            imported[root] = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    return [{"root": str(root), "argv": argv, "median_s": statistics.median(t), "min_s": min(t), "max_s": max(t),
             "runs": runs, "heavy_imported": imported[root].split()} for root, t in times.items()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--verb", action="append", default=[], help="also time VERB --help (repeatable)")
    ap.add_argument("--compare", metavar="DIR", help="also time the checkout in DIR (interleaved)")
    ap.add_argument("--json", help="write the results as JSON")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = time.perf_counter() - t0
    roots = (ROOT,) if not args.compare else (ROOT, Path(args.compare).resolve())
    argvs = [["--help"]] + [[v, "--help"] for v in args.verb]
    results = [r for argv in argvs for r in time_help(argv, args.runs, roots)]
    print(f"bare interpreter start: {bare:.3f} s")
    for r in results:
        print(f"{r['root']}: fastslam-bench {' '.join(r['argv']):16s} median {r['median_s']:.3f} s "
              f"(min {r['min_s']:.3f}, max {r['max_s']:.3f}, {r['runs']} runs); "
              f"imported: {', '.join(r['heavy_imported']) or 'none of ' + '/'.join(HEAVY)}")
    if args.json:
        Path(args.json).write_text(json.dumps({"bare_s": bare, "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
