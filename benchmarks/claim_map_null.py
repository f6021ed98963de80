"""The claim map's false cells on simulated maps without an effect, under the map's own decision rule.

    python benchmarks/claim_map_null.py [--maps 300] [--cells 108] [--trials 30] [--sd 1 0.1] [--alpha 0.05] [--seed 0]

Per ``--sd``: ``--maps`` maps of ``--cells`` cells, each cell ``--trials`` paired log ratios drawn as
d ~ N(0, sd^2) (FS2 = FS1: no effect), its sign-test p-values (``validation.judge.claim_map.sign_p_values``)
and the map decided by ``validation.judge.claim_map.decide`` (Benjamini-Hochberg at ``--alpha``, a decided
equivalence first). Printed: the share of maps with a false "better" cell, the same share were each
cell judged alone (its difference p-value <= alpha), and per map the mean number of cells called
equivalent, of false "better" cells and their share of the decided cells (the false-discovery share).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=300)
    ap.add_argument("--cells", type=int, default=108)
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--sd", type=float, nargs="+", default=[1.0, 0.1])
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from validation.judge.claim_map import A_BETTER, B_BETTER, EQUIVALENT, decide_rows

    c0 = time.process_time()
    rng = np.random.default_rng(args.seed)
    for sd in args.sd:
        any_false = any_alone = 0
        eq, false, share = [], [], []
        for _ in range(args.maps):
            d = sd * rng.standard_normal((args.cells, args.trials))
            cs = decide_rows(d, args.alpha)
            f = sum(c.verdict in (A_BETTER, B_BETTER) for c in cs)
            dec = sum(c.verdict != "undecided" for c in cs)
            any_false += f > 0
            any_alone += any(c.p_difference <= args.alpha for c in cs)
            eq.append(sum(c.verdict == EQUIVALENT for c in cs))
            false.append(f)
            share.append(f / dec if dec else 0.0)
        print(f"sd {sd:g}: maps with a false 'better' cell {any_false / args.maps:.1%} (each cell alone "
              f"{any_alone / args.maps:.1%}); per map: equivalent {np.mean(eq):.1f} of {args.cells}, false 'better' "
              f"{np.mean(false):.2f}, false-discovery share {np.mean(share):.2%}", flush=True)
    print(f"cpu {time.process_time() - c0:.1f} s")


if __name__ == "__main__":
    main()
