"""Loader for the UTIAS Multi-Robot Cooperative Localization and Mapping (MRCLAM) dataset.

A dataset directory (e.g. ``MRCLAM_Dataset6``) holds ``Barcodes.dat`` (subject -> barcode),
``Landmark_Groundtruth.dat`` (subject, x, y, sd x, sd y), and per robot i
``Robot{i}_Odometry.dat`` (time, v, omega), ``Robot{i}_Measurement.dat`` (time, barcode, range,
bearing) and ``Robot{i}_Groundtruth.dat`` (time, x, y, heading: Vicon). Lines starting with ``#`` and
blank lines are skipped, columns are separated by whitespace, times are absolute seconds. Anything
else (a missing file, a row with the wrong number of columns or a non-numeric or non-finite value, a
time earlier than the row before, a duplicate subject or barcode, a negative range, a value beyond the
plausibility bounds :data:`BOUNDS`) is refused with :class:`~datasets.errors.DataFormatError` naming
the file and line. The bounds are far beyond MRCLAM's own figures (an indoor arena of about
15 m x 8 m; Dataset 6: speeds up to 0.09 m/s, turn rates 0.57 rad/s, ranges 8.6 m, bearings
0.6 rad, headings wrapped to [-pi, pi]): |x|, |y| <= 1000 m (ground truth and landmarks);
|heading| <= 2 pi; range <= 100 m; |bearing| <= 2 pi (wrapped when read); |v| <= 10 m/s;
|omega| <= 100 rad/s; subjects and barcodes in 0..1e9; times >= 0 and no gap between consecutive records
longer than 1 h. A window longer than ``datasets.limits.MAX_STEPS`` control steps (``--dt`` too
small for the record) is refused before anything is allocated unless ``max_steps=None``.

:func:`load_mrclam` turns one robot's records into an ordinary :class:`~datasets.Log`:

* **Window.** Time zero (``start = 0``) is the robot's first instant with both odometry and ground
  truth, ``t0 = max(first odometry time, first ground-truth time)``; the log covers ``[t0 + start,
  t0 + start + duration]`` (the whole record up to ``min(last odometry, last ground truth)`` when
  ``duration`` is None), cut down to a whole number of scans.
* **Control step.** Fixed ``dt`` (default 0.02 s, 50 Hz; the odometry comes at ~100 Hz with gaps up
  to 1 s). The logged odometry command is held until the next record (zero-order hold, the last one
  held to the end), and control k is the time average of the held command over ``[k dt, (k+1) dt]``:
  the exact distance and heading change over the step. The motion model is ``unicycle`` (v, omega,
  mid-step heading).
* **Scans.** A scan every ``observe_every`` steps (default 5: 0.1 s, 10 Hz, above the camera's
  ~4 Hz frame rate). Each kept measurement goes to the nearest scan step (ties up) — the contract's
  obs_step must be a scan step — unchanged: the snapping error (at most 0.05 s) is below the data's
  own noise (docs/measurements.md). With ``compensate=True`` its range and bearing are instead moved
  to the scan time with the robot's motion over that interval integrated from the logged odometry
  (the estimators' own information); on Dataset 6 that does not help, so it is off by default.
  Several measurements of one landmark may share a scan.
* **Datasets 1-9** share the format; what differs is read from the files, not fixed here: the robots
  (robot numbers) are the subjects of ``Barcodes.dat`` that are not landmarks
  (:func:`robot_subjects`; 1..5 in every MRCLAM dataset), those with files are
  :func:`robots_in` (the default of :func:`estimate_noise`), the landmarks and their ids the
  subjects of ``Landmark_Groundtruth.dat``. (Dataset 9 has barriers that
  occlude measurements; the others differ in duration and landmark layout.)
* **Data association.** Measurement barcodes map to subjects through ``Barcodes.dat``; landmarks are
  the subjects of ``Landmark_Groundtruth.dat`` (ids = subject numbers, 6..20 in MRCLAM). Measurements
  of robots (the other subjects of ``Barcodes.dat``, 1..5 in MRCLAM) and of unknown barcodes (not in
  ``Barcodes.dat``) are dropped and counted in
  ``header["mrclam"]``, over the whole measurement file: ``measurements`` = ``kept`` +
  ``dropped_robot`` + ``dropped_unknown_barcode`` + ``outside_window`` (landmark measurements
  outside the log's time window; the Dataset 6 counts are in docs/measurements.md).
* **Gross errors** stay in the log (the estimators get what the sensor gave: Dataset 6 has a few
  bearings off by up to 3 rad, probably misread barcodes, and ranges off by up to 3 m); their
  number beyond 5 robust sigmas of this log's residuals is ``header["mrclam"]["outliers_5sigma"]``.
* **Ground truth.** ``true_poses[k]`` is Vicon linearly interpolated at step k's time (heading
  unwrapped, interpolated, wrapped: the shorter arc between samples). ``true_controls`` are the
  controls of the ground truth: omega = heading change / dt, v = displacement along the mid-step
  heading / dt, so integrating them from ``true_poses[0]`` follows the true headings exactly and the
  positions up to Vicon's sideways jitter. The landmarks are the landmark file's positions.
* **Noise.** ``assumed_noise`` (what the estimators use) defaults to the dataset's estimate in
  :data:`DATASET_NOISE` (the dataset number from the directory name ``MRCLAM_Dataset<N>``); only
  Dataset 6 has been estimated (:data:`DATASET6_NOISE`, by :func:`estimate_noise` over all five
  robots at full length with the default step settings), and the other datasets default to it,
  recorded as such in ``header["mrclam"]["noise_default"]`` (estimate theirs with
  :func:`estimate_noise` and add them to :data:`DATASET_NOISE`); it can be overridden
  (``assumed_noise=``, single ``sigma_*=``) or scaled (``inflation=``). The control sigmas are per
  0.02 s step; for another ``dt`` the default is scaled by sqrt(0.02 / dt).
  ``true_noise`` is the same estimate made on this log alone (the best knowledge of its noise; an
  entry with fewer than 20 residuals behind it is the assumed value instead).
  Estimation, against ground truth: measurement residuals (range, wrapped bearing) between the
  log's measurements and those predicted from the true pose at their scan step and the landmark
  truth; control residuals between the mean logged control and the mean true control over
  consecutive 1 s windows (50 steps; summing makes Vicon's jitter telescope, and the window keeps
  the odometry's short-term correlation), scaled by sqrt(window) to a per-step sigma. Every sigma is
  the robust MAD x 1.4826 about the median; the medians (biases) are recorded in the header too.
  The odometry error is not white (the estimate grows with the window; docs/measurements.md has the
  figures per window): 1 s is the documented compromise (landmark sightings come every ~0.24 s while
  seen, with gaps of seconds between).

Header: ``course`` = "<directory name>/Robot<i>", vehicle ``{"model": "unicycle", "dt": dt}`` with
the bicycle fields null, sensor ``max_range`` = the largest range measured by the robot (whole file
and this log) rounded up to a metre, ``fov`` = twice the largest |bearing| rounded up to 0.01 rad
(at most 2 pi), ``observe_every``; regime ``{"name": "mrclam", ...}``; ``seed`` null; and
``mrclam`` with the provenance and the counts.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .angles import wrap_angle
from .errors import ConfigError, DataFormatError, require_positive
from .limits import DT_RANGE, MAX_STEPS
from .logfile import LOG_SCHEMA, LOG_VERSION, Log, make_log, validate_log
from .models import observe
from .version import package_version
from .world import Noise

#: Default control step (s) and scan interval (control steps) of :func:`load_mrclam`.
DEFAULT_DT = 0.02
DEFAULT_OBSERVE_EVERY = 5
#: Window (s) over which control residuals are averaged by :func:`estimate_noise`.
NOISE_WINDOW_S = 1.0
#: Robot subjects of the MRCLAM datasets as published (the loader reads them from Barcodes.dat).
ROBOT_SUBJECTS = (1, 2, 3, 4, 5)
LOADER_VERSION = 1

#: Noise of MRCLAM Dataset 6, estimated by :func:`estimate_noise` over robots 1..5 at full length with
#: the defaults dt = 0.02 s, observe_every = 5, compensate = False (sigma_v m/s and sigma_g rad/s per
#: 0.02 s control step; for another dt the loader scales them by sqrt(0.02 / dt), white-noise
#: equivalent). Pooled over 15 383 measurements and 4 301 one-second windows; the medians (biases)
#: are +0.012 m range, -0.0014 rad bearing, +0.00003 m/s, +0.0014 rad/s.
DATASET6_NOISE = Noise(sigma_v=0.05430, sigma_g=0.1111, sigma_r=0.1317, sigma_b=0.008534)
#: Default assumed noise per MRCLAM dataset number (per 0.02 s control step); a dataset without an
#: estimate here defaults to Dataset 6's.
DATASET_NOISE = {6: DATASET6_NOISE}
#: ``noise=``: "table" (:data:`DATASET_NOISE`, Dataset 6's for a dataset without an entry) or
#: "truth-fit" (:func:`estimate_noise` over the directory's robots at load time, against its Vicon
#: truth: the direct fit, for any dataset; for Dataset 6 it reproduces the table).
NOISE_SOURCES = ("table", "truth-fit")
NOISE_METHOD = ("robust sigma (MAD x 1.4826) of residuals against the Vicon ground truth, pooled over the "
                "dataset's robots: measurements vs predicted from the true pose and landmark; controls as 1 s "
                "window means x sqrt(steps per window) (datasets.mrclam.estimate_noise)")

_FILES = {
    "odometry": ("Robot{robot}_Odometry.dat", 3, "time, v, omega"),
    "measurement": ("Robot{robot}_Measurement.dat", 4, "time, barcode, range, bearing"),
    "groundtruth": ("Robot{robot}_Groundtruth.dat", 4, "time, x, y, heading"),
}

#: Plausibility bounds of the data files (see the module documentation): file key -> column ->
#: (name, lowest, highest). A negative range is refused separately ("negative range").
BOUNDS = {
    "odometry": {0: ("time", 0.0, math.inf), 1: ("v", -10.0, 10.0), 2: ("omega", -100.0, 100.0)},
    "measurement": {0: ("time", 0.0, math.inf), 1: ("barcode", 0.0, 1e9), 2: ("range", -math.inf, 100.0),
                    3: ("bearing", -2 * math.pi, 2 * math.pi)},
    "groundtruth": {0: ("time", 0.0, math.inf), 1: ("x", -1000.0, 1000.0), 2: ("y", -1000.0, 1000.0),
                    3: ("heading", -2 * math.pi, 2 * math.pi)},
    "barcodes": {0: ("subject", 0.0, 1e9), 1: ("barcode", 0.0, 1e9)},
    "landmarks": {0: ("subject", 0.0, 1e9), 1: ("x", -1000.0, 1000.0), 2: ("y", -1000.0, 1000.0)},
}
#: Longest plausible gap (s) between consecutive records of one file.
MAX_RECORD_GAP_S = 3600.0

MAD_SCALE = 1.4826
#: Fewer residuals than this and the log's true_noise entry is the assumed one instead.
MIN_NOISE_SAMPLES = 20


# ------------------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class Table:
    """Rows of one data file as floats, with the 1-based line number of each row."""

    path: Path
    rows: np.ndarray  # (n, ncols)
    lines: np.ndarray  # (n,) int

    def column(self, j: int) -> np.ndarray:
        return self.rows[:, j]


def read_table(path, ncols: int, what: str = "") -> Table:
    """Read a whitespace-separated table with ``#`` comments; refuse bad rows naming the line."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError("missing file" + (f" (expected columns: {what})" if what else ""), path=path)
    text = path.read_text(errors="replace")
    rows, lines = [], []
    for i, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != ncols:
            raise DataFormatError(f"expected {ncols} columns ({what}), got {len(parts)}: {s[:60]!r}", path=path,
                                  record=f"line {i}")
        rows.append(parts)
        lines.append(i)
    if not rows:
        raise DataFormatError(f"no data rows (expected columns: {what})", path=path)
    try:
        arr = np.array(rows, dtype=float)
    except ValueError:
        arr = None
    if arr is None or not np.all(np.isfinite(arr)):
        for parts, i in zip(rows, lines, strict=True):
            for p in parts:
                try:
                    v = float(p)
                except ValueError:
                    raise DataFormatError(f"not a number: {p!r}", path=path, record=f"line {i}") from None
                if not math.isfinite(v):
                    raise DataFormatError(f"not a finite number: {p!r}", path=path, record=f"line {i}")
    return Table(path, arr, np.asarray(lines, dtype=np.int64))


