"""The dense particle maps of FastSLAM before the copy-on-write tree, kept as a test reference.

Until the map tree (``fastslam/maps.py``) every particle's map was a dense array: landmark means
(M, N, 2), packed covariances (M, N, 3) and one ``seen`` mask (N,) for all particles, resampled by
copying rows, with landmarks updated observation by observation. This module is that code,
verbatim (the landmark update and initialisation, both filters' ``scan``, resampling and the map
moments), grafted onto the current run classes, which share everything else (motion, draws,
moments of the poses): the current filters must reproduce it on the same logs and seeds.
"""

from __future__ import annotations

import math

import numpy as np

from datasets import wrap_angle
from fastslam.fastslam1 import _FS1Run
from fastslam.fastslam2 import LOG2PI, _FS2Run, chol3, gauss3_logpdf_chol
from fastslam.landmark import gauss_loglik, innovation_cov, predict_observation


def landmark_update(pose, lm_mean, lm_cov, j, z, R):
    """EKF update of landmark j in every particle from the particle's pose (in place, Joseph form).

    Returns (loglik (M,), vr, vb, s00, s01, s11): log N(innovation; 0, S) with
    S = H_l P H_l^T + R at the particle's pose, and the innovation and S themselves.
    """
    x, y, phi = pose[:, 0], pose[:, 1], pose[:, 2]
    mx, my = lm_mean[:, j, 0], lm_mean[:, j, 1]
    P = lm_cov[:, j]
    p00, p01, p11 = P[:, 0], P[:, 1], P[:, 2]
    d, bearing, a, b, c, e = predict_observation(x, y, phi, mx, my)
    vr = z[0] - d
    vb = wrap_angle(z[1] - bearing)
    s00, s01, s11, t00, t01, t10, t11 = innovation_cov(a, b, c, e, p00, p01, p11, R)
    ll, i00, i01, i11 = gauss_loglik(vr, vb, s00, s01, s11)
    # gain K = P H^T S^-1
    k00 = t00 * i00 + t01 * i01
    k01 = t00 * i01 + t01 * i11
    k10 = t10 * i00 + t11 * i01
    k11 = t10 * i01 + t11 * i11
    new_mx = mx + k00 * vr + k01 * vb
    new_my = my + k10 * vr + k11 * vb
    # Joseph form: A P A^T + K R K^T with A = I - K H
    a00 = 1.0 - (k00 * a + k01 * c)
    a01 = -(k00 * b + k01 * e)
    a10 = -(k10 * a + k11 * c)
    a11 = 1.0 - (k10 * b + k11 * e)
    ap00 = a00 * p00 + a01 * p01
    ap01 = a00 * p01 + a01 * p11
    ap10 = a10 * p00 + a11 * p01
    ap11 = a10 * p01 + a11 * p11
    r00, r01, r11 = R[0, 0], R[0, 1], R[1, 1]
    kr00 = k00 * r00 + k01 * r01
    kr01 = k00 * r01 + k01 * r11
    kr10 = k10 * r00 + k11 * r01
    kr11 = k10 * r01 + k11 * r11
    n00 = ap00 * a00 + ap01 * a01 + kr00 * k00 + kr01 * k01
    n01 = ap00 * a10 + ap01 * a11 + kr00 * k10 + kr01 * k11
    n11 = ap10 * a10 + ap11 * a11 + kr10 * k10 + kr11 * k11
    lm_mean[:, j, 0] = new_mx
    lm_mean[:, j, 1] = new_my
    P[:, 0] = n00
    P[:, 1] = n01
    P[:, 2] = n11
    return ll, vr, vb, s00, s01, s11


def landmark_init(pose, lm_mean, lm_cov, j, z, R) -> None:
    """Initialise landmark j in every particle: m = inverse_observe(pose, z), P = G_z R G_z^T."""
    x, y, phi = pose[:, 0], pose[:, 1], pose[:, 2]
    r = z[0]
    ang = phi + z[1]
    c = np.cos(ang)
    s = np.sin(ang)
    lm_mean[:, j, 0] = x + r * c
    lm_mean[:, j, 1] = y + r * s
    # G_z = [[c, -r s], [s, r c]]
    r00, r01, r11 = R[0, 0], R[0, 1], R[1, 1]
    rs = r * s
    rc = r * c
    g00 = c * r00 - rs * r01
    g01 = c * r01 - rs * r11
    g10 = s * r00 + rc * r01
    g11 = s * r01 + rc * r11
    lm_cov[:, j, 0] = g00 * c - g01 * rs
    lm_cov[:, j, 1] = g00 * s + g01 * rc
    lm_cov[:, j, 2] = g10 * s + g11 * rc


