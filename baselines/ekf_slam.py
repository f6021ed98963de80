"""EKF-SLAM on filterpy's ``ExtendedKalmanFilter``.

State ``x = [x_v (3), m_1 (2), m_2 (2), ...]`` (vehicle pose, then landmarks in the order of their
first sighting), covariance ``P`` over all of it. Data association: ``association = "known"`` reads
the log's landmark ids (false returns, ``obs_landmark = -1``, are skipped); ``"nn"`` and ``"jcbb"``
associate each scan themselves (:mod:`baselines.association`; see "Unknown association" below).

* Prediction (:meth:`SlamEKF.predict`, overriding filterpy's linear ``F x + B u``): the controls
  between two epochs are applied one step at a time with the log's motion model (bicycle or
  unicycle), linearised at the predicted mean. Only the vehicle rows and columns of P change, so
  the prediction uses the block structure: ``P_vv <- Phi P_vv Phi^T + Sigma``, ``P_vm <- Phi P_vm``,
  where ``Phi`` is the product of the per-step Jacobians and ``Sigma`` the propagated control noise
  (see :func:`datasets.se2.integrate`). This equals the step-by-step full-state prediction
  ``F P F^T + G Q G^T`` exactly (the linearisation points depend on the mean only).
* Update: filterpy's ``update`` (Joseph form) one observation at a time, with a measurement
  Jacobian that is zero except in the vehicle and the landmark's columns, and a residual that wraps
  the bearing; the heading is wrapped after each update. NIS ``y^T S^-1 y`` (2 dof) is recorded per
  update.
* Augmentation on a landmark's first sighting (Bailey's ``add_feature``): ``m = g(x_v, z)``,
  ``P_mm = G_v P_vv G_v^T + G_z R G_z^T``, ``P_mx = G_v P_vx`` (full cross-covariance with the whole
  state). Within one scan, the observations of mapped landmarks are used first, then new landmarks
  are added (as in Bailey's ``ekfslam_sim``).

The start pose is known exactly (``P = 0`` at step 0).

Unknown association (``"nn"`` / ``"jcbb"``): at each scan every observation is paired against every
landmark in the state (confirmed or provisional) at the predicted state, by greedy nearest neighbour
or by JCBB, inside the chi-square gate ``gate_probability`` (2 dof); the pairs update the filter one
at a time, then:

* an unpaired observation whose Mahalanobis distance to *every* landmark exceeds the wider
  new-landmark gate (``new_landmark_probability``, 0.9999 by default) starts a new, **provisional**
  landmark (augmented like a first sighting, with an internal id: 0, 1, 2, ... in order of
  creation); an unpaired observation inside it (it lost to another observation, JCBB left it out,
  or it fell just outside the association gate, as 1 % of the right pairs do at 0.99) is treated as
  clutter. (With one gate for both, every such 1 % observation would duplicate its landmark.)
* a provisional landmark is **confirmed** when it has been paired ``confirm_hits`` times in all
  (its creating observation counts as the first; 2 = "seen twice before kept"); one not confirmed
  within ``confirm_scans`` scans after its creation is removed from the state (its rows and columns
  dropped, which is exact marginalisation) and its observations count as clutter. Clutter is uniform
  over the field of view, so two false returns rarely fall inside one gate on consecutive scans.

The estimate's landmarks are the confirmed ones with their internal ids, and ``obs_assoc`` gives
every observation's landmark (an index into them) or -1 (clutter, or a landmark later removed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from datasets import (
    ConfigError,
    Estimate,
    Log,
    config_dict,
    inverse_observe,
    inverse_observe_jacobians,
    observe,
    observe_jacobians,
    wrap_angle,
)
from datasets.errors import require_positive
from datasets.se2 import compose, compose_jacobians, integrate, integrate_segments, is_equivariant, rot_block

from . import association as assoc_mod
from .odometry import epoch_bounds

ASSOCIATION_MODES = ("known", "nn", "jcbb")


def residual_rb(a, b):
    """Range-bearing innovation a - b with the bearing wrapped to [-pi, pi)."""
    return np.array([a[0] - b[0], wrap_angle(a[1] - b[1])])


class SlamEKF(ExtendedKalmanFilter):
    """filterpy's EKF with a nonlinear, block-structured SLAM prediction and state augmentation."""

    def __init__(self, pose, model, Q, R):
        super().__init__(dim_x=3, dim_z=2)
        self.model = model
        self.Q_u = np.asarray(Q, dtype=float)  # control covariance per step (2, 2)
        self.R = np.asarray(R, dtype=float)
        self.x = np.asarray(pose, dtype=float).copy()  # 1-D state throughout
        self.P = np.zeros((3, 3))
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self.slot = {}  # landmark id -> index of its x coordinate in the state
        self._Phi = np.eye(3)
        self._Sigma = np.zeros((3, 3))

    # ---------------------------------------------------------------- prediction
    def predict_x(self, u=0, Q=None):
        """Nonlinear mean prediction over the control steps ``u`` (n, c); keeps Phi and Sigma. ``Q``: the
        steps' own control covariances (n, c, c) (se2_increment), else ``Q_u`` for every step."""
        pose, self._Phi, self._Sigma = integrate(self.model, self.x[:3], u, self.Q_u if Q is None else Q)
        self.x[:3] = pose

    def predict_relative(self, delta, cov_rel):
        """Mean and Phi, Sigma from a relative motion precomputed from the identity pose.

        For a motion model that commutes with rigid motions (checked by the caller), integrating the
        controls from the current mean equals composing the mean with ``delta`` (the same controls
        integrated from the identity), the product of the per-step Jacobians is the Jacobian of that
        composition, and the propagated noise is ``A cov_rel A^T`` with ``A = blockdiag(R(phi), 1)``.
        """
        pose = self.x[:3]
        self._Phi = compose_jacobians(pose, delta)[0]
        A = rot_block(pose[2])
        self._Sigma = A @ cov_rel @ A.T
        self.x[:3] = compose(pose, delta)

    def predict(self, u=0, relative=None, Q=None):
        """Predict over the controls ``u`` (n, 2) (or one control (2,)) using P's block structure.

        ``relative = (delta, cov_rel)``: the same controls already integrated from the identity
        (:meth:`predict_relative`), which is exact for equivariant models and avoids a per-step loop.
        """
        if relative is None:
            self.predict_x(u, Q)
        else:
            self.predict_relative(*relative)
        Phi, P = self._Phi, self.P
        P[:3, :3] = Phi @ P[:3, :3] @ Phi.T + self._Sigma
        if self.dim_x > 3:
            P[:3, 3:] = Phi @ P[:3, 3:]
            P[3:, :3] = P[:3, 3:].T
        self.x_prior = self.x.copy()
        self.P_prior = P.copy()

    # ---------------------------------------------------------------- update
    def h_jacobian(self, x, i):
        H = np.zeros((2, self.dim_x))
        Hv, Hl = observe_jacobians(x[:3], x[i:i + 2])
        H[:, :3] = Hv
        H[:, i:i + 2] = Hl
        return H

    @staticmethod
    def hx(x, i):
        return observe(x[:3], x[i:i + 2])

    def update_landmark(self, z, landmark_id) -> float:
        """filterpy update with one range-bearing measurement of a mapped landmark; returns its NIS."""
        i = self.slot[landmark_id]
        self.update(np.asarray(z, dtype=float), self.h_jacobian, self.hx, args=(i,), hx_args=(i,),
                    residual=residual_rb)
        self.x[2] = wrap_angle(self.x[2])
        self.x_post[2] = self.x[2]
        # Joseph form keeps P positive semi-definite only if P stays symmetric; rounding makes it drift
        # slowly and the drift compounds over thousands of updates, so symmetrise.
        self.P = 0.5 * (self.P + self.P.T)
        self.P_post = self.P.copy()
        y = self.y
        return float(y @ self.SI @ y)

    # ---------------------------------------------------------------- augmentation
    def augment(self, z, landmark_id) -> None:
        """Add a landmark from its first measurement with the full cross-covariance."""
        z = np.asarray(z, dtype=float)
        n = self.dim_x
        xv = self.x[:3]
        Gv, Gz = inverse_observe_jacobians(xv, z)
        m = inverse_observe(xv, z)
        P = np.empty((n + 2, n + 2))
        P[:n, :n] = self.P
        Pmx = Gv @ self.P[:3, :]
        P[n:, :n] = Pmx
        P[:n, n:] = Pmx.T
        P[n:, n:] = Gv @ self.P[:3, :3] @ Gv.T + Gz @ self.R @ Gz.T
        self._grow_state(np.concatenate([self.x, m]), P)
        self.slot[landmark_id] = n

    def _grow_state(self, x, P) -> None:
        """Adopt a state of another size. filterpy's ``ExtendedKalmanFilter`` sizes its work matrices at
        construction (``dim_x``, the identity ``_I``, ``F``, ``Q``, the gain ``K``, the prior/posterior
        copies); this is the one place that resizes them to ``x``."""
        n = x.shape[0]
        self.x = x
        self.P = P
        self.dim_x = n
        self._I = np.eye(n)
        self.F = np.eye(n)
        self.Q = np.zeros((n, n))
        self.K = np.zeros((n, self.dim_z))
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()

    def remove(self, landmark_id) -> None:
        """Drop a landmark from the state (marginalise it out: delete its rows and columns)."""
        i = self.slot.pop(landmark_id)
        keep = np.r_[0:i, i + 2:self.dim_x]
        for k, s in self.slot.items():
            if s > i:
                self.slot[k] = s - 2
        self._grow_state(self.x[keep], self.P[np.ix_(keep, keep)])


