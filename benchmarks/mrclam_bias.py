"""MRCLAM's slow turn-rate error: a fit of it against the Vicon truth, and FastSLAM 2.0 carrying it per particle
(a prototype on the numpy path; not a filter option).

    nice -n 10 .venv/bin/python benchmarks/mrclam_bias.py [--data DIR] --fit | --fit-ml
    nice -n 10 .venv/bin/python benchmarks/mrclam_bias.py [--data DIR] [--robots 1 2 3 4 5] [--seeds 3] [--first-seed 0]
        [--sd-b 0.0097] [--tau-b 6.7] [--s0 0] [--sd-s 0] [--tau-s 30] [--sigma-g S] [--sampled]
        [--assoc known ml] [--particles 100] [--trace T0 T1]

**The fit** (``--fit``). With ``e`` the logged minus the true (Vicon) turn rate per 0.02 s step, the
heading error of dead reckoning over a window of T seconds is the sum of ``e dt`` over it. Its
variance over every (overlapping) window, robust (MAD x 1.4826 about the median, squared), at T = 0.2,
0.5, 1, 2, 5, 10, 20, 40, 60, 120 s, is fitted by least squares in log variance with the growth curve
of white noise plus a first-order Gauss-Markov (Ornstein-Uhlenbeck) turn-rate bias b and a constant
(the Vicon heading's jitter at the window ends)::

    var(T) = c0 + q T + 2 s^2 tau (T - tau (1 - exp(-T / tau)))

(q: the white part's heading variance per second; s: the bias's stationary standard deviation, rad/s;
tau: its time constant, s), per robot and pooled over the five (the mean of their curves); several
starting values of tau, the best kept. Printed: the curves and the fits.

``--fit-ml``: maximum likelihood instead, on the 1 s means of the turn-rate error pooled over the
robots, by a Kalman filter per robot: ``e_k = b_k + s_k w_k + n_k`` (w_k the logged turn rate's mean;
b, s Ornstein-Uhlenbeck about 0 and s0; n white), and the bias-only model (s = 0); Nelder-Mead on the
log parameters. Gaussian, so the heavy tails of the error weigh in (the growth-curve fit is robust).

**The filter** (every other invocation). FS2 (``fastslam.FastSLAM2``, numpy path) with a turn-rate
error state per particle, ``omega_true = omega_logged - (b + s omega_logged)``, b (bias) and s (scale)
each an Ornstein-Uhlenbeck process about its mean (0 and ``--s0``) with stationary standard deviation
``--sd-b`` / ``--sd-s`` and time constant ``--tau-b`` / ``--tau-s``. It is Rao-Blackwellised: each particle
keeps the Gaussian posterior (mean per particle, covariance shared) of (b, s) given its sampled pose
history, and FS2's proposal sees it:

* between scans (T seconds, logged mean turn rate w, g = (1, w)) the pose moves with the logged
  odometry, its heading mean less ``T g . m``, its heading variance plus ``T^2 g V g^T`` (the
  position effect of the bias within one 0.1 s segment is neglected);
* after the scan's pose sample x_s, (b, s) is conditioned on it (the joint Gaussian of the prior pose
  and (b, s), cov = ``-T V g^T e_phi^T``): ``m += -T V g^T [P^-1 (x_s - x_prior)]_phi``,
  ``V -= T^2 [P^-1]_phiphi V g^T g V`` (P the prior pose covariance; in the body frame, so V stays the
  same for every particle and is computed once per segment), then propagated by the OU step;
* resampling copies each particle's mean.

``--sampled``: the same model drawn instead (each particle's (b, s) from the stationary distribution at
the start and an OU step per segment, its own stream ``[20261217, robot, seed]``; the heading mean
less ``T g . (b, s)``, no added variance, no conditioning): what the particles can learn by selection
alone.

With ``--sd-b 0 --sd-s 0 --s0 0`` it is the plain filter to the digit (robot 3 ml seed 0: 3.398 m).
Streams ``[20261213, robot, seed]``, 100 particles, ml with ``existence_miss = "detection"``, ATE raw
against the Vicon truth (m), as benchmarks/mrclam_eval.py. One JSON line per (robot, association).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
WINDOWS_S = (0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 60.0, 120.0)
MAD_SCALE = 1.4826


def heading_error_growth(log, windows=WINDOWS_S) -> np.ndarray:
    """Robust variance (rad^2) of dead reckoning's heading error over every window of each length (s)."""
    e = (np.asarray(log.controls, float)[:, 1] - np.asarray(log.true_controls, float)[:, 1]) * log.dt
    c = np.concatenate([[0.0], np.cumsum(e)])
    out = []
    for w in windows:
        n = int(round(w / log.dt))
        d = c[n:] - c[:-n]
        out.append((MAD_SCALE * np.median(np.abs(d - np.median(d)))) ** 2)
    return np.asarray(out)