def _check_times(table: Table) -> np.ndarray:
    t = table.column(0)
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise DataFormatError(f"time goes backwards: {float(t[j])!r} after {float(t[j - 1])!r} (line "
                              f"{table.lines[j - 1]})", path=table.path, record=f"line {int(table.lines[j])}")
    bad = np.flatnonzero(np.diff(t) > MAX_RECORD_GAP_S)
    if bad.size:
        j = int(bad[0]) + 1
        raise DataFormatError(f"time jumps by {t[j] - t[j - 1]:.6g} s after line {table.lines[j - 1]} (more than "
                              f"the plausible {MAX_RECORD_GAP_S:g} s)", path=table.path,
                              record=f"line {int(table.lines[j])}")
    return t


def _check_bounds(table: Table, key: str) -> None:
    """Refuse the first value beyond the plausibility bounds :data:`BOUNDS` of its column."""
    for j, (name, lo, hi) in BOUNDS[key].items():
        col = table.column(j)
        bad = np.flatnonzero((col < lo) | (col > hi))
        if bad.size:
            i = int(bad[0])
            raise DataFormatError(f"{name} {float(col[i])!r} outside the plausible range [{lo:g}, {hi:g}] (see "
                                  "datasets.mrclam.BOUNDS)", path=table.path, record=f"line {int(table.lines[i])}")


