"""GTSAM baselines: full smoothing (batch Levenberg-Marquardt) and iSAM2, over the same factors.

The factor graph (one per log):

* a ``Pose2`` ``x_i`` at every epoch ``i`` (every scan step and the last step) and a ``Point2``
  ``l_j`` for every landmark seen at least ``min_sightings`` times;
* a tight ``PriorFactorPose2`` on ``x_0`` at the known start pose (isotropic ``prior_sigma``);
* a ``BetweenFactorPose2`` ``x_i -> x_{i+1}`` whose measured relative pose is the logged controls
  between the two epochs integrated with the log's motion model, starting at the identity pose (so
  it is expressed in the frame of ``x_i``), and whose 3x3 covariance is the control noise ``Q``
  propagated through the motion model's Jacobians from zero at ``x_i``
  (:func:`baselines.odometry.integrate_segments`). GTSAM's between error is
  ``Logmap(measured^-1 (x_i^-1 x_{i+1}))``, a tangent vector at the *measured* relative pose in its
  own body frame, so the covariance is rotated from the (x, y, phi) coordinates of ``x_i``'s frame
  into that body frame (``world_to_body`` with the measured relative heading). A singular covariance
  (e.g. a one-step segment) is floored (:func:`baselines.odometry.floor_covariance`);
* a ``BearingRangeFactor2D`` per observation with the assumed ``R`` (GTSAM orders the measurement
  (bearing, range)).

``smoother``: initial values from dead reckoning and first-sighting landmark positions, LM to
convergence, marginals from ``gtsam.Marginals``. ``isam2``: the same factors fed epoch by epoch to
``gtsam.ISAM2``; the reported pose at each epoch is the filtered estimate right after that epoch's
update with its marginal covariance, the map is the last estimate's. Pose covariances are
converted from GTSAM's body-frame tangent space to the world-frame (x, y, phi) of the estimate file
(``Sigma_world = J Sigma_body J^T``, ``J = blockdiag(R(theta), 1)``).

Observations at (numerically) zero range are not used and counted in the info (a zero range has no
bearing). If ``gtsam.Marginals`` finds the system indeterminate, the smoother keeps its solution and
reports non-finite covariances (the metrics count that as diverged) with the error in the info. Each
odometry covariance's eigenvalues are capped at a ratio ``odometry_max_condition`` (default 1e3;
an 8-step segment spans ~5 decades because the lateral offset is nearly fixed by the heading change,
and iSAM2's incremental Cholesky then throws "indeterminate linear system" on webmap); the batch
smoother uses the same factors. iSAM2 retries with QR factorisation if Cholesky still fails.

Marginals in iSAM2: ``ISAM2.marginalCovariance`` of the newest pose is cheap (it sits at the root of
the Bayes tree; ~0.1 s for 2 400 epochs of webmap), so it is called at every epoch; most of iSAM2's
time goes into the updates and ``calculateEstimate``.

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

from datasets import ConfigError, Estimate, Log, inverse_observe

from .odometry import body_to_world, epoch_bounds, floor_covariance, integrate_segments, world_to_body

MIN_RANGE = 1e-6  # m: observations at a smaller range are not used (their bearing is undefined)


def X(i: int) -> int:
    return gtsam.symbol("x", int(i))


def L(j: int) -> int:
    return gtsam.symbol("l", int(j))


def _positive(name, value):
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ConfigError(f"must be a positive finite number, got {value!r}", field=name)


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


def _build(log: Log, prior_sigma: float, min_sightings: int, floor_sigma: float,
           max_condition: float | None) -> _Problem:
    noise = log.assumed_noise
    epochs = np.asarray(log.epochs, dtype=np.int64)
    bounds = epoch_bounds(log)
    delta, cov_frame = integrate_segments(log.motion_model, log.controls, bounds, noise.Q)
    cov_body = floor_covariance(world_to_body(cov_frame, delta[:, 2]), floor_sigma, max_condition)
    odo_noise = [gtsam.noiseModel.Gaussian.Covariance(c) for c in cov_body]
    R = noise.R  # (range, bearing)
    R_br = floor_covariance(R[::-1, ::-1], floor_sigma)  # GTSAM: (bearing, range)
    # a zero range has no bearing (the factor's Jacobian is singular): such observations are not used
    usable = log.obs_range > MIN_RANGE
    obs_lm = np.asarray(log.obs_landmark_index, dtype=np.int64)[usable]
    counts = np.bincount(obs_lm, minlength=len(log.landmark_ids))
    return _Problem(
        epochs=epochs,
        delta=delta,
        odo_noise=odo_noise,
        obs_epoch=np.searchsorted(epochs, log.obs_step[usable]),
        obs_lm=obs_lm,
        z=log.obs_z[usable],
        n_unusable=int((~usable).sum()),
        used=counts >= min_sightings,
        counts=counts,
        rb_noise=gtsam.noiseModel.Gaussian.Covariance(R_br),
        prior_noise=gtsam.noiseModel.Isotropic.Sigma(3, prior_sigma),
        start=log.start_pose,
    )


def _residual_dim(graph) -> int:
    return int(sum(graph.at(i).dim() for i in range(graph.size())))


def _pose2(p) -> gtsam.Pose2:
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def _pose_array(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def _br_factor(prob: _Problem, o: int):
    return gtsam.BearingRangeFactor2D(X(prob.obs_epoch[o]), L(prob.obs_lm[o]), gtsam.Rot2(float(prob.z[o, 1])),
                                      float(prob.z[o, 0]), prob.rb_noise)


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
    _positive("prior_sigma", cfg.prior_sigma)
    _positive("floor_sigma", cfg.floor_sigma)
    c = cfg.odometry_max_condition
    if not (isinstance(c, int | float) and math.isfinite(c) and (c == 0 or c >= 1)):
        raise ConfigError(f"must be 0 (no cap) or a finite number >= 1, got {c!r}", field="odometry_max_condition")
    if not (isinstance(cfg.min_sightings, int) and cfg.min_sightings >= 1):
        raise ConfigError(f"must be an integer >= 1, got {cfg.min_sightings!r}", field="min_sightings")


@dataclass(frozen=True)
class Smoother:
    """GTSAM full smoothing: one factor graph over the whole log, Levenberg-Marquardt, marginals."""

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
    # bound far from the minimum when dead reckoning is poor (MRCLAM robot 2: error 1.5e5 vs 8.4e3)
    diagonal_damping: bool = True
    optimizer: str = "lm"  # "lm" (Levenberg-Marquardt) or "dogleg" (Powell's dogleg; often fewer iterations)

    def __post_init__(self):
        _check_common(self)
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ConfigError(f"must be an integer >= 1, got {self.max_iterations!r}", field="max_iterations")
        if not isinstance(self.diagonal_damping, bool):
            raise ConfigError(f"must be true or false, got {self.diagonal_damping!r}", field="diagonal_damping")
        if self.optimizer not in ("lm", "dogleg"):
            raise ConfigError(f"must be 'lm' or 'dogleg', got {self.optimizer!r}", field="optimizer")
        for name in ("relative_error_tol", "absolute_error_tol", "lambda_initial", "lambda_upper_bound"):
            _positive(name, getattr(self, name))

    def graph(self, log: Log):
        """(problem, graph, initial values): the factor graph and its dead-reckoning initial values."""
        prob = _build(log, self.prior_sigma, self.min_sightings, self.floor_sigma, self.odometry_max_condition or None)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(gtsam.PriorFactorPose2(X(0), _pose2(prob.start), prob.prior_noise))
        pose = _pose2(prob.start)
        values.insert(X(0), pose)
        dr = [prob.start.copy()]
        for i, d in enumerate(prob.delta):
            rel = _pose2(d)
            graph.add(gtsam.BetweenFactorPose2(X(i), X(i + 1), rel, prob.odo_noise[i]))
            pose = pose.compose(rel)
            values.insert(X(i + 1), pose)
            dr.append(_pose_array(pose))
        dr = np.asarray(dr)
        first = {}
        for o in range(len(prob.obs_lm)):
            j = int(prob.obs_lm[o])
            if not prob.used[j]:
                continue
            graph.add(_br_factor(prob, o))
            if j not in first:
                first[j] = o
                values.insert(L(j), inverse_observe(dr[prob.obs_epoch[o]], prob.z[o]))
        return prob, graph, values

    def run(self, log: Log, rng=None) -> Estimate:  # rng unused: deterministic
        t0 = time.perf_counter()
        prob, graph, values = self.graph(log)
        if self.optimizer == "lm":
            params = gtsam.LevenbergMarquardtParams()
            params.setlambdaInitial(self.lambda_initial)
            params.setlambdaUpperBound(self.lambda_upper_bound)
            params.setDiagonalDamping(self.diagonal_damping)
        else:
            params = gtsam.DoglegParams()
        params.setMaxIterations(self.max_iterations)
        params.setRelativeErrorTol(self.relative_error_tol)
        params.setAbsoluteErrorTol(self.absolute_error_tol)
        make = gtsam.LevenbergMarquardtOptimizer if self.optimizer == "lm" else gtsam.DoglegOptimizer
        opt = make(graph, values, params)
        initial_error = graph.error(values)
        result = opt.optimize()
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
        info = {
            "iterations": int(opt.iterations()),
            "initial_error": float(initial_error),
            "final_error": float(graph.error(result)),
            # 2 x error / (residual dimensions - unknowns): ~1 when the model and the noise are right
            "chi2_per_dof": float(2.0 * graph.error(result) / max(1, _residual_dim(graph) - result.dim())),
            "converged": bool(opt.iterations() < self.max_iterations),
            "n_factors": int(graph.size()),
            "optimise_s": t_opt,
            "marginals_s": wall - t_opt,
            "motion_model": log.motion_model.name,
            **_left_out_info(log, prob, self.min_sightings),
        }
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
    relinearize_threshold: float = 0.1  # GTSAM's defaults; 0.01 / 1 gives the same poses here, 4x slower
    relinearize_skip: int = 10
    extra_updates: int = 0  # additional iSAM2 iterations after each epoch's update

    def __post_init__(self):
        _check_common(self)
        _positive("relinearize_threshold", self.relinearize_threshold)
        if not (isinstance(self.relinearize_skip, int) and self.relinearize_skip >= 1):
            raise ConfigError(f"must be an integer >= 1, got {self.relinearize_skip!r}", field="relinearize_skip")
        if not (isinstance(self.extra_updates, int) and self.extra_updates >= 0):
            raise ConfigError(f"must be an integer >= 0, got {self.extra_updates!r}", field="extra_updates")

    def run(self, log: Log, rng=None) -> Estimate:  # rng unused: deterministic
        t0 = time.perf_counter()
        prob = _build(log, self.prior_sigma, self.min_sightings, self.floor_sigma, self.odometry_max_condition or None)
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
                graph.add(gtsam.PriorFactorPose2(X(0), pose, prob.prior_noise))
            else:
                rel = _pose2(prob.delta[i - 1])
                graph.add(gtsam.BetweenFactorPose2(X(i - 1), X(i), rel, prob.odo_noise[i - 1]))
                pose = prev.compose(rel)
            values.insert(X(i), pose)
            p_arr = _pose_array(pose)
            for o in obs_by_epoch[i]:
                j = int(prob.obs_lm[o])
                if in_graph[j]:
                    graph.add(_br_factor(prob, o))
                    continue
                pending.setdefault(j, []).append(int(o))
                if len(pending[j]) >= self.min_sightings:
                    values.insert(L(j), inverse_observe(p_arr, prob.z[o]))
                    for oo in pending.pop(j):
                        graph.add(_br_factor(prob, oo))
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
