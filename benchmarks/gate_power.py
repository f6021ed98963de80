"""The gate's power and false-alarm rate, measured on the ``ci`` profile's logs (docs/gate.md).

Design (a full ci sweep per change would be 60+ sweeps): take one ``ci`` sweep directory (its logs and
its runs are stream offset 0) and rerun its FastSLAM tasks under K - 1 further **stream offsets**: the
task's estimator seed ``SeedSequence(root, spawn_key=(trial, h1, h2))`` becomes ``(trial, h1, h2, k)``,
so offset k is the same code on the same logs with other random draws. The EKF and smoother rows are
deterministic (rng unused) and identical at every offset. Then:

* **false alarms**: every ordered pair (a, b), a != b, of offsets is a change that only alters the
  filters' random draws: reference made from offset a's rows, gate run on offset b's; the share that
  fails. (The K (K - 1) pairs share offsets, so they are not independent; the disjoint pairs
  (0, 1), (2, 3), ... are also reported.)
* **planted regressions of exact size**: the same pairs with offset b's ATE multiplied by f (1.1, 1.2,
  1.5, 2) on every FastSLAM row, on FastSLAM 2.0's rows only, on one label (fastslam2-M100, nominal),
  or on the EKF rows (a deterministic baseline: its reference and new values then differ by f
  exactly); the share that fails.
* **real planted bugs**, run once each on offset 0's streams: FastSLAM told a sensor noise x0.5 or a
  motion noise x2 of the truth (the log's ``assumed_noise``), FastSLAM 2.0's observation Jacobian x1.3,
  the EKF's observation pose Jacobian's heading column x1.5, the EKF told a motion noise x2; for each
  the median paired ATE ratio per label and the gate's verdict against offset 0.

``python benchmarks/gate_power.py SWEEP_DIR --work DIR [--offsets 11] [--workers 2]`` runs what is not
cached in DIR (one parquet file per offset and per bug) and prints the tables.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

FACTORS = (1.1, 1.2, 1.5, 2.0)
COLUMNS = ("ate_raw", "map_rmse_raw", "nees_share_in_band", "nees_share_above", "diverged", "wall_time_s")
BUGS = {
    "fs-sensor-noise-x0.5": ("fastslam", "assumed sigma_r, sigma_b x0.5 (over-confident sensor)"),
    "fs-motion-noise-x2": ("fastslam", "assumed sigma_v, sigma_g x2"),
    "fs2-jacobian-x1.3": ("fastslam2", "FastSLAM 2.0's observation Jacobian x1.3"),
    "ekf-jacobian-heading-x1.5": ("ekf", "EKF observation Jacobian's heading column x1.5"),
    "ekf-motion-noise-x2": ("ekf", "EKF assumed sigma_v, sigma_g x2"),
}


def _log_with_noise(log, scale: dict):
    noise = {**log.header["assumed_noise"]}
    for k, f in scale.items():
        noise[k] = float(noise[k]) * f
    return log.replace(header={**log.header, "assumed_noise": noise})


@contextlib.contextmanager
def _patched(bug: str | None):
    undo = []
    if bug == "fs2-jacobian-x1.3":
        import fastslam.fastslam2 as f2

        orig = f2.predict_observation

        def wrong(*a):
            d, b, a_, b_, c_, e_ = orig(*a)
            return d, b, 1.3 * a_, 1.3 * b_, 1.3 * c_, 1.3 * e_

        f2.predict_observation = wrong
        undo.append(lambda: setattr(f2, "predict_observation", orig))
    elif bug == "ekf-jacobian-heading-x1.5":
        import baselines.ekf_slam as E

        orig = E.observe_jacobians

        def wrong(xv, lm):
            Hv, Hl = orig(xv, lm)
            Hv = np.array(Hv, dtype=float)
            Hv[..., 2] *= 1.5
            return Hv, Hl

        E.observe_jacobians = wrong
        undo.append(lambda: setattr(E, "observe_jacobians", orig))
    try:
        yield
    finally:
        for u in undo:
            u()


def run_task(job: dict) -> dict:
    """One estimator run of the study (a top-level function: it pickles for the process pool)."""
    from datasets import load_log
    from validation.metrics import compute_metrics
    from validation.runner import run_estimator
    from validation.sweep.plan import rng_from

    log = load_log(job["log_path"])
    run_log = log
    bug = job.get("bug")
    if bug == "fs-sensor-noise-x0.5":
        run_log = _log_with_noise(log, {"sigma_r": 0.5, "sigma_b": 0.5})
    elif bug in ("fs-motion-noise-x2", "ekf-motion-noise-x2"):
        run_log = _log_with_noise(log, {"sigma_v": 2.0, "sigma_g": 2.0})
    seed = json.loads(job["estimator_seed"])
    if job["offset"]:
        seed = {**seed, "spawn_key": [*seed["spawn_key"], int(job["offset"])]}
    with _patched(bug):
        est = run_estimator(job["estimator"], json.loads(job["params"]), run_log, rng_from(seed), seed=seed)
    m = compute_metrics(log, est.replace(log_sha256=log.sha256), job["divergence_threshold"]).scalars
    return {**{k: job[k] for k in ("task_id", "trial", "trial_id", "regime", "estimator", "label", "config_hash",
                                    "log_sha256", "status")}, **{k: m[k] for k in COLUMNS if k in m},
            "wall_time_s": float(est.wall_time_s), "offset": int(job["offset"]), "bug": bug or ""}


def _jobs(base: pd.DataFrame, root: Path, offset: int, bug: str | None, which) -> list[dict]:
    rows = base[which(base)]
    return [{**r, "log_path": str(root / "logs" / f"{r['trial_id']}.npz"), "offset": offset, "bug": bug}
            for r in rows.to_dict("records")]


def _run(jobs, workers: int) -> pd.DataFrame:
    if workers <= 1:
        return pd.DataFrame([run_task(j) for j in jobs])
    with ProcessPoolExecutor(workers) as ex:
        return pd.DataFrame(list(ex.map(run_task, jobs, chunksize=1)))


def collect(sweep: Path, work: Path, k: int, workers: int, skip_bugs: bool = False) -> tuple[dict, dict]:
    base = pd.read_parquet(sweep / "runs.parquet")
    base = base[base["status"] == "ok"].copy()
    fs = base["estimator"].str.startswith("fastslam")
    work.mkdir(parents=True, exist_ok=True)
    offsets = {0: base}
    for off in range(1, k):
        path = work / f"offset_{off:02d}.parquet"
        if not path.exists():
            t0 = time.perf_counter()
            new = _run(_jobs(base, sweep, off, None, lambda b: b["estimator"].str.startswith("fastslam")), workers)
            new.to_parquet(path, index=False)
            print(f"offset {off}: {len(new)} runs in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        new = pd.read_parquet(path)
        offsets[off] = pd.concat([base[~fs], new], ignore_index=True)
    bugs = {}
    for bug, (who, _) in ({} if skip_bugs else BUGS).items():
        path = work / f"bug_{bug}.parquet"
        if not path.exists():
            t0 = time.perf_counter()
            new = _run(_jobs(base, sweep, 0, bug, lambda b, w=who: b["estimator"].str.startswith(w)), workers)
            new.to_parquet(path, index=False)
            print(f"bug {bug}: {len(new)} runs in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        new = pd.read_parquet(path)
        bugs[bug] = pd.concat([base[~base["task_id"].isin(new["task_id"])], new], ignore_index=True)
    return offsets, bugs


#: the bootstrap intervals only print (and decide unpaired rows, of which the study has none): fewer resamples
STUDY_SETTINGS = {"n_boot": 100}


def gate_fails(ref_runs: pd.DataFrame, new_runs: pd.DataFrame, ref_cache: dict, key) -> tuple[bool, list]:
    from validation.judge.gate import compare, distributions

    if key not in ref_cache:
        ref_cache[key] = {"entries": list(distributions(ref_runs, STUDY_SETTINGS).values())}
    res = compare(ref_cache[key], distributions(new_runs, STUDY_SETTINGS))
    return (not res.passed), [f"{r.regime}/{r.label} ({r.metric})" for r in res.regressions]


def planted(runs: pd.DataFrame, f: float, where: str) -> pd.DataFrame:
    r = runs.copy()
    if where == "all FastSLAM labels":
        sel = r["estimator"].str.startswith("fastslam")
    elif where == "FastSLAM 2.0 labels":
        sel = r["estimator"] == "fastslam2"
    elif where == "one label (fastslam2-M100, nominal)":
        sel = (r["label"] == "fastslam2-M100") & (r["regime"] == "nominal")
    else:  # "EKF (deterministic)"
        sel = r["estimator"] == "ekf"
    r.loc[sel, "ate_raw"] = r.loc[sel, "ate_raw"].to_numpy(dtype=float) * f
    return r


def project(offsets: dict, n_seeds: int, factor: float, rng: np.random.Generator, reps: int = 600,
            alpha: float = 0.01, m: int = 8) -> float:
    """Projected detection rate of the pooled FastSLAM rows at ``n_seeds`` seeds (a projection, not a
    measurement): per trial of the projected sweep one of the sweep's logs (of its regime) and an
    independent ordered pair of offsets, ATE x ``factor`` on the new side, the stratified signed-rank
    p of each FastSLAM estimator, detected when the smaller p x ``m`` (Bonferroni over the live pooled
    rows) is below ``alpha``."""
    from validation.judge.paired import signed_rank, stratified

    k = len(offsets)
    fs = {o: r[r["estimator"].str.startswith("fastslam")] for o, r in offsets.items()}
    table = pd.concat([r.assign(offset=o) for o, r in fs.items()])
    table["ate"] = np.minimum(table["ate_raw"].astype(float).fillna(np.inf), 1e3)
    piv = {key: g.pivot(index="trial", columns="offset", values="ate").to_numpy()
           for key, g in table.groupby(["regime", "label"])}
    est_of = table.groupby("label")["estimator"].first().to_dict()
    hits = 0
    for _ in range(reps):
        pick = {reg: rng.choice(x.shape[0], n_seeds, replace=n_seeds > x.shape[0]) for (reg, _), x in piv.items()}
        ab = np.array([rng.choice(k, 2, replace=False) for _ in range(n_seeds)])
        strata: dict = {}
        for (reg, lab), x in piv.items():
            rows = x[pick[reg]]
            i = np.arange(n_seeds)
            d = np.log(rows[i, ab[:, 1]] * factor) - np.log(rows[i, ab[:, 0]])
            strata.setdefault(est_of[lab], []).append(signed_rank(d))
        hits += min(stratified(t).p_up for t in strata.values()) * m < alpha
    return hits / reps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, help="a ci sweep directory (offset 0; its logs are reused)")
    ap.add_argument("--work", type=Path, required=True, help="where the offsets' and bugs' runs are cached")
    ap.add_argument("--offsets", type=int, default=11)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-pairs", type=int, default=0, help="use only the first N ordered pairs (0 = all)")
    ap.add_argument("--skip-bugs", action="store_true", help="leave the planted bugs out")
    ap.add_argument("--project", type=int, nargs="*", default=[], metavar="SEEDS",
                    help="also project the pooled rows' detection rate at these seed counts (from the offsets)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    offsets, bugs = collect(a.sweep, a.work, a.offsets, a.workers, a.skip_bugs)
    pairs = [(x, y) for x in offsets for y in offsets if x != y]
    if a.max_pairs:
        pairs = pairs[: a.max_pairs]
    disjoint = [(x, x + 1) for x in range(0, a.offsets - 1, 2)]
    cache: dict = {}
    fa = [gate_fails(offsets[x], offsets[y], cache, x) for x, y in pairs]
    n_fa = sum(f for f, _ in fa)
    n_fa_dis = sum(gate_fails(offsets[x], offsets[y], cache, x)[0] for x, y in disjoint)
    print(f"# gate power study: {a.sweep} with {a.offsets} stream offsets ({len(pairs)} ordered pairs)\n")
    print(f"false alarms (changes of the random draws only): {n_fa} / {len(pairs)} ordered pairs "
          f"({100 * n_fa / len(pairs):.1f} %); disjoint pairs {n_fa_dis} / {len(disjoint)}")
    why = sorted({w for f, ws in fa if f for w in ws})
    if why:
        print("  rows that fired: " + "; ".join(why))
    print("\n| planted x f on | " + " | ".join(f"x{f:g}" for f in FACTORS) + " |")
    print("|---|" + "---|" * len(FACTORS))
    for where in ("all FastSLAM labels", "FastSLAM 2.0 labels", "one label (fastslam2-M100, nominal)",
                  "EKF (deterministic)"):
        cells = []
        for f in FACTORS:
            hits = sum(gate_fails(offsets[x], planted(offsets[y], f, where), cache, x)[0] for x, y in pairs)
            cells.append(f"{100 * hits / len(pairs):.0f} % ({hits}/{len(pairs)})")
        print(f"| {where} | " + " | ".join(cells) + " |")
    print("\n| planted bug | label: median paired ATE ratio (new / offset 0) | gate |")
    print("|---|---|---|")
    base = offsets[0]
    for bug, (_who, what) in BUGS.items():
        if bug not in bugs:
            continue
        new = bugs[bug]
        changed = new[new["bug"].fillna("") == bug] if "bug" in new else new
        ratios = []
        for (reg, lab), g in changed.groupby(["regime", "label"], sort=True):
            b = base[(base["regime"] == reg) & (base["label"] == lab)].set_index("trial")["ate_raw"]
            n = g.set_index("trial")["ate_raw"].reindex(b.index)
            ratios.append(f"{reg}/{lab} x{np.exp(np.nanmedian(np.log(n.to_numpy() / b.to_numpy()))):.2f}")
        failed, regs = gate_fails(base, new, cache, 0)
        verdict = ("FAIL: " + ", ".join(regs[:4]) + (" ..." if len(regs) > 4 else "")) if failed else "PASS"
        print(f"| {bug}: {what} | {'; '.join(ratios)} | {verdict} |")
    if a.project:
        rng = np.random.default_rng(0)
        print("\n| projected at seeds | " + " | ".join(f"x{f:g}" for f in (1.0, *FACTORS)) + " |")
        print("|---|" + "---|" * (len(FACTORS) + 1))
        for n in a.project:
            print(f"| {n} | " + " | ".join(f"{100 * project(offsets, n, f, rng):.0f} %" for f in (1.0, *FACTORS))
                  + " |")
    print(f"\n(analysis and runs: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