def _integers(table: Table, j: int, name: str) -> np.ndarray:
    col = table.column(j)
    bad = np.flatnonzero(col != np.round(col))
    if bad.size:
        raise DataFormatError(f"{name} must be an integer, got {float(col[bad[0]])!r}", path=table.path,
                              record=f"line {int(table.lines[bad[0]])}")
    return col.astype(np.int64)


def _unique(table: Table, values: np.ndarray, name: str) -> None:
    _, first, counts = np.unique(values, return_index=True, return_counts=True)
    if np.any(counts > 1):
        v = values[first[counts > 1][0]]
        dup = np.flatnonzero(values == v)[1]
        raise DataFormatError(f"duplicate {name} {int(v)}", path=table.path, record=f"line {int(table.lines[dup])}")


def read_barcodes(data_dir) -> dict[int, int]:
    """``Barcodes.dat`` as {barcode: subject}."""
    t = read_table(Path(data_dir) / "Barcodes.dat", 2, "subject, barcode")
    _check_bounds(t, "barcodes")
    subj, code = _integers(t, 0, "subject"), _integers(t, 1, "barcode")
    _unique(t, subj, "subject")
    _unique(t, code, "barcode")
    return {int(c): int(s) for s, c in zip(subj, code, strict=True)}


def read_landmarks(data_dir) -> tuple[np.ndarray, np.ndarray]:
    """``Landmark_Groundtruth.dat`` as (ids (N,), positions (N, 2)), sorted by id."""
    t = read_table(Path(data_dir) / "Landmark_Groundtruth.dat", 5, "subject, x, y, x sd, y sd")
    _check_bounds(t, "landmarks")
    ids = _integers(t, 0, "subject")
    _unique(t, ids, "subject")
    order = np.argsort(ids, kind="stable")
    return ids[order], t.rows[order, 1:3].copy()


