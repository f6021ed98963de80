"""The vectorised filters against a plain per-particle loop written here from the equations.

The reference uses the datasets models (``observe``, ``observe_jacobians``, ``inverse_observe``,
``inverse_observe_jacobians``, the log's motion model) and 2x2 / 3x3 matrix algebra particle by
particle, and consumes the random draws documented in the filter modules one vector at a time:
``motion, resample = rng.spawn(2)``; FastSLAM 1.0 draws 2 standard normals per particle per control
step, FastSLAM 2.0 draws 3 per particle per scan; resampling uses the same scheme functions (tested
on their own in test_resampling.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from datasets import (
    circular_mean,
    inverse_observe,
    inverse_observe_jacobians,
    observe,
    observe_jacobians,
    wrap_angle,
)
from fastslam import FastSLAM1, FastSLAM2
from fastslam.resampling import get_resampler


def _logpdf(v, S):
    sol = np.linalg.solve(S, v)
    return float(-0.5 * v @ sol - 0.5 * math.log(np.linalg.det(S)) - 0.5 * len(v) * math.log(2 * math.pi))


class _Particle:
    def __init__(self, pose):
        self.x = np.array(pose, dtype=float)
        self.P = np.zeros((3, 3))
        self.lm = {}  # j -> [mean (2,), cov (2, 2)]

    def copy(self):
        p = _Particle(self.x)
        p.P = self.P.copy()
        p.lm = {j: [m.copy(), c.copy()] for j, (m, c) in self.lm.items()}
        return p


def _innovation(part, j, z, R):
    """The innovation v of ``z`` at landmark ``j`` from the particle's pose, the Jacobians (Hv, Hl) and
    the landmark's part of the innovation covariance, Hl P Hl^T + R."""
    m, P = part.lm[j]
    zhat = observe(part.x, m)
    Hv, Hl = observe_jacobians(part.x, m)
    v = z - zhat
    v[1] = wrap_angle(v[1])
    return v, Hv, Hl, Hl @ P @ Hl.T + R


def _ekf(part, j, z, R):
    """FastSLAM 1.0 landmark update from the particle's pose; returns (log-likelihood, v, S)."""
    m, P = part.lm[j]
    v, _, Hl, S = _innovation(part, j, z, R)
    K = P @ Hl.T @ np.linalg.inv(S)
    A = np.eye(2) - K @ Hl
    part.lm[j] = [m + K @ v, A @ P @ A.T + K @ R @ K.T]
    return _logpdf(v, S), v, S


def _init(part, j, z, R):
    _, Gz = inverse_observe_jacobians(part.x, z)
    part.lm[j] = [inverse_observe(part.x, z), Gz @ R @ Gz.T]


def _nis(w, vs, Ss):
    vbar = sum(wi * v for wi, v in zip(w, vs, strict=True))
    C = sum(wi * (S + np.outer(v - vbar, v - vbar)) for wi, v, S in zip(w, vs, Ss, strict=True))
    return float(vbar @ np.linalg.solve(C, vbar))


def _moments(w, parts, with_cov):
    xs = np.array([p.x for p in parts])
    mean = np.array([w @ xs[:, 0], w @ xs[:, 1], circular_mean(xs[:, 2], w)])
    cov = np.zeros((3, 3))
    for wi, p in zip(w, parts, strict=True):
        d = p.x - mean
        d[2] = wrap_angle(d[2])
        cov += wi * np.outer(d, d)
        if with_cov:
            cov += wi * p.P
    return mean, cov


def _chol(P):
    if not np.any(P):
        return np.zeros((3, 3))
    return np.linalg.cholesky(P)


