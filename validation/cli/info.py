"""``fastslam-bench info``: what a log file holds."""

from __future__ import annotations

import math

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench info log.npz
  fastslam-bench info log.npz --json
"""


def summarize(log) -> dict:
    import numpy as np

    scans = log.scan_steps
    steps, counts = np.unique(log.obs_step, return_counts=True)
    per_scan = np.zeros(len(scans))
    per_scan[np.searchsorted(scans, steps)] = counts
    return {
        "course": log.header.get("course"),
        "motion_model": log.header["vehicle"]["model"],
        "steps": log.n_steps,
        "duration_s": log.n_steps * log.dt,
        "dt": log.dt,
        "scans": len(scans),
        "observe_every": log.observe_every,
        "observations": int(len(log.obs_step)),
        "landmarks": int(len(log.landmark_ids)),
        "landmarks_seen": int(len(np.unique(log.obs_landmark))),
        "visible_per_scan_mean": float(per_scan.mean()),
        "visible_per_scan_max": int(per_scan.max()) if len(per_scan) else 0,
        "has_truth": log.has_truth,
        # the true path, or without truth the dead-reckoned one (the controls integrated from the start)
        "path_length_m": float(np.sum(np.hypot(*np.diff(_path(log)[:, :2], axis=0).T))),
        "regime": log.header.get("regime"),
        "true_noise": log.header["true_noise"],
        "assumed_noise": log.header["assumed_noise"],
        "seed": log.header.get("seed"),
    }


def _path(log):
    import numpy as np

    if log.has_truth:
        return log.true_poses
    poses = np.empty((log.n_steps + 1, 3))
    poses[0] = log.start_pose
    for k in range(log.n_steps):
        poses[k + 1] = log.motion_model.step(poses[k], log.controls[k])
    return poses


def _noise(n: dict) -> str:
    motion = (f"sigma_v {n['sigma_v']:.3g} m/s, sigma_g {math.degrees(n['sigma_g']):.3g} deg, "
              if "sigma_v" in n else "control noise per step (control_cov), ")
    return motion + f"sigma_r {n['sigma_r']:.3g} m, sigma_b {math.degrees(n['sigma_b']):.3g} deg"


def register(sub):
    p = add_verb(sub, "info", "summarise a log file", EXAMPLES)
    p.add_argument("log", help="log file (.npz)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets import load_log

    log = load_log(args.log)
    s = summarize(log)
    if args.json:
        import json

        print(json.dumps(s, indent=2))
        return 0
    regime = s["regime"]
    rname = regime.get("name") if isinstance(regime, dict) else regime
    print(f"log          {args.log}")
    print(f"course       {s['course']}  (motion model {s['motion_model']})")
    print(f"steps        {s['steps']}  ({s['duration_s']:.1f} s at dt {s['dt']:g} s, path {s['path_length_m']:.1f} m)")
    print(f"scans        {s['scans']}  (every {s['observe_every']} steps)")
    print(f"observations {s['observations']}")
    print(f"landmarks    {s['landmarks_seen']} seen of {s['landmarks']}")
    print(f"visible/scan mean {s['visible_per_scan_mean']:.2f}, max {s['visible_per_scan_max']}")
    seed = f", seed {s['seed']}" if s["seed"] is not None else ""
    print(f"regime       {rname}{seed}" + ("" if s["has_truth"] else "  (no ground truth)"))
    if s["has_truth"]:  # real data: the noise is what the converter assumed, the truth's is unknown
        print(f"true noise   {_noise(s['true_noise'])}")
    print(f"assumed      {_noise(s['assumed_noise'])}")
    return 0
