"""The log file: the one versioned record of a trial that every estimator reads.

A log is an uncompressed ``.npz`` holding exactly these arrays (T control steps, N landmarks,
O observations):

==================  ===========  ===========================================================
``header``          0-d str      JSON object, see below
``controls``        (T, 2) f8    controls as the estimators see them (with the regime's noise)
``true_controls``   (T, 2) f8    noise-free controls the true vehicle followed
``true_poses``      (T+1, 3) f8  true pose at every step k = 0..T (pose k is after k controls)
``obs_step``        (O,) int     step of each observation, sorted, a scan step (k % observe_every == 0)
``obs_landmark``    (O,) int     landmark id (known data association), one of ``landmark_ids``
``obs_range``       (O,) f8      measured range, m
``obs_bearing``     (O,) f8      measured bearing relative to the heading, rad, in [-pi, pi]
``landmark_ids``    (N,) int     unique landmark ids
``landmarks``       (N, 2) f8    true landmark positions
==================  ===========  ===========================================================

Header keys: ``schema`` = "fastslam-bench.log", ``version`` = 1, ``course``, ``vehicle`` (``model``,
``wheelbase``, ``speed``, ``max_steer``, ``steer_rate``, ``dt``), ``sensor`` (``max_range``, ``fov``,
``observe_every``), ``regime``, ``true_noise`` and ``assumed_noise`` (``sigma_v``, ``sigma_g``,
``sigma_r``, ``sigma_b``, SI), ``seed``, ``generator`` (package and version that wrote it). Extra
header keys are allowed (e.g. a real-data loader's provenance) and kept.

A measured range is refused when it is negative or beyond ``max_range`` by more than five true range
sigmas (noise can push an in-range landmark slightly past the limit, never that far).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import LogFormatError, require_positive
from .files import parse_json_header, read_npz, write_npz_atomic
from .models import MOTION_MODELS, MotionModel, motion_model_from_header
from .world import Noise

LOG_SCHEMA = "fastslam-bench.log"
LOG_VERSION = 1

FLOAT_ARRAYS = {
    "controls": 2,
    "true_controls": 2,
    "true_poses": 2,
    "obs_range": 1,
    "obs_bearing": 1,
    "landmarks": 2,
}
INT_ARRAYS = {"obs_step": 1, "obs_landmark": 1, "landmark_ids": 1}
ARRAYS = ("header", *FLOAT_ARRAYS, *INT_ARRAYS)
HEADER_KEYS = ("schema", "version", "course", "vehicle", "sensor", "regime", "true_noise", "assumed_noise",
               "seed", "generator")
NOISE_KEYS = ("sigma_v", "sigma_g", "sigma_r", "sigma_b")


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True, eq=False)
class Log:
    header: dict
    controls: np.ndarray
    true_controls: np.ndarray
    true_poses: np.ndarray
    obs_step: np.ndarray
    obs_landmark: np.ndarray
    obs_range: np.ndarray
    obs_bearing: np.ndarray
    landmark_ids: np.ndarray
    landmarks: np.ndarray

    # ------------------------------------------------------------------ convenience views
    @property
    def n_steps(self) -> int:
        """T, the number of control steps (poses run 0..T)."""
        return int(self.controls.shape[0])

    @property
    def dt(self) -> float:
        return float(self.header["vehicle"]["dt"])

    @property
    def observe_every(self) -> int:
        return int(self.header["sensor"]["observe_every"])

    @cached_property
    def motion_model(self) -> MotionModel:
        return motion_model_from_header(self.header["vehicle"])

    @property
    def true_noise(self) -> Noise:
        return Noise.from_dict(self.header["true_noise"])

    @property
    def assumed_noise(self) -> Noise:
        return Noise.from_dict(self.header["assumed_noise"])

    @property
    def start_pose(self) -> np.ndarray:
        """The known start pose (the true pose at step 0)."""
        return self.true_poses[0].copy()

    @cached_property
    def scan_steps(self) -> np.ndarray:
        return np.arange(0, self.n_steps + 1, self.observe_every, dtype=np.int64)

    @cached_property
    def epochs(self) -> np.ndarray:
        """Steps at which estimators report a pose: every scan step, plus the last step."""
        e = self.scan_steps
        if e[-1] != self.n_steps:
            e = np.append(e, self.n_steps)
        return e

    @cached_property
    def obs_landmark_index(self) -> np.ndarray:
        """Position of each observation's landmark in ``landmark_ids`` (0..N-1)."""
        order = np.argsort(self.landmark_ids, kind="stable")
        pos = np.searchsorted(self.landmark_ids[order], self.obs_landmark)
        return order[pos]

    def obs_slices(self) -> dict[int, slice]:
        """Map scan step -> slice of the observation arrays taken at that step (only steps with any)."""
        steps, starts, counts = np.unique(self.obs_step, return_index=True, return_counts=True)
        return {int(k): slice(int(s), int(s + c)) for k, s, c in zip(steps, starts, counts, strict=True)}

    @property
    def obs_z(self) -> np.ndarray:
        """Measurements as (O, 2) = (range, bearing)."""
        return np.stack([self.obs_range, self.obs_bearing], axis=1)

    def arrays(self) -> dict:
        out = {"header": np.array(canonical_json(self.header))}
        for name in ARRAYS[1:]:
            out[name] = getattr(self, name)
        return out

    @cached_property
    def sha256(self) -> str:
        """Digest of the log's content (canonical header JSON and every array's dtype, shape, bytes)."""
        return arrays_sha256(self.arrays())

    def replace(self, **changes) -> Log:
        return replace(self, **changes)

    def head(self, n_steps: int) -> Log:
        """The first ``n_steps`` control steps of this log (poses 0..n_steps, their observations)."""
        n = int(n_steps)
        if not 1 <= n <= self.n_steps:
            raise ValueError(f"n_steps must be in 1..{self.n_steps}, got {n}")
        keep = self.obs_step <= n
        return replace(
            self,
            header={**self.header},
            controls=self.controls[:n].copy(),
            true_controls=self.true_controls[:n].copy(),
            true_poses=self.true_poses[: n + 1].copy(),
            obs_step=self.obs_step[keep].copy(),
            obs_landmark=self.obs_landmark[keep].copy(),
            obs_range=self.obs_range[keep].copy(),
            obs_bearing=self.obs_bearing[keep].copy(),
        )