def oracle(log, cfg, rng, fs2: bool):
    M = cfg.n_particles
    motion, res = rng.spawn(2)
    resampler = get_resampler(cfg.resampler)
    model = log.motion_model
    Q, R = log.assumed_noise.Q, log.assumed_noise.R
    LQ = np.linalg.cholesky(Q)
    parts = [_Particle(log.start_pose) for _ in range(M)]
    logw = np.full(M, -math.log(M))
    slices = log.obs_slices()
    lm_index, z_all = log.obs_landmark_index, log.obs_z
    epochs = set(log.epochs.tolist())
    out = {"pose_mean": [], "pose_cov": [], "ess": [], "nis": [], "n_resamples": 0}
    seen = set()
    weighting = getattr(cfg, "weighting", None)
    use_prop = getattr(cfg, "proposal", True)
    ratio = fs2 and (weighting == "ratio" or not use_prop)
    for k in range(log.n_steps + 1):
        scan = k % log.observe_every == 0
        if scan:
            sl = slices.get(k, slice(0, 0))
            obs = [(int(j), z_all[o]) for o, j in zip(range(sl.start, sl.stop), lm_index[sl], strict=True)]
            if not fs2:
                for j, z in obs:
                    if j in seen:
                        w = np.exp(logw - logsumexp(logw))
                        vs, Ss = [], []
                        for i, p in enumerate(parts):
                            ll, v, S = _ekf(p, j, z, R)
                            logw[i] += ll
                            vs.append(v)
                            Ss.append(S)
                        out["nis"].append(_nis(w, vs, Ss))
                    else:
                        for p in parts:
                            _init(p, j, z, R)
                        seen.add(j)
            else:
                known = [(j, z) for j, z in obs if j in seen]
                prior = [(p.x.copy(), p.P.copy()) for p in parts]
                for j, z in known:
                    w = np.exp(logw - logsumexp(logw))
                    vs, Ss = [], []
                    for i, p in enumerate(parts):
                        v, Hv, _, Sf = _innovation(p, j, z, R)
                        S = Hv @ p.P @ Hv.T + Sf
                        vs.append(v)
                        Ss.append(S)
                        if not ratio:
                            logw[i] += _logpdf(v, S)
                        if use_prop:
                            K = p.P @ Hv.T @ np.linalg.inv(S)
                            p.x = p.x + K @ v
                            p.x[2] = wrap_angle(p.x[2])
                            A = np.eye(3) - K @ Hv
                            p.P = A @ p.P @ A.T + K @ Sf @ K.T
                    out["nis"].append(_nis(w, vs, Ss))
                for i, p in enumerate(parts):
                    L = _chol(0.5 * (p.P + p.P.T))
                    e = motion.standard_normal(3)
                    xv, Pv = p.x.copy(), p.P.copy()
                    p.x = xv + L @ e
                    p.x[2] = wrap_angle(p.x[2])
                    like = 0.0
                    for j, z in obs:
                        if j in p.lm:
                            ll = _ekf(p, j, z, R)[0]
                            if any(j == jk for jk, _ in known):
                                like += ll
                        else:
                            _init(p, j, z, R)
                    if ratio:
                        logw[i] += like
                        x0, P0 = prior[i]
                        if use_prop and np.any(P0):
                            d0 = p.x - x0
                            d0[2] = wrap_angle(d0[2])
                            d1 = p.x - xv
                            d1[2] = wrap_angle(d1[2])
                            logw[i] += _logpdf(d0, P0) - _logpdf(d1, Pv)
                    p.P = np.zeros((3, 3))
                seen.update(j for j, _ in obs)
            logw -= logsumexp(logw)
        if k in epochs:
            w = np.exp(logw)
            ess = 1.0 / np.sum(w**2)
            mean, cov = _moments(w, parts, with_cov=fs2 and not scan)
            out["pose_mean"].append(mean)
            out["pose_cov"].append(cov)
            out["ess"].append(ess)
            if scan and ess < cfg.resample_threshold * M:
                idx = resampler(w, res)
                parts = [parts[i].copy() for i in idx]
                logw = np.full(M, -math.log(M))
                out["n_resamples"] += 1
        if k < log.n_steps:
            u0 = log.controls[k]
            for p in parts:
                if fs2:
                    F, G = model.jacobians(p.x, u0)
                    p.x = model.step(p.x, u0)
                    p.P = F @ p.P @ F.T + G @ Q @ G.T
                else:
                    p.x = model.step(p.x, u0 + LQ @ motion.standard_normal(2))
    w = np.exp(logw)
    ids = sorted(seen)
    out["landmark_mean"] = np.array([sum(wi * p.lm[j][0] for wi, p in zip(w, parts, strict=True)) for j in ids])
    covs = []
    for j, mj in zip(ids, out["landmark_mean"], strict=True):
        covs.append(sum(wi * (p.lm[j][1] + np.outer(p.lm[j][0] - mj, p.lm[j][0] - mj))
                        for wi, p in zip(w, parts, strict=True)))
    out["landmark_cov"] = np.array(covs)
    out["landmark_ids"] = log.landmark_ids[ids]
    return out


CASES = [
    ("fs1", FastSLAM1(n_particles=16)),
    ("fs1-residual", FastSLAM1(n_particles=12, resampler="residual", resample_threshold=0.9)),
    ("fs2-marginal", FastSLAM2(n_particles=16)),
    ("fs2-ratio", FastSLAM2(n_particles=16, weighting="ratio")),
    ("fs2-no-proposal", FastSLAM2(n_particles=12, proposal=False, resampler="stratified")),
]


@pytest.fixture(scope="module")
def short_log(log_small):
    return log_small.head(500)


@pytest.mark.parametrize("name,cfg", CASES, ids=[c[0] for c in CASES])
def test_vectorised_matches_per_particle_oracle(short_log, name, cfg):
    fs2 = isinstance(cfg, FastSLAM2)
    est = cfg.run(short_log, np.random.default_rng(5))
    ref = oracle(short_log, cfg, np.random.default_rng(5), fs2)
    assert est.n_resamples == ref["n_resamples"] > 0  # the comparison covers resampling
    assert len(ref["nis"]) > 20
    tol = {"rtol": 1e-9, "atol": 1e-9}
    np.testing.assert_allclose(est.pose_mean, np.array(ref["pose_mean"]), **tol)
    np.testing.assert_allclose(est.pose_cov, np.array(ref["pose_cov"]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.ess, ref["ess"], **tol)
    np.testing.assert_allclose(est.nis_value, ref["nis"], **tol)
    np.testing.assert_array_equal(est.landmark_ids, ref["landmark_ids"])
    np.testing.assert_allclose(est.landmark_mean, ref["landmark_mean"], **tol)
    np.testing.assert_allclose(est.landmark_cov, ref["landmark_cov"], rtol=1e-9, atol=1e-12)
