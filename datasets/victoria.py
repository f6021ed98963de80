"""Loader for the Victoria Park run as shipped with GTSAM (``victoria_park.txt``).

The classic outdoor FastSLAM data set (a car with a laser range finder driving through a park, the
trees are the landmarks; Guivant and Nebot), in the pre-processed form of GTSAM's example data:
``gtsam.findExampleDataFile("victoria_park.txt")`` (:func:`default_path`; read where it is, never
copied). Two kinds of line, fields separated by whitespace:

* ``ODOMETRY i j dx dy dtheta c11 c12 c13 c22 c23 c33``: pose ``j`` relative to pose ``i``
  (``gtsam.Pose2(dx, dy, dtheta)``) with its 3x3 covariance given by its upper triangle. The
  covariance is that of the ``BetweenFactorPose2`` gtsam.load2D builds from the line (its sigmas are
  the square roots of c11, c22, c33), i.e. in the ``Pose2`` tangent space at the increment:
  ``xi`` with ``true = measured * Exp(xi)``. The file has 6 968 lines, every one
  ``diag(1e-4, 4e-6, 4e-6)``; the lines form one chain of 6 969 poses, ids 0..7119 without the
  landmark ids (the two share one id space).
* ``LANDMARK i l dx dy c11 c12 c22``: landmark ``l`` seen from pose ``i`` at ``(dx, dy)`` in the
  pose's body frame, with a 2x2 matrix (every line: ``0.4 0 0.4``). 3 640 lines, 151 landmarks; the
  association is known (the id); there is no ground truth.

:func:`load_victoria` makes an ordinary log (format version 2, no truth arrays):

* motion model ``se2_increment``: control k = the k-th ODOMETRY line's (dx, dy, dtheta) along the
  chain; ``control_cov[k] = J(dtheta) C_k J(dtheta)^T`` (``J = blockdiag(R, 1)``,
  :func:`datasets.se2.body_to_world`), the file's tangent-space covariance ``C_k`` as a covariance
  of additive noise on (dx, dy, dtheta) (first order). The GTSAM smoother rotates it back, so its
  between factor for a one-step epoch is exactly the file's (measurement and covariance);
* the noise told to the estimators (``noise``, recorded in ``header["noise_calibration"]``):
  "conditional" (default) the "turn" odometry with the observation sigmas
  :data:`CONDITIONAL_OBSERVATION_SIGMAS` estimated given it; "floor" the file's odometry covariances
  with the sigmas x 3 (:data:`ODOMETRY_FLOOR_FACTOR`: a
  particle filter fails on the file's own), "turn" the floor plus a heading component proportional
  to the step's turn (:data:`ODOMETRY_TURN_SIGMA`, estimated from the data), "file" the file's own,
  "calibrated" the sigmas
  :data:`CALIBRATED_NOISE` estimated from the data (docs/realdata.md);
* one control step per pose (``observe_every = 1``, every pose an epoch); ``dt = 1`` is nominal
  (the file has no time stamps);
* observations: range ``hypot(dx, dy)`` and bearing ``atan2(dy, dx)``, at the step of pose ``i``,
  sorted by step (file order within a step; repeated lines kept, as gtsam.load2D keeps them);
* observation noise, ``observation_noise="gtsam"`` (default): what gtsam.load2D uses for this file
  (``sigma_range = sqrt(c11)``, ``sigma_bearing = sqrt(c11 / 10)`` from the first LANDMARK line:
  0.632 m, 0.2 rad), so the suite's smoother builds GTSAM's own graph of the file;
  ``"propagated"``: the 2x2 position covariance propagated to (range, bearing) to first order at
  the median observed range (range variance along the ray, bearing variance across it divided by
  r^2) -- the log holds one sensor noise for all observations, so the range dependence of the
  bearing sigma (sqrt(0.4) / r, 0.02-0.3 rad here) cannot be carried per observation;
* ``start_pose`` the pose at the first step of the window composed from the file's start (pose 0
  at the origin), so windows share one frame with the whole run; ``landmark_ids`` the landmarks
  seen in the window; ``sensor.max_range`` the largest range rounded up to a metre; ``fov`` twice
  the largest |bearing| rounded up to 0.01 rad (at most 2 pi).

The header's ``victoria`` entry records the source file (path, size, sha256), the window, the
counts and both conversions in words. ``start`` and ``duration`` are in steps (poses), the window
``[start, start + duration]`` of poses.

A malformed line (unknown tag, wrong number of fields, a non-numeric or non-finite value, an id that
is not an integer, a chain that breaks, an observation from an unknown pose, a covariance that is
not symmetric positive definite) raises :class:`~datasets.errors.DataFormatError` naming the file
and the line.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .angles import wrap_angle
from .errors import ConfigError, DataFormatError
from .limits import MAX_CONTROL, MAX_ID, MAX_RANGE, MAX_SIGMA
from .logfile import LOG_SCHEMA, LOG_VERSION, Log, validate_log
from .se2 import body_to_world, compose
from .version import package_version

LOADER_VERSION = 3  # 3: no outlier_share in the default header
FILE_NAME = "victoria_park.txt"
OBSERVATION_NOISE = ("gtsam", "propagated")
#: ``noise=``: the file's own covariances, or the calibrated sigmas :data:`CALIBRATED_NOISE`.
NOISE_SOURCES = ("file", "floor", "turn", "conditional", "calibrated")
DEFAULT_NOISE = "conditional"
#: ``noise="floor"``: the file's odometry covariances with the sigmas multiplied by this factor (a
#: floor for particle filters; observations as "file"). 3 is about the smallest per-axis ratio of the
#: calibrated odometry sigmas to the file's (x: 2.3 on the whole run, 3.3 on its first 1000 steps; the
#: lateral and heading ratios are 4.6-65); docs/realdata.md has the measurements behind it.
ODOMETRY_FLOOR_FACTOR = 3.0
#: Victoria Park's noise calibrated from the data by ``baselines.calibration.calibrate`` (variance
#: components of the smoother's residuals, iterated to a fixed point; the method is in that module and
#: docs/realdata.md): whole run, started from the file's noise, smoother defaults. Odometry sigmas per
#: step in the increment's tangent space (x, y m; phi rad), the same for every step, as the file's;
#: observation sigmas (range m, bearing rad).
CALIBRATED_NOISE = {
    "odometry_sigmas": (0.02268, 0.1293, 0.04931),
    "observation_sigmas": (0.1088, 0.003607),
    "method": ("variance component estimation (Foerstner): per axis, sigma^2 <- sigma^2 x chi2 / redundancy of "
               "the batch smoother's whitened residuals (redundancy = rows - trace of the hat matrix's block, "
               "Hutchinson, 64 probes), iterated to a fixed point (REML); baselines.calibration.calibrate"),
}
#: ``noise="turn"``: the floor plus a turn component of the heading noise (rad per rad turned), added
#: to every step's heading variance as ``(sigma * dtheta)^2`` (the file gives every step the same
#: covariance whatever it turned; the smoother's heading residuals grow with the turn). Estimated
#: from the data by ``baselines.calibration.calibrate`` with ``turn_sigma``: the restricted
#: maximum-likelihood value of this one component given the floor's other sigmas and gtsam's
#: observation noise (whole run, started from 0.1, warm-started from the floor's smoother, 4
#: iterations; docs/realdata.md, ``benchmarks/victoria_calibrate.py --turn``).
ODOMETRY_TURN_SIGMA = 0.286
#: ``noise="conditional"`` (the default): the "turn" odometry and the observation sigmas (range m,
#: bearing rad) estimated by the same REML given it (``benchmarks/victoria_calibrate.py --start floor
#: --turn 0.286 --fix x y phi phi_turn --warm DIR/smoother.npz``, DIR the "turn" smoother; 5 iterations,
#: chi-square / redundancy 0.99 and 1.00). The smoother under it has chi2/dof 1.055 (docs/realdata.md).
CONDITIONAL_OBSERVATION_SIGMAS = (0.1565, 0.0204)
#: The laser's detection probability per step (header ``detection_probability``, read by FastSLAM's
#: ``existence_miss = "detection"``): the share of (step, landmark) pairs with the landmark within
#: ``max_range`` and the field of view from the pose, in the floor smoother's estimate of the whole run
#: (poses and map), that have a sighting: 3 612 of 21 482 (``benchmarks/victoria_unknown.py --reference``).
DETECTION_PROBABILITY = 0.168
#: The share of the sightings that are gross (for a log's header ``outlier_share``: misread trees,
#: multiple returns; FastSLAM's ``outliers = "header"`` treats them as clutter): :func:`fit_outlier_share`,
#: the EM fit of a 2-D Gaussian + uniform mixture (the uniform density over the sensor's range x bearing
#: span, 1 / (21 m x 2.66 rad)) to the (range, bearing) residuals of the whole run's sightings against
#: the smoother of the default noise (``benchmarks/victoria_outliers.py --reference DIR/smoother.npz``,
#: DIR of ``benchmarks/victoria_eval.py --only smoother ekf --save DIR``; docs/realdata.md). The loader
#: does not record it: the default's observation sigmas are the REML fit to every residual, tails
#: included, so a clutter decision on top of them counts the tails twice (the accepted observations'
#: mean NIS falls to the core's, about 0.35; docs/realdata.md, "The outlier model off by default").
#: Kept for runs that add it to the header themselves.
OUTLIER_SHARE = 0.0183
#: How FastSLAM restores the path uncertainty lost to resampling (header ``coalescence``; its
#: ``coalescence = "header"``, fastslam.core): "odometry", each landmark last seen before the particles'
#: most recent common ancestor gains the covariance the told odometry accumulates over the path every
#: particle shares since. Why Victoria Park needs it: after its long loops every particle descends from
#: one ancestor hundreds of steps back, and the re-observed old trees gave NIS values in the thousands
#: (docs/realdata.md, "The path lost to coalescence"). Recorded with ``noise="conditional"`` only (the
#: set-up it was measured in).
COALESCENCE = "odometry"
_FIELDS = {"ODOMETRY": 12, "LANDMARK": 8}
_FORMS = {"ODOMETRY": "ODOMETRY i j dx dy dtheta c11 c12 c13 c22 c23 c33",
          "LANDMARK": "LANDMARK pose landmark dx dy c11 c12 c22"}


def observation_residuals(log: Log, est) -> tuple[np.ndarray, np.ndarray]:
    """(residuals (O, 2), has (O,) bool): each sighting's (range, wrapped bearing) minus its prediction
    from an estimate's pose at the sighting's step and its landmark (``est`` an Estimate over the
    log's epochs, every step an epoch); rows of landmarks the estimate does not hold are 0, has False."""
    step = np.asarray(log.obs_step, dtype=np.int64)
    pos = {int(k): i for i, k in enumerate(np.asarray(est.epochs).tolist())}
    pose = np.asarray(est.pose_mean)[[pos[int(k)] for k in step.tolist()]]
    where = {int(i): j for j, i in enumerate(np.asarray(est.landmark_ids).tolist())}
    has = np.array([int(lm) in where for lm in log.obs_landmark.tolist()], dtype=bool)
    lm = np.zeros((step.size, 2))
    if has.any():
        lm[has] = np.asarray(est.landmark_mean)[[where[int(i)] for i in log.obs_landmark[has].tolist()]]
    dx, dy = lm[:, 0] - pose[:, 0], lm[:, 1] - pose[:, 1]
    res = np.zeros((step.size, 2))
    res[:, 0] = log.obs_range - np.hypot(dx, dy)
    res[:, 1] = wrap_angle(log.obs_bearing - (np.arctan2(dy, dx) - pose[:, 2]))
    res[~has] = 0.0
    return res, has


def fit_outlier_share(res, density: float, tol: float = 1e-10, max_iterations: int = 1000) -> dict:
    """EM fit of the mixture (1 - eps) N(v; 0, C) + eps ``density`` to residuals ``res`` (n, 2): the
    outliers uniform with the given density (1 / (range span x bearing span) of the sensor), the
    inliers a zero-mean Gaussian of free covariance C. E step: each residual's posterior probability
    of being an outlier r_i; M step: eps = mean(r), C = sum (1 - r_i) v_i v_i^T / sum (1 - r_i); from
    eps = 0.1 and C the sample covariance until eps moves by less than ``tol``. Returns eps, C, the
    iterations and the share of residuals with r_i > 1/2."""
    v = np.asarray(res, dtype=float).reshape(-1, 2)
    eps, C = 0.1, np.cov(v.T)
    r = np.zeros(v.shape[0])
    it = 0
    while it < max_iterations:
        it += 1
        det = C[0, 0] * C[1, 1] - C[0, 1] ** 2
        q = (v[:, 0] ** 2 * C[1, 1] - 2 * v[:, 0] * v[:, 1] * C[0, 1] + v[:, 1] ** 2 * C[0, 0]) / det
        g = (1.0 - eps) * np.exp(-0.5 * q) / (2.0 * math.pi * math.sqrt(det))
        r = eps * density / (eps * density + g)
        new = float(r.mean())
        w = 1.0 - r
        C = (v * w[:, None]).T @ v / w.sum()
        moved, eps = abs(new - eps), new
        if moved < tol:
            break
    return {"outlier_share": eps, "inlier_cov": C, "iterations": it, "hard_share": float(np.mean(r > 0.5))}


def default_path() -> Path:
    """Where the GTSAM wheel keeps ``victoria_park.txt`` (ConfigError if gtsam is not installed)."""
    try:
        import gtsam
    except ImportError:  # pragma: no cover - gtsam is a dependency
        raise ConfigError("the Victoria Park file comes with gtsam, which is not installed", field="data") from None
    try:
        return Path(gtsam.findExampleDataFile(FILE_NAME))
    except (RuntimeError, ValueError) as e:  # pragma: no cover
        raise ConfigError(f"gtsam does not ship {FILE_NAME}: {e}", field="data") from None


@dataclass(frozen=True)
class VictoriaFile:
    """The parsed file: the odometry chain and the observations, with line numbers."""

    path: Path
    pose_ids: np.ndarray  # (T+1,) pose ids along the chain
    odometry: np.ndarray  # (T, 3) dx, dy, dtheta
    odometry_cov: np.ndarray  # (T, 3, 3) the file's covariances (Pose2 tangent space)
    odometry_lines: np.ndarray  # (T,)
    obs_pose: np.ndarray  # (O,) pose id
    obs_landmark: np.ndarray  # (O,) landmark id
    obs_xy: np.ndarray  # (O, 2) body-frame position
    obs_cov: np.ndarray  # (O, 2, 2)
    obs_lines: np.ndarray  # (O,)


def _fail(msg, path, line):
    raise DataFormatError(msg, path=path, record=f"line {line}")


def _int(text, path, line, what) -> int:
    try:
        v = int(text)
    except ValueError:
        _fail(f"{what} must be an integer, got {text!r}", path, line)
    if not 0 <= v <= MAX_ID:
        _fail(f"{what} must be in 0..{MAX_ID} (int64), got {text[:30]}", path, line)
    return v


def _check_bounds(tag: str, vals: list, path, line) -> None:
    """The documented bounds (datasets.limits) on a record's numbers, before any is used: an odometry
    increment's |dx|, |dy| at most MAX_CONTROL and |dtheta| at most 2 pi; a landmark sighting within
    MAX_RANGE; every covariance's sigmas (square roots of its diagonal) at most MAX_SIGMA."""
    if tag == "ODOMETRY":
        if max(abs(vals[0]), abs(vals[1])) > MAX_CONTROL:
            _fail(f"odometry increment ({vals[0]:g}, {vals[1]:g}) m beyond the bound {MAX_CONTROL:g}", path, line)
        if abs(vals[2]) > 2 * math.pi:
            _fail(f"odometry dtheta {vals[2]:g} rad is more than a turn", path, line)
        diag = (vals[3], vals[6], vals[8])
    else:
        if max(abs(vals[0]), abs(vals[1])) > MAX_RANGE:
            _fail(f"landmark sighting ({vals[0]:g}, {vals[1]:g}) m beyond the range bound {MAX_RANGE:g}", path, line)
        diag = (vals[2], vals[4])
    if max(diag) > MAX_SIGMA**2:
        _fail(f"covariance diagonal {max(diag):g} (a sigma of {math.sqrt(max(diag)):g}) beyond the bound "
              f"sigma <= {MAX_SIGMA:g}", path, line)


def read_victoria(path=None) -> VictoriaFile:
    """Parse and check the file (default: the gtsam wheel's copy)."""
    path = default_path() if path is None else Path(path)
    if not path.is_file():
        raise DataFormatError("missing file (the Victoria Park data of the gtsam wheel)", path=path)
    text = path.read_text(errors="replace")
    chain: list[int] = []
    odo, odo_cov, odo_lines = [], [], []
    ob_pose, ob_lm, ob_xy, ob_cov, ob_lines = [], [], [], [], []
    for n, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        tag = parts[0]
        if tag not in _FIELDS:
            _fail(f"unknown record {tag[:20]!r} (expected ODOMETRY or LANDMARK)", path, n)
        if len(parts) != _FIELDS[tag]:
            _fail(f"expected {_FIELDS[tag]} fields ({_FORMS[tag]}), got {len(parts)}", path, n)
        a = _int(parts[1], path, n, "pose id")
        b = _int(parts[2], path, n, "pose id" if tag == "ODOMETRY" else "landmark id")
        vals = []
        for p in parts[3:]:
            try:
                v = float(p)
            except ValueError:
                _fail(f"not a number: {p[:20]!r}", path, n)
            if not math.isfinite(v):
                _fail(f"not a finite number: {p!r}", path, n)
            vals.append(v)
        _check_bounds(tag, vals, path, n)
        if tag == "ODOMETRY":
            if not chain:
                chain.append(a)
            elif a != chain[-1]:
                _fail(f"odometry from pose {a} does not continue the chain (last pose {chain[-1]})", path, n)
            if b in chain[-2:] or b == a:
                _fail(f"odometry to pose {b} goes back along the chain", path, n)
            c11, c12, c13, c22, c23, c33 = vals[3:]
            C = np.array([[c11, c12, c13], [c12, c22, c23], [c13, c23, c33]])
            if np.linalg.eigvalsh(C)[0] <= 0:
                _fail("odometry covariance not positive definite", path, n)
            chain.append(b)
            odo.append(vals[:3])
            odo_cov.append(C)
            odo_lines.append(n)
        else:
            c11, c12, c22 = vals[2:]
            C = np.array([[c11, c12], [c12, c22]])
            if c11 <= 0 or c11 * c22 - c12 * c12 <= 0:
                _fail("landmark covariance not positive definite", path, n)
            ob_pose.append(a)
            ob_lm.append(b)
            ob_xy.append(vals[:2])
            ob_cov.append(C)
            ob_lines.append(n)
    if not odo:
        raise DataFormatError("no ODOMETRY lines (not a Victoria Park file?)", path=path)
    pose_ids = np.asarray(chain, dtype=np.int64)
    if np.unique(pose_ids).size != pose_ids.size:
        dup = int(np.flatnonzero(np.bincount(np.unique(pose_ids, return_inverse=True)[1]) > 1)[0])
        raise DataFormatError(f"the odometry chain visits pose {int(np.unique(pose_ids)[dup])} twice", path=path)
    known = set(chain)
    for p, line in zip(ob_pose, ob_lines, strict=True):
        if p not in known:
            _fail(f"observation from pose {p}, which is not on the odometry chain", path, line)
    return VictoriaFile(
        path=path, pose_ids=pose_ids, odometry=np.asarray(odo, float).reshape(-1, 3),
        odometry_cov=np.asarray(odo_cov, float).reshape(-1, 3, 3), odometry_lines=np.asarray(odo_lines, np.int64),
        obs_pose=np.asarray(ob_pose, np.int64), obs_landmark=np.asarray(ob_lm, np.int64),
        obs_xy=np.asarray(ob_xy, float).reshape(-1, 2), obs_cov=np.asarray(ob_cov, float).reshape(-1, 2, 2),
        obs_lines=np.asarray(ob_lines, np.int64))


def dead_reckoning(vf: VictoriaFile) -> np.ndarray:
    """The poses (T+1, 3) composed along the chain from pose 0 at the origin."""
    poses = np.zeros((vf.odometry.shape[0] + 1, 3))
    for k, u in enumerate(vf.odometry):
        poses[k + 1] = compose(poses[k], u)
    return poses


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _window(start, duration, T):
    for name, v in (("start", start), ("duration", duration)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer)):
            raise ConfigError(f"must be an integer number of steps, got {v!r}", field=name)
    start = 0 if start is None else int(start)
    if not 0 <= start < T:
        raise ConfigError(f"must be in 0..{T - 1} (the file has {T} odometry steps), got {start}", field="start")
    end = T if duration is None else start + int(duration)
    if duration is not None and int(duration) < 1:
        raise ConfigError(f"must be at least 1 step, got {duration}", field="duration")
    if end > T:
        raise ConfigError(f"start + duration = {end} is beyond the file's {T} odometry steps", field="duration")
    return start, end


