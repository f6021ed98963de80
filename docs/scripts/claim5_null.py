"""Null simulation for claim 5: n logs, 3 filters, K epochs; each log has its own NEES trend shared by
the filters, b_j ~ N(0, sd) (scale exp(b_j (t/(K-1) - 1/2)) on chi2(3) draws), symmetric about 0, so
the population's expected change of the share above the band is 0. Counts how often each interval
method decides "holds" (lower bound > 0; at most 2.5 % promised at 95 %) and how often its interval
misses the true growth 0 (lo > 0 or hi < 0; at most 5 % promised).
Usage: python docs/scripts/claim5_null.py REPS (1000 for the table in docs/measurements.md)."""
import sys

import numpy as np
from scipy import stats

from validation.stats import median_interval

N_BOOT = 2000
HI = stats.chi2.ppf(0.975, 3)


def sim(rng, n, K, F=3, sd=1.0, noise=0.3):
    b = rng.normal(0, sd, n)
    t = np.arange(K) / (K - 1) - 0.5
    out = []
    for _ in range(F):
        c = rng.normal(0, noise, n)  # per filter and log level
        scale = np.exp(b[:, None] * t[None, :] + c[:, None])
        out.append(scale * rng.chisquare(3, (n, K)))
    return out


def thirds(K):
    third = K // 3
    return np.arange(third), np.arange(K - third, K)


def pct(b, level):
    rest = b[1:]
    return np.percentile(rest, [100 * (1 - level) / 2, 100 * (1 + level) / 2], method="nearest")


def old(mats, rng, level=0.95):
    diffs = []
    for m in mats:
        first, last = thirds(m.shape[1])
        above = m > HI
        res = []
        for cols in (last, first):
            num = above[:, cols].sum(1).astype(float)
            den = np.full(m.shape[0], float(len(cols)))
            n = num.size
            idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
            res.append(num[idx].sum(1) / den[idx].sum(1))
        diffs.append(res[0] - res[1])
    return pct(np.mean(diffs, axis=0), level)


def shared(mats, rng, level=0.95):
    n = mats[0].shape[0]
    idx = np.vstack([np.arange(n), rng.integers(0, n, size=(N_BOOT, n))])
    diffs = []
    for m in mats:
        first, last = thirds(m.shape[1])
        above = m > HI
        nl, nf = above[:, last].sum(1).astype(float), above[:, first].sum(1).astype(float)
        dl, df = np.full(n, float(len(last))), np.full(n, float(len(first)))
        diffs.append(nl[idx].sum(1) / dl[idx].sum(1) - nf[idx].sum(1) / df[idx].sum(1))
    return pct(np.mean(diffs, axis=0), level)


def sign(mats, rng, level=0.95):
    per = []
    for m in mats:
        first, last = thirds(m.shape[1])
        above = m > HI
        per.append(above[:, last].mean(1) - above[:, first].mean(1))
    ci = median_interval(np.mean(per, axis=0), level)
    return ci.lo, ci.hi


def main():
    reps = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    for n, K in ((10, 60), (16, 60), (30, 60)):
        rng = np.random.default_rng(12345 + n)
        counts = {k: [0, 0] for k in ("old", "shared", "sign")}
        for _ in range(reps):
            mats = sim(rng, n, K)
            for name, f in (("old", old), ("shared", shared), ("sign", sign)):
                lo, hi = f(mats, rng)
                counts[name][0] += lo > 0
                counts[name][1] += (lo > 0) or (hi < 0)
        print(f"n={n} logs, K={K} epochs, {reps} null sweeps: " + "; ".join(
            f"{k}: false 'holds' {100 * a / reps:.1f} %, interval misses 0 {100 * b / reps:.1f} %"
            for k, (a, b) in counts.items()))


main()
