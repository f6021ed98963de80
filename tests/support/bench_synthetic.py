"""Synthetic sweep results with the store's schema, for testing the report and the gate.

``synthetic_tables(rng)`` builds ``runs`` and ``series`` DataFrames with the columns of
:mod:`validation.metrics` from seeded random numbers, following a simple model in which FastSLAM 2.0
beats 1.0 (its error grows slowly with the motion noise, and it hardly diverges), the smoother is the
most accurate and consistent, and the filters' NEES grows with time. ``write_synthetic_sweep`` writes
them as a sweep directory, optionally with a real log and hand-made estimates for the representative
seed (seed index 0) of every regime, so the trajectory figures have something to draw.

Nothing here is used by a real sweep: it is the test fixture of the report and the gate.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

REGIMES = {  # name: (motion_scale, sensor_scale)
    "nominal": (1.0, 1.0),
    "high_motion": (3.0, 1.0),
    "very_high_motion": (6.0, 1.0),
    "precise_sensor": (1.0, 0.2),
    "motion_x2": (2.0, 1.0),
    "motion_x4": (4.0, 1.0),
    "motion_x8": (8.0, 1.0),
}
LADDER = ("motion_x2", "motion_x4", "motion_x8")
PARTICLES = (1, 10, 100, 1000)


def label_of(estimator: str, n_particles=None, weighting=None) -> str:
    if n_particles is None:
        return estimator
    out = f"{estimator}-M{int(n_particles)}"
    return f"{out}-{weighting}" if weighting else out


def configs(regime: str):
    """The (estimator, n_particles, weighting) grid of a nightly-like sweep for ``regime``."""
    grid = []
    counts = (100,) if regime in LADDER else PARTICLES
    for m in counts:
        grid.append(("fastslam1", m, None))
        for w in ("marginal", "ratio") if (m == 100 or regime in LADDER) else ("marginal",):
            grid.append(("fastslam2", m, w))
    if regime not in LADDER:
        grid += [("ekf", None, None), ("smoother", None, None), ("isam2", None, None)]
    return grid


def _base_ate(est, m, s, sens):
    if est == "fastslam1":
        return 0.4 * (1 + 4 / np.sqrt(m)) * s ** 0.9 * sens ** 0.3
    if est == "fastslam2":
        return 0.25 * (1 + 0.5 / np.sqrt(m)) * s ** 0.25 * sens ** 0.3
    if est == "ekf":
        return 0.35 * s ** 0.5
    if est == "smoother":
        return 0.15 * s ** 0.5
    return 0.16 * s ** 0.5


def _p_diverge(est, m, s):
    if est == "fastslam1":
        return float(min(0.9, 0.03 * s * (1 + 3 / np.sqrt(m))))
    if est == "ekf":
        return 0.02 * s
    return 0.0


def _nees_growth(est):
    return {"fastslam1": 3.0, "fastslam2": 1.5, "ekf": 1.0}.get(est, 0.0)


def synthetic_tables(rng: np.random.Generator, n_seeds: int = 12, n_epochs: int = 40, regimes=None,
                     root_seed: int = 20261213, dt_epoch: float = 0.2):
    """(runs, series) DataFrames with the store's columns; deterministic given ``rng``'s state."""
    regimes = list(regimes or REGIMES)
    single = stats.chi2.ppf([0.025, 0.975], 3)
    runs, series = [], []
    trial = 0
    epochs = np.arange(n_epochs) * 8
    for regime in regimes:
        s, sens = REGIMES[regime]
        for seed_index in range(n_seeds):
            trial_id = f"t{trial:04d}-{regime}-s{seed_index:04d}"
            shared = np.exp(0.15 * rng.standard_normal())
            for est, m, w in configs(regime):
                label = label_of(est, m, w)
                params = {"n_particles": m} if m else {}
                if w:
                    params["weighting"] = w
                diverged = bool(rng.random() < _p_diverge(est, m or 1, s))
                ate = _base_ate(est, m or 1, s, sens) * shared * np.exp(0.2 * rng.standard_normal())
                if diverged:
                    ate = 10 + 40 * rng.random()
                t = np.linspace(0, 1, n_epochs)
                nees = rng.chisquare(3, n_epochs) * (1 + _nees_growth(est) * t)
                if diverged:
                    nees *= 100
                pe = np.abs(ate * np.exp(0.3 * rng.standard_normal(n_epochs)))
                runs.append({
                    "trial": trial, "trial_id": trial_id, "regime": regime, "motion_scale": s,
                    "sensor_scale": sens, "inflation": 1.0, "seed_index": seed_index, "root_seed": root_seed,
                    "estimator": est, "label": label, "params": json.dumps(params, sort_keys=True),
                    "n_particles": m, "weighting": w, "status": "ok", "error": None,
                    "ate_raw": ate, "ate_aligned": 0.8 * ate,
                    "map_rmse_raw": 0.9 * ate * np.exp(0.1 * rng.standard_normal()),
                    "map_rmse_aligned": 0.7 * ate, "final_position_error": float(pe[-1]),
                    "max_position_error": float(pe.max()),
                    "final_heading_error": 0.01 * ate, "mean_pose_nees": float(nees.mean()),
                    "mean_landmark_nees": float(2 * nees.mean() / 3), "mean_nis": np.nan,
                    "nees_share_in_band": float(np.mean((nees >= single[0]) & (nees <= single[1]))),
                    "nees_share_above": float(np.mean(nees > single[1])),
                    "nees_share_below": float(np.mean(nees < single[0])),
                    "diverged": diverged, "wall_time_s": 0.5 + 0.002 * (m or 200) * (1.5 if est == "fastslam2" else 1),
                    "n_resamples": int(3 * (m or 0) ** 0.5), "n_epochs": n_epochs, "log_sha256": "0" * 64,
                    "config_hash": f"h-{label}", "package_version": "0.1.0", "code_version": "synthetic",
                })
                for k in range(n_epochs):
                    series.append((trial, regime, seed_index, est, label, f"h-{label}", int(epochs[k]),
                                   float(epochs[k] * dt_epoch / 8), float(nees[k]), float(pe[k]), 0.01 * float(pe[k])))
            trial += 1
    runs = pd.DataFrame(runs)
    runs["n_particles"] = runs["n_particles"].astype("Int64")
    series = pd.DataFrame(series, columns=["trial", "regime", "seed_index", "estimator", "label", "config_hash",
                                           "epoch", "time_s", "pose_nees", "position_error", "heading_error"])
    return runs, series


def fake_estimate(log, label: str, estimator: str, config: dict, rng: np.random.Generator, error_scale: float):
    """An estimate of ``log`` whose errors are drawn from its own stated covariances."""
    from datasets import Estimate, wrap_angle

    ep = log.epochs
    K = ep.size
    sig = np.array([error_scale, error_scale, 0.02 * error_scale])
    walk = np.cumsum(rng.standard_normal((K, 3)), axis=0) / np.sqrt(np.arange(1, K + 1))[:, None]
    pose = log.true_poses[ep] + walk * sig
    pose[:, 2] = wrap_angle(pose[:, 2])
    pose[0] = log.true_poses[0]
    cov = np.broadcast_to(np.diag(sig ** 2), (K, 3, 3)).copy()
    L = log.landmark_ids.size
    lm_sig = 0.7 * error_scale
    lm = log.landmarks + lm_sig * rng.standard_normal((L, 2))
    a = rng.uniform(0.5, 1.5, L)
    lcov = np.zeros((L, 2, 2))
    lcov[:, 0, 0] = (lm_sig * a) ** 2
    lcov[:, 1, 1] = (lm_sig / a) ** 2
    return Estimate(estimator=estimator, config=config, log_sha256=log.sha256, epochs=ep, pose_mean=pose,
                    pose_cov=cov, landmark_ids=log.landmark_ids.copy(), landmark_mean=lm, landmark_cov=lcov,
                    ess=np.ones(K), seed=0, wall_time_s=1.0, info={"synthetic": True, "label": label})


def write_synthetic_sweep(out_dir, rng: np.random.Generator, course=None, **kw) -> Path:
    """Write runs.parquet, series.parquet, config and manifest into ``out_dir``; with a ``course``,
    also a log per regime (seed index 0) and an estimate per label on it."""
    from datasets import make_regime, save_estimate, save_log, simulate

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs, series = synthetic_tables(rng, **kw)
    runs.to_parquet(out / "runs.parquet", index=False)
    series.to_parquet(out / "series.parquet", index=False)
    (out / "manifest.json").write_text(json.dumps({"synthetic": True, "name": "synthetic"}))
    (out / "config.json").write_text(json.dumps({"name": "synthetic", "divergence_threshold": 10.0}))
    if course is not None:
        first = runs[runs.seed_index == 0]
        for trial_id, grp in first.groupby("trial_id", sort=True):
            row = grp.iloc[0]
            regime = make_regime(row.motion_scale, row.sensor_scale, name=row.regime)
            log = simulate(course, regime, loops=1, rng=rng, seed=int(row.trial))
            save_log(log, out / "logs" / f"{trial_id}.npz")
            for r in grp.itertuples():
                est = fake_estimate(log, r.label, r.estimator, json.loads(r.params), rng,
                                    error_scale=min(float(r.ate_raw), 5.0))
                save_estimate(est, out / "estimates" / f"{trial_id}--{r.label}.npz")
    return out