def _sigmas(v, n, name):
    if v is None:
        return None
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(f"must be {n} positive numbers, got {v!r}", field=name) from None
    if len(t) != n or not all(math.isfinite(x) and x > 0 for x in t):
        raise ConfigError(f"must be {n} positive finite numbers, got {v!r}", field=name)
    return t


def _turn_sigma(v, noise, odo_s) -> float:
    if v is None:
        return ODOMETRY_TURN_SIGMA if noise in ("turn", "conditional") and odo_s is None else 0.0
    if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and 0 <= v <= MAX_SIGMA):
        raise ConfigError(f"must be a finite number in [0, {MAX_SIGMA:g}], got {v!r}", field="odometry_turn_sigma")
    return float(v)


#: the noise kinds that read ``observation_noise`` (the others set their own observation sigmas)
OBSERVATION_NOISE_KINDS = ("file", "floor", "turn")


def check_noise(noise: str, observation_noise: str | None) -> str:
    """Validate the loader's ``noise`` and ``observation_noise`` together and return the observation
    noise to use ("gtsam" when not given). ``observation_noise`` takes effect only with ``noise`` "file",
    "floor" or "turn" ("conditional" and "calibrated" set their own observation sigmas): given with either
    of those it is refused (:class:`ConfigError`, field ``observation_noise``) rather than ignored."""
    if noise not in NOISE_SOURCES:
        raise ConfigError(f"must be one of {', '.join(NOISE_SOURCES)}, got {noise!r}", field="noise")
    if observation_noise is None:
        return "gtsam"
    if observation_noise not in OBSERVATION_NOISE:
        raise ConfigError(f"must be one of {', '.join(OBSERVATION_NOISE)}, got {observation_noise!r}",
                          field="observation_noise")
    if noise not in OBSERVATION_NOISE_KINDS:
        raise ConfigError(f"has no effect with noise {noise!r} (it sets its own observation noise); it takes "
                          "effect with noise file, floor or turn", field="observation_noise")
    return observation_noise