def robots_in(data_dir) -> tuple[int, ...]:
    """The robot numbers of a dataset directory: those with a ``Robot<i>_Odometry.dat`` file."""
    out = []
    for p in Path(data_dir).glob("Robot*_Odometry.dat"):
        m = re.fullmatch(r"Robot(\d+)_Odometry\.dat", p.name)
        if m:
            out.append(int(m.group(1)))
    return tuple(sorted(out))


def robot_subjects(barcodes: dict[int, int], landmark_ids) -> np.ndarray:
    """The subjects of ``Barcodes.dat`` that are not landmarks: the robots (1..5 in MRCLAM)."""
    lm = set(int(i) for i in landmark_ids)
    return np.array(sorted(s for s in barcodes.values() if s not in lm), dtype=np.int64)


def dataset_number(data_dir) -> int | None:
    """N of a directory named ``MRCLAM_Dataset<N>`` (None for another name)."""
    m = re.fullmatch(r"MRCLAM_Dataset(\d+)", Path(data_dir).resolve().name)
    return int(m.group(1)) if m else None


def default_noise(data_dir) -> tuple[Noise, str]:
    """The dataset's default assumed noise (per 0.02 s step) and where it comes from."""
    n = dataset_number(data_dir)
    if n in DATASET_NOISE:
        return DATASET_NOISE[n], f"estimated on MRCLAM Dataset {n}"
    which = f"Dataset {n}" if n is not None else "this directory"
    return DATASET6_NOISE, f"MRCLAM Dataset 6's estimate (none estimated for {which})"


def _robot_number(robot, data_dir=None) -> int:
    """Check a robot number: one of the dataset's robot subjects (Barcodes.dat's subjects that are not
    landmarks; 1..5 in MRCLAM, and without a readable directory)."""
    known = tuple(ROBOT_SUBJECTS)
    if data_dir is not None and (Path(data_dir) / "Barcodes.dat").is_file() and \
            (Path(data_dir) / "Landmark_Groundtruth.dat").is_file():
        known = tuple(int(i) for i in robot_subjects(read_barcodes(data_dir), read_landmarks(data_dir)[0]))
    if isinstance(robot, bool) or not isinstance(robot, int | np.integer) or int(robot) not in known:
        raise ConfigError(f"must be one of {list(known)} (the robot subjects of the dataset), got {robot!r}",
                          field="robot")
    return int(robot)


def read_robot(data_dir, robot: int) -> dict[str, Table]:
    """A robot's odometry, measurement and ground-truth tables, each checked for time order."""
    robot = _robot_number(robot, data_dir)
    out = {}
    for key, (pattern, ncols, what) in _FILES.items():
        table = read_table(Path(data_dir) / pattern.format(robot=robot), ncols, what)
        _check_bounds(table, key)
        _check_times(table)
        out[key] = table
    m = out["measurement"]
    _integers(m, 1, "barcode")
    bad = np.flatnonzero(m.column(2) < 0)
    if bad.size:
        raise DataFormatError(f"negative range {float(m.column(2)[bad[0]])!r}", path=m.path,
                              record=f"line {int(m.lines[bad[0]])}")
    return out


# ---------------------------------------------------------------------------------- resampling


