"""The log file: the one versioned record of a trial that every estimator reads.

A log is an uncompressed ``.npz`` holding these arrays (T control steps, N landmarks, O observations,
c the motion model's control dimension: 2 for ``bicycle`` and ``unicycle``, 3 for ``se2_increment``):

==================  ==============  ========================================================================
``header``          0-d str         JSON object, see below
``controls``        (T, c) f8       controls as the estimators see them (with the noise)
``true_controls``   (T, c) f8       noise-free controls the true vehicle followed (optional in version 2)
``true_poses``      (T+1, 3) f8     true pose at every step k = 0..T (pose k is after k controls; optional
                                    in version 2: real data without ground truth)
``control_cov``     (T, c, c) f8    version 2, ``se2_increment`` only (and required there): the covariance
                                    of each step's control (what the estimators assume), symmetric PSD
``obs_step``        (O,) int        step of each observation, sorted, a scan step (k % observe_every == 0)
``obs_landmark``    (O,) int        landmark id (known data association), one of ``landmark_ids``; in
                                    version 2 also -1: a false return (clutter), from no landmark
``obs_range``       (O,) f8         measured range, m
``obs_bearing``     (O,) f8         measured bearing relative to the heading, rad, in [-pi, pi]
``landmark_ids``    (N,) int        unique landmark ids (non-negative in version 2; -1 is clutter)
``landmarks``       (N, 2) f8       true landmark positions (optional in version 2, absent without truth)
==================  ==============  ========================================================================

Version 1 holds exactly header, controls, true_controls, true_poses, obs_*, landmark_ids, landmarks
(controls (T, 2)); version 1 files keep loading. The suite writes version 2. A version 2 log holds the
required arrays (header, controls, obs_*, landmark_ids), ``control_cov`` exactly when the model is
``se2_increment``, and any of the optional truth arrays; no others.

Header keys: ``schema`` = "fastslam-bench.log", ``version`` = 1 or 2, ``course``, ``vehicle``
(``model`` in bicycle, unicycle, se2_increment (version 2); ``dt`` > 0, nominal for se2_increment;
``wheelbase`` > 0 for the bicycle; ``speed``, ``max_steer``, ``steer_rate`` informative),
``sensor`` (``max_range`` > 0, ``fov`` in (0, 2 pi], ``observe_every`` >= 1), ``regime``,
``true_noise`` and ``assumed_noise`` (``sigma_v``, ``sigma_g``, ``sigma_r``, ``sigma_b``, SI; true ones
>= 0, assumed ones > 0; for ``se2_increment`` only ``sigma_r`` and ``sigma_b``: the control noise is
``control_cov``), ``seed``, ``generator`` (package and version that wrote it). Version 2 adds:

* ``start_pose`` ([x, y, phi]): the known start pose; required when ``true_poses`` is absent
  (otherwise the start is ``true_poses[0]``, and a ``start_pose`` given as well must equal it);
* ``clutter`` (>= 0, default 0): the mean number of false returns per scan the sensor produces;
* ``detection_probability`` (in (0, 1], default 1): the probability that a landmark in view is
  measured at a scan;
* ``outlier_share`` (in [0, 1), default 0): the share of the observations of a landmark that are
  gross (a misread or multiple return: not from the sensor model's Gaussian), as whoever wrote the
  log estimated it (no loader writes it by default: docs/realdata.md, "The outlier model off by
  default"); FastSLAM models them as clutter uniform over the sensor's range x bearing span;
* ``coalescence`` (optional, one of :data:`COALESCENCE_METHODS`): how FastSLAM is to restore the path
  uncertainty resampling loses ("odometry": fastslam.core), as the loader chose it for the data;
* ``noise_calibration`` (optional; real-data loaders write it): where ``assumed_noise`` (and, for
  ``se2_increment``, ``control_cov``) came from, an object with ``kind`` (a non-empty string: "file",
  "calibrated", "truth-fit", "given", ...), ``method`` (a non-empty string: how it was found) and
  ``sigmas`` (an object of name -> positive finite number: the estimate per axis); further keys are
  kept. Logs written before this key existed (any version) have none and read as before.

Extra header keys are allowed (e.g. a real-data loader's provenance, such as how it converted the
source's measurements) and kept.

A measured range is refused when it is negative or beyond ``max_range`` by more than five true range
sigmas (noise can push an in-range landmark slightly past the limit, never that far).

:class:`Log` gives convenient views: ``has_truth`` (true poses present), ``has_map_truth``
(landmark positions present), ``start_pose``, ``clutter``, ``detection_probability``, ``outlier_share``,
``control_covariance`` (the per-step ``control_cov`` or the assumed (2, 2) ``Q``), ``is_clutter``.

Finite but absurd values (dt, wheelbase, max_range, sigmas, |controls|, coordinates, ids beyond
int64) are refused with the documented bounds of :mod:`datasets.limits`.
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
from .limits import (
    DT_RANGE,
    MAX_CONTROL,
    MAX_COORDINATE,
    MAX_OBSERVE_EVERY,
    MAX_RANGE,
    MAX_SIGMA,
    MAX_WHEELBASE,
    MIN_ASSUMED_SIGMA,
    ids_out_of_range,
)
from .models import MOTION_MODELS, MotionModel, motion_model_from_header
from .world import Noise

LOG_SCHEMA = "fastslam-bench.log"
LOG_VERSION = 2  # what the suite writes
READ_VERSIONS = (1, 2)  # what it reads
CLUTTER = -1  # obs_landmark of a false return (version 2)
#: header ``coalescence`` values (how FastSLAM restores the path uncertainty resampling loses; fastslam.core)
COALESCENCE_METHODS = ("odometry",)

FLOAT_ARRAYS = {
    "controls": 2,
    "true_controls": 2,
    "true_poses": 2,
    "obs_range": 1,
    "obs_bearing": 1,
    "landmarks": 2,
    "control_cov": 3,
}
INT_ARRAYS = {"obs_step": 1, "obs_landmark": 1, "landmark_ids": 1}
ARRAYS = ("header", *FLOAT_ARRAYS, *INT_ARRAYS)
V1_ARRAYS = tuple(a for a in ARRAYS if a != "control_cov")
OPTIONAL_ARRAYS = ("true_controls", "true_poses", "landmarks", "control_cov")  # version 2
REQUIRED_ARRAYS = tuple(a for a in ARRAYS if a not in OPTIONAL_ARRAYS)
HEADER_KEYS = ("schema", "version", "course", "vehicle", "sensor", "regime", "true_noise", "assumed_noise",
               "seed", "generator")
NOISE_KEYS = ("sigma_v", "sigma_g", "sigma_r", "sigma_b")
SENSOR_NOISE_KEYS = ("sigma_r", "sigma_b")


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def json_tree(obj, leaf):
    """``obj`` as a JSON tree: dict keys as strings, lists and tuples as lists, ``leaf(value)`` for the rest."""
    if isinstance(obj, dict):
        return {str(k): json_tree(v, leaf) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_tree(v, leaf) for v in obj]
    return leaf(obj)


@dataclass(frozen=True, eq=False)
class Log:
    header: dict
    controls: np.ndarray
    true_controls: np.ndarray | None = None
    true_poses: np.ndarray | None = None
    obs_step: np.ndarray = None
    obs_landmark: np.ndarray = None
    obs_range: np.ndarray = None
    obs_bearing: np.ndarray = None
    landmark_ids: np.ndarray = None
    landmarks: np.ndarray | None = None
    control_cov: np.ndarray | None = None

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
    def version(self) -> int:
        return int(self.header["version"])

    @property
    def has_truth(self) -> bool:
        """Whether the log carries the true poses (simulated data, or real data with ground truth)."""
        return self.true_poses is not None

    @property
    def has_map_truth(self) -> bool:
        """Whether the log carries the true landmark positions."""
        return self.landmarks is not None

    @property
    def clutter(self) -> float:
        """Mean number of false returns per scan (header ``clutter``, default 0)."""
        return float(self.header.get("clutter", 0.0))

    @property
    def detection_probability(self) -> float:
        """Probability that a landmark in view is measured (header ``detection_probability``, default 1)."""
        return float(self.header.get("detection_probability", 1.0))

    @property
    def outlier_share(self) -> float:
        """Share of a landmark's observations that are gross (header ``outlier_share``, default 0)."""
        return float(self.header.get("outlier_share", 0.0))

    @property
    def is_clutter(self) -> np.ndarray:
        """(O,) bool: observations that are false returns (``obs_landmark == -1``)."""
        return np.asarray(self.obs_landmark) == CLUTTER

    @property
    def control_covariance(self) -> np.ndarray:
        """The control noise the estimators assume: the per-step ``control_cov`` (T, c, c) when the log
        has one (``se2_increment``), else the assumed noise's (2, 2) ``Q`` for every step. Accepted as
        ``Q`` by :func:`datasets.se2.integrate` and :func:`datasets.se2.integrate_segments`."""
        if self.control_cov is not None:
            return self.control_cov
        return self.assumed_noise.Q

    @property
    def start_pose(self) -> np.ndarray:
        """The known start pose (header ``start_pose``, else the true pose at step 0)."""
        if "start_pose" in self.header:
            return np.asarray(self.header["start_pose"], dtype=float).copy()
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
        """Position of each observation's landmark in ``landmark_ids`` (0..N-1); -1 for clutter."""
        order = np.argsort(self.landmark_ids, kind="stable")
        if order.size == 0:
            return np.full(self.obs_landmark.shape, -1, dtype=np.int64)
        pos = np.searchsorted(self.landmark_ids[order], self.obs_landmark)
        out = order[np.minimum(pos, order.size - 1)]
        return np.where(self.obs_landmark == CLUTTER, -1, out)

    def obs_slices(self) -> dict[int, slice]:
        """Map scan step -> slice of the observation arrays taken at that step (only steps with any)."""
        steps, starts, counts = np.unique(self.obs_step, return_index=True, return_counts=True)
        return {int(k): slice(int(s), int(s + c)) for k, s, c in zip(steps, starts, counts, strict=True)}

    @property
    def obs_z(self) -> np.ndarray:
        """Measurements as (O, 2) = (range, bearing)."""
        return np.stack([self.obs_range, self.obs_bearing], axis=1)

    def arrays(self) -> dict:
        """The arrays of the file (the absent optional ones left out)."""
        out = {"header": np.array(canonical_json(self.header))}
        for name in ARRAYS[1:]:
            a = getattr(self, name)
            if a is not None:
                out[name] = a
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

        def cut(a, m):
            return None if a is None else a[:m].copy()

        return replace(
            self,
            header={**self.header},
            controls=self.controls[:n].copy(),
            true_controls=cut(self.true_controls, n),
            true_poses=cut(self.true_poses, n + 1),
            control_cov=cut(self.control_cov, n),
            obs_step=self.obs_step[keep].copy(),
            obs_landmark=self.obs_landmark[keep].copy(),
            obs_range=self.obs_range[keep].copy(),
            obs_bearing=self.obs_bearing[keep].copy(),
        )


