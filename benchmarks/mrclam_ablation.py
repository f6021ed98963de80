"""Which part of MRCLAM's odometry error FS2 without barcodes cannot bear: the odometry replaced or filtered.

    nice -n 10 .venv/bin/python benchmarks/mrclam_ablation.py [--data DIR] [--robots 1 2 3 4 5] [--seeds 3]
        [--modes logged true white highpass:20 lowpass:20 v-only omega-only] [--particles 100] [--json FILE]

Each robot's log (``datasets.mrclam.load_mrclam``, defaults) is run as it is (``logged``) and with its
controls replaced; everything else (observations, the noise told to the estimators, the header) is
unchanged. With ``e`` = logged minus true controls per 0.02 s step (the true controls are the
Vicon's, ``Log.true_controls``):

* ``true``: the true controls (no odometry error at all);
* ``white``: true + white noise at the assumed sigmas (the model the filters are told, exactly;
  stream ``[20261217, robot]``);
* ``highpass:W``: true + ``e`` minus its W-second moving mean (only the error's fast part);
* ``lowpass:W``: true + the W-second moving mean of ``e`` (only its slow part);
* ``v-only`` / ``omega-only``: the logged speed (turn rate) with the true turn rate (speed);
* ``true-until:T`` / ``true-after:T``: the true controls before (after) T seconds, the logged ones
  after (before): which part of the run the filter cannot bear;
* ``debias``: the logged controls with the turn rate's fitted systematic part removed, ``a + k v``
  (least squares of the 1 s window means of ``e``'s turn rate on the true speed: an oracle odometry
  calibration against the truth);
* ``omega-scale:S``: the logged controls with the turn rate divided by 1 + S (a scale-factor
  calibration: Dataset 6's logged turn rate is about 10 % larger than the Vicon's, the slope of the
  1 s window means of ``e``'s turn rate on the logged one, in a least-squares fit on (1, omega, |omega|,
  v), being 0.086-0.129 on robots 1-5).

FS2 with the barcodes (``known``) and without (``ml``, ``existence_miss = "detection"``), ``--particles``,
streams ``[20261213, robot, seed]`` as in benchmarks/mrclam_eval.py; ATE raw against the Vicon truth
(m). One JSON line per (mode, robot, association) with the per-seed ATEs and CPU seconds (and for
ml the seeds' mean drift-free association error rate and split / merged true landmarks,
``validation.metrics.association.association_scores``), then a table of the means and the ml / known
ratios.

Before the runs, per robot: the RMS heading error of dead reckoning over 20 s and 60 s windows
against the white model's ``sigma_g dt sqrt(steps)``, the fitted ``k`` (rad per metre) and the share
of the 20 s windows' heading-error variance that a linear fit on (time, net turn, total turn,
distance) explains; and the odometry's heading drift at **revisits** (a landmark seen again
after more than 5 s): the integrated turn-rate error over the gap, its RMS, and the share of
revisits where it exceeds 3.7 model standard deviations (``sigma_g dt sqrt(steps)``, the 0.999
gate's radius were heading the only error).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
MODES = ("logged", "true", "white", "highpass:20", "lowpass:20", "v-only", "omega-only", "debias")
GAP_S = 5.0


def modified_controls(log, mode: str) -> np.ndarray:
    """The controls of ``mode`` (module docstring) for ``log``."""
    c, t = np.asarray(log.controls, float), np.asarray(log.true_controls, float)
    e = c - t
    if mode == "logged":
        return c.copy()
    if mode == "true":
        return t.copy()
    if mode == "white":
        n = log.assumed_noise
        g = np.random.default_rng([20261217, int(log.header["mrclam"]["robot"])])
        return t + g.standard_normal(t.shape) * [n.sigma_v, n.sigma_g]
    if mode == "v-only":
        return np.column_stack([c[:, 0], t[:, 1]])
    if mode == "omega-only":
        return np.column_stack([t[:, 0], c[:, 1]])
    if mode == "debias":
        a, k = turn_rate_bias(log)
        return np.column_stack([c[:, 0], c[:, 1] - (a + k * c[:, 0])])
    kind, _, w = mode.partition(":")
    if kind == "omega-scale" and w:
        return np.column_stack([c[:, 0], c[:, 1] / (1.0 + float(w))])
    if kind in ("true-until", "true-after") and w:
        k = min(c.shape[0], max(0, int(round(float(w) / log.dt))))
        first, then = (t, c) if kind == "true-until" else (c, t)
        return np.concatenate([first[:k], then[k:]])
    if kind in ("highpass", "lowpass") and w:
        n = max(1, int(round(float(w) / log.dt)))
        k = np.ones(n) / n
        slow = np.column_stack([np.convolve(e[:, i], k, mode="same") for i in range(2)])
        return t + (slow if kind == "lowpass" else e - slow)
    raise ValueError(f"unknown mode {mode!r} (one of {', '.join(MODES)}; any W s for highpass:W, lowpass:W, "
                     "true-until:W, true-after:W, omega-scale:S)")


def _windows(x, n):
    m = x.shape[0] // n
    return x[: m * n].reshape(m, n, *x.shape[1:])


def turn_rate_bias(log) -> tuple[float, float]:
    """(a rad/s, k rad/m): least squares of the 1 s window means of the turn-rate error on the true speed."""
    n = max(1, int(round(1.0 / log.dt)))
    e = _windows(log.controls - log.true_controls, n).mean(axis=1)
    v = _windows(log.true_controls, n).mean(axis=1)[:, 0]
    a, k = np.linalg.lstsq(np.column_stack([np.ones_like(v), v]), e[:, 1], rcond=None)[0]
    return float(a), float(k)


def odometry_statistics(log) -> dict:
    """The heading-error figures of the module docstring (before the revisit ones)."""
    out = {}
    sd_step = log.assumed_noise.sigma_g * log.dt
    for w in (20, 60):
        n = int(round(w / log.dt))
        d = _windows(log.controls[:, 1] - log.true_controls[:, 1], n).sum(axis=1) * log.dt
        out[f"heading_rms_{w}s"] = float(np.sqrt(np.mean(d**2)))
        out[f"model_{w}s"] = float(sd_step * np.sqrt(n))
    n = int(round(20 / log.dt))
    d = _windows(log.controls[:, 1] - log.true_controls[:, 1], n).sum(axis=1) * log.dt
    tc = _windows(log.true_controls, n)
    X = np.column_stack([np.full(d.size, 20.0), tc[..., 1].sum(1) * log.dt, np.abs(tc[..., 1]).sum(1) * log.dt,
                         tc[..., 0].sum(1) * log.dt])
    res = d - X @ np.linalg.lstsq(X, d, rcond=None)[0]
    out["explained_20s"] = float(1 - np.sum(res**2) / np.sum((d - d.mean()) ** 2))
    out["k_rad_per_m"] = turn_rate_bias(log)[1]
    return out


def revisit_drift(log, gap_s: float = GAP_S) -> dict:
    """The odometry's heading drift over the gaps before revisits (module docstring)."""
    err = np.concatenate([[0.0], np.cumsum(log.controls[:, 1] - log.true_controls[:, 1])]) * log.dt
    sd_step = log.assumed_noise.sigma_g * log.dt
    drift, z = [], []
    for lm in np.unique(log.obs_landmark):
        st = np.unique(log.obs_step[log.obs_landmark == lm])
        a, b = st[:-1], st[1:]
        g = (b - a) * log.dt > gap_s
        d = err[b[g]] - err[a[g]]
        drift.append(d)
        z.append(d / (sd_step * np.sqrt(b[g] - a[g])))
    d, z = np.concatenate(drift), np.concatenate(z)
    return {"revisits": int(d.size), "drift_rms_rad": float(np.sqrt(np.mean(d**2))) if d.size else 0.0,
            "beyond_gate": float(np.mean(np.abs(z) > 3.7)) if d.size else 0.0,
            "detection_probability": float(log.detection_probability)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--json", default=None, help="also write the JSON lines to this file")
    args = ap.parse_args(argv)
    from datasets.mrclam import load_mrclam
    from fastslam import FastSLAM2
    from validation.metrics.association import association_scores

    logs = {r: load_mrclam(args.data, r) for r in args.robots}
    for m in args.modes:  # refuse an unknown mode before any run
        try:
            modified_controls(logs[args.robots[0]], m)
        except ValueError as e:
            ap.error(f"--modes: {e}")
    out = open(args.json, "w") if args.json else None  # noqa: SIM115 - closed below
    for r, log in logs.items():
        stats = {k: round(v, 4) if isinstance(v, float) else v for k, v in
                 {**odometry_statistics(log), **revisit_drift(log)}.items()}
        print(json.dumps({"robot": r, **stats}), flush=True)
    table = {}
    for mode in args.modes:
        for r, log in logs.items():
            lg = dataclasses.replace(log, controls=modified_controls(log, mode))
            for assoc in ("known", "ml"):
                cfg = {"n_particles": args.particles}
                if assoc == "ml":
                    cfg.update(association="ml", existence_miss="detection")
                ates, scores, c0 = [], [], time.process_time()
                for s in range(args.seeds):
                    est = FastSLAM2(**cfg).run(lg, np.random.default_rng([20261213, r, s]))
                    d = est.pose_mean[:, :2] - lg.true_poses[est.epochs, :2]
                    ates.append(float(np.sqrt(np.mean(np.sum(d**2, 1)))))
                    if assoc == "ml":
                        scores.append(association_scores(lg.obs_landmark, est.obs_assoc, len(est.landmark_ids)))
                row = {"mode": mode, "robot": r, "association": assoc, "ate": [round(a, 3) for a in ates],
                       "mean": round(float(np.mean(ates)), 3), "cpu_s": round(time.process_time() - c0, 1)}
                if scores:
                    row.update({k: round(float(np.mean([sc[k] for sc in scores])), 3) for k in
                                ("association_error_rate", "n_split_landmarks", "n_merged_landmarks")})
                table[mode, r, assoc] = row["mean"]
                line = json.dumps(row)
                print(line, flush=True)
                if out:
                    out.write(line + "\n")
    if out:
        out.close()
    print("\n| odometry | " + " | ".join(f"robot {r} ml / known" for r in args.robots) + " | mean ml / known |")
    print("|---" * (len(args.robots) + 2) + "|")
    for mode in args.modes:
        cells = [f"{table[mode, r, 'ml']:.2f} / {table[mode, r, 'known']:.2f} "
                 f"({table[mode, r, 'ml'] / table[mode, r, 'known']:.1f}x)" for r in args.robots]
        ml = np.mean([table[mode, r, "ml"] for r in args.robots])
        kn = np.mean([table[mode, r, "known"] for r in args.robots])
        print(f"| {mode} | " + " | ".join(cells) + f" | {ml:.2f} / {kn:.2f} |")


if __name__ == "__main__":
    main()
