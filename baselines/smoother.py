"""GTSAM baselines: full smoothing (batch Levenberg-Marquardt) and iSAM2, over the same factors.

The factor graph (one per log):

* a ``Pose2`` ``x_i`` at every epoch ``i`` (every scan step and the last step) and a ``Point2``
  ``l_j`` for every landmark seen at least ``min_sightings`` times;
* a tight ``PriorFactorPose2`` on ``x_0`` at the known start pose (isotropic ``prior_sigma``);
* a ``BetweenFactorPose2`` ``x_i -> x_{i+1}`` whose measured relative pose is the logged controls
  between the two epochs integrated with the log's motion model, starting at the identity pose (so
  it is expressed in the frame of ``x_i``), and whose 3x3 covariance is the control noise ``Q``
  propagated through the motion model's Jacobians from zero at ``x_i``
  (:func:`datasets.se2.integrate_segments`). GTSAM's between error is
  ``Logmap(measured^-1 (x_i^-1 x_{i+1}))``, a tangent vector at the *measured* relative pose in its
  own body frame, so the covariance is rotated from the (x, y, phi) coordinates of ``x_i``'s frame
  into that body frame (``world_to_body`` with the measured relative heading). A singular covariance
  (e.g. a one-step segment) is floored (:func:`baselines.odometry.floor_covariance`);
* a ``BearingRangeFactor2D`` per observation with the assumed ``R`` (GTSAM orders the measurement
  (bearing, range)).

``smoother``: initial values from dead reckoning and first-sighting landmark positions, optimised to
convergence (relative and absolute error decrease below 1e-10, at most ``max_iterations``), marginals
from ``gtsam.Marginals``. **Optimizer** (``optimizer``): Powell's dogleg (default), a trust region
around the Gauss-Newton step; where its Gauss-Newton system is indeterminate (GTSAM raises, far from
the minimum on some real logs) Levenberg-Marquardt runs from the same values instead (recorded in
``info["lm_fallback"]``); or LM throughout ("lm", with Marquardt's diagonal damping). Both reach the
same minima where they converge; from dead reckoning at high motion noise LM crawls (its error still
falling after hundreds of iterations) where dogleg converges in tens (docs/measurements.md). From
the same start the two can end in different basins, either one the lower: a dogleg solution that did
not converge or whose chi2/dof (below) lies more than ``lm_check_sigmas`` (default 5) standard
deviations above 1 is checked by LM from the same start and the lower is kept (``info["lm_check"]``).
An optimizer only finds the minimum of the basin it starts in, and on long real logs dead reckoning
can start it in the wrong one.
**Second start.** The solution is judged by ``chi2_per_dof = 2 error / (residual dims - unknowns)``:
about 1 for a consistent model at its minimum (standard deviation sqrt(2 / dof)); a trapped solution
lies far above. Rule: if ``chi2_per_dof > restart_chi2`` (default 3; 0 = always) or the first run
stopped at ``max_iterations`` (no minimum yet), the optimizer runs again over the same graph from a
second start, and the solution with the lower final graph error is kept (the MAP estimate is the
lowest-error one; a trapped solution is a higher local minimum). ``converged`` in the info is the kept
solution's. The rule only catches gross traps (a statistically plausible local minimum passes it);
``restart_chi2 = 0`` always makes the second start (a second run; its cost: docs/measurements.md).
The info records ``start``
(which won), ``dead_reckoning_final_error`` and ``restart_final_error``. Second starts (``restart``):
``"ekf"`` (default), EKF-SLAM's filtered poses and final landmark means
(:class:`baselines.ekf_slam.EKFSLAM` over the same log, or its estimate passed in as
``second_start`` by a caller that has run it: ``info["restart_ekf"]`` says "given" or "run");
``"incremental"``, the graph grown ``restart_window`` epochs at a time, each window optimised from the
previous solution extended with dead reckoning; ``"none"``. The measurements behind these choices
(MRCLAM Dataset 6 per robot, the ci profile's logs) are in ``docs/measurements.md``.

**Robust loss** (``robust`` = "huber" | "cauchy", ``robust_k`` in whitened units, both estimators):
each bearing-range factor's Gaussian noise wrapped in ``gtsam.noiseModel.Robust`` with GTSAM's
``mEstimator.Huber`` / ``Cauchy`` (defaults: none; k 1.345, the Huber constant of 95 % efficiency at
the Gaussian; 2.385 is Cauchy's). Simulated data are Gaussian and the NEES tests rely on the plain
model, so the default stays "none". With a robust loss the graph error (and so ``chi2_per_dof`` and
the restart rule) is the robust cost, at most the Gaussian one. Marginals with robust factors: GTSAM
linearises a robust factor as the Gaussian one reweighted by the M-estimator's weight
``w(r) = rho'(r) / r`` at the solution (iteratively reweighted least squares), so the covariances are
those of the weighted least-squares problem at convergence: an observation beyond ``k`` sigmas counts
with weight ``k / |r|`` (Huber) or ``1 / (1 + r^2 / k^2)`` (Cauchy), a gross error almost not at all.
They are a Laplace approximation of the robust posterior, not a Gaussian posterior, and for inliers
(Huber: ``|r| < k``) the same as the plain model's. ``isam2``: the same factors fed epoch by epoch to
``gtsam.ISAM2``; the reported pose at each epoch is the filtered estimate right after that epoch's
update with its marginal covariance, the map is the last estimate's. Pose covariances are
converted from GTSAM's body-frame tangent space to the world-frame (x, y, phi) of the estimate file
(``Sigma_world = J Sigma_body J^T``, ``J = blockdiag(R(theta), 1)``).

Observations at (numerically) zero range are not used and counted in the info (a zero range has no
bearing). If ``gtsam.Marginals`` finds the system indeterminate, the smoother keeps its solution and
reports non-finite covariances (the metrics count that as diverged) with the error in the info. Each
odometry covariance's eigenvalues are capped at a ratio ``odometry_max_condition`` (default 1e3: a
short segment's covariance is nearly singular, since the lateral offset is nearly fixed by the heading
change, and iSAM2's incremental Cholesky then fails); the batch smoother uses the same factors.
iSAM2 retries with QR factorisation if Cholesky still fails.

Marginals in iSAM2: ``ISAM2.marginalCovariance`` of the newest pose is cheap (it sits at the root of
the Bayes tree), so it is called at every epoch.

A landmark seen fewer than ``min_sightings`` times is left out of the graph (one range-bearing
sighting determines a landmark but carries no information about the poses, so leaving it out does
not change any pose estimate) and counted in the estimate's info. In iSAM2 a landmark's
observations are held back until it reaches ``min_sightings``, then added together.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X  # pose x_i at epoch i, landmark l_j (index into the log's ids)

from datasets import ConfigError, Estimate, Log, inverse_observe
from datasets.errors import require_positive
from datasets.limits import MAX_EXTRA_UPDATES
from datasets.se2 import body_to_world, integrate_segments, world_to_body

from .ekf_slam import EKFSLAM
from .odometry import epoch_bounds, floor_covariance

MIN_RANGE = 1e-6  # m: observations at a smaller range are not used (their bearing is undefined)


@dataclass
class _Problem:
    """Everything both GTSAM estimators need, computed once from the log."""

    epochs: np.ndarray  # (K,)
    delta: np.ndarray  # (K-1, 3) relative pose between epochs, in the earlier pose's frame
    odo_noise: list  # K-1 Gaussian noise models (body frame of the measured relative pose)
    obs_epoch: np.ndarray  # (O,) epoch index of each observation
    obs_lm: np.ndarray  # (O,) landmark index (into log.landmark_ids)
    z: np.ndarray  # (O, 2) range, bearing
    used: np.ndarray  # (N,) bool: landmark enters the graph
    counts: np.ndarray  # (N,) sightings
    n_unusable: int  # observations left out (range ~ 0)
    rb_noise: object  # bearing-range noise model
    prior_noise: object
    start: np.ndarray  # (3,)

    # The graph's three stages, as GTSAM's examples keep them apart; every graph of this module (the
    # batch smoother's, the incremental second start's, iSAM2's per-epoch updates) is built from them.
    def prior_factor(self):
        """The tight prior on the known start pose x_0."""
        return gtsam.PriorFactorPose2(X(0), _pose2(self.start), self.prior_noise)

    def odometry_factor(self, i: int):
        """The between factor x_i -> x_{i+1} (the integrated controls between epochs i and i+1)."""
        return gtsam.BetweenFactorPose2(X(i), X(i + 1), _pose2(self.delta[i]), self.odo_noise[i])

    def sighting_factor(self, o: int):
        """The bearing-range factor of observation o (GTSAM orders the measurement bearing, range)."""
        return gtsam.BearingRangeFactor2D(X(self.obs_epoch[o]), L(self.obs_lm[o]), gtsam.Rot2(float(self.z[o, 1])),
                                          float(self.z[o, 0]), self.rb_noise)


ROBUST = ("none", "huber", "cauchy")
RESTARTS = ("ekf", "incremental", "none")


def _robust_noise(gaussian, robust: str, k: float):
    """``gaussian`` wrapped in GTSAM's M-estimator (``k`` in whitened units), or unchanged for "none"."""
    if robust == "none":
        return gaussian
    m = (gtsam.noiseModel.mEstimator.Huber if robust == "huber" else gtsam.noiseModel.mEstimator.Cauchy).Create(k)
    return gtsam.noiseModel.Robust.Create(m, gaussian)