def make_log(header: dict, controls, truth, observations, landmark_map) -> Log:
    """A :class:`Log` from its parts, as the simulator and the real-data loaders assemble it.

    ``truth`` = (true_controls, true_poses), ``observations`` = (obs_step, obs_landmark, obs_range,
    obs_bearing), ``landmark_map`` = (landmark_ids, landmarks); any truth part may be None.
    """
    true_controls, true_poses = truth
    obs_step, obs_landmark, obs_range, obs_bearing = observations
    landmark_ids, landmarks = landmark_map
    return Log(header=header, controls=controls, true_controls=true_controls, true_poses=true_poses,
               obs_step=obs_step, obs_landmark=obs_landmark, obs_range=obs_range, obs_bearing=obs_bearing,
               landmark_ids=landmark_ids, landmarks=landmarks)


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


def _positive(d, key, path, prefix, allow_zero=False, lo=None, hi=None):
    """A positive (or non-negative) finite number, within the documented bounds [lo, hi] of
    :mod:`datasets.limits` when given."""
    v = require_positive(d.get(key), f"{prefix}.{key}", path=path, allow_zero=allow_zero, error=LogFormatError)
    if (lo is not None and v < lo and not (allow_zero and v == 0)) or (hi is not None and v > hi):
        _fail(f"{v!r} outside the documented bounds [{lo or 0:g}, {hi:g}] (datasets.limits)", path, f"{prefix}.{key}")
    return v


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))