class _HeldSignal:
    """A piecewise-constant signal (zero-order hold of records (t_i, u_i)), with its exact integral.

    Before the first record the signal is zero; after the last it holds the last value.
    """

    def __init__(self, t: np.ndarray, u: np.ndarray):
        self.t = np.asarray(t, float)
        self.u = np.asarray(u, float)
        seg = np.diff(self.t)[:, None] * self.u[:-1]
        self.cum = np.vstack([np.zeros((1, self.u.shape[1])), np.cumsum(seg, axis=0)])

    def integral(self, s: np.ndarray) -> np.ndarray:
        """Integral of the held signal from t_0 to each time in ``s`` (..., ncols)."""
        s = np.asarray(s, float)
        i = np.searchsorted(self.t, s, side="right") - 1
        before = i < 0
        i = np.clip(i, 0, len(self.t) - 1)
        out = self.cum[i] + self.u[i] * (s - self.t[i])[..., None]
        out[before] = 0.0
        return out


def _interp_poses(t_gt: np.ndarray, poses: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Vicon poses linearly interpolated at times ``s``; headings along the shorter arc, wrapped."""
    heading = np.unwrap(poses[:, 2])
    out = np.empty((len(s), 3))
    out[:, 0] = np.interp(s, t_gt, poses[:, 0])
    out[:, 1] = np.interp(s, t_gt, poses[:, 1])
    out[:, 2] = wrap_angle(np.interp(s, t_gt, heading))
    return out


def controls_from_poses(poses: np.ndarray, dt: float) -> np.ndarray:
    """The unicycle controls (T, 2) taking each pose to the next: omega = heading change / dt,
    v = displacement along the mid-step heading / dt."""
    dphi = wrap_angle(np.diff(poses[:, 2]))
    a = poses[:-1, 2] + 0.5 * dphi
    d = np.diff(poses[:, :2], axis=0)
    v = (d[:, 0] * np.cos(a) + d[:, 1] * np.sin(a)) / dt
    return np.column_stack([v, dphi / dt])


def _compensate(z: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Range-bearing measurements moved into the frame reached after ``motion`` = (distance, turn)
    (negative: the frame before). The robot moves ``distance`` along its mid-turn heading."""
    d, th = motion[:, 0], motion[:, 1]
    px = z[:, 0] * np.cos(z[:, 1]) - d * np.cos(0.5 * th)
    py = z[:, 0] * np.sin(z[:, 1]) - d * np.sin(0.5 * th)
    out = np.empty_like(z)
    out[:, 0] = np.hypot(px, py)
    out[:, 1] = wrap_angle(np.arctan2(py, px) - th)
    return out


# ------------------------------------------------------------------------------------ the loader


def resolve_data_dir(data_dir) -> Path:
    """A dataset directory, or a catalogue name (``mrclam-6``; :mod:`datasets.catalog`) resolved to where
    that dataset is (the cache or a local copy). An existing path always wins."""
    p = Path(data_dir)
    if not p.exists():
        from . import catalog

        if str(data_dir) in catalog.CATALOG and catalog.CATALOG[str(data_dir)].kind == "mrclam":
            return catalog.require(str(data_dir))
    return p


def _noise_arg(noise, field) -> Noise | None:
    if noise is None or isinstance(noise, Noise):
        return noise
    if isinstance(noise, dict):
        try:
            return Noise.from_dict(noise)
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"bad noise {noise!r}: {e}", field=field) from None
    raise ConfigError(f"must be a Noise or a dict of sigma_v, sigma_g, sigma_r, sigma_b, got {noise!r}", field=field)