def growth_model(params, T):
    """var(T) of the module docstring for params (c0, q, s^2, tau)."""
    c0, q, s2, tau = params
    T = np.asarray(T, float)
    return c0 + q * T + 2.0 * s2 * tau * (T - tau * (1.0 - np.exp(-T / tau)))


def fit_growth(var, windows=WINDOWS_S) -> dict:
    """Least squares in log variance of :func:`growth_model` to ``var`` (module docstring)."""
    from scipy.optimize import least_squares

    T = np.asarray(windows, float)
    lo, hi = np.log([1e-10, 1e-10, 1e-12, 0.5]), np.log([1e-2, 1e-1, 1e-2, 1e4])
    best = None
    for tau0 in (5.0, 20.0, 60.0, 200.0):
        r = least_squares(lambda p: np.log(growth_model(np.exp(p), T)) - np.log(var),
                          np.log([1e-5, 1e-4, 4e-5, tau0]), bounds=(lo, hi))
        if best is None or r.cost < best.cost:
            best = r
    c0, q, s2, tau = np.exp(best.x)
    return {"c0_sd_rad": float(np.sqrt(c0)), "white_rad_per_sqrt_s": float(np.sqrt(q)),
            "white_sigma_g_per_step": float(np.sqrt(q / 0.02)), "bias_sd_rad_s": float(np.sqrt(s2)),
            "bias_tau_s": float(tau), "cost": float(best.cost),
            "fit_sd": [round(float(x), 4) for x in np.sqrt(growth_model((c0, q, s2, tau), T))]}


def kalman_nll(params, data, window_s: float, scale: bool) -> float:
    """Gaussian negative log-likelihood of the turn-rate error's ``window_s`` means ``e_k`` (rad/s) under
    ``e_k = b_k + s_k w_k + n_k`` (w_k the logged turn rate's mean, n_k white), b and s Ornstein-Uhlenbeck
    about 0 and s0 (``scale=False``: s = 0), by a Kalman filter per robot; ``params`` = log sd_b,
    log tau_b, s0, log sd_s, log tau_s, log sd_n; ``data`` = [(e, w), ...] per robot."""
    sb, tb, s0, ss, ts, sn = (np.exp(params[0]), np.exp(params[1]), params[2], np.exp(params[3]),
                              np.exp(params[4]), np.exp(params[5]))
    if not scale:
        s0, ss = 0.0, 1e-9
    a = np.exp(-window_s / np.array([tb, ts]))
    F = np.diag(a)
    Qd = np.diag([sb * sb * (1 - a[0] ** 2), ss * ss * (1 - a[1] ** 2)])
    mean = np.array([0.0, s0])
    total = 0.0
    for e, w in data:
        x, P = mean.copy(), np.diag([sb * sb, ss * ss])
        for ek, wk in zip(e.tolist(), w.tolist(), strict=True):
            H = np.array([1.0, wk])
            S = H @ P @ H + sn * sn
            v = ek - H @ x
            total += 0.5 * (np.log(2 * np.pi * S) + v * v / S)
            K = P @ H / S
            x, P = x + K * v, P - np.outer(K, H @ P)
            x, P = mean + F @ (x - mean), F @ P @ F + Qd
    return float(total)