def _check_noise_calibration(nc, path) -> None:
    field = "header.noise_calibration"
    if not isinstance(nc, dict):
        _fail("must be an object with kind, method and sigmas", path, field)
    for key in ("kind", "method"):
        v = nc.get(key)
        if not isinstance(v, str) or not v.strip():
            _fail(f"must be a non-empty string, got {v!r}", path, f"{field}.{key}")
    sig = nc.get("sigmas")
    if not isinstance(sig, dict) or not sig:
        _fail(f"must be a non-empty object of name -> sigma, got {sig!r}", path, f"{field}.sigmas")
    for name, v in sig.items():
        if not (_number(v) and 0 < v <= MAX_SIGMA):
            _fail(f"must be a positive finite number at most {MAX_SIGMA:g}, got {v!r}", path, f"{field}.sigmas.{name}")


def validate_header(header, path=None) -> dict:
    if not isinstance(header, dict):
        _fail("must be a JSON object", path, "header")
    if header.get("schema") != LOG_SCHEMA:
        _fail(f"unknown schema {header.get('schema')!r} (expected {LOG_SCHEMA!r})", path, "header.schema")
    version = header.get("version")
    if version not in READ_VERSIONS or isinstance(version, bool | float):
        _fail(f"unsupported version {version!r} (this build reads {', '.join(map(str, READ_VERSIONS))})", path,
              "header.version")
    for key in HEADER_KEYS:
        if key not in header:
            _fail("missing", path, f"header.{key}")
    veh = header["vehicle"]
    if not isinstance(veh, dict):
        _fail("must be an object", path, "header.vehicle")
    models = MOTION_MODELS if version >= 2 else ("bicycle", "unicycle")
    if veh.get("model") not in models:
        _fail(f"unknown motion model {veh.get('model')!r} (known in version {version}: {', '.join(models)})", path,
              "header.vehicle.model")
    _positive(veh, "dt", path, "header.vehicle", lo=DT_RANGE[0], hi=DT_RANGE[1])
    if veh["model"] == "bicycle":
        _positive(veh, "wheelbase", path, "header.vehicle", hi=MAX_WHEELBASE)
    sen = header["sensor"]
    if not isinstance(sen, dict):
        _fail("must be an object", path, "header.sensor")
    _positive(sen, "max_range", path, "header.sensor", hi=MAX_RANGE)
    fov = _positive(sen, "fov", path, "header.sensor")
    if fov > 2 * np.pi + 1e-12:
        _fail(f"must be at most 2 pi, got {fov!r}", path, "header.sensor.fov")
    oe = sen.get("observe_every")
    if not isinstance(oe, int) or isinstance(oe, bool) or oe < 1:
        _fail(f"must be a positive integer, got {oe!r}", path, "header.sensor.observe_every")
    if oe > MAX_OBSERVE_EVERY:
        _fail(f"{oe} beyond the documented bound {MAX_OBSERVE_EVERY} (datasets.limits)", path,
              "header.sensor.observe_every")
    keys = SENSOR_NOISE_KEYS if veh["model"] == "se2_increment" else NOISE_KEYS
    for nk in ("true_noise", "assumed_noise"):
        nd = header[nk]
        if not isinstance(nd, dict):
            _fail("must be an object", path, f"header.{nk}")
        for key in keys:
            _positive(nd, key, path, f"header.{nk}", allow_zero=(nk == "true_noise"),
                      lo=None if nk == "true_noise" else MIN_ASSUMED_SIGMA, hi=MAX_SIGMA)
    if version >= 2:
        if "clutter" in header and not (_number(header["clutter"]) and header["clutter"] >= 0):
            _fail(f"must be a non-negative finite number, got {header['clutter']!r}", path, "header.clutter")
        if "detection_probability" in header:
            pd = header["detection_probability"]
            if not (_number(pd) and 0.0 < pd <= 1.0):
                _fail(f"must be a number in (0, 1], got {pd!r}", path, "header.detection_probability")
        if "outlier_share" in header:
            eps = header["outlier_share"]
            if not (_number(eps) and 0.0 <= eps < 1.0):
                _fail(f"must be a number in [0, 1), got {eps!r}", path, "header.outlier_share")
        if "coalescence" in header and header["coalescence"] not in COALESCENCE_METHODS:
            _fail(f"must be one of {', '.join(COALESCENCE_METHODS)}, got {str(header['coalescence'])[:40]!r}", path,
                  "header.coalescence")
        if "noise_calibration" in header:
            _check_noise_calibration(header["noise_calibration"], path)
        if "start_pose" in header:
            sp = header["start_pose"]
            if not (isinstance(sp, list) and len(sp) == 3 and all(_number(v) for v in sp)):
                _fail(f"must be a list of three finite numbers [x, y, phi], got {sp!r}", path, "header.start_pose")
            if abs(sp[2]) > np.pi + 1e-12:
                _fail(f"heading {sp[2]!r} outside [-pi, pi]", path, "header.start_pose")
    return header