def _build(log: Log, prior_sigma: float, min_sightings: int, floor_sigma: float,
           max_condition: float | None, robust: str = "none", robust_k: float = 1.345) -> _Problem:
    noise = log.assumed_noise
    epochs = np.asarray(log.epochs, dtype=np.int64)
    bounds = epoch_bounds(log)
    # the logged controls' covariance: the assumed Q, or each step's own (se2_increment: an epoch of one
    # step then gets the increment itself as the measurement and its covariance, rotated to GTSAM's frame)
    delta, cov_frame = integrate_segments(log.motion_model, log.controls, bounds, log.control_covariance)
    cov_body = floor_covariance(world_to_body(cov_frame, delta[:, 2]), floor_sigma, max_condition)
    odo_noise = [gtsam.noiseModel.Gaussian.Covariance(c) for c in cov_body]
    R = noise.R  # (range, bearing)
    R_br = floor_covariance(R[::-1, ::-1], floor_sigma)  # GTSAM: (bearing, range)
    # a zero range has no bearing (the factor's Jacobian is singular): such observations are not used
    # false returns (obs_landmark = -1): the smoother has the true association and leaves them out
    real = ~log.is_clutter
    usable = (log.obs_range > MIN_RANGE) & real
    obs_lm = np.asarray(log.obs_landmark_index, dtype=np.int64)[usable]
    counts = np.bincount(obs_lm, minlength=len(log.landmark_ids))
    return _Problem(
        epochs=epochs,
        delta=delta,
        odo_noise=odo_noise,
        obs_epoch=np.searchsorted(epochs, log.obs_step[usable]),
        obs_lm=obs_lm,
        z=log.obs_z[usable],
        n_unusable=int((real & ~usable).sum()),
        used=counts >= min_sightings,
        counts=counts,
        rb_noise=_robust_noise(gtsam.noiseModel.Gaussian.Covariance(R_br), robust, robust_k),
        prior_noise=gtsam.noiseModel.Isotropic.Sigma(3, prior_sigma),
        start=log.start_pose,
    )