def arrays_sha256(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(a.dtype.str.encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


# ------------------------------------------------------------------------------------ validation


def _fail(msg, path, field, record=None):
    raise LogFormatError(msg, path=path, field=field, record=record)


def _positive(d, key, path, prefix, allow_zero=False):
    return require_positive(d.get(key), f"{prefix}.{key}", path=path, allow_zero=allow_zero, error=LogFormatError)


def validate_header(header, path=None) -> dict:
    if not isinstance(header, dict):
        _fail("must be a JSON object", path, "header")
    if header.get("schema") != LOG_SCHEMA:
        _fail(f"unknown schema {header.get('schema')!r} (expected {LOG_SCHEMA!r})", path, "header.schema")
    if header.get("version") != LOG_VERSION or isinstance(header.get("version"), bool | float):
        _fail(f"unsupported version {header.get('version')!r} (this build reads {LOG_VERSION})", path,
              "header.version")
    for key in HEADER_KEYS:
        if key not in header:
            _fail("missing", path, f"header.{key}")
    veh = header["vehicle"]
    if not isinstance(veh, dict):
        _fail("must be an object", path, "header.vehicle")
    if veh.get("model") not in MOTION_MODELS:
        _fail(f"unknown motion model {veh.get('model')!r} (known: {', '.join(MOTION_MODELS)})", path,
              "header.vehicle.model")
    _positive(veh, "dt", path, "header.vehicle")
    if veh["model"] == "bicycle":
        _positive(veh, "wheelbase", path, "header.vehicle")
    sen = header["sensor"]
    if not isinstance(sen, dict):
        _fail("must be an object", path, "header.sensor")
    _positive(sen, "max_range", path, "header.sensor")
    fov = _positive(sen, "fov", path, "header.sensor")
    if fov > 2 * np.pi + 1e-12:
        _fail(f"must be at most 2 pi, got {fov!r}", path, "header.sensor.fov")
    oe = sen.get("observe_every")
    if not isinstance(oe, int) or isinstance(oe, bool) or oe < 1:
        _fail(f"must be a positive integer, got {oe!r}", path, "header.sensor.observe_every")
    for nk in ("true_noise", "assumed_noise"):
        nd = header[nk]
        if not isinstance(nd, dict):
            _fail("must be an object", path, f"header.{nk}")
        for key in NOISE_KEYS:
            _positive(nd, key, path, f"header.{nk}", allow_zero=(nk == "true_noise"))
    return header


def _check_names(names, path) -> None:
    names = set(names)
    missing = [n for n in ARRAYS if n not in names]
    if missing:
        _fail("missing array", path, missing[0])
    extra = sorted(names - set(ARRAYS))
    if extra:
        _fail("unexpected array (a log holds exactly the arrays of the contract)", path, extra[0])


def _check_contents(arrays: dict, header: dict, path) -> None:
    """Check the arrays (all but ``header``) against the contract and the parsed header."""
    for name, ndim in FLOAT_ARRAYS.items():
        a = arrays[name]
        if a.dtype.kind != "f":
            _fail(f"must be floating point, got dtype {a.dtype}", path, name)
        if a.ndim != ndim:
            _fail(f"must have {ndim} dimension(s), got shape {a.shape}", path, name)
        bad = ~np.isfinite(a) if ndim == 1 else ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            _fail("non-finite value", path, name, int(np.flatnonzero(bad)[0]))
    for name in INT_ARRAYS:
        a = arrays[name]
        if a.dtype.kind not in "iu":
            _fail(f"must be integer, got dtype {a.dtype}", path, name)
        if a.ndim != 1:
            _fail(f"must be one-dimensional, got shape {a.shape}", path, name)

    T = arrays["controls"].shape[0]
    if T < 1:
        _fail("a log needs at least one control step", path, "controls")
    for name, shape in (("controls", (T, 2)), ("true_controls", (T, 2)), ("true_poses", (T + 1, 3))):
        if arrays[name].shape != shape:
            _fail(f"must have shape {shape} (T = {T} control steps), got {arrays[name].shape}", path, name)
    heading = arrays["true_poses"][:, 2]
    bad = np.flatnonzero(np.abs(heading) > np.pi + 1e-12)
    if bad.size:
        _fail(f"heading {heading[bad[0]]!r} outside [-pi, pi]", path, "true_poses", int(bad[0]))

    ids = arrays["landmark_ids"]
    n = ids.shape[0]
    if arrays["landmarks"].shape != (n, 2):
        _fail(f"must have shape ({n}, 2) to match landmark_ids, got {arrays['landmarks'].shape}", path, "landmarks")
    uniq, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = uniq[counts > 1][0]
        _fail(f"duplicate landmark id {int(dup)}", path, "landmark_ids", int(np.flatnonzero(ids == dup)[1]))

    o = arrays["obs_step"].shape[0]
    for name in ("obs_landmark", "obs_range", "obs_bearing"):
        if arrays[name].shape != (o,):
            _fail(f"must have shape ({o},) like obs_step, got {arrays[name].shape}", path, name)
    step = arrays["obs_step"]
    if o:
        bad = np.flatnonzero(np.diff(step) < 0)
        if bad.size:
            _fail(f"obs_step not sorted: {int(step[bad[0]])} then {int(step[bad[0] + 1])}", path, "obs_step",
                  int(bad[0] + 1))
        bad = np.flatnonzero((step < 0) | (step > T))
        if bad.size:
            _fail(f"step {int(step[bad[0]])} outside 0..T = 0..{T}", path, "obs_step", int(bad[0]))
        oe = int(header["sensor"]["observe_every"])
        bad = np.flatnonzero(step % oe != 0)
        if bad.size:
            _fail(f"step {int(step[bad[0]])} is not a scan step (multiple of observe_every = {oe})", path,
                  "obs_step", int(bad[0]))
        known = np.isin(arrays["obs_landmark"], ids)
        if not known.all():
            i = int(np.flatnonzero(~known)[0])
            _fail(f"landmark id {int(arrays['obs_landmark'][i])} not in landmark_ids", path, "obs_landmark", i)
        rng_ = arrays["obs_range"]
        bad = np.flatnonzero(rng_ < 0)
        if bad.size:
            _fail(f"negative range {rng_[bad[0]]!r}", path, "obs_range", int(bad[0]))
        limit = float(header["sensor"]["max_range"]) + 5.0 * float(header["true_noise"]["sigma_r"]) + 1e-9
        bad = np.flatnonzero(rng_ > limit)
        if bad.size:
            _fail(f"range {rng_[bad[0]]!r} beyond the sensor's max_range {header['sensor']['max_range']!r}", path,
                  "obs_range", int(bad[0]))
        b = arrays["obs_bearing"]
        bad = np.flatnonzero(np.abs(b) > np.pi + 1e-12)
        if bad.size:
            _fail(f"bearing {b[bad[0]]!r} outside [-pi, pi]", path, "obs_bearing", int(bad[0]))


def validate_log(log: Log, path=None) -> Log:
    """Check an in-memory log against the contract; raise LogFormatError on the first problem."""
    validate_header(log.header, path)
    _check_contents({name: np.asarray(getattr(log, name)) for name in ARRAYS[1:]}, log.header, path)
    return log


# ------------------------------------------------------------------------------------------ files


def save_log(log: Log, path) -> Path:
    """Validate and write ``log`` to ``path`` atomically (temporary file, then rename)."""
    validate_log(log, path)
    path = Path(path)
    write_npz_atomic(path, log.arrays())
    return path


def load_log(path) -> Log:
    """Read and validate a log file. Raises LogFormatError naming the file, field and first bad record."""
    arrays = read_npz(path, LogFormatError)
    _check_names(arrays, path)
    header = validate_header(parse_json_header(arrays["header"], path, LogFormatError), path)
    _check_contents(arrays, header, path)
    return Log(header=header, **{name: arrays[name] for name in ARRAYS[1:]})