def _check_names(names, header, path) -> None:
    names = set(names)
    version = header["version"]
    se2 = header["vehicle"]["model"] == "se2_increment"
    if version == 1:
        required, allowed = V1_ARRAYS, set(V1_ARRAYS)
    else:
        required = REQUIRED_ARRAYS + (("control_cov",) if se2 else ())
        allowed = set(REQUIRED_ARRAYS) | {"true_controls", "true_poses", "landmarks"}
        if se2:
            allowed.add("control_cov")
    missing = [n for n in required if n not in names]
    if missing:
        why = " (the se2_increment model needs its per-step covariance)" if missing[0] == "control_cov" else ""
        _fail("missing array" + why, path, missing[0])
    extra = sorted(names - allowed)
    if extra:
        why = " (only the se2_increment model has one)" if extra[0] == "control_cov" else ""
        _fail(f"unexpected array in a version {version} log{why} (a log holds exactly the arrays of the contract)",
              path, extra[0])
    if version >= 2 and "true_poses" not in names and "start_pose" not in header:
        _fail("missing (a log without true_poses must give its start pose)", path, "header.start_pose")


#: |value| bounds of float arrays (bound, number of leading columns it applies to): coordinates,
#: controls and ranges (datasets.limits). Headings and bearings are checked against [-pi, pi].
_BOUNDS = {"controls": (MAX_CONTROL, 2), "true_controls": (MAX_CONTROL, 2), "true_poses": (MAX_COORDINATE, 2),
           "landmarks": (MAX_COORDINATE, 2), "obs_range": (MAX_RANGE, 1)}