def _residual_dim(graph) -> int:
    return int(sum(graph.at(i).dim() for i in range(graph.size())))


def _pose2(p) -> gtsam.Pose2:
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def _pose_array(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def _left_out_info(log: Log, prob: _Problem, min_sightings: int) -> dict:
    seen = prob.counts > 0
    out = seen & ~prob.used
    return {
        "min_sightings": int(min_sightings),
        "n_landmarks_mapped": int(prob.used.sum()),
        "n_landmarks_left_out": int(out.sum()),
        "landmarks_left_out": [int(i) for i in log.landmark_ids[out]],
        "n_landmarks_never_seen": int((~seen).sum()),
        "n_observations_unusable": prob.n_unusable,
    }


def _estimate(name, cfg, log, pose_mean, pose_cov, ids, lm_mean, lm_cov, wall, info) -> Estimate:
    K = len(log.epochs)
    return Estimate(
        estimator=name,
        config=cfg,
        log_sha256=log.sha256,
        epochs=np.asarray(log.epochs, dtype=np.int64).copy(),
        pose_mean=pose_mean,
        pose_cov=pose_cov,
        landmark_ids=np.asarray(ids, dtype=np.int64),
        landmark_mean=np.asarray(lm_mean, dtype=float).reshape(-1, 2),
        landmark_cov=np.asarray(lm_cov, dtype=float).reshape(-1, 2, 2),
        ess=np.ones(K),
        wall_time_s=wall,
        n_resamples=0,
        info=info,
    )


def _check_common(cfg):
    require_positive(cfg.prior_sigma, "prior_sigma")
    require_positive(cfg.floor_sigma, "floor_sigma")
    c = cfg.odometry_max_condition
    if not (isinstance(c, int | float) and math.isfinite(c) and (c == 0 or c >= 1)):
        raise ConfigError(f"must be 0 (no cap) or a finite number >= 1, got {c!r}", field="odometry_max_condition")
    if not (isinstance(cfg.min_sightings, int) and cfg.min_sightings >= 1):
        raise ConfigError(f"must be an integer >= 1, got {cfg.min_sightings!r}", field="min_sightings")
    if cfg.robust not in ROBUST:
        raise ConfigError(f"must be one of {', '.join(ROBUST)}, got {cfg.robust!r}", field="robust")
    require_positive(cfg.robust_k, "robust_k")


@dataclass(frozen=True)
class Smoother:
    """GTSAM full smoothing: one factor graph over the whole log, dogleg (or LM), marginals."""

    prior_sigma: float = 1e-6  # m and rad: the tight prior on the known start pose
    min_sightings: int = 2  # landmarks seen fewer times are left out of the map
    floor_sigma: float = 1e-9  # smallest sigma a factor covariance may have (singular-covariance guard)
    odometry_max_condition: float = 1e3  # eigenvalue ratio cap of each odometry covariance (0: no cap)
    max_iterations: int = 200
    relative_error_tol: float = 1e-10
    absolute_error_tol: float = 1e-10
    lambda_initial: float = 1e-5
    lambda_upper_bound: float = 1e5
    # Marquardt's scaling of the damping by the Hessian diagonal: without it LM stalls at the lambda
    # bound far from the minimum when dead reckoning is poor (docs/measurements.md)
    diagonal_damping: bool = True
    # "dogleg" (Powell's dogleg trust region; LM from the same start if its Gauss-Newton system is
    # indeterminate) or "lm" (Levenberg-Marquardt throughout); why dogleg: docs/measurements.md
    optimizer: str = "dogleg"
    # second start when the first converged solution is implausible (chi2 per dof > restart_chi2; 0: always):
    # "ekf" (EKF-SLAM's filtered poses and map), "incremental" (windows of epochs), "none"
    restart: str = "ekf"
    restart_chi2: float = 3.0
    # dogleg's solution is checked by LM from the same start when it did not converge or its chi2/dof
    # lies more than this many standard deviations sqrt(2 / dof) above 1 (0: always; inf: never)
    lm_check_sigmas: float = 5.0
    restart_window: int = 500  # epochs per window of the "incremental" start
    robust: str = "none"  # M-estimator on the bearing-range factors: "none" | "huber" | "cauchy"
    robust_k: float = 1.345  # its threshold in whitened (sigma) units

    def __post_init__(self):
        _check_common(self)
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ConfigError(f"must be an integer >= 1, got {self.max_iterations!r}", field="max_iterations")
        if not isinstance(self.diagonal_damping, bool):
            raise ConfigError(f"must be true or false, got {self.diagonal_damping!r}", field="diagonal_damping")
        if self.optimizer not in ("lm", "dogleg"):
            raise ConfigError(f"must be 'lm' or 'dogleg', got {self.optimizer!r}", field="optimizer")
        if self.restart not in RESTARTS:
            raise ConfigError(f"must be one of {', '.join(RESTARTS)}, got {self.restart!r}", field="restart")
        c = self.restart_chi2
        if not (isinstance(c, int | float) and math.isfinite(c) and c >= 0):
            raise ConfigError(f"must be a finite number >= 0 (0: always), got {c!r}", field="restart_chi2")
        c = self.lm_check_sigmas
        if not (isinstance(c, int | float) and not math.isnan(c) and c >= 0):
            raise ConfigError(f"must be a number >= 0 (inf: never), got {c!r}", field="lm_check_sigmas")
        if not (isinstance(self.restart_window, int) and self.restart_window >= 1):
            raise ConfigError(f"must be an integer >= 1, got {self.restart_window!r}", field="restart_window")
        for name in ("relative_error_tol", "absolute_error_tol", "lambda_initial", "lambda_upper_bound"):
            require_positive(getattr(self, name), name)

    def _problem(self, log: Log) -> _Problem:
        return _build(log, self.prior_sigma, self.min_sightings, self.floor_sigma, self.odometry_max_condition or None,
                      self.robust, self.robust_k)

    def graph(self, log: Log):
        """(problem, graph, initial values): the factor graph and its dead-reckoning initial values."""
        prob = self._problem(log)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(prob.prior_factor())
        pose = _pose2(prob.start)
        values.insert(X(0), pose)
        dr = [prob.start.copy()]
        for i, d in enumerate(prob.delta):
            rel = _pose2(d)
            graph.add(prob.odometry_factor(i))
            pose = pose.compose(rel)
            values.insert(X(i + 1), pose)
            dr.append(_pose_array(pose))
        dr = np.asarray(dr)
        first = {}
        for o in range(len(prob.obs_lm)):
            j = int(prob.obs_lm[o])
            if not prob.used[j]:
                continue
            graph.add(prob.sighting_factor(o))
            if j not in first:
                first[j] = o
                values.insert(L(j), inverse_observe(dr[prob.obs_epoch[o]], prob.z[o]))
        return prob, graph, values

    def _solve(self, graph, values, method: str):
        if method == "lm":
            params = gtsam.LevenbergMarquardtParams()
            params.setlambdaInitial(self.lambda_initial)
            params.setlambdaUpperBound(self.lambda_upper_bound)
            params.setDiagonalDamping(self.diagonal_damping)
        else:
            params = gtsam.DoglegParams()
        params.setMaxIterations(self.max_iterations)
        params.setRelativeErrorTol(self.relative_error_tol)
        params.setAbsoluteErrorTol(self.absolute_error_tol)
        make = gtsam.LevenbergMarquardtOptimizer if method == "lm" else gtsam.DoglegOptimizer
        opt = make(graph, values, params)
        result = opt.optimize()
        return result, int(opt.iterations())

    def _optimize(self, graph, values, notes: dict | None = None):
        """(solution, iterations) of the configured optimizer from ``values``. Dogleg's Gauss-Newton
        system can be indeterminate far from the minimum (GTSAM raises); LM (whose damping keeps the
        system definite) then runs from the same values. A dogleg solution that did not converge or
        whose chi2/dof exceeds ``1 + lm_check_sigmas sqrt(2 / dof)`` (implausible for a consistent
        model at a minimum) is checked by LM from the same values, and the lower-error solution is
        kept. ``notes`` (if given) receives "lm_fallback" (the error message) and "lm_check"
        (dogleg's and LM's final errors)."""
        if self.optimizer == "lm":
            return self._solve(graph, values, "lm")
        try:
            result, it = self._solve(graph, values, "dogleg")
        except RuntimeError as e:
            if "ndetermin" not in str(e):
                raise
            if notes is not None:
                notes["lm_fallback"] = str(e).strip().splitlines()[0][:120]
            return self._solve(graph, values, "lm")
        dof = max(1, _residual_dim(graph) - result.dim())
        err = graph.error(result)
        if it < self.max_iterations and 2.0 * err / dof <= 1.0 + self.lm_check_sigmas * math.sqrt(2.0 / dof):
            return result, it
        lm, it_lm = self._solve(graph, values, "lm")
        err_lm = graph.error(lm)
        if notes is not None:
            notes["lm_check"] = {"dogleg_final_error": float(err), "lm_final_error": float(err_lm)}
        return (lm, it_lm) if err_lm < err else (result, it)

    def _ekf_start(self, log: Log, prob: _Problem, est: Estimate | None = None) -> gtsam.Values:
        """EKF-SLAM's filtered poses and final landmark means (a landmark the EKF has not mapped:
        its first sighting from the EKF pose); ``est``: EKF-SLAM's estimate of this log if the caller
        already has it (default: run :class:`baselines.ekf_slam.EKFSLAM` here)."""
        if est is None:
            est = EKFSLAM().run(log)
        elif est.log_sha256 != log.sha256 or not np.array_equal(est.epochs, prob.epochs):
            raise ValueError("second_start: an estimate of another log (log_sha256 or epochs differ)")
        values = gtsam.Values()
        for i, p in enumerate(est.pose_mean):
            values.insert(X(i), _pose2(p))
        ekf_lm = dict(zip(est.landmark_ids.tolist(), est.landmark_mean, strict=True))
        for o in range(len(prob.obs_lm)):
            j = int(prob.obs_lm[o])
            if prob.used[j] and not values.exists(L(j)):
                lid = int(log.landmark_ids[j])
                values.insert(L(j), ekf_lm[lid] if lid in ekf_lm else
                              inverse_observe(est.pose_mean[prob.obs_epoch[o]], prob.z[o]))
        return values

    def _incremental_start(self, prob: _Problem):
        """The graph grown ``restart_window`` epochs at a time, each window optimised from the previous
        window's solution, the new poses by composing the odometry from its last pose and the new
        landmarks from their first sighting at the current pose values; returns the last window's
        solution."""
        K = len(prob.epochs)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(prob.prior_factor())
        values.insert(X(0), _pose2(prob.start))
        o = 0
        n_obs = len(prob.obs_lm)
        iters = 0
        last = 0
        for stop in range(self.restart_window, K + self.restart_window, self.restart_window):
            stop = min(stop, K)
            pose = values.atPose2(X(last))
            for i in range(last, stop - 1):
                rel = _pose2(prob.delta[i])
                graph.add(prob.odometry_factor(i))
                pose = pose.compose(rel)
                values.insert(X(i + 1), pose)
            while o < n_obs and prob.obs_epoch[o] < stop:
                j = int(prob.obs_lm[o])
                if prob.used[j]:
                    graph.add(prob.sighting_factor(o))
                    if not values.exists(L(j)):
                        p = _pose_array(values.atPose2(X(int(prob.obs_epoch[o]))))
                        values.insert(L(j), inverse_observe(p, prob.z[o]))
                o += 1
            values, it = self._optimize(graph, values)
            iters += it
            last = stop - 1
        return values, iters

    def second_start_estimator(self):
        """The estimator whose estimate of the log the "ekf" second start uses (EKF-SLAM, default
        configuration), or None when the second start needs none; a caller that has run it on the log
        passes its estimate to :meth:`run` as ``second_start``."""
        return EKFSLAM() if self.restart == "ekf" else None

    def run(self, log: Log, rng=None, second_start: Estimate | None = None) -> Estimate:  # rng unused: deterministic
        """Smooth ``log``. ``second_start``: with ``restart = "ekf"``, EKF-SLAM's estimate of the same
        log (default configuration) to seed the second start, when the caller has run it already (a
        sweep runs the EKF on every log); the result is the same as without it, minus the EKF run."""
        t0 = time.perf_counter()
        prob, graph, values = self.graph(log)
        initial_error = graph.error(values)
        notes: dict = {}  # per start: dogleg's system indeterminate (LM instead), dogleg checked by LM
        result, iterations = self._optimize(graph, values, notes)
        dof = max(1, _residual_dim(graph) - result.dim())
        final_error = graph.error(result)
        converged = iterations < self.max_iterations
        info = {"start": "dead reckoning", "initial_error": float(initial_error), "iterations": iterations,
                "dead_reckoning_final_error": float(final_error)}
        for k, v in notes.items():
            info.setdefault(k, {})["dead reckoning"] = v
        if self.restart != "none" and (2.0 * final_error / dof > self.restart_chi2 or not converged):
            t1 = time.perf_counter()
            notes = {}
            if self.restart == "ekf":
                start = self._ekf_start(log, prob, second_start)
                info["restart_ekf"] = "given" if second_start is not None else "run"
                result2, it2 = self._optimize(graph, start, notes)
                last_it = it2
            else:
                start, it_inc = self._incremental_start(prob)
                result2, last_it = self._optimize(graph, start, notes)
                it2 = last_it + it_inc
            err2 = graph.error(result2)
            info.update({"restart": self.restart, "restart_final_error": float(err2),
                         "restart_iterations": it2, "restart_s": time.perf_counter() - t1})
            for k, v in notes.items():
                info.setdefault(k, {})[self.restart] = v
            if err2 < final_error:
                result, final_error, iterations = result2, err2, it2
                converged = last_it < self.max_iterations
                info.update({"start": self.restart, "iterations": it2})
        t_opt = time.perf_counter() - t0
        K = len(prob.epochs)
        idx = np.flatnonzero(prob.used)
        pose_mean = np.array([_pose_array(result.atPose2(X(i))) for i in range(K)])
        lm_mean = np.array([result.atPoint2(L(j)) for j in idx]).reshape(-1, 2)
        marginals_error = None
        try:
            marg = gtsam.Marginals(graph, result)
            cov_body = np.array([marg.marginalCovariance(X(i)) for i in range(K)])
            lm_cov = np.array([marg.marginalCovariance(L(j)) for j in idx]).reshape(-1, 2, 2)
        except RuntimeError as e:  # an indeterminate system: keep the solution, mark the covariances
            marginals_error = str(e).strip().splitlines()[0][:200]
            cov_body = np.full((K, 3, 3), np.nan)
            lm_cov = np.full((len(idx), 2, 2), np.nan)
        pose_cov = body_to_world(cov_body, pose_mean[:, 2])
        wall = time.perf_counter() - t0
        info.update({
            "final_error": float(final_error),
            # 2 x error / (residual dimensions - unknowns): ~1 when the model and the noise are right
            "chi2_per_dof": float(2.0 * final_error / dof),
            "converged": bool(converged),  # the kept solution's optimizer stopped before max_iterations
            "n_factors": int(graph.size()),
            "optimise_s": t_opt,
            "marginals_s": wall - t_opt,
            "motion_model": log.motion_model.name,
            **_left_out_info(log, prob, self.min_sightings),
        })
        if marginals_error:
            info["marginals_error"] = marginals_error
        return _estimate("smoother", asdict(self), log, pose_mean, pose_cov, log.landmark_ids[idx], lm_mean, lm_cov,
                         wall, info)


@dataclass(frozen=True)
class ISAM2Smoother:
    """The same factors fed epoch by epoch to ``gtsam.ISAM2``; reports the filtered pose at each epoch."""

    prior_sigma: float = 1e-6
    min_sightings: int = 2
    floor_sigma: float = 1e-9
    odometry_max_condition: float = 1e3
    relinearize_threshold: float = 0.1  # GTSAM's defaults (the alternative measured: docs/measurements.md)
    relinearize_skip: int = 10
    extra_updates: int = 0  # additional iSAM2 iterations after each epoch's update
    robust: str = "none"  # M-estimator on the bearing-range factors: "none" | "huber" | "cauchy"
    robust_k: float = 1.345  # its threshold in whitened (sigma) units

    def __post_init__(self):
        _check_common(self)
        require_positive(self.relinearize_threshold, "relinearize_threshold")
        if not (isinstance(self.relinearize_skip, int) and self.relinearize_skip >= 1):
            raise ConfigError(f"must be an integer >= 1, got {self.relinearize_skip!r}", field="relinearize_skip")
        if not (isinstance(self.extra_updates, int) and 0 <= self.extra_updates <= MAX_EXTRA_UPDATES):
            raise ConfigError(f"must be an integer in [0, {MAX_EXTRA_UPDATES}], got {self.extra_updates!r}",
                              field="extra_updates")

    def run(self, log: Log, rng=None) -> Estimate:  # rng unused: deterministic
        """Feed ``log``'s factors to iSAM2 epoch by epoch (no second start: iSAM2 has no restart)."""
        t0 = time.perf_counter()
        prob = _build(log, self.prior_sigma, self.min_sightings, self.floor_sigma, self.odometry_max_condition or None,
                      self.robust, self.robust_k)
        try:
            out = self._run(log, prob, "CHOLESKY")
            note = "CHOLESKY"
        except RuntimeError as e:  # gtsam's IndeterminantLinearSystemException: redo with QR (slower, robust)
            out = self._run(log, prob, "QR")
            note = f"QR (Cholesky failed: {str(e).strip().splitlines()[0][:120]})"
        pose_mean, pose_cov, idx, lm_mean, lm_cov = out
        wall = time.perf_counter() - t0
        info = {"motion_model": log.motion_model.name, "factorization": note,
                **_left_out_info(log, prob, self.min_sightings)}
        return _estimate("isam2", asdict(self), log, pose_mean, pose_cov, log.landmark_ids[idx], lm_mean, lm_cov,
                         wall, info)

    def _run(self, log: Log, prob: _Problem, factorization: str):
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        params.relinearizeSkip = self.relinearize_skip
        params.setFactorization(factorization)
        isam = gtsam.ISAM2(params)
        K = len(prob.epochs)
        pose_mean = np.empty((K, 3))
        cov_body = np.empty((K, 3, 3))
        obs_by_epoch = np.split(np.arange(len(prob.obs_lm)), np.searchsorted(prob.obs_epoch, np.arange(1, K)))
        pending: dict[int, list[int]] = {}
        in_graph = np.zeros(len(prob.used), dtype=bool)
        prev = None
        for i in range(K):
            graph = gtsam.NonlinearFactorGraph()
            values = gtsam.Values()
            if i == 0:
                pose = _pose2(prob.start)
                graph.add(prob.prior_factor())
            else:
                rel = _pose2(prob.delta[i - 1])
                graph.add(prob.odometry_factor(i - 1))
                pose = prev.compose(rel)
            values.insert(X(i), pose)
            p_arr = _pose_array(pose)
            for o in obs_by_epoch[i]:
                j = int(prob.obs_lm[o])
                if in_graph[j]:
                    graph.add(prob.sighting_factor(o))
                    continue
                pending.setdefault(j, []).append(int(o))
                if len(pending[j]) >= self.min_sightings:
                    values.insert(L(j), inverse_observe(p_arr, prob.z[o]))
                    for oo in pending.pop(j):
                        graph.add(prob.sighting_factor(oo))
                    in_graph[j] = True
            isam.update(graph, values)
            for _ in range(self.extra_updates):
                isam.update()
            prev = isam.calculateEstimatePose2(X(i))
            pose_mean[i] = _pose_array(prev)
            cov_body[i] = isam.marginalCovariance(X(i))
        pose_cov = body_to_world(cov_body, pose_mean[:, 2])
        est = isam.calculateEstimate()
        idx = np.flatnonzero(in_graph)
        lm_mean = np.array([est.atPoint2(L(j)) for j in idx]).reshape(-1, 2)
        lm_cov = np.array([isam.marginalCovariance(L(j)) for j in idx]).reshape(-1, 2, 2)
        return pose_mean, pose_cov, idx, lm_mean, lm_cov