def load_victoria(path=None, start: int | None = None, duration: int | None = None,
                  observation_noise: str | None = None, odometry_inflation: float = 1.0, *,
                  noise: str = DEFAULT_NOISE, odometry_sigmas=None, observation_sigmas=None,
                  odometry_turn_sigma: float | None = None) -> Log:
    """Victoria Park as a log: steps ``start .. start + duration`` (default: the whole run).

    ``noise``: "file" (the file's odometry covariances; the observation noise as ``observation_noise``
    says: "gtsam", the default, or "propagated"; given with "conditional" or "calibrated" it is refused,
    :func:`check_noise`), "floor" (the same with the odometry sigmas x :data:`ODOMETRY_FLOOR_FACTOR`), "turn" (the
    floor and every step's heading variance + ``(ODOMETRY_TURN_SIGMA * dtheta)^2``), "conditional"
    (the default: "turn" with the observation sigmas :data:`CONDITIONAL_OBSERVATION_SIGMAS`) or
    "calibrated" (:data:`CALIBRATED_NOISE` for both).
    ``odometry_sigmas`` (x, y, phi) and ``observation_sigmas`` (range, bearing) replace either part
    (every step's odometry covariance is then ``diag(sigmas^2)`` in the tangent space, as the file's).
    ``odometry_inflation`` multiplies the odometry sigmas (the covariances by its square; default 1).
    ``odometry_turn_sigma`` replaces the turn component of the heading noise (rad per rad turned:
    every step's heading variance gains ``(odometry_turn_sigma * dtheta)^2``; 0 = none)."""
    f = odometry_inflation
    if isinstance(f, bool) or not isinstance(f, int | float) or not (math.isfinite(f) and f > 0):
        raise ConfigError(f"must be a positive finite number, got {f!r}", field="odometry_inflation")
    observation_noise = check_noise(noise, observation_noise)
    odo_s = _sigmas(odometry_sigmas, 3, "odometry_sigmas")
    obs_s = _sigmas(observation_sigmas, 2, "observation_sigmas")
    if noise == "conditional":
        obs_s = obs_s or CONDITIONAL_OBSERVATION_SIGMAS
    if noise == "calibrated":
        odo_s = odo_s or tuple(CALIBRATED_NOISE["odometry_sigmas"])
        obs_s = obs_s or tuple(CALIBRATED_NOISE["observation_sigmas"])
    vf = read_victoria(path)
    T_all = vf.odometry.shape[0]
    a, b = _window(start, duration, T_all)
    step_of = {int(p): k for k, p in enumerate(vf.pose_ids)}
    obs_step_all = np.array([step_of[int(p)] for p in vf.obs_pose], dtype=np.int64)
    keep = (obs_step_all >= a) & (obs_step_all <= b)
    order = np.flatnonzero(keep)[np.argsort(obs_step_all[keep], kind="stable")]
    xy = vf.obs_xy[order]
    rng_ = np.hypot(xy[:, 0], xy[:, 1])
    bearing = np.arctan2(xy[:, 1], xy[:, 0])
    u = vf.odometry[a:b]
    file_cov = vf.odometry_cov[a:b]
    if odo_s is not None:
        file_cov = np.broadcast_to(np.diag(np.square(odo_s)), file_cov.shape)
    cov = body_to_world(file_cov, u[:, 2])
    if noise in ("floor", "turn", "conditional") and odo_s is None:
        f = float(f) * ODOMETRY_FLOOR_FACTOR
    cov = 0.5 * (cov + cov.swapaxes(1, 2)) * float(f) ** 2
    turn = _turn_sigma(odometry_turn_sigma, noise, odo_s)
    # J = blockdiag(R, 1) leaves the heading entry as it is; odometry_inflation scales this part too
    cov[:, 2, 2] += (turn * u[:, 2] * float(odometry_inflation)) ** 2
    poses = dead_reckoning(vf)

    if vf.obs_cov.shape[0] == 0:
        raise DataFormatError("no LANDMARK lines", path=vf.path)
    c0 = vf.obs_cov[0]
    distinct = int(np.unique(vf.obs_cov.reshape(-1, 4), axis=0).shape[0])
    if observation_noise == "gtsam":
        sigma_r, sigma_b = math.sqrt(c0[0, 0]), math.sqrt(c0[0, 0] / 10.0)
        how = ("as gtsam.load2D reads this file: a diagonal (bearing, range) noise from the first LANDMARK "
               "line's c11, sigma_range = sqrt(c11), sigma_bearing = sqrt(c11 / 10)")
    else:
        r_med = float(np.median(rng_)) if rng_.size else float(np.median(np.hypot(*vf.obs_xy.T)))
        ang = np.arctan2(vf.obs_xy[:, 1], vf.obs_xy[:, 0])
        cs, sn = np.cos(ang), np.sin(ang)
        radial = cs * cs * vf.obs_cov[:, 0, 0] + 2 * cs * sn * vf.obs_cov[:, 0, 1] + sn * sn * vf.obs_cov[:, 1, 1]
        across = sn * sn * vf.obs_cov[:, 0, 0] - 2 * cs * sn * vf.obs_cov[:, 0, 1] + cs * cs * vf.obs_cov[:, 1, 1]
        sigma_r = math.sqrt(float(np.median(radial)))
        sigma_b = math.sqrt(float(np.median(across))) / r_med
        how = (f"first-order propagation of the LANDMARK lines' (x, y) covariance to (range, bearing): median "
               f"variance along the ray, median variance across it / r^2 at the median range {r_med:.3f} m")
    if obs_s is not None:
        sigma_r, sigma_b = obs_s
        how = f"given sigmas (range {sigma_r:.6g} m, bearing {sigma_b:.6g} rad)"
    max_b = float(np.max(np.abs(bearing))) if bearing.size else math.pi / 2
    ids = np.unique(vf.obs_landmark[order]) if order.size else np.zeros(0, np.int64)
    sensor_noise = {"sigma_r": sigma_r, "sigma_b": sigma_b}
    given = odometry_sigmas is not None or observation_sigmas is not None
    if noise == "conditional" and not given:
        how = ("estimated from the data given the floor and turn odometry (restricted maximum likelihood of the "
               "variance components, baselines.calibration.calibrate)")
    if noise == "calibrated" and not given:
        kind, method = "calibrated", CALIBRATED_NOISE["method"]
    elif noise in ("floor", "turn", "conditional") and odometry_sigmas is None:
        kind, method = noise, (f"the file's covariances, odometry sigmas x {ODOMETRY_FLOOR_FACTOR:g} (the floor a "
                                 "particle filter needs; about the smallest calibrated/file sigma ratio); "
                                 "observations " + how)
    elif given:
        kind, method = "given", "sigmas given to the loader (odometry_sigmas / observation_sigmas)"
    else:
        kind, method = "file", "the file's own covariances (odometry per line; observations " + how + ")"
    odo_axes = (np.sqrt(np.diag(file_cov[0])) * float(f)).tolist() if file_cov.shape[0] else [math.nan] * 3
    calibration = {"kind": kind, "method": method,
                   "sigmas": {"odometry_x": odo_axes[0], "odometry_y": odo_axes[1], "odometry_phi": odo_axes[2],
                              "range": float(sigma_r), "bearing": float(sigma_b)}}
    if turn > 0:
        calibration["sigmas"]["odometry_turn"] = turn
        calibration["method"] += f"; heading variance + ({turn:g} x dtheta)^2 per step (turn component)"
    header = {
        "schema": LOG_SCHEMA,
        "version": LOG_VERSION,
        "course": "victoria_park",
        "vehicle": {"model": "se2_increment", "dt": 1.0},
        "sensor": {"max_range": float(math.ceil(float(rng_.max()) if rng_.size else 1.0)),
                   "fov": min(2 * math.pi, 2 * math.ceil(max_b * 100) / 100), "observe_every": 1},
        "regime": {"name": "victoria_park"},
        "true_noise": dict(sensor_noise),
        "assumed_noise": dict(sensor_noise),
        "seed": None,
        "generator": {"package": "fastslam-bench", "version": package_version(), "victoria_loader": LOADER_VERSION},
        "start_pose": [float(v) for v in poses[a]],
        "noise_calibration": calibration,
        "detection_probability": DETECTION_PROBABILITY,
        "victoria": {
            "source": str(vf.path), "size": vf.path.stat().st_size, "sha256": _sha256(vf.path),
            "start": a, "duration": b - a, "pose_ids": [int(vf.pose_ids[a]), int(vf.pose_ids[b])],
            "file_odometry": int(T_all), "file_observations": int(vf.obs_pose.size),
            "file_landmarks": int(np.unique(vf.obs_landmark).size),
            "observations": int(order.size), "landmarks": int(ids.size),
            "odometry_covariance": ("the file's 3x3 covariance, in gtsam.Pose2's tangent space at the increment "
                                    "(as gtsam.load2D reads it), as additive noise on (dx, dy, dtheta): "
                                    "J(dtheta) C J(dtheta)^T, J = blockdiag(R(dtheta), 1)"),
            "noise": kind,
            "observation_noise": observation_noise if obs_s is None else kind,
            "odometry_inflation": float(f),  # the total factor on the file's sigmas
            "observation_conversion": "range = hypot(dx, dy), bearing = atan2(dy, dx); noise " + how,
            "landmark_covariances_distinct": distinct,
            "time": "no time stamps in the file: one step per pose, dt = 1 nominal",
        },
    }
    if kind == "conditional":  # measured in this set-up
        header["coalescence"] = COALESCENCE
    log = Log(
        header=header,
        controls=u.copy(),
        control_cov=cov,
        obs_step=obs_step_all[order] - a,
        obs_landmark=vf.obs_landmark[order].copy(),
        obs_range=rng_,
        obs_bearing=bearing,
        landmark_ids=ids.astype(np.int64),
    )
    return validate_log(log, vf.path)