def load_mrclam(
    data_dir,
    robot: int,
    start: float = 0.0,
    duration: float | None = None,
    *,
    dt: float = DEFAULT_DT,
    observe_every: int = DEFAULT_OBSERVE_EVERY,
    compensate: bool = False,
    assumed_noise: Noise | dict | None = None,
    sigma_v: float | None = None,
    sigma_g: float | None = None,
    sigma_r: float | None = None,
    sigma_b: float | None = None,
    inflation: float = 1.0,
    max_steps: int | None = MAX_STEPS,
    noise: str = "table",
) -> Log:
    """One MRCLAM robot's records as a :class:`~datasets.Log` (see the module documentation).

    ``start`` and ``duration`` are seconds (``start`` from the robot's first instant with odometry
    and ground truth; ``duration`` None = to the end of the record). The noise told to the
    estimators is ``assumed_noise`` (default :data:`DATASET6_NOISE`), with any of ``sigma_*``
    replacing single sigmas, then every sigma multiplied by ``inflation``. A window of more than
    ``max_steps`` control steps is refused (ConfigError on ``dt``) before anything is allocated;
    ``max_steps=None`` lifts the limit. ``noise`` (:data:`NOISE_SOURCES`) chooses the default that
    ``assumed_noise`` replaces: the recorded table or a fit against this directory's truth now.
    """
    if noise not in NOISE_SOURCES:
        raise ConfigError(f"must be one of {', '.join(NOISE_SOURCES)}, got {noise!r}", field="noise")
    data_dir = resolve_data_dir(data_dir)
    robot = _robot_number(robot, data_dir)
    dt = require_positive(dt, "dt")
    if not DT_RANGE[0] <= dt <= DT_RANGE[1]:
        raise ConfigError(f"{dt!r} s outside the documented bounds [{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] s "
                          "(datasets.limits)", field="dt")
    if isinstance(observe_every, bool) or not isinstance(observe_every, int | np.integer) or observe_every < 1:
        raise ConfigError(f"must be a positive integer, got {observe_every!r}", field="observe_every")
    observe_every = int(observe_every)
    if isinstance(start, bool) or not isinstance(start, int | float | np.floating | np.integer) or \
            not math.isfinite(start) or start < 0:
        raise ConfigError(f"must be a non-negative number of seconds, got {start!r}", field="start")
    start = float(start)
    duration = require_positive(duration, "duration", allow_none=True)
    inflation = require_positive(inflation, "inflation")
    base = _noise_arg(assumed_noise, "assumed_noise")
    noise_from = "given (assumed_noise)"
    if base is None:  # the defaults are per 0.02 s step: white-noise equivalent for another step
        f = math.sqrt(DEFAULT_DT / dt)
        if noise == "truth-fit":
            d, noise_from = truth_fit(data_dir), "fitted to this directory's Vicon truth (truth-fit)"
        else:
            d, noise_from = default_noise(data_dir)
        base = Noise(d.sigma_v * f, d.sigma_g * f, d.sigma_r, d.sigma_b)
    over = {k: require_positive(v, k) for k, v in
            (("sigma_v", sigma_v), ("sigma_g", sigma_g), ("sigma_r", sigma_r), ("sigma_b", sigma_b)) if v is not None}
    assumed = Noise(**{**base.as_dict(), **over}).scaled(inflation, inflation)

    if not data_dir.is_dir():
        raise DataFormatError("not a directory (expected an MRCLAM dataset directory)", path=data_dir)
    barcodes = read_barcodes(data_dir)
    lm_ids, lm_pos = read_landmarks(data_dir)
    tables = read_robot(data_dir, robot)
    odo, meas, gt = tables["odometry"], tables["measurement"], tables["groundtruth"]

    t_odo, t_gt = odo.column(0), gt.column(0)
    t0 = max(t_odo[0], t_gt[0])
    t_last = min(t_odo[-1], t_gt[-1])
    if t_last <= t0:
        raise DataFormatError(f"odometry ({float(t_odo[0])!r}..{float(t_odo[-1])!r}) and ground truth "
                              f"({float(t_gt[0])!r}..{float(t_gt[-1])!r}) do not overlap in time", path=odo.path)
    total = t_last - t0
    if start >= total:
        raise ConfigError(f"start {start:g} s is at or past the end of robot {robot}'s record ({total:.1f} s)",
                          field="start")
    span = total - start if duration is None else min(duration, total - start)
    scan_dt = dt * observe_every
    n_scans = int(math.floor(span / scan_dt + 1e-9))
    if n_scans < 1:
        raise ConfigError(f"window of {span:.3g} s is shorter than one scan interval ({scan_dt:g} s)",
                          field="duration")
    T = n_scans * observe_every
    if max_steps is not None and T > max_steps:
        raise ConfigError(f"a window of {span:.6g} s at dt {dt:g} s is {T} control steps, above the limit of "
                          f"{max_steps} (datasets.limits.MAX_STEPS; choose a larger dt, a shorter duration, or lift "
                          "the limit)", field="dt")
    t_begin = t0 + start
    # all times below are relative to t_begin
    odo_sig = _HeldSignal(t_odo - t_begin, odo.rows[:, 1:3])
    bounds = np.arange(T + 1) * dt
    cum = odo_sig.integral(bounds)
    controls = np.diff(cum, axis=0) / dt
    true_poses = _interp_poses(t_gt - t_begin, gt.rows[:, 1:4], bounds)
    true_controls = controls_from_poses(true_poses, dt)

    # measurements: association, window, scan snapping, motion compensation
    t_m = meas.column(0) - t_begin
    codes = meas.column(1).astype(np.int64)
    subjects = np.array([barcodes.get(int(c), -1) for c in codes], dtype=np.int64)
    is_robot = np.isin(subjects, robot_subjects(barcodes, lm_ids))
    is_landmark = np.isin(subjects, lm_ids)
    unknown = ~is_robot & ~is_landmark
    in_window = (t_m >= 0) & (t_m <= T * dt + 1e-9)
    keep = is_landmark & in_window
    steps = observe_every * np.floor(t_m[keep] / scan_dt + 0.5).astype(np.int64)
    z = meas.rows[keep][:, 2:4].copy()
    z[:, 1] = wrap_angle(z[:, 1])
    if compensate and z.shape[0]:
        motion = odo_sig.integral(steps * dt) - odo_sig.integral(t_m[keep])
        z = _compensate(z, motion)
    order = np.argsort(steps, kind="stable")
    obs_step = steps[order]
    obs_landmark = subjects[keep][order]
    z = z[order]

    # sensor limits: cover the whole file's landmark measurements and this log's
    raw = meas.rows[is_landmark]
    r_max = max([0.0, *raw[:, 2], *z[:, 0]])
    b_max = max([0.0, *np.abs(wrap_angle(raw[:, 3])), *np.abs(z[:, 1])])
    sensor = {
        "max_range": float(max(1.0, math.ceil(r_max))),
        "fov": float(min(2 * math.pi, max(0.01, math.ceil(200 * b_max) / 100))),
        "observe_every": observe_every,
    }
    name = data_dir.resolve().name
    gt_in = (t_gt >= t_begin) & (t_gt <= t_begin + T * dt)
    gaps = np.diff(t_gt[gt_in]) if gt_in.sum() > 1 else np.zeros(1)
    odo_in = (t_odo >= t_begin) & (t_odo <= t_begin + T * dt)
    header = {
        "schema": LOG_SCHEMA,
        "version": LOG_VERSION,
        "course": f"{name}/Robot{robot}",
        "vehicle": {"model": "unicycle", "dt": dt, "wheelbase": None, "speed": None, "max_steer": None,
                    "steer_rate": None},
        "sensor": sensor,
        "regime": {"name": "mrclam", "motion_scale": 1.0, "sensor_scale": 1.0, "inflation": inflation},
        "true_noise": assumed.as_dict(),  # replaced by this log's own estimate below
        "assumed_noise": assumed.as_dict(),
        "seed": None,
        "generator": {"package": "fastslam-bench", "version": package_version(), "mrclam_loader": LOADER_VERSION},
        "mrclam": {
            "dataset": name,
            "robot": robot,
            "robots": list(robots_in(data_dir)),
            "noise_default": noise_from,
            "t0": float(t0),
            "t_begin": float(t_begin),
            "start": start,
            "duration": T * dt,
            "control_step": "time average of the zero-order-held odometry over each step",
            "scan_snapping": "nearest scan step" + (", range and bearing motion-compensated from odometry"
                                                    if compensate else ""),
            "compensate": bool(compensate),
            "odometry_records": int(odo_in.sum()),
            "groundtruth_records": int(gt_in.sum()),
            "groundtruth_max_gap_s": float(gaps.max()),
            "measurements": int(len(t_m)),
            "kept": int(keep.sum()),
            "dropped_robot": int(is_robot.sum()),
            "dropped_unknown_barcode": int(unknown.sum()),
            "outside_window": int((is_landmark & ~in_window).sum()),
            "max_snap_s": float(np.abs(obs_step * dt - t_m[keep][order]).max()) if keep.any() else 0.0,
        },
    }
    log = make_log(header, controls, (true_controls, true_poses),
                   (obs_step, obs_landmark, z[:, 0].copy(), z[:, 1].copy()), (lm_ids, lm_pos))
    stats = noise_statistics(log)
    enough = {"sigma_v": stats["n_windows"] >= MIN_NOISE_SAMPLES, "sigma_g": stats["n_windows"] >= MIN_NOISE_SAMPLES,
              "sigma_r": stats["n_measurements"] >= MIN_NOISE_SAMPLES,
              "sigma_b": stats["n_measurements"] >= MIN_NOISE_SAMPLES}
    true = Noise(**{k: stats[k] if ok else getattr(assumed, k) for k, ok in enough.items()})
    header["true_noise"] = true.as_dict()
    header["mrclam"]["true_noise_from"] = {k: "this log" if ok else "assumed (too few samples)"
                                           for k, ok in enough.items()}
    header["mrclam"]["noise_bias"] = {k: v for k, v in stats.items() if k.startswith("bias_") and np.isfinite(v)}
    header["mrclam"]["noise_samples"] = {"measurements": stats["n_measurements"], "windows": stats["n_windows"]}
    # gross errors (kept in the log: the estimators see what the sensor gave), counted for the record
    res = measurement_residuals(log)
    header["mrclam"]["outliers_5sigma"] = {
        "range": int(np.sum(np.abs(res[:, 0] - stats["bias_r"]) > 5 * true.sigma_r)) if len(res) else 0,
        "bearing": int(np.sum(np.abs(res[:, 1] - stats["bias_b"]) > 5 * true.sigma_b)) if len(res) else 0,
    }
    header["detection_probability"] = detection_probability(log)
    header["noise_calibration"] = {
        "kind": "given" if noise_from.startswith("given") or over or inflation != 1.0 else noise,
        "method": NOISE_METHOD, "source": noise_from,
        "sigmas": {k: float(v) for k, v in assumed.as_dict().items()},
        "detection_probability": ("share of (scan, landmark) pairs with the landmark inside the sensor's range and "
                                  "field of view seen from the true pose that have a measurement of it"),
    }
    header["mrclam"]["noise_estimate"] = ("robust sigma (MAD x 1.4826) of residuals vs ground truth: measurements vs "
                                          "predicted from the true pose at their scan step; controls as 1 s window "
                                          "means x sqrt(steps per window)")
    return validate_log(log, path=data_dir)