def map_moments(w, lm_mean, lm_cov, seen):
    """Weighted mixture moments of each seen landmark: (index (L,), mean (L, 2), cov (L, 2, 2))."""
    idx = np.flatnonzero(seen)
    mu = lm_mean[:, idx]  # (M, L, 2)
    pc = lm_cov[:, idx]  # (M, L, 3)
    mean = np.tensordot(w, mu, axes=1)  # (L, 2)
    dev = mu - mean
    packed = np.tensordot(w, pc, axes=1)  # (L, 3)
    cov = np.empty((idx.size, 2, 2))
    cov[:, 0, 0] = packed[:, 0] + np.tensordot(w, dev[..., 0] ** 2, axes=1)
    cov[:, 0, 1] = packed[:, 1] + np.tensordot(w, dev[..., 0] * dev[..., 1], axes=1)
    cov[:, 1, 0] = cov[:, 0, 1]
    cov[:, 1, 1] = packed[:, 2] + np.tensordot(w, dev[..., 1] ** 2, axes=1)
    return idx, mean, cov


class _DenseMaps:
    def kernels(self):  # the reference's own scan and resampling always run (never the compiled loop)
        return None

    def _dense_init(self):
        self.lm_mean = np.zeros((self.M, self.N, 2))
        self.lm_cov = np.zeros((self.M, self.N, 3))
        self.seen = np.zeros(self.N, dtype=bool)

    def resample(self) -> None:
        idx = self.resampler(self.w, self.resample_rng)
        self.pose = self.pose[idx]
        self.lm_mean = self.lm_mean[idx]
        self.lm_cov = self.lm_cov[idx]
        self.resample_extra(idx)
        self.logw.fill(-math.log(self.M))
        self.w = np.full(self.M, 1.0 / self.M)
        self.n_resamples += 1

    def map_estimate(self):
        return map_moments(self.w, self.lm_mean, self.lm_cov, self.seen)


class DenseFS1Run(_DenseMaps, _FS1Run):
    def __init__(self, cfg, log, rng):
        super().__init__(cfg, log, rng)
        self._dense_init()

    def scan(self, k, lm_idx, z):
        seen, R = self.seen, self.R
        for j, zj in zip(lm_idx.tolist(), z, strict=True):
            if seen[j]:
                ll, vr, vb, s00, s01, s11 = landmark_update(self.pose, self.lm_mean, self.lm_cov, j, zj, R)
                self.record_nis(k, vr, vb, s00, s01, s11)
                self.logw += ll
                self.n_updates += 1
            else:
                landmark_init(self.pose, self.lm_mean, self.lm_cov, j, zj, R)
                seen[j] = True
                self.n_inits += 1


