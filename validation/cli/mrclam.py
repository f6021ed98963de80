"""``fastslam-bench mrclam DIR --robot N -o LOG.npz``: one UTIAS MRCLAM robot as a log file."""

from __future__ import annotations

from pathlib import Path

from . import _limits, add_verb

# datasets.mrclam.DEFAULT_DT and DEFAULT_OBSERVE_EVERY, not imported here (numpy); a test checks they agree
DEFAULT_DT = 0.02
DEFAULT_OBSERVE_EVERY = 5

EXAMPLES = """examples:
  fastslam-bench mrclam ../shared/data/mrclam/MRCLAM_Dataset6 --robot 1 -o robot1.npz
  fastslam-bench mrclam ../shared/data/mrclam/MRCLAM_Dataset6 --robot 2 --start 60 --duration 300 -o r2.npz
"""


def register(sub):
    p = add_verb(sub, "mrclam",
                 "convert one robot of a UTIAS MRCLAM dataset directory into a log file",
                 EXAMPLES,
                 description="Read one robot of a UTIAS MRCLAM dataset directory (odometry, range-bearing "
                             "measurements, Vicon ground truth) and write it as an ordinary log file. "
                             "The noise the estimators are told defaults to the figures estimated from "
                             "Dataset 6 against ground truth (see datasets/mrclam.py).")
    p.add_argument("data", metavar="DIR", help="dataset directory, e.g. ../shared/data/mrclam/MRCLAM_Dataset6")
    p.add_argument("--robot", type=_limits.int_range(1), required=True, help="robot number (1..5 in MRCLAM)")
    p.add_argument("-o", "--output", required=True, help="log file to write (.npz)")
    p.add_argument("--start", type=_limits.non_negative, default=0.0,
                   help="seconds after the robot's first instant with odometry and ground truth (default 0)")
    p.add_argument("--duration", type=_limits.positive, default=None, help="seconds to keep (default: to the end)")
    p.add_argument("--dt", type=_limits.float_range(*_limits.DT_RANGE), default=DEFAULT_DT,
                   help=f"control step, s (default {DEFAULT_DT}; the window may have at most {_limits.MAX_STEPS} steps "
                        "unless --allow-large)")
    p.add_argument("--observe-every", type=_limits.int_range(1, 10_000), default=DEFAULT_OBSERVE_EVERY,
                   help=f"control steps per scan; measurements go to the nearest scan (default "
                        f"{DEFAULT_OBSERVE_EVERY})")
    p.add_argument("--compensate", action="store_true",
                   help="move each measurement to its scan time with the odometry's motion (default off)")
    g = p.add_argument_group("noise told to the estimators (default: Dataset 6 estimates)")
    g.add_argument("--sigma-v", type=_limits.sigma, help="forward speed sigma per control step, m/s")
    g.add_argument("--sigma-g", "--sigma-omega", dest="sigma_g", type=_limits.sigma,
                   help="turn rate sigma per control step, rad/s")
    g.add_argument("--sigma-r", type=_limits.sigma, help="range sigma, m")
    g.add_argument("--sigma-b", type=_limits.sigma, help="bearing sigma, rad")
    g.add_argument("--inflation", type=_limits.scale, default=1.0, help="factor on every assumed sigma (default 1)")
    _limits.add_force(p)
    _limits.add_allow_large(p, "the number of control steps (--dt)")
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets import save_log
    from datasets.files import check_output, guarded_file
    from datasets.mrclam import _FILES, load_mrclam

    data = Path(args.data)
    inputs = [data / "Barcodes.dat", data / "Landmark_Groundtruth.dat",
              *(data / pattern.format(robot=args.robot) for pattern, _, _ in _FILES.values())]
    check_output(args.output, inputs=inputs, force=args.force)
    log = load_mrclam(
        args.data, args.robot, start=args.start, duration=args.duration, dt=args.dt,
        observe_every=args.observe_every, compensate=args.compensate, sigma_v=args.sigma_v, sigma_g=args.sigma_g,
        sigma_r=args.sigma_r, sigma_b=args.sigma_b, inflation=args.inflation,
        max_steps=None if args.allow_large else _limits.MAX_STEPS,
    )
    with guarded_file(args.output, inputs=inputs, force=args.force) as tmp:
        save_log(log, tmp)
    m = log.header["mrclam"]
    print(f"wrote {args.output}: {log.header['course']}, {log.n_steps} steps of {log.dt:g} s "
          f"({log.n_steps * log.dt:.1f} s), {len(log.obs_step)} observations of {len(set(log.obs_landmark.tolist()))} "
          f"landmarks (dropped: {m['dropped_robot']} of robots, {m['dropped_unknown_barcode']} unknown barcodes, "
          f"{m['outside_window']} outside the window)")
    return 0
