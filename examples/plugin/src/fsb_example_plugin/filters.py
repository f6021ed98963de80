"""Dead reckoning from jittered controls: a deliberately simple estimator to show the plugin contract.

The contract (docs/plugins.md): a frozen dataclass whose fields are the configuration (they are
hashed, with the estimator's name, into the config hash that keys its random stream), and
``run(log, rng) -> Estimate`` using only ``rng`` for randomness. The estimate reports a pose (and its
covariance) at every step of ``log.epochs``; the suite scores it like a built-in.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from datasets import Estimate, Log


@dataclass(frozen=True)
class JitteredDeadReckoning:
    """Integrate the controls, each perturbed by ``jitter`` times the assumed control noise; the pose
    covariance grows by the assumed control covariance times ``1 + jitter**2`` per step (first order)."""

    jitter: float = 0.5

    def __post_init__(self):
        if not (isinstance(self.jitter, int | float) and 0 <= self.jitter < 10):
            raise ValueError(f"jitter must be in [0, 10), got {self.jitter!r}")

    def run(self, log: Log, rng: np.random.Generator) -> Estimate:
        t0 = time.perf_counter()
        model = log.motion_model
        u = log.controls.copy()
        if log.control_cov is None:  # bicycle / unicycle: independent speed and steering noise
            sig = np.sqrt(np.diag(log.assumed_noise.Q))
            u = u + self.jitter * sig * rng.standard_normal(u.shape)
        poses = np.empty((log.n_steps + 1, 3))
        poses[0] = log.start_pose
        for k in range(log.n_steps):
            poses[k + 1] = model.step(poses[k], u[k])
        F, G = model.jacobians(poses[:-1], u)
        Q = log.control_covariance * (1 + self.jitter**2)
        P, covs, want = np.zeros((3, 3)), [], set(log.epochs.tolist())
        for k in range(log.n_steps + 1):
            if k in want:
                covs.append(P.copy())
            if k < log.n_steps:
                Qk = Q if Q.ndim == 2 else Q[k]
                P = F[k] @ P @ F[k].T + G[k] @ Qk @ G[k].T
        e = log.epochs
        return Estimate(estimator="jittered_dr", config=asdict(self), log_sha256=log.sha256, epochs=e.copy(),
                        pose_mean=poses[e], pose_cov=np.array(covs), landmark_ids=np.zeros(0, dtype=np.int64),
                        landmark_mean=np.zeros((0, 2)), landmark_cov=np.zeros((0, 2, 2)), ess=np.ones(len(e)),
                        wall_time_s=time.perf_counter() - t0)