def fit_kalman(logs, window_s: float = 1.0) -> list[dict]:
    """Maximum likelihood (Nelder-Mead on :func:`kalman_nll`) of the bias-only and the bias + scale models
    over every robot's ``window_s`` means."""
    from scipy.optimize import minimize

    data = []
    for lg in logs:
        n = int(round(window_s / lg.dt))
        m = lg.controls.shape[0] // n
        c, t = np.asarray(lg.controls, float), np.asarray(lg.true_controls, float)
        data.append(((c[: m * n, 1] - t[: m * n, 1]).reshape(m, n).mean(1), c[: m * n, 1].reshape(m, n).mean(1)))
    out = []
    for scale in (False, True):
        p0 = np.array([np.log(0.008), np.log(20.0), 0.1, np.log(0.1), np.log(60.0), np.log(0.02)])
        r = minimize(kalman_nll, p0, args=(data, window_s, scale), method="Nelder-Mead",
                     options={"maxiter": 3000, "xatol": 1e-4, "fatol": 1e-3})
        p = r.x
        row = {"model": "bias + scale" if scale else "bias", "nll": round(float(r.fun), 1),
               "bias_sd_rad_s": float(np.exp(p[0])), "bias_tau_s": float(np.exp(p[1])),
               "white_sd_rad_s_per_window": float(np.exp(p[5])),
               "white_sigma_g_per_step": float(np.exp(p[5]) * np.sqrt(window_s / logs[0].dt))}
        if scale:
            row.update(scale_mean=float(p[2]), scale_sd=float(np.exp(p[3])), scale_tau_s=float(np.exp(p[4])))
        out.append(row)
    return out


def _run_class():
    from datasets import wrap_angle
    from fastslam.fastslam2 import _FS2Run

    class BiasRun(_FS2Run):
        """FS2 with the Rao-Blackwellised turn-rate error state of the module docstring (numpy path)."""

        params: dict = {}

        def __init__(self, cfg, log, rng):
            super().__init__(cfg, log, rng)
            p = self.params
            sd = np.array([p["sd_b"], max(p["sd_s"], 1e-12)])
            tau = np.array([p["tau_b"], p["tau_s"]])
            self.m0 = np.array([0.0, p["s0"]])
            self.mb = np.tile(self.m0, (self.M, 1))
            self.sampled = None
            if p.get("sampled"):  # its own stream: the filter's motion and resampling streams are untouched
                self.sampled = np.random.default_rng(p["sampled"])
                self.mb = self.mb + self.sampled.standard_normal((self.M, 2)) * sd
            epochs = np.asarray(log.epochs, dtype=np.int64)
            om = np.asarray(log.controls, float)[:, 1]
            V = np.diag(sd * sd)
            self.bseg = {}
            for k0, k1 in zip(epochs[:-1].tolist(), epochs[1:].tolist(), strict=True):
                T = (k1 - k0) * log.dt
                g = np.array([1.0, om[k0:k1].mean()])
                add = T * T * float(g @ V @ g)
                Sig = self.segments[k0][2].copy()
                Sig[2, 2] += add
                Pi = np.linalg.pinv(Sig)
                Vg = V @ g
                a = np.exp(-T / tau)
                self.bseg[k0] = (T, g, add, -T * np.outer(Vg, Pi[2]), a)
                Vp = V - (T * T * Pi[2, 2]) * np.outer(Vg, Vg)
                V = a[:, None] * Vp * a[None, :] + np.diag(sd * sd * (1.0 - a * a))
            self.cur = None

        def compiled_supported(self):
            return False

        def propagate(self, k0, k1):
            phi0 = self.pose[:, 2].copy()
            super().propagate(k0, k1)
            T, g, add, K, a = self.bseg[k0]
            if self.sampled is not None:  # the sampled variant: (b, s) drawn, not conditioned
                self.pose[:, 2] = wrap_angle(self.pose[:, 2] - T * (self.mb @ g))
                sd = np.array([self.params["sd_b"], self.params["sd_s"]])
                self.mb = self.m0 + a * (self.mb - self.m0) + self.sampled.standard_normal((self.M, 2)) * (
                    sd * np.sqrt(1.0 - a * a))
                return
            self.pose[:, 2] = wrap_angle(self.pose[:, 2] - T * (self.mb @ g))
            self.Pv[:, 2, 2] += add
            self.cur = (self.pose.copy(), phi0, K, a)

        def _condition(self):
            if self.cur is None:
                return
            xp, phi0, K, a = self.cur
            d = self.pose - xp
            d[:, 2] = wrap_angle(d[:, 2])
            c, s = np.cos(phi0), np.sin(phi0)
            body = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
            self.mb = self.m0 + a * (self.mb + body @ K.T - self.m0)
            self.cur = None

        def scan(self, k, lm_idx, z):
            super().scan(k, lm_idx, z)
            self._condition()

        def scan_ml(self, k, sl, z):
            super().scan_ml(k, sl, z)
            self._condition()

        def resample_extra(self, idx):
            super().resample_extra(idx)
            self.mb = self.mb[idx]

    return BiasRun