@dataclass(frozen=True)
class EKFSLAM:
    """EKF-SLAM (filterpy).

    ``sensor_noise_scale`` / ``motion_noise_scale`` multiply the sigmas the filter assumes (the log's
    ``assumed_noise``): 1 for an honest filter, e.g. 0.1 to tell it the sensor is 10x more precise
    than it is (a negative control for consistency checks). ``composed_prediction``: integrate each
    inter-epoch segment once from the identity and compose (exact for motion models that commute
    with rigid motions, checked at run time; the faster one, docs/measurements.md); False integrates
    step by step from the current mean.

    ``association``: "known" (the log's ids), "nn" or "jcbb" (see the module docstring, with
    ``gate_probability``, ``new_landmark_probability``, ``confirm_hits``, ``confirm_scans`` and
    ``jcbb_max_nodes``). With "known" the association parameters are left out of the recorded
    configuration (and so of its hash)."""

    sensor_noise_scale: float = 1.0
    motion_noise_scale: float = 1.0
    composed_prediction: bool = True
    association: str = "known"
    gate_probability: float = field(default=0.99, metadata={"association": True})
    new_landmark_probability: float = field(default=0.9999, metadata={"association": True})
    confirm_hits: int = field(default=2, metadata={"association": True})
    confirm_scans: int = field(default=5, metadata={"association": True})
    jcbb_max_nodes: int = field(default=20000, metadata={"association": True})

    def __post_init__(self):
        require_positive(self.sensor_noise_scale, "sensor_noise_scale")
        require_positive(self.motion_noise_scale, "motion_noise_scale")
        if not isinstance(self.composed_prediction, bool):
            raise ConfigError(f"must be true or false, got {self.composed_prediction!r}", field="composed_prediction")
        if self.association not in ASSOCIATION_MODES:
            raise ConfigError(f"must be one of {', '.join(ASSOCIATION_MODES)} for the EKF, got {self.association!r}",
                              field="association")
        for name in ("gate_probability", "new_landmark_probability"):
            gp = getattr(self, name)
            if not (isinstance(gp, int | float) and not isinstance(gp, bool) and 0 < gp < 1):
                raise ConfigError(f"must be a probability in (0, 1), got {gp!r}", field=name)
        if self.new_landmark_probability < self.gate_probability:
            raise ConfigError(f"must be at least gate_probability ({self.gate_probability}), got "
                              f"{self.new_landmark_probability!r}", field="new_landmark_probability")
        for name in ("confirm_hits", "confirm_scans", "jcbb_max_nodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"must be a positive integer, got {v!r}", field=name)

    def _filter(self, log: Log):
        """The filter at the start pose, a ``predict(e, k0, k1)`` from epoch e (step k0) to step k1, and
        the composed segments (None when integrating step by step)."""
        noise = log.assumed_noise.scaled(self.motion_noise_scale, self.sensor_noise_scale)
        # the control covariance: the noise's Q, or each step's own (se2_increment), scaled likewise
        Q = noise.Q if log.control_cov is None else log.control_cov * self.motion_noise_scale**2
        per_step = Q.ndim == 3
        ekf = SlamEKF(log.start_pose, log.motion_model, Q[0] if per_step else Q, noise.R)
        # the relative motion of every inter-epoch segment, integrated from the identity at once; used
        # when the model commutes with rigid motions (both of ours do), else integrate step by step
        relative = None
        if self.composed_prediction and is_equivariant(log.motion_model, log.controls):
            relative = integrate_segments(log.motion_model, log.controls, epoch_bounds(log), Q)

        def predict(e, k, k1):
            if relative is None:
                ekf.predict(log.controls[k:k1], Q=Q[k:k1] if per_step else None)
            else:
                ekf.predict(relative=(relative[0][e], relative[1][e]))

        return ekf, predict, relative

    def run(self, log: Log, rng=None) -> Estimate:  # rng unused: the EKF is deterministic
        if self.association != "known":
            return self._run_unknown(log)
        t0 = time.perf_counter()
        ekf, predict, relative = self._filter(log)
        epochs = log.epochs
        K = len(epochs)
        slices = log.obs_slices()
        z_all = log.obs_z
        lm_all = log.obs_landmark
        pose_mean = np.empty((K, 3))
        pose_cov = np.empty((K, 3, 3))
        nis_step, nis_value = [], []

        def update(o, k):
            nis_value.append(ekf.update_landmark(z_all[o], int(lm_all[o])))
            nis_step.append(k)

        for e, k in enumerate(epochs):
            k = int(k)
            sl = slices.get(k)
            if sl is not None:
                new = []
                for o in range(sl.start, sl.stop):
                    if lm_all[o] < 0:  # a false return: known association knows it is one
                        continue
                    if int(lm_all[o]) in ekf.slot:
                        update(o, k)
                    else:
                        new.append(o)
                for o in new:  # new landmarks after the updates; a repeat within the scan updates
                    if int(lm_all[o]) in ekf.slot:
                        update(o, k)
                    else:
                        ekf.augment(z_all[o], int(lm_all[o]))
            pose_mean[e] = ekf.x[:3]
            pose_cov[e] = ekf.P[:3, :3]
            if e + 1 < K:
                predict(e, k, int(epochs[e + 1]))

        ids = np.array(sorted(ekf.slot), dtype=np.int64)
        return self._estimate(log, ekf, ids, epochs, pose_mean, pose_cov, nis_step, nis_value, t0,
                              {"prediction": "step-by-step" if relative is None else "composed segments"})

    def _estimate(self, log, ekf, ids, epochs, pose_mean, pose_cov, nis_step, nis_value, t0, info,
                  obs_assoc=None) -> Estimate:
        """The estimate of a finished run: the map of landmarks ``ids`` read from the state, the info."""
        lm_mean = np.empty((len(ids), 2))
        lm_cov = np.empty((len(ids), 2, 2))
        for j, i in enumerate(ids):
            s = ekf.slot[int(i)]
            lm_mean[j] = ekf.x[s:s + 2]
            lm_cov[j] = ekf.P[s:s + 2, s:s + 2]
        info = {"n_updates": len(nis_step), "n_landmarks": len(ids), "state_dim": int(ekf.dim_x),
                "motion_model": log.motion_model.name, **info}
        return Estimate(
            estimator="ekf",
            config=config_dict(self),
            log_sha256=log.sha256,
            epochs=np.asarray(epochs, dtype=np.int64).copy(),
            pose_mean=pose_mean,
            pose_cov=pose_cov,
            landmark_ids=ids,
            landmark_mean=lm_mean,
            landmark_cov=lm_cov,
            ess=np.ones(len(epochs)),
            wall_time_s=time.perf_counter() - t0,
            n_resamples=0,
            nis_step=np.asarray(nis_step, dtype=np.int64),
            nis_value=np.asarray(nis_value, dtype=float),
            obs_assoc=obs_assoc,
            info=info,
        )

    # ------------------------------------------------------------------ unknown association
    def _run_unknown(self, log: Log) -> Estimate:
        """EKF-SLAM that associates every scan itself ("nn" / "jcbb"; see the module docstring)."""
        t0 = time.perf_counter()
        ekf, predict, relative = self._filter(log)
        R = ekf.R
        epochs = log.epochs
        K = len(epochs)
        slices = log.obs_slices()
        z_all = log.obs_z
        obs_lm = np.full(len(z_all), -1, dtype=np.int64)  # internal landmark id per observation
        g_new = assoc_mod.gate(self.new_landmark_probability)
        hits: dict[int, int] = {}  # provisional landmark -> times paired so far
        born: dict[int, int] = {}  # provisional landmark -> scan index of its creation
        confirmed: set[int] = set()
        next_id = 0
        n_clutter = n_removed = jcbb_nodes = jcbb_cut = 0
        pose_mean = np.empty((K, 3))
        pose_cov = np.empty((K, 3, 3))
        nis_step, nis_value = [], []

        for e, k in enumerate(epochs):
            k = int(k)
            sl = slices.get(k)
            if sl is not None:
                ids = list(ekf.slot)
                c = assoc_mod.candidates(ekf.x, ekf.P, R, z_all[sl], [ekf.slot[i] for i in ids])
                if self.association == "nn":
                    a = assoc_mod.nearest_neighbour(c, self.gate_probability)
                else:
                    res = assoc_mod.jcbb(c, ekf.P, R, self.gate_probability, self.jcbb_max_nodes)
                    a = res.assoc
                    jcbb_nodes += res.nodes
                    jcbb_cut += not res.complete
                new = []
                for i, o in enumerate(range(sl.start, sl.stop)):
                    if a[i] >= 0:
                        lid = ids[int(a[i])]
                        nis_value.append(ekf.update_landmark(z_all[o], lid))
                        nis_step.append(k)
                        obs_lm[o] = lid
                        if lid not in confirmed:
                            hits[lid] += 1
                            if hits[lid] >= self.confirm_hits:
                                confirmed.add(lid)
                                del hits[lid], born[lid]
                    elif c.d2.shape[1] == 0 or not np.any(c.d2[i] <= g_new):
                        new.append(o)
                    else:
                        n_clutter += 1
                for o in new:
                    lid = next_id
                    next_id += 1
                    ekf.augment(z_all[o], lid)
                    obs_lm[o] = lid
                    if self.confirm_hits <= 1:
                        confirmed.add(lid)
                    else:
                        hits[lid], born[lid] = 1, e
                for lid in [i for i, b in born.items() if e - b >= self.confirm_scans]:
                    ekf.remove(lid)
                    del hits[lid], born[lid]
                    n_removed += 1
            pose_mean[e] = ekf.x[:3]
            pose_cov[e] = ekf.P[:3, :3]
            if e + 1 < K:
                predict(e, k, int(epochs[e + 1]))

        ids = np.array(sorted(confirmed), dtype=np.int64)
        index = {int(i): j for j, i in enumerate(ids)}
        obs_assoc = np.array([index.get(int(i), -1) for i in obs_lm], dtype=np.int64)
        info = {"prediction": "step-by-step" if relative is None else "composed segments",
                "association": self.association, "n_clutter": int((obs_assoc < 0).sum()),
                "n_gated_unpaired": n_clutter, "n_provisional_removed": n_removed,
                "n_provisional_left": len(born)}
        if self.association == "jcbb":
            info.update(jcbb_nodes=jcbb_nodes, jcbb_scans_cut=jcbb_cut)
        return self._estimate(log, ekf, ids, epochs, pose_mean, pose_cov, nis_step, nis_value, t0, info, obs_assoc)