def _check_contents(arrays: dict, header: dict, path) -> None:
    """Check the arrays (all but ``header``) against the contract and the parsed header."""
    for name, ndim in FLOAT_ARRAYS.items():
        if name not in arrays:
            continue
        a = arrays[name]
        if a.dtype.kind != "f":
            _fail(f"must be floating point, got dtype {a.dtype}", path, name)
        if a.ndim != ndim:
            _fail(f"must have {ndim} dimension(s), got shape {a.shape}", path, name)
        bad = ~np.isfinite(a) if ndim == 1 else ~np.all(np.isfinite(a), axis=tuple(range(1, a.ndim)))
        if bad.any():
            _fail("non-finite value", path, name, int(np.flatnonzero(bad)[0]))
        bound = _BOUNDS.get(name)
        if bound is not None and a.size:
            cols = a if ndim == 1 else a[:, : bound[1]]
            big = np.abs(cols) > bound[0] if ndim == 1 else np.any(np.abs(cols) > bound[0], axis=1)
            if big.any():
                i = int(np.flatnonzero(big)[0])
                _fail(f"value {a[i].tolist()!r} beyond the documented bound {bound[0]:g} (datasets.limits)", path,
                      name, i)
    for name in INT_ARRAYS:
        a = arrays[name]
        if a.dtype.kind not in "iu":
            _fail(f"must be integer, got dtype {a.dtype}", path, name)
        if a.ndim != 1:
            _fail(f"must be one-dimensional, got shape {a.shape}", path, name)
        i = ids_out_of_range(a)
        if i is not None:
            _fail(f"value {int(a[i])} beyond int64 (at most 2^63 - 1)", path, name, i)

    version = header["version"]
    c = 3 if header["vehicle"]["model"] == "se2_increment" else 2
    T = arrays["controls"].shape[0]
    if T < 1:
        _fail("a log needs at least one control step", path, "controls")
    for name, shape in (("controls", (T, c)), ("true_controls", (T, c)), ("true_poses", (T + 1, 3)),
                        ("control_cov", (T, c, c))):
        if name in arrays and arrays[name].shape != shape:
            _fail(f"must have shape {shape} (T = {T} control steps), got {arrays[name].shape}", path, name)
    if "control_cov" in arrays:
        cc = arrays["control_cov"]
        asym = np.abs(cc - np.swapaxes(cc, 1, 2)).max(axis=(1, 2)) > 1e-12 * (1.0 + np.abs(cc).max(axis=(1, 2)))
        if asym.any():
            _fail("covariance not symmetric", path, "control_cov", int(np.flatnonzero(asym)[0]))
        ev = np.linalg.eigvalsh(0.5 * (cc + np.swapaxes(cc, 1, 2)))
        bad = ev[:, 0] < -1e-12 * np.maximum(1.0, ev[:, -1])
        if bad.any():
            _fail(f"covariance not positive semi-definite (eigenvalue {ev[np.flatnonzero(bad)[0], 0]!r})", path,
                  "control_cov", int(np.flatnonzero(bad)[0]))
    if "true_poses" in arrays:
        heading = arrays["true_poses"][:, 2]
        bad = np.flatnonzero(np.abs(heading) > np.pi + 1e-12)
        if bad.size:
            _fail(f"heading {heading[bad[0]]!r} outside [-pi, pi]", path, "true_poses", int(bad[0]))
        sp = header.get("start_pose")
        if sp is not None and not np.allclose(sp, arrays["true_poses"][0], rtol=0, atol=1e-9):
            _fail(f"start_pose {sp!r} differs from true_poses[0]", path, "header.start_pose")

    ids = arrays["landmark_ids"]
    n = ids.shape[0]
    if "landmarks" in arrays and arrays["landmarks"].shape != (n, 2):
        _fail(f"must have shape ({n}, 2) to match landmark_ids, got {arrays['landmarks'].shape}", path, "landmarks")
    uniq, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = uniq[counts > 1][0]
        _fail(f"duplicate landmark id {int(dup)}", path, "landmark_ids", int(np.flatnonzero(ids == dup)[1]))
    if version >= 2 and n and ids.min() < 0:
        _fail(f"landmark id {int(ids.min())} is negative (-1 marks clutter)", path, "landmark_ids",
              int(np.argmin(ids)))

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
        lm = arrays["obs_landmark"]
        known = np.isin(lm, ids)
        if version >= 2:
            known |= lm == CLUTTER
        if not known.all():
            i = int(np.flatnonzero(~known)[0])
            hint = " (-1, clutter, needs a version 2 log)" if version == 1 and lm[i] == CLUTTER else ""
            _fail(f"landmark id {int(lm[i])} not in landmark_ids{hint}", path, "obs_landmark", i)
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
    arrays = {name: np.asarray(getattr(log, name)) for name in ARRAYS[1:] if getattr(log, name) is not None}
    _check_names(["header", *arrays], log.header, path)
    _check_contents(arrays, log.header, path)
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
    if "header" not in arrays:
        _fail("missing array", path, "header")
    header = validate_header(parse_json_header(arrays["header"], path, LogFormatError), path)
    _check_names(arrays, header, path)
    _check_contents(arrays, header, path)
    return Log(header=header, **{name: arrays[name] for name in ARRAYS[1:] if name in arrays})