def trace(BiasRun, log, seed: int, t0: float, t1: float, particles: int) -> None:
    """Print, for the scans with sightings in [t0, t1] s of one ml run, the particles' heading error
    against the truth (weighted 5 / 50 / 95 %, before the scan) and, for every tenth particle by heading
    error, each observation's decision (P paired, N new, C clutter) and its log-weight change relative
    to the scan's best; every 5 s also the cloud's quantiles after the scan."""
    import fastslam.fastslam2 as f2
    from datasets import wrap_angle
    from fastslam import FastSLAM2

    held = {}
    orig = f2.associate

    def associate(*a, **k):
        held["A"] = orig(*a, **k)
        return held["A"]

    class Traced(BiasRun):
        def scan_ml(self, k, sl, z):
            t = k * log.dt
            he = wrap_angle(self.pose[:, 2] - log.true_poses[k, 2])
            lw0 = self.logw.copy()
            super().scan_ml(k, sl, z)
            if not t0 <= t <= t1:
                return
            if z.shape[0]:
                A, dl = held["A"], self.logw - lw0
                dl -= dl.max()
                ids = np.asarray(log.obs_landmark)[sl].tolist()
                print(f"t={t:.1f} s, observations of true landmarks {ids}")
                for i in np.argsort(he)[::10].tolist():
                    kinds = "".join("P" if A.pick[j, i] >= 0 else ("N" if A.new[j, i] else "C")
                                    for j in range(z.shape[0]))
                    print(f"    heading error {he[i]:+.2f}  {kinds}  dlogw {dl[i]:7.1f}")
            if abs(t / 5.0 - round(t / 5.0)) < 1e-9:
                e = wrap_angle(self.pose[:, 2] - log.true_poses[k, 2])
                o = np.argsort(e)
                cw = np.cumsum(self.w[o])
                q = [e[o][min(np.searchsorted(cw, p), e.size - 1)] for p in (0.05, 0.5, 0.95)]
                print(f"t={t:.0f} s cloud heading error 5/50/95 %: {q[0]:+.2f} {q[1]:+.2f} {q[2]:+.2f}")

    f2.associate = associate
    try:
        cfg = FastSLAM2(n_particles=particles, backend="numpy", association="ml", existence_miss="detection")
        Traced(cfg, log, np.random.default_rng([20261213, int(log.header["mrclam"]["robot"]), seed])).execute()
    finally:
        f2.associate = orig


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--fit", action="store_true", help="fit the turn-rate error's growth curve and stop")
    ap.add_argument("--fit-ml", action="store_true",
                    help="fit the bias (and bias + scale) model by maximum likelihood on 1 s means and stop (slow)")
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--sd-b", type=float, default=0.0097)
    ap.add_argument("--tau-b", type=float, default=6.7)
    ap.add_argument("--s0", type=float, default=0.0)
    ap.add_argument("--sd-s", type=float, default=0.0)
    ap.add_argument("--tau-s", type=float, default=30.0)
    ap.add_argument("--sigma-g", type=float, default=None,
                    help="the turn-rate sigma told to the filter (rad/s per 0.02 s step; default the loader's)")
    ap.add_argument("--sampled", action="store_true",
                    help="draw (b, s) per particle from the OU model (stream [20261217, robot, seed]) instead of "
                         "conditioning them on the sampled poses")
    ap.add_argument("--trace", type=float, nargs=2, metavar=("T0", "T1"),
                    help="trace the ml run of the first robot and seed over [T0, T1] s (see trace()) and stop")
    ap.add_argument("--assoc", nargs="+", choices=("known", "ml"), default=["known", "ml"])
    args = ap.parse_args(argv)
    if args.sigma_g is not None and not args.sigma_g > 0:
        ap.error("--sigma-g must be > 0")
    if args.seeds < 1 or args.particles < 1:
        ap.error("--seeds and --particles must be >= 1")
    for name in ("sd_b", "sd_s"):
        if not getattr(args, name) >= 0:
            ap.error(f"--{name.replace('_', '-')} must be >= 0")
    for name in ("tau_b", "tau_s"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')} must be > 0")
    from datasets.errors import ConfigError, DataFormatError
    from datasets.mrclam import load_mrclam
    from fastslam import FastSLAM2

    try:
        logs = {r: load_mrclam(args.data, r, sigma_g=args.sigma_g) for r in args.robots}
    except (ConfigError, DataFormatError) as e:
        ap.error(" ".join(str(e).split()))
    if args.fit_ml:
        for row in fit_kalman(list(logs.values())):
            print(json.dumps(row))
        return
    if args.fit:
        curves = {r: heading_error_growth(lg) for r, lg in logs.items()}
        for r, v in curves.items():
            print(json.dumps({"robot": r, "windows_s": list(WINDOWS_S), "robust_sd_rad": [round(float(x), 4) for x in
                                                                                         np.sqrt(v)],
                              "fit": fit_growth(v)}))
        pooled = np.mean(list(curves.values()), axis=0)
        print(json.dumps({"robot": "pooled", "robust_sd_rad": [round(float(x), 4) for x in np.sqrt(pooled)],
                          "fit": fit_growth(pooled)}))
        return
    BiasRun = _run_class()
    BiasRun.params = {"sd_b": args.sd_b, "tau_b": args.tau_b, "s0": args.s0, "sd_s": args.sd_s, "tau_s": args.tau_s}
    if args.trace:
        trace(BiasRun, logs[args.robots[0]], args.first_seed, *args.trace, args.particles)
        return
    for r, lg in logs.items():
        for assoc in args.assoc:
            cfg = {"n_particles": args.particles, "backend": "numpy"}
            if assoc == "ml":
                cfg.update(association="ml", existence_miss="detection")
            c0, ates = time.process_time(), []
            for s in range(args.first_seed, args.first_seed + args.seeds):
                if args.sampled:
                    BiasRun.params["sampled"] = [20261217, r, s]
                est = BiasRun(FastSLAM2(**cfg), lg, np.random.default_rng([20261213, r, s])).execute()
                d = est.pose_mean[:, :2] - lg.true_poses[est.epochs, :2]
                ates.append(float(np.sqrt(np.mean(np.sum(d**2, 1)))))
            se = float(np.std(ates, ddof=1) / np.sqrt(len(ates))) if len(ates) > 1 else float("nan")
            BiasRun.params.pop("sampled", None)
            print(json.dumps({"robot": r, "association": assoc, **BiasRun.params, "sampled": args.sampled,
                              "sigma_g": args.sigma_g,
                              "ate": [round(a, 3) for a in ates],
                              "mean": round(float(np.mean(ates)), 3), "se": round(se, 3),
                              "cpu_s": round(time.process_time() - c0, 1)}), flush=True)


if __name__ == "__main__":
    main()
