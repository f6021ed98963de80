"""Dead reckoning: integrate the logged controls from the known start, ignore every measurement.

The weakest sensible baseline (a SLAM estimator that does worse has a bug). The pose follows
``log.motion_model.step`` from ``log.start_pose``; its covariance propagates with the model's
Jacobians, ``P <- F P F^T + G_u Q G_u^T`` with ``Q = log.assumed_noise.Q``, starting from zero (the
start pose is known). No map is reported. Deterministic: the random generator is not used.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from datasets import Estimate, Log
from datasets.errors import require_positive


@dataclass(frozen=True)
class DeadReckoning:
    """Integrate the controls; ``q_scale`` multiplies the assumed control covariance."""

    q_scale: float = 1.0

    def __post_init__(self):
        require_positive(self.q_scale, "q_scale")

    def run(self, log: Log, rng: np.random.Generator | None = None) -> Estimate:
        t0 = time.perf_counter()
        model = log.motion_model
        T = log.n_steps
        poses = np.empty((T + 1, 3))
        poses[0] = log.start_pose
        for k in range(T):
            poses[k + 1] = model.step(poses[k], log.controls[k])
        # Jacobians at every step at once (the models are vectorised over leading dimensions)
        F, Gu = model.jacobians(poses[:-1], log.controls)
        Q = log.control_covariance  # (c, c), or per step (T, c, c) for se2_increment
        Qd = np.einsum("kij,jl,kml->kim" if Q.ndim == 2 else "kij,kjl,kml->kim", Gu, self.q_scale * Q, Gu)
        epochs = log.epochs
        want = np.zeros(T + 1, dtype=bool)
        want[epochs] = True
        covs = np.empty((len(epochs), 3, 3))
        P = np.zeros((3, 3))
        j = 0
        for k in range(T + 1):
            if want[k]:
                covs[j] = P
                j += 1
            if k < T:
                P = F[k] @ P @ F[k].T + Qd[k]
                P = 0.5 * (P + P.T)
        return Estimate(
            estimator="deadreckoning",
            config=asdict(self),
            log_sha256=log.sha256,
            epochs=epochs.copy(),
            pose_mean=poses[epochs],
            pose_cov=covs,
            landmark_ids=np.zeros(0, dtype=np.int64),
            landmark_mean=np.zeros((0, 2)),
            landmark_cov=np.zeros((0, 2, 2)),
            ess=np.ones(len(epochs)),
            wall_time_s=time.perf_counter() - t0,
            n_resamples=0,
        )