class DenseFS2Run(_DenseMaps, _FS2Run):
    def __init__(self, cfg, log, rng):
        super().__init__(cfg, log, rng)
        self._dense_init()

    def scan(self, k, lm_idx, z):
        cfg, R, seen = self.cfg, self.R, self.seen
        lm_list = lm_idx.tolist()
        known = [seen[j] for j in lm_list]
        Pv = self.Pv  # symmetric: propagate() keeps it so
        xv = self.pose.copy()
        ratio = cfg.weighting == "ratio" or not cfg.proposal
        if ratio and cfg.proposal:
            xv0 = xv.copy()
            Pv0 = Pv.copy()
        for j, zj, kn in zip(lm_list, z, known, strict=True):
            if not kn:
                continue
            x, y, phi = xv[:, 0], xv[:, 1], xv[:, 2]
            P = self.lm_cov[:, j]
            d, bearing, a, b, c, e = predict_observation(x, y, phi, self.lm_mean[:, j, 0], self.lm_mean[:, j, 1])
            vr = zj[0] - d
            vb = wrap_angle(zj[1] - bearing)
            f00, f01, f11 = innovation_cov(a, b, c, e, P[:, 0], P[:, 1], P[:, 2], R)[:3]
            # u0 = P_v h0^T, u1 = P_v h1^T with h0 = (-a, -b, 0), h1 = (-c, -e, -1)
            u0 = -(Pv[:, :, 0] * a[:, None] + Pv[:, :, 1] * b[:, None])
            u1 = -(Pv[:, :, 0] * c[:, None] + Pv[:, :, 1] * e[:, None] + Pv[:, :, 2])
            s00 = f00 - (a * u0[:, 0] + b * u0[:, 1])
            s01 = f01 - (a * u1[:, 0] + b * u1[:, 1])
            s11 = f11 - (c * u1[:, 0] + e * u1[:, 1] + u1[:, 2])
            self.record_nis(k, vr, vb, s00, s01, s11)
            ll, i00, i01, i11 = gauss_loglik(vr, vb, s00, s01, s11)
            if not ratio:
                self.logw += ll
            if not cfg.proposal:
                continue
            kr = u0 * i00[:, None] + u1 * i01[:, None]  # K[:, :, 0]
            kb = u0 * i01[:, None] + u1 * i11[:, None]  # K[:, :, 1]
            xv += kr * vr[:, None] + kb * vb[:, None]
            xv[:, 2] = wrap_angle(xv[:, 2])
            # Joseph form A P A^T + K S_f K^T, A = I - K H_v, evaluated with outer products:
            # A P = P - K (H_v P) = P - kr u0^T - kb u1^T; (A P) A^T = A P - (A P H_v^T) K^T;
            # K S_f K^T = (K S_f)[:, 0] kr^T + (K S_f)[:, 1] kb^T.
            AP = Pv - kr[:, :, None] * u0[:, None, :] - kb[:, :, None] * u1[:, None, :]
            v0 = -(AP[:, :, 0] * a[:, None] + AP[:, :, 1] * b[:, None])  # (A P) h0^T
            v1 = -(AP[:, :, 0] * c[:, None] + AP[:, :, 1] * e[:, None] + AP[:, :, 2])  # (A P) h1^T
            ksf0 = kr * f00[:, None] + kb * f01[:, None]  # (K S_f)[:, :, 0]
            ksf1 = kr * f01[:, None] + kb * f11[:, None]
            Pv = AP + (ksf0 - v0)[:, :, None] * kr[:, None, :] + (ksf1 - v1)[:, :, None] * kb[:, None, :]
            Pv = 0.5 * (Pv + Pv.swapaxes(1, 2))
        # sample the pose from the proposal
        L = chol3(Pv)
        l00, l10, l11, l20, l21, l22 = L
        eps = self.normals.take(1)[0]  # (M, 3)
        e0, e1, e2 = eps[:, 0], eps[:, 1], eps[:, 2]
        xs = np.empty_like(xv)
        xs[:, 0] = xv[:, 0] + l00 * e0
        xs[:, 1] = xv[:, 1] + l10 * e0 + l11 * e1
        xs[:, 2] = wrap_angle(xv[:, 2] + l20 * e0 + l21 * e1 + l22 * e2)
        self.pose = xs
        like = np.zeros(self.M) if ratio else None
        for j, zj, kn in zip(lm_list, z, known, strict=True):
            if seen[j]:
                ll = landmark_update(xs, self.lm_mean, self.lm_cov, j, zj, R)[0]
                self.n_updates += 1
                if ratio and kn:
                    like += ll
            else:
                landmark_init(xs, self.lm_mean, self.lm_cov, j, zj, R)
                seen[j] = True
                self.n_inits += 1
        if ratio:
            self.logw += like
            if cfg.proposal:
                # prior / proposal at the sample; 1 where the propagated covariance is exactly zero
                L0 = chol3(Pv0)
                ok = (L0[0] > 0) & (L0[2] > 0) & (L0[5] > 0) & (l00 > 0) & (l11 > 0) & (l22 > 0)
                if ok.any():
                    dev = xs - xv0
                    dev[:, 2] = wrap_angle(dev[:, 2])
                    with np.errstate(divide="ignore", invalid="ignore"):
                        prior = gauss3_logpdf_chol(dev, L0)
                        prop = -0.5 * (e0 * e0 + e1 * e1 + e2 * e2) - np.log(l00 * l11 * l22) - 1.5 * LOG2PI
                    self.logw += np.where(ok, prior - prop, 0.0)
        self.Pv = np.zeros_like(Pv)
        self.pv_zero = True