# --------------------------------------------------------------------------------- noise estimation


_FITS: dict = {}


def truth_fit(data_dir) -> Noise:
    """:func:`estimate_noise` of the directory (every robot, full length, default step settings),
    per 0.02 s step; computed once per directory and process."""
    key = str(Path(data_dir).resolve())
    if key not in _FITS:
        _FITS[key] = estimate_noise(data_dir, max_steps=None)[0]
    return _FITS[key]


def detection_probability(log: Log) -> float:
    """The sensor's detection probability measured against the truth: over the scans, the share of
    landmarks inside ``max_range`` and the field of view (seen from the true pose) that have at least
    one measurement at that scan. 1 when no landmark is ever in view."""
    scans = log.scan_steps
    pred = observe(log.true_poses[scans][:, None, :], log.landmarks[None, :, :])  # (scans, N, 2)
    sensor = log.header["sensor"]
    in_view = (pred[..., 0] <= sensor["max_range"]) & (np.abs(pred[..., 1]) <= 0.5 * sensor["fov"])
    seen = np.zeros_like(in_view)
    real = log.obs_landmark_index >= 0
    seen[(log.obs_step[real] // log.observe_every), log.obs_landmark_index[real]] = True
    n = int(in_view.sum())
    return 1.0 if n == 0 else float(max(1e-6, (seen & in_view).sum() / n))


def robust_sigma(x) -> float:
    """MAD x 1.4826 about the median (nan for an empty sample)."""
    x = np.asarray(x, float)
    if x.size == 0:
        return float("nan")
    return float(MAD_SCALE * np.median(np.abs(x - np.median(x))))


def measurement_residuals(log: Log) -> np.ndarray:
    """(O, 2) measured minus predicted (range, wrapped bearing), predicted from the true pose at each
    observation's step and the true landmark."""
    pred = observe(log.true_poses[log.obs_step], log.landmarks[log.obs_landmark_index])
    res = log.obs_z - pred
    res[:, 1] = wrap_angle(res[:, 1])
    return res.reshape(-1, 2)


def control_residuals(log: Log, window_s: float = NOISE_WINDOW_S) -> tuple[np.ndarray, int]:
    """(W, 2) per-window mean logged control minus mean true control over consecutive windows of
    ``window_s`` seconds, and the number of steps per window."""
    n = max(1, int(round(window_s / log.dt)))
    m = log.n_steps // n
    d = (log.controls[: m * n] - log.true_controls[: m * n]).reshape(m, n, 2)
    return d.mean(axis=1), n


def noise_statistics(log_or_logs, window_s: float = NOISE_WINDOW_S) -> dict:
    """Robust sigmas (per control step for v, omega) and medians (``bias_*``) of the residuals of
    one log or of several logs pooled."""
    logs = [log_or_logs] if isinstance(log_or_logs, Log) else list(log_or_logs)
    zr = np.concatenate([measurement_residuals(lg) for lg in logs]) if logs else np.zeros((0, 2))
    cr, ns = [], []
    for lg in logs:
        c, n = control_residuals(lg, window_s)
        cr.append(c)
        ns.append(n)
    cr = np.concatenate(cr) if cr else np.zeros((0, 2))
    scale = math.sqrt(ns[0]) if ns else 1.0
    return {
        "sigma_v": robust_sigma(cr[:, 0]) * scale,
        "sigma_g": robust_sigma(cr[:, 1]) * scale,
        "sigma_r": robust_sigma(zr[:, 0]),
        "sigma_b": robust_sigma(zr[:, 1]),
        "bias_v": float(np.median(cr[:, 0])) if cr.size else float("nan"),
        "bias_g": float(np.median(cr[:, 1])) if cr.size else float("nan"),
        "bias_r": float(np.median(zr[:, 0])) if zr.size else float("nan"),
        "bias_b": float(np.median(zr[:, 1])) if zr.size else float("nan"),
        "n_measurements": int(zr.shape[0]),
        "n_windows": int(cr.shape[0]),
    }


def estimate_noise(data_dir, robots=None, **load_kwargs) -> tuple[Noise, dict]:
    """The noise of a dataset: :func:`noise_statistics` pooled over ``robots`` (default: every robot of
    the directory) at full length. Returns (Noise, the full statistics)."""
    if robots is None:
        robots = robots_in(resolve_data_dir(data_dir))
    logs = [load_mrclam(data_dir, r, **load_kwargs) for r in robots]
    stats = noise_statistics(logs)
    return Noise(stats["sigma_v"], stats["sigma_g"], stats["sigma_r"], stats["sigma_b"]), stats
