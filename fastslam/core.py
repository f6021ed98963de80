"""Shared machinery of FastSLAM 1.0 and 2.0: particle arrays, the run loop, moments, draws (the
landmark EKF is :mod:`fastslam.landmark`).

Particle state (M particles), all particles at once:

* ``pose`` (M, 3) float: (x, y, phi) of each particle;
* ``maps`` (:class:`fastslam.maps.AdaptiveMaps`): every particle's landmark EKFs, 5 floats each
  (mean x, y and the symmetric 2x2 covariance packed as xx, xy, yy), keyed by the landmark's index
  in the log (known data association);
* ``logw`` (M,) float: log weights, normalised with logsumexp after every scan.

The map representation. Maps of up to ``DENSE_MAX`` (140) landmarks, such as Bailey's 35-landmark
webmap, the default course (35) and Bailey's densemap (135), are dense rows
(:class:`fastslam.maps.DenseMaps`): every particle's EKFs in one (M, C, 5) array with a presence
mask (M, C), written in place, resampled by gathering
rows. On such maps a scan touches one or two landmarks and the per-scan bookkeeping of a tree costs
more than copying the rows at a resampling (measured: docs/measurements.md, "FastSLAM"); for known
association run by the compiled kernels the threshold is ``DENSE_MAX_COMPILED`` (320, docs/speed.md:
their rows are cheaper against their tree). Larger maps use a
radix tree (:class:`fastslam.maps.ParticleMaps`; ``FANOUT`` = 16 children per node,
``ceil(log16 N)`` levels, 4 for 25,000 landmarks) whose leaves point into one pool of landmark
EKFs; the nodes live in a second pool. Particles descending from
one ancestor share every node and EKF neither has written since: resampling copies the M root
references, not maps (O(M), not O(M N)); a write copies only the path from the root to the EKF that
the particle does not own yet (path copying, Montemerlo et al.'s binary tree with wider nodes), so
writing one particle's landmark never changes another's. Ownership is a per-particle stamp on the
nodes and EKFs it created since it was last duplicated by resampling, which lets a particle update
its own EKFs in place. Unreachable nodes and EKFs are reclaimed by mark-and-sweep when a pool
fills, so memory follows the number of distinct EKFs alive (about N plus the recently observed
landmarks' per-lineage copies), not M x N x 5 floats. With "ml" association a particle's keys can
outgrow the log's landmark count: :class:`fastslam.maps.AdaptiveMaps` moves the dense rows into the
tree when the first key at or beyond ``DENSE_MAX`` is written. In both representations a particle
may hold landmarks another does not (``append``, ``delete``), so nothing assumes one "seen" mask;
both give bit-identical estimates. With
known association every particle initialises a landmark at the same scan, and the filters read
whether a landmark is known off particle 0. Per observation the tree's cost is O(M log N) with a small
log (a handful of gathers per tree level); see ``fastslam/maps.py`` and
``benchmarks/bench_map_scaling.py``.

A scan's observations of distinct landmarks are processed at once: one walk of the tree for all of
them, the EKF arithmetic written out on (K, M) arrays (range-bearing prediction and Jacobian,
innovation covariance, gain, Joseph-form covariance update, entry by entry rather than as stacks
of 2x2 matrix products), then the weights and NIS accumulated observation by observation in log order, so the
results are those of updating landmark by landmark. A landmark observed twice in one scan splits
the scan into runs of distinct landmarks, processed in order.

Gross observations (``outliers = "header"``, the default; known association): when the log's header
gives a share eps > 0 of gross observations (``outlier_share``), an observation of a landmark seen
before is either the landmark's, N(v; 0, S), or clutter uniform over the sensor's range x bearing
span (density p_clutter = 1 / (max_range x fov)), prior odds (1 - eps) : eps. The filter decides
once per observation, under its own predictive (the particle mixture's moment-matched N(vbar,
S_mix), as the NIS): clutter when (1 - eps) N(vbar; 0, S_mix) < eps p_clutter. Clutter changes
nothing (no weight, no landmark update, no FastSLAM 2.0 proposal refinement); an accepted
observation is processed as without the model. Clutter is independent from observation to
observation and a wrong predictive is not: after ``run_max`` consecutive clutter decisions (the
shortest run the log's n observations produce by chance at most ``RUN_FALSE_ALARMS`` times, eps^r n
<= 0.05) the predictive is taken to be wrong and every observation accepted until one passes the
test. The NIS is recorded for the accepted observations; the share rejected and its expectation
under the model go to the estimate's info (``nis_rejected_share``, ``nis_rejected_expected``).
Without the share (every simulated log) or with ``outliers = "none"`` nothing changes.

The path lost to coalescence (``coalescence = "header"``, the default; known association): when the
log's header says ``coalescence = "odometry"``, the uncertainty of the path that resampling has made
common to every particle is put back into the landmarks anchored before it. Ancestry is kept as
checkpoints: at each resampling (step k, indices idx) the current particles' ancestors among those alive
at k, mapped through every later resampling's indices; the particle set's most recent common ancestor
is at the latest checkpoint whose entries are all equal (step t_c; older checkpoints are dropped). A
landmark last observed at t_l < t_c sits on the stretch [t_l, t_c] of path that every particle now
shares: its spread is gone from the filter, not from the truth. Before the landmark is used again, the
covariance the told odometry model accumulates over [t_l, t_c] (:func:`datasets.se2.integrate_segments`,
rotated to the world by the mean heading at t_l; P) is taken as a rigid perturbation
(dx, dy, dphi) of the path after t_c, i.e. an inverse rigid motion of the landmark about the mean pose
p_c at t_c: each particle's landmark covariance gains A P A^T, A = -[I, perp(m - p_c)], perp(v) =
(-v_y, v_x). Exact for a stretch along which nothing constrains the relative motion but the odometry
(dead reckoning); where landmarks seen along it constrain it (the common case), an upper bound (the
conditional covariance given them is smaller). Deterministic (no draws), so the streams are unchanged.
The compiled kernels do not implement it: a run with it active runs the numpy loop (``backend``
"numpy" in the estimate's info). Without the header entry (every simulated log) or with
``coalescence = "none"`` nothing changes.

Random streams: ``run(log, rng)`` spawns two child generators, ``motion, resample = rng.spawn(2)``.
``motion`` serves only standard normals, consumed in a fixed order (documented in the filter
modules) and drawn in blocks of many steps; since a Generator's standard-normal stream does not
depend on how the draws are chunked, a per-particle reference implementation drawing one vector at
a time consumes exactly the same numbers. ``resample`` serves the resampling scheme only.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from datasets import Estimate, Log, config_dict, wrap_angle
from datasets.errors import ConfigError
from datasets.logfile import COALESCENCE_METHODS
from datasets.se2 import integrate_segments

from .association import LandmarkIndex, best_hypothesis, log_p0
from .landmark import LOG2PI, ekf_init, ekf_update, outlier_expectation
from .maps import DENSE_MAX, DENSE_MAX_COMPILED, AdaptiveMaps
from .resampling import RESAMPLERS, get_resampler

ASSOCIATION_MODES = ("known", "ml")
BACKENDS = ("numba", "numpy")
OUTLIER_MODES = ("header", "none")
COALESCENCE_MODES = ("header", "none")
# the outlier model: the expected number of runs of consecutive clutter decisions over a log that
# the run-length rule may take for a wrong predictive (ParticleFilterRun.decide_outlier)
RUN_FALSE_ALARMS = 0.05
FANOUT = 16  # children per node of the particle maps' tree (chosen by benchmarks/bench_map_scaling.py)
# DENSE_MAX (from fastslam.maps): maps of up to this many landmarks are dense rows (docs/measurements.md);
# DENSE_MAX_COMPILED the same for known association with the numba backend (docs/speed.md)


def check_common(cfg) -> None:
    """Validate the fields both filters share (ConfigError names the field)."""
    m = cfg.n_particles
    if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
        raise ConfigError(f"n_particles must be a positive integer, got {m!r}", field="n_particles")
    if getattr(cfg, "association", "known") not in ASSOCIATION_MODES:
        raise ConfigError(f"must be one of {', '.join(ASSOCIATION_MODES)} for FastSLAM, got {cfg.association!r}",
                          field="association")
    em = getattr(cfg, "existence_miss", 1.0)
    if em != "detection" and (isinstance(em, bool) or not isinstance(em, int | float) or not (0.0 <= em < math.inf)):
        raise ConfigError(f"must be a finite number >= 0 or \"detection\", got {em!r}", field="existence_miss")
    for name in ("gate_probability", "new_landmark_probability"):
        q = getattr(cfg, name, 0.5)
        if isinstance(q, bool) or not isinstance(q, int | float) or not (0.0 < q < 1.0):
            raise ConfigError(f"must be a probability in (0, 1), got {q!r}", field=name)
    t = cfg.resample_threshold
    if isinstance(t, bool) or not isinstance(t, int | float) or not (0.0 <= float(t) <= 1.0):
        raise ConfigError(f"resample_threshold must be a number in [0, 1], got {t!r}", field="resample_threshold")
    if getattr(cfg, "outliers", "none") not in OUTLIER_MODES:
        raise ConfigError(f"must be one of {', '.join(OUTLIER_MODES)}, got {cfg.outliers!r}", field="outliers")
    if getattr(cfg, "coalescence", "none") not in COALESCENCE_MODES:
        raise ConfigError(f"must be one of {', '.join(COALESCENCE_MODES)}, got {cfg.coalescence!r}",
                          field="coalescence")
    if getattr(cfg, "backend", "numpy") not in BACKENDS:
        raise ConfigError(f"must be one of {', '.join(BACKENDS)}, got {cfg.backend!r}", field="backend")
    if cfg.resampler not in RESAMPLERS:
        raise ConfigError(f"resampler must be one of {', '.join(RESAMPLERS)}, got {cfg.resampler!r}",
                          field="resampler")


def existence_miss(value, detection_probability: float) -> float:
    """The existence penalty of a landmark expected in view and not seen: ``value`` itself, or for
    "detection" half the break-even penalty of the log's detection probability P_D,
    ``min(1, P_D / (2 (1 - P_D)))``: a real landmark then gains P_D / 2 per scan in view on average,
    a landmark that is never seen again loses that penalty per scan in view (at P_D >= 2/3 the default 1)."""
    if value != "detection":
        return float(value)
    pd = float(detection_probability)
    return 1.0 if pd >= 2.0 / 3.0 else pd / (2.0 * (1.0 - pd))


# -------------------------------------------------------------------------------- compiled kernels

_KERNELS: dict = {}  # "module": fastslam.kernels once imported and compiled, or None when unusable


def _drop_stale_kernel_cache() -> None:
    """numba's disk cache is invalidated by edits of the file a kernel is defined in, not of the files
    whose functions it compiles in: the kernels compile :mod:`fastslam.landmark`'s arithmetic, so
    cached kernels older than landmark.py are removed (recompiled at the next call)."""
    from pathlib import Path

    here = Path(__file__).resolve().parent
    dep = (here / "landmark.py").stat().st_mtime
    for index in (here / "__pycache__").glob("kernels.*.nbi"):
        if index.stat().st_mtime < dep:
            for f in index.parent.glob(index.name[:-len(".nbi")] + "*.nbc"):
                f.unlink(missing_ok=True)
            index.unlink(missing_ok=True)


def compiled_kernels():
    """:mod:`fastslam.kernels`, imported and compiled (or loaded from numba's disk cache) once per
    process; None, with one warning line, when numba is missing or fails (the numpy backend runs)."""
    if "module" not in _KERNELS:
        try:
            _drop_stale_kernel_cache()
            from . import kernels

            kernels.warm()
            _KERNELS["module"] = kernels
        except Exception as e:  # noqa: BLE001 (any failure of numba: fall back to numpy)
            _KERNELS["module"] = None
            warnings.warn(f"fastslam: numba backend unavailable ({type(e).__name__}: {e}); using numpy",
                          RuntimeWarning, stacklevel=3)
    return _KERNELS["module"]


# ------------------------------------------------------------------------------------------ draws


class NormalStream:
    """Standard normals of shape (n, *tail) served from blocks pre-drawn from one generator.

    ``take(n)`` returns the next n rows. The numbers equal those of successive
    ``rng.standard_normal((n, *tail))`` calls whatever the block size.
    """

    def __init__(self, rng: np.random.Generator, tail: tuple, block_rows: int):
        self.rng = rng
        self.tail = tuple(tail)
        self.block_rows = max(1, int(block_rows))
        self.buf = np.empty((0, *self.tail))
        self.pos = 0

    def take(self, n: int) -> np.ndarray:
        if self.pos + n > self.buf.shape[0]:
            rest = self.buf[self.pos:]
            fresh = self.rng.standard_normal((max(self.block_rows, n - rest.shape[0]), *self.tail))
            self.buf = np.concatenate([rest, fresh]) if rest.shape[0] else fresh
            self.pos = 0
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out


def noise_factors(Q) -> np.ndarray:
    """Lower square-root factors L (L L^T = Q) of a stack of control covariances (..., c, c): Cholesky,
    or for a singular one the symmetric square root from its eigen-decomposition."""
    Q = np.asarray(Q, dtype=float)
    try:
        return np.linalg.cholesky(Q)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (Q + np.swapaxes(Q, -1, -2)))
        return (V * np.sqrt(np.maximum(w, 0.0))[..., None, :]) @ np.swapaxes(V, -1, -2)


def block_rows(m: int, per_row: int, budget: int = 1 << 18) -> int:
    """Rows per pre-drawn block: about ``budget`` numbers, at least one row."""
    return max(1, budget // max(1, m * per_row))


# ------------------------------------------------------------------ motion in the body frame (SE(2))


def relative_segments(model, controls, starts, n, Q):
    """Motion over n control steps from each start step, relative to the identity pose.

    For start steps ``starts`` (S,) returns (delta (S, 3), Phi (S, 3, 3), Sigma (S, 3, 3)): the
    relative pose after the n logged controls, the product of the state Jacobians, and the
    propagated control noise (body frame, symmetrised); see :func:`datasets.se2.integrate_segments`.
    With an equivariant model the world-frame result for a pose p with covariance P0 is
    pose = p (+) delta, P = J (Phi J^-1 P0 J^-T Phi^T + Sigma) J^T."""
    starts = np.asarray(starts, dtype=np.int64)
    q, Phi, Sig = integrate_segments(model, controls, np.stack([starts, starts + int(n)], axis=1), Q, with_phi=True)
    return q, Phi, 0.5 * (Sig + Sig.swapaxes(1, 2))


# ------------------------------------------------------------------------------ landmark filters


def distinct_runs(keys) -> list[tuple[int, int]]:
    """Split a scan's landmark keys into consecutive runs without repeats: [(start, stop), ...].

    Observations within a run touch distinct landmarks, so they can be processed at once; a repeat
    starts a new run (it must see the earlier observation's update)."""
    keys = np.asarray(keys)
    n = keys.size
    if n <= 1:
        return [(0, n)]
    ks = keys.tolist()
    if len(set(ks)) == n:
        return [(0, n)]
    runs, start, held = [], 0, set()
    for i, k in enumerate(ks):
        if k in held:
            runs.append((start, i))
            start, held = i, set()
        held.add(k)
    runs.append((start, n))
    return runs


def mixture_nis(w, vr, vb, s00, s01, s11) -> float:
    """NIS of one measurement under the particle mixture's moment-matched predictive.

    Each particle i predicts the measurement with innovation v_i and covariance S_i; the mixture's
    innovation is vbar = sum w_i v_i and its covariance sum w_i (S_i + (v_i - vbar)(v_i - vbar)^T).
    Returns vbar^T S_mix^-1 vbar (chi-square with 2 dof for a consistent filter).
    """
    return mixture_predictive(w, vr, vb, s00, s01, s11)[0]


def mixture_predictive(w, vr, vb, s00, s01, s11) -> tuple[float, float]:
    """(NIS, det S_mix) of one measurement under the particle mixture's moment-matched predictive
    (:func:`mixture_nis`)."""
    mr = w @ vr
    mb = w @ vb
    dr = vr - mr
    db = vb - mb
    wdr = w * dr
    c00 = w @ s00 + wdr @ dr
    c01 = w @ s01 + wdr @ db
    c11 = w @ s11 + (w * db) @ db
    det = c00 * c11 - c01 * c01
    return float((mr * mr * c11 - 2.0 * mr * mb * c01 + mb * mb * c00) / det), float(det)


# ---------------------------------------------------------------------------------------- moments


def normalise_log_weights(logw: np.ndarray) -> np.ndarray:
    """Subtract logsumexp in place; return the normalised weights."""
    mx = logw.max()
    if not np.isfinite(mx):
        # every weight underflowed to zero (or a NaN crept in): reset to uniform, keep running
        logw.fill(-math.log(logw.size))
        return np.full(logw.size, 1.0 / logw.size)
    w = np.exp(logw - mx)
    s = w.sum()
    logw -= mx + math.log(s)
    w /= s
    return w


def pose_moments(w, pose, pose_cov=None):
    """Weighted mixture moments of particle poses: mean (3,) with the heading averaged on the
    circle, covariance (3, 3) = spread (heading deviations wrapped about the circular mean) plus
    sum w_i P_i when per-particle covariances ``pose_cov`` (M, 3, 3) are given."""
    mean = np.empty(3)
    mean[0] = w @ pose[:, 0]
    mean[1] = w @ pose[:, 1]
    mean[2] = math.atan2(w @ np.sin(pose[:, 2]), w @ np.cos(pose[:, 2]))
    dev = pose - mean
    dev[:, 2] = wrap_angle(dev[:, 2])
    cov = (dev * w[:, None]).T @ dev
    if pose_cov is not None:
        cov += np.tensordot(w, pose_cov, axes=1)
    cov = 0.5 * (cov + cov.T)
    mean[2] = wrap_angle(mean[2])
    return mean, cov


def map_moments(w, maps, budget: int = 1 << 18):
    """Weighted mixture moments of each landmark the particles hold: (keys (L,), mean (L, 2),
    cov (L, 2, 2)). Landmarks are gathered from the maps in blocks of about ``budget`` floats
    (all at once for small maps)."""
    keys = maps.keys_held()
    M = w.size
    step = max(1, budget // (M * 5))
    mean = np.empty((keys.size, 2))
    cov = np.empty((keys.size, 2, 2))
    for a in range(0, keys.size, step):
        kb = keys[a:a + step]
        vals = maps.ekf[maps.lookup(kb).T]  # (M, L, 5)
        mu = vals[..., :2]
        pc = vals[..., 2:]
        m = np.tensordot(w, mu, axes=1)  # (L, 2)
        dev = mu - m
        packed = np.tensordot(w, pc, axes=1)  # (L, 3)
        c = cov[a:a + step]
        c[:, 0, 0] = packed[:, 0] + np.tensordot(w, dev[..., 0] ** 2, axes=1)
        c[:, 0, 1] = packed[:, 1] + np.tensordot(w, dev[..., 0] * dev[..., 1], axes=1)
        c[:, 1, 0] = c[:, 0, 1]
        c[:, 1, 1] = packed[:, 2] + np.tensordot(w, dev[..., 1] ** 2, axes=1)
        mean[a:a + step] = m
    return keys, mean, cov


# -------------------------------------------------------------------------------- the run harness


class ParticleFilterRun:
    """One run of a FastSLAM filter over a log; subclasses supply ``scan`` and ``propagate``.

    Per step k (the suite's time convention): (1) if k is a scan step, ``scan(k, lm_idx, z)`` uses
    its observations with pose k and the log weights are normalised; (2) if k is an epoch, the
    mixture moments and Neff are reported; then, at a scan, the particles are resampled if
    Neff < threshold x M (after the report, so the reported moments use the pre-resampling weights);
    (3) the controls up to the next epoch are applied by ``propagate(k0, k1)``.
    """

    name = "fastslam"
    motion_path = "per-step"  # or "se2-segments" when the model is SE(2)-equivariant

    def __init__(self, cfg, log: Log, rng: np.random.Generator):
        self.cfg = cfg
        self.log = log
        self.M = M = int(cfg.n_particles)
        self.N = N = int(log.landmark_ids.shape[0])
        self.model = log.motion_model
        noise = log.assumed_noise
        self.Q = np.asarray(log.control_covariance, dtype=float)  # (2, 2), or per step (T, 3, 3) for se2_increment
        self.R = np.asarray(noise.R, dtype=float)
        self.motion_rng, self.resample_rng = rng.spawn(2)
        self.resampler = get_resampler(cfg.resampler)
        self.pose = np.tile(np.asarray(log.start_pose, dtype=float), (M, 1))
        self.ml = getattr(cfg, "association", "known") == "ml"
        # dense rows for maps of up to DENSE_MAX landmarks (DENSE_MAX_COMPILED for known association run
        # by the kernels), the tree beyond (with "ml" a particle's map can outgrow the log's landmark
        # count: AdaptiveMaps moves to the tree when it does)
        compiled = not self.ml and getattr(cfg, "backend", "numpy") == "numba"
        self.maps = AdaptiveMaps(M, capacity=N, width=6 if self.ml else 5, fanout=FANOUT,
                                 dense_max=DENSE_MAX_COMPILED if compiled else DENSE_MAX)
        self.history: list = []  # "ml": ("scan", slice, record) and ("resample", idx) events
        if self.ml:
            from scipy.stats import chi2  # here: importing fastslam (e.g. for `run --help`'s defaults) stays light

            self.lm_index = LandmarkIndex()  # the association's candidate pre-filter
            self.gate_d2 = float(chi2.ppf(cfg.gate_probability, 2))
            self.existence_miss = existence_miss(cfg.existence_miss, log.detection_probability)
            self.lp0 = log_p0(self.R, cfg.new_landmark_probability)
            sensor = log.header["sensor"]
            self.max_range, self.fov = float(sensor["max_range"]), float(sensor["fov"])
        self.n_removed = 0
        # gross observations as clutter (known association): the log's outlier share eps, the clutter
        # density uniform over the sensor's range x bearing span; an observation is clutter when
        # (1 - eps) N(vbar; 0, S_mix) < eps p_clutter under the filter's predictive (the particle
        # mixture's, moment-matched: record_nis), i.e. when that Gaussian log likelihood is below ll_min
        self.eps = 0.0 if self.ml or getattr(cfg, "outliers", "none") != "header" else float(log.outlier_share)
        self.robust = self.eps > 0.0
        if self.robust:
            sensor = log.header["sensor"]
            self.clutter_density = 1.0 / (float(sensor["max_range"]) * float(sensor["fov"]))
            self.log_inlier = math.log1p(-self.eps)
            self.log_clutter = math.log(self.eps * self.clutter_density)
            self.ll_min = self.log_clutter - self.log_inlier
            self.run_rejected, self.suspect = 0, False
            # r consecutive clutter events have probability eps^r under the model: the shortest run that
            # the log's n observations produce by chance RUN_FALSE_ALARMS times or less (at least 2)
            n = max(int(np.count_nonzero(np.asarray(log.obs_landmark) >= 0)), 1)
            self.run_max = max(2, math.ceil(math.log(RUN_FALSE_ALARMS / n) / math.log(self.eps)))
        # the path lost to coalescence (known association, the header's "coalescence"): ancestry checkpoints
        # (steps, and each current particle's ancestor at each), each landmark's last observation step,
        # the mean pose per epoch (execute)
        self.coalescence = (not self.ml and getattr(cfg, "coalescence", "none") == "header"
                            and log.header.get("coalescence") in COALESCENCE_METHODS)
        if self.coalescence:
            self.ck_t = [0]
            self.ck_a = np.zeros((1, M), dtype=np.int64)
            self.t_common = 0
            self.last_seen = np.full(N, -1, dtype=np.int64)
            self.epoch_steps = np.asarray(log.epochs, dtype=np.int64)
            self.mean_pose = np.empty((0, 3))  # execute's pose_mean (K, 3): the mean pose at past epochs
            self.n_restored = 0
            self.Q_lost = self.Q  # the odometry covariance per step counted as lost
        self.nis_rejected: list[float] = []  # per scored observation: 1.0 if called clutter, else 0.0
        self.nis_expected: list[float] = []  # its probability under the model (outlier_expectation)
        self.logw = np.full(M, -math.log(M))
        self.w = np.full(M, 1.0 / M)
        self.nis_step: list[int] = []
        self.nis_value: list[float] = []
        self.n_resamples = 0
        self.n_updates = 0
        self.n_inits = 0
        self.n_weight_resets = 0  # scans at which every weight underflowed (or went NaN)

    # hooks -------------------------------------------------------------------------------------
    def scan(self, k: int, lm_idx: np.ndarray, z: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError

    def propagate(self, k0: int, k1: int) -> None:  # pragma: no cover
        raise NotImplementedError

    def report_cov(self, k: int, is_scan: bool):
        """Per-particle pose covariances to add to the mixture at epoch k (None: point particles)."""
        return None

    def resample_extra(self, idx: np.ndarray) -> None:
        """Copy any filter-specific per-particle state by ``idx``."""

    # compiled runs (fastslam.kernels) ------------------------------------------------------------
    def compiled_supported(self) -> bool:
        """Whether this run's case is compiled (subclasses add theirs): known association on dense rows
        (maps of up to DENSE_MAX_COMPILED landmarks) and on the tree (the kernels work on the tree itself);
        "ml" association whatever the log's landmark count (the kernels keep each particle's live
        landmarks in rows of their own, ML_ROWS doubled as needed up to ML_ROWS_MAX, and write them
        into the maps, dense or tree, at the end). Not with the path lost to coalescence restored
        (the numpy loop runs)."""
        return not self.coalescence

    def compiled_grow(self, kern, st) -> bool:
        """After the kernel stopped at a scan: known association on the tree, the pools collected (and
        grown) by the tree's own mark and sweep for what the scan may need; "ml", every particle's rows
        doubled (up to ML_ROWS_MAX); False (nothing changed) when they are at the limit."""
        if st["on_tree"]:
            t, tree = self.maps.backend, st["tree"]
            kern.tree_sync(t, tree)
            t._collect(need_nodes=int(tree[8][kern.T_NEED_NODES]), need_ekf=int(tree[8][kern.T_NEED_EKF]))
            st["tree"] = kern.tree_state(t)
            return True
        L2, keys = st["L2"], st["ml"][0]
        C = L2.shape[2]
        if not self.ml or C >= kern.ML_ROWS_MAX:
            return False
        C2 = min(2 * C, kern.ML_ROWS_MAX)
        st["L2"] = np.zeros((2, self.M, C2, L2.shape[3]))
        st["L2"][:, :, :C] = L2
        grown = np.zeros((2, self.M, C2), dtype=np.int64)
        grown[:, :, :C] = keys
        st["ml"] = (grown, *st["ml"][1:])
        return True

    def kernels(self):
        """fastslam.kernels when this run uses them (``backend = "numba"``, a compiled case), else None."""
        if getattr(self.cfg, "backend", "numpy") != "numba" or not self.compiled_supported():
            return None
        return compiled_kernels()

    def run_compiled(self, kern, epochs, threshold, pose_mean, pose_cov, ess) -> int:  # pragma: no cover
        """Run the epochs in the kernels; returns the first epoch left to the numpy loop (K when none)."""
        raise NotImplementedError

    def compiled_state(self, kern, epochs):
        """The arrays the kernels work on (a dict), from the run's current state: per-epoch observation
        ranges, every particle's EKFs in two buffers (resampling gathers from one into the other),
        the shared ``seen`` mask (known association: every particle holds the same landmarks), the
        counters and NIS buffers. The kernels draw from the run's own Generators (numba's Generator
        gives numpy's numbers, bit for bit), the ``resample`` stream's uniforms as
        :mod:`fastslam.resampling` draws them. Known association on the tree: the tree's own arrays
        (``tree``, :func:`fastslam.kernels.tree_state`), no rows."""
        log, M, N = self.log, self.M, self.N
        oe = int(log.observe_every)
        slices = log.obs_slices()
        lo = np.zeros(epochs.size, dtype=np.int64)
        hi = np.zeros(epochs.size, dtype=np.int64)
        for i, k in enumerate(epochs.tolist()):
            sl = slices.get(k) if k % oe == 0 else None
            if sl is not None:
                lo[i], hi[i] = sl.start, sl.stop
        n_obs = int(log.obs_step.size)
        tree = None
        if self.ml:  # every particle's own live landmarks and their keys, from empty maps (the run's start)
            L2 = np.zeros((2, M, kern.ML_ROWS, 6))
            held = np.zeros((N, 1), dtype=bool)
            det = float(self.R[0, 0] * self.R[1, 1] - self.R[0, 1] ** 2)
            t_new = -2.0 * (self.lp0 + math.log(2.0 * math.pi)) - math.log(det)  # as LandmarkIndex.candidates
            par = [self.gate_d2, self.lp0, 1.01 * max(self.gate_d2, t_new), self.max_range, self.fov,
                   self.existence_miss]
            ml = kern.ml_state(M, kern.ML_ROWS, int(np.count_nonzero(epochs % oe == 0)), n_obs, par)
        elif not self.maps.dense:  # the tree, worked on in place; particle 0's keys held by all (known association)
            held = (self.maps.lookup(np.arange(N), rows=np.zeros(N, dtype=np.int64)) != 0)[:, None]
            L2 = np.zeros((2, M, 0, 5))
            ml = kern.no_ml()
            tree = kern.tree_state(self.maps.backend)
        else:
            vals, held = self.maps.get(np.arange(N))  # (N, M, 5), (N, M)
            L2 = np.empty((2, M, N, 5))
            L2[0] = vals[..., :5].swapaxes(0, 1)
            ml = kern.no_ml()
        counters = np.zeros(kern.N_COUNTERS, dtype=np.int64)
        if self.robust:
            counters[kern.RUN_REJ], counters[kern.SUSPECT] = self.run_rejected, int(self.suspect)
        return {
            "oe": oe, "lo": lo, "hi": hi, "lm": np.ascontiguousarray(log.obs_landmark_index, dtype=np.int64),
            "z": np.ascontiguousarray(log.obs_z, dtype=float), "R": np.ascontiguousarray(self.R, dtype=float),
            "L2": L2, "seen": np.ascontiguousarray(held[:, 0] if N else np.zeros(0, dtype=bool)),
            "counters": counters, "nis_step": np.empty(n_obs, dtype=np.int64), "nis_value": np.empty(n_obs),
            "scheme": kern.SCHEMES[self.cfg.resampler], "pose": np.ascontiguousarray(self.pose, dtype=float),
            "logw": self.logw, "w": self.w, "kern": kern, "ml": ml, "on_tree": tree is not None,
            "tree": kern.no_tree() if tree is None else tree, "seen0": held[:, 0].copy() if N else None,
            "outl": (np.array([self.eps, self.ll_min, self.log_inlier, self.log_clutter, self.clutter_density,
                               self.run_max]) if self.robust else np.zeros(6)), "rej": np.empty((n_obs, 2)),
        }

    def compiled_finish(self, kern, st) -> None:
        """Write the kernels' final state back into the run (poses, weights, maps, counters, NIS)."""
        c = st["counters"]
        self.pose = st["pose"]
        self.logw, self.w = st["logw"], st["w"]
        self.n_resamples = int(c[kern.N_RESAMPLES])
        self.n_updates = int(c[kern.N_UPDATES])
        self.n_inits = int(c[kern.N_INITS])
        self.n_weight_resets = int(c[kern.N_RESETS])
        n = int(c[kern.N_NIS])
        self.nis_step = st["nis_step"][:n].tolist()
        self.nis_value = st["nis_value"][:n].tolist()
        n = int(c[kern.N_SCORED])
        self.nis_rejected = st["rej"][:n, 0].tolist()
        self.nis_expected = st["rej"][:n, 1].tolist()
        if self.robust:
            self.run_rejected, self.suspect = int(c[kern.RUN_REJ]), bool(c[kern.SUSPECT])
        if self.ml:
            self._compiled_finish_ml(kern, st, int(c[kern.STOP]))
            return
        keys = np.flatnonzero(st["seen"])
        if st["on_tree"]:  # the tree was written in place; its counts and next keys as the numpy path's
            t = self.maps.backend
            kern.tree_sync(t, st["tree"])
            t.count += int(np.count_nonzero(st["seen"] & ~st["seen0"]))
            top = int(keys[-1]) + 1 if keys.size else 0
            if top > t._shared_next:
                np.maximum(t.next_key, top, out=t.next_key)
                t._shared_next = top
            return
        if keys.size:
            slot, ent = self.maps.prepare(keys)
            self.maps.store(slot, ent, st["L2"][c[kern.CUR]][:, keys].swapaxes(0, 1))

    def _compiled_finish_ml(self, kern, st, stop: int) -> None:
        """"ml": the maps (dense rows, or the tree when a key is beyond them), the run's history (scans
        and resamplings up to epoch ``stop``, in time order) and the association's candidate index,
        as the numpy path leaves them."""
        c = st["counters"]
        keys2, cnt, nk, ridx, repoch, rec = st["ml"][:6]
        cur = int(c[kern.CUR])
        self.n_removed = int(c[kern.N_REMOVED])
        rows = np.repeat(np.arange(self.M), cnt)
        live = np.arange(keys2.shape[2])[None, :] < cnt[:, None]  # (M, rows)
        keys = keys2[cur][live]
        if rows.size:
            vals = st["L2"][cur][live]
            self.maps.set(rows, keys, vals)
            self.lm_index.include(keys, vals)
        self.maps.backend.next_key[:] = nk
        epochs = np.asarray(self.log.epochs, dtype=np.int64)[:stop]
        lo, hi = st["lo"], st["hi"]
        events = []
        for i in np.flatnonzero(epochs % st["oe"] == 0).tolist():
            if hi[i] > lo[i]:
                events.append((i, 0, ("scan", slice(int(lo[i]), int(hi[i])), rec[lo[i]:hi[i]].copy())))
        for r in range(int(c[kern.N_RESAMPLES])):
            events.append((int(repoch[r]), 1, ("resample", ridx[r].copy())))
        events.sort(key=lambda e: (e[0], e[1]))
        self.history = [e[2] for e in events]

    # -------------------------------------------------------------------------------------------
    def update_landmarks(self, pose, keys, z, prepared=None, accept=None, decide=None):
        """EKF-update (or initialise, where not held) the distinct landmarks ``keys`` (K,) in every
        particle from ``pose`` (M, 3) with measurements ``z`` (K, 2), all at once.

        ``prepared``: the result of ``self.maps.prepare(keys)`` if already taken (nothing written
        since). Returns (known (K,) bool, (ll, vr, vb, s00, s01, s11)), the arrays (Ku, M) for the
        Ku known landmarks in order (see :func:`ekf_update`). With known data association every
        particle holds the same landmarks, so ``known`` is read off particle 0.

        The outlier model: ``accept`` (K,) bool, a known landmark is updated only where True (else
        every particle keeps its EKF: the observation is clutter); or ``decide``, a function of the
        known landmarks' (ll, vr, vb, s00, s01, s11) (the innovations before the update) returning their
        (Ku,) decisions. New landmarks are initialised in every particle."""
        if accept is None and decide is None:
            return self._update_landmarks(pose, keys, z, prepared)
        R, maps = self.R, self.maps
        x, y, phi = pose[:, 0], pose[:, 1], pose[:, 2]
        slot, ent = maps.prepare(keys) if prepared is None else prepared  # (K, M)
        known = ent[:, 0] != 0
        new = np.empty(ent.shape + (5,))
        res = (None,) * 6
        cu, ci = np.flatnonzero(known), np.flatnonzero(~known)
        if cu.size:
            old = maps.ekf[ent[cu]]  # (Ku, M, 5)
            upd = np.empty_like(old)
            res = ekf_update(x, y, phi, old, z[cu, 0:1], z[cu, 1:2], R, upd)
            acc = decide(res) if decide is not None else np.asarray(accept)[cu]
            new[cu] = np.where(acc[:, None, None], upd, old)
        if ci.size:
            ini = np.empty((ci.size,) + new.shape[1:])
            ekf_init(x, y, phi, z[ci, 0:1], z[ci, 1:2], R, ini)
            new[ci] = ini
        maps.store(slot, ent, new)
        return known, res

    def _update_landmarks(self, pose, keys, z, prepared=None):
        """:meth:`update_landmarks` without the outlier model (every particle updates)."""
        R, maps = self.R, self.maps
        x, y, phi = pose[:, 0], pose[:, 1], pose[:, 2]
        if keys.size == 1 and prepared is None and maps.dense:
            col = maps.column(int(keys[0]))
            if col is not None:  # dense rows, one landmark: its column of every particle, in place
                L, held = col
                known = held[:1].copy()
                res = (None,) * 6
                if known[0]:
                    res = tuple([r[None] for r in ekf_update(x, y, phi, L, z[0, 0], z[0, 1], R, L)])
                else:
                    ekf_init(x, y, phi, z[0, 0], z[0, 1], R, L)
                    maps.hold(int(keys[0]))
                return known, res
        slot, ent = maps.prepare(keys) if prepared is None else prepared  # (K, M)
        known = ent[:, 0] != 0
        new = np.empty(ent.shape + (5,))
        res = (None,) * 6
        if known.size == 1:  # one observation (most scans of small maps): (M,) arrays, scalar z
            zr, zb = z[0, 0], z[0, 1]
            if known[0]:
                res = tuple([r[None] for r in ekf_update(x, y, phi, maps.ekf[ent[0]], zr, zb, R, new[0])])
            else:
                ekf_init(x, y, phi, zr, zb, R, new[0])
            maps.store(slot, ent, new)
            return known, res
        zr, zb = z[:, 0:1], z[:, 1:2]
        if known.all():
            res = ekf_update(x, y, phi, maps.ekf[ent], zr, zb, R, new)
        elif not known.any():
            ekf_init(x, y, phi, zr, zb, R, new)
        else:
            cu, ci = np.flatnonzero(known), np.flatnonzero(~known)
            upd = np.empty((cu.size,) + new.shape[1:])
            ini = np.empty((ci.size,) + new.shape[1:])
            res = ekf_update(x, y, phi, maps.ekf[ent[cu]], zr[cu], zb[cu], R, upd)
            ekf_init(x, y, phi, zr[ci], zb[ci], R, ini)
            new[cu] = upd
            new[ci] = ini
        maps.store(slot, ent, new)
        return known, res


    def current_weights(self) -> np.ndarray:
        lw = self.logw
        w = np.exp(lw - lw.max())
        w /= w.sum()
        return w

    def record_nis(self, k, vr, vb, s00, s01, s11) -> None:
        self.nis_step.append(k)
        self.nis_value.append(mixture_nis(self.current_weights(), vr, vb, s00, s01, s11))

    def decide_outlier(self, k, vr, vb, s00, s01, s11) -> bool:
        """The outlier model's decision on one observation of a known landmark (True: the landmark's):
        under the filter's predictive N(vbar, S_mix) (the particle mixture's, moment-matched, as the
        NIS), it is clutter when (1 - eps) N(vbar; 0, S_mix) < eps p_clutter, i.e. when the NIS exceeds
        -2 log t (:func:`outlier_expectation`). Clutter is independent from observation to
        observation, a wrong predictive is not: after ``run_max`` consecutive rejections the
        predictive is taken to be wrong, and every observation is the landmark's (the Gaussian model)
        until one passes the test again. An accepted observation's NIS is recorded; the decision and
        its probability under the model are kept beside (``nis_rejected``, ``nis_expected``)."""
        nis, det = mixture_predictive(self.current_weights(), vr, vb, s00, s01, s11)
        ok = -0.5 * (nis + math.log(det)) - LOG2PI >= self.ll_min
        if self.suspect:  # the filter's predictive is wrong: the Gaussian model until an observation fits
            self.suspect = not ok
            ok = True
        elif ok:
            self.run_rejected = 0
        else:
            self.run_rejected += 1
            if self.run_rejected >= self.run_max:
                self.suspect, self.run_rejected, ok = True, 0, True
        self.nis_rejected.append(0.0 if ok else 1.0)
        self.nis_expected.append(outlier_expectation(self.eps, self.clutter_density, det))
        if ok:
            self.nis_step.append(k)
            self.nis_value.append(nis)
        return ok

    def track_ancestry(self, idx: np.ndarray) -> None:
        """The ancestry checkpoints after a resampling at the current step with indices ``idx``: every
        checkpoint's ancestors mapped through ``idx``, a new checkpoint (this step, ``idx``), and the
        most recent common ancestor's step ``t_common`` (the latest checkpoint with one ancestor)."""
        self.ck_a = np.vstack([self.ck_a[:, idx], idx[None]])
        self.ck_t.append(self.k_now)
        one = np.flatnonzero(np.all(self.ck_a == self.ck_a[:, :1], axis=1))
        j = int(one[-1]) if one.size else 0
        self.t_common = self.ck_t[j]
        self.ck_t, self.ck_a = self.ck_t[j:], self.ck_a[j:]

    def restore_lost_path(self, k: int, keys: np.ndarray) -> None:
        """Before a scan at step k observes ``keys`` (known association): every landmark last observed
        before the particles' most recent common ancestor (step t_c) gains, in every particle, the
        covariance of the path [t_l, t_c] the odometry model accumulates, as an inverse rigid motion
        of the landmark about the mean pose at t_c (the module docstring); every observed landmark's
        last step becomes k."""
        self.k_now = k
        if keys.size == 0:
            return
        keys = np.unique(keys)
        tl = self.last_seen[keys]
        tc = self.t_common
        lost = (tl >= 0) & (tl < tc)
        old = keys[lost]
        self.last_seen[keys] = k
        if old.size == 0:
            return
        at = np.searchsorted(self.epoch_steps, np.append(tl[lost], tc))  # t_l and t_c are scans, so epochs
        heading, pc = self.mean_pose[at[:-1], 2], self.mean_pose[at[-1]]
        bounds = np.stack([tl[lost], np.full(old.size, tc)], axis=1)
        _, sig = integrate_segments(self.model, self.log.controls, bounds, self.Q_lost)  # (K, 3, 3), frame of t_l
        slot, ent = self.maps.prepare(old)
        vals = self.maps.ekf[ent]  # (K, M, 5)
        for i in range(old.size):
            c, s = math.cos(heading[i]), math.sin(heading[i])
            J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            P = J @ sig[i] @ J.T
            rx, ry = vals[i, :, 0] - pc[0], vals[i, :, 1] - pc[1]  # (M,)
            # A = -[[1, 0, -ry], [0, 1, rx]]: A P A^T written out
            a0 = P[0, 0] - 2.0 * ry * P[0, 2] + ry * ry * P[2, 2]
            a1 = P[0, 1] + rx * P[0, 2] - ry * P[1, 2] - rx * ry * P[2, 2]
            a2 = P[1, 1] + 2.0 * rx * P[1, 2] + rx * rx * P[2, 2]
            vals[i, :, 2] += a0
            vals[i, :, 3] += a1
            vals[i, :, 4] += a2
        self.maps.store(slot, ent, vals)
        self.n_restored += int(old.size)

    def scan_ml(self, k: int, sl: slice, z: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError

    def resample(self) -> None:
        idx = self.resampler(self.w, self.resample_rng)
        if self.ml:
            self.history.append(("resample", idx))
        if self.coalescence:
            self.track_ancestry(idx)
        self.pose = self.pose[idx]
        self.maps.resample(idx)
        self.resample_extra(idx)
        self.logw.fill(-math.log(self.M))
        self.w = np.full(self.M, 1.0 / self.M)
        self.n_resamples += 1

    def map_estimate(self):
        """(keys (L,), mean (L, 2), cov (L, 2, 2)) of the landmarks held, weighted mixture moments."""
        return map_moments(self.w, self.maps)

    def execute(self) -> Estimate:
        t0 = time.perf_counter()
        c0 = time.process_time()
        log, cfg, M = self.log, self.cfg, self.M
        epochs = np.asarray(log.epochs, dtype=np.int64)
        oe = log.observe_every
        slices = log.obs_slices()
        lm_index = np.asarray(log.obs_landmark_index, dtype=np.int64)
        has_clutter = bool(np.any(lm_index < 0))
        z_all = log.obs_z
        empty_idx = np.empty(0, dtype=np.int64)
        empty_z = np.empty((0, 2))
        K = epochs.size
        pose_mean = np.empty((K, 3))
        if self.coalescence:
            self.mean_pose = pose_mean
        pose_cov = np.empty((K, 3, 3))
        ess = np.empty(K)
        threshold = float(cfg.resample_threshold) * M
        kern = self.kernels()
        self.backend = "numpy" if kern is None else "numba"
        start = 0  # the numpy loop's first epoch (a compiled run may hand the rest over)
        if kern is not None:
            start = self.run_compiled(kern, epochs, threshold, pose_mean, pose_cov, ess)
            if start < K:
                self.backend = f"numba to epoch {start}, then numpy"
        for i in range(start, K):
            k = int(epochs[i])
            is_scan = k % oe == 0
            if is_scan:
                sl = slices.get(k)
                if self.ml:
                    if sl is not None:
                        self.scan_ml(k, sl, z_all[sl])
                    else:
                        self.scan_ml(k, slice(0, 0), empty_z)
                elif sl is None:
                    if self.coalescence:
                        self.restore_lost_path(k, empty_idx)
                    self.scan(k, empty_idx, empty_z)
                elif has_clutter and np.any(lm_index[sl] < 0):  # known association skips false returns
                    real = lm_index[sl] >= 0
                    if self.coalescence:
                        self.restore_lost_path(k, lm_index[sl][real])
                    self.scan(k, lm_index[sl][real], z_all[sl][real])
                else:
                    if self.coalescence:
                        self.restore_lost_path(k, lm_index[sl])
                    self.scan(k, lm_index[sl], z_all[sl])
                if not np.isfinite(self.logw.max()):
                    self.n_weight_resets += 1
                self.w = normalise_log_weights(self.logw)
            w = self.w
            ess[i] = 1.0 / (w @ w)
            pose_mean[i], pose_cov[i] = pose_moments(w, self.pose, self.report_cov(k, is_scan))
            if is_scan and ess[i] < threshold:
                self.resample()
            if i + 1 < K:
                self.propagate(k, int(epochs[i + 1]))
        self.loop_wall_s = time.perf_counter() - t0  # the step loop alone (benchmarks/bench_map_scaling.py)
        self.loop_cpu_s = time.process_time() - c0
        obs_assoc = None
        if self.ml:
            ids, lmean, lcov, obs_assoc = best_hypothesis(self.w, self.maps, self.history, len(log.obs_step))
        else:
            idx, lmean, lcov = self.map_estimate()
            ids = np.asarray(log.landmark_ids)[idx].astype(np.int64)
        wall = time.perf_counter() - t0
        return Estimate(
            estimator=self.name,
            config=config_dict(cfg),
            log_sha256=log.sha256,
            epochs=epochs,
            pose_mean=pose_mean,
            pose_cov=pose_cov,
            landmark_ids=ids,
            landmark_mean=lmean,
            landmark_cov=lcov,
            ess=ess,
            wall_time_s=wall,
            n_resamples=self.n_resamples,
            nis_step=np.asarray(self.nis_step, dtype=np.int64),
            nis_value=np.asarray(self.nis_value, dtype=float),
            info={
                "n_particles": M,
                "n_scans": int(np.count_nonzero(epochs % oe == 0)),
                "n_resamples": self.n_resamples,
                "n_landmark_updates": self.n_updates,
                "n_landmark_inits": self.n_inits,
                "min_ess": float(ess.min()),
                "mean_ess": float(ess.mean()),
                "nis": "mixture (moment-matched predictive of the weighted particles), per known landmark",
                "motion": self.motion_path,
                "n_weight_resets": self.n_weight_resets,
                "backend": self.backend,
                **({"coalescence": self.log.header["coalescence"], "n_landmarks_restored": self.n_restored}
                   if self.coalescence else {}),
                **({"outlier_share": self.eps, "clutter_density": self.clutter_density, "outlier_run_max": self.run_max,
                    "n_scored": len(self.nis_rejected),
                    "nis_rejected_share": float(np.mean(self.nis_rejected)) if self.nis_rejected else math.nan,
                    "nis_rejected_expected": float(np.mean(self.nis_expected)) if self.nis_expected else math.nan,
                    "nis": "mixture (moment-matched predictive of the weighted particles), per known landmark, of "
                           "the observations the outlier model accepted (nis_rejected_share: the share called "
                           "clutter; nis_rejected_expected: its expectation under the model)"}
                   if self.robust else {}),
                **({"association": "ml", "n_landmarks_removed": self.n_removed,
                    "nis": "none (the particles' landmarks differ)"} if self.ml else {}),
            },
            obs_assoc=obs_assoc,
        )
