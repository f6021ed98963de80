"""FastSLAM 2.0 on MRCLAM with and without the path lost to coalescence restored: ATE against the Vicon.

    nice -n 10 .venv/bin/python benchmarks/mrclam_coalescence.py
        [--data ../shared/data/mrclam/MRCLAM_Dataset6] [--robots 1 2 3 4 5] [--seeds 3]
        [--first-seed 0] [--association known ml] [--modes none odometry] [--particles 100]
        [--param gate_probability=0.999 ...] [--lost-scale 1] [--lost-scale-v S]
        [--into maps|association] [--visible-plain] [--weigh-restored] [--bias] [--workers 1] [-o runs.json]
    nice -n 10 .venv/bin/python benchmarks/mrclam_coalescence.py --revisits [--robots ...] [--first-seed 0]

Each robot's log comes from ``datasets.mrclam.load_mrclam`` with its defaults; mode ``odometry``
sets the log header's ``coalescence = "odometry"`` (on a copy) and runs the filter with its default
``coalescence = "header"``, mode ``none`` runs it with ``coalescence = "none"`` (whatever the header
says). ml association runs with ``existence_miss = "detection"``. Streams ``[20261213, robot, seed]``
as ``benchmarks/mrclam_eval.py``. The table: per robot the mean ATE (raw, m) +- its standard error
over the seeds, and the ml / known ratios for like modes. CPU seconds and the load are printed.

**ml association** (a prototype on the numpy path, a subclass of FS2's run here; ``fastslam.core``
restores the lost path under known association only). In ml mode every particle holds landmarks of
its own, so the step from which a landmark's path is still spread in the particles is kept per
particle and key (``last_seen`` (M, keys): the scan that last paired or created the entry), gathered
at each resampling like the maps. Which landmarks a scan will pair is decided by the association,
which needs the covariance first, so the restoration is applied at once to every landmark held when
a resampling moves the most recent common ancestor to t_c: each entry last paired (or last restored)
at t_l < t_c gains the covariance of the path [t_l, t_c] exactly as ``restore_lost_path`` gives it
(told odometry over the stretch, rotated by the mean heading at t_l, as an inverse rigid motion about
the mean pose at t_c), the association's candidate index is widened by it, and the entry's step
becomes t_c. The stretches restored to one entry abut, so their sum is, to first order, the
covariance of the whole stretch. Deterministic: the streams are those of the plain filter.

``--lost-scale S`` multiplies the odometry covariance counted as lost (``Q_lost``, the told per-step
control covariance by default) by S, known and ml alike (``--lost-scale-v`` a separate factor for the
speed's variance, the turn rate's keeping S; the covariance is scaled as ``Q * outer(f, f)``, f the
square roots of the two factors): the restoration sized to the odometry's
error at the revisit scale rather than to the white model (``--lost-scale 1`` is the plain method).

``--into association`` (ml only; known association runs plain): the restored covariance is kept beside
the maps per (particle, key), added to the landmarks' covariances for the association alone (gate,
new-landmark test, expected-in-view test; the candidate index is widened by it) and cleared when the
entry is paired; FS2's proposal, the weights and the landmark updates see the unrestored landmark, so
a revisit that now pairs pulls the pose as hard as under known association. ``--visible-plain``:
the existence rule's expected-in-view test is taken from a second association of the scan with the
unrestored landmarks (a landmark is expected in view when both say so). ``--weigh-restored``: the
particles' weights too come from the restored landmarks (the marginal likelihood of a pairing given
the lost path), the proposal still from the unrestored ones (FS2's scan_ml, copied here).

``--bias``: the run class is ``benchmarks/mrclam_bias.py``'s (the Rao-Blackwellised Gauss-Markov
turn-rate bias per particle, its pooled fit: 0.0097 rad/s, 6.7 s) with the above on top.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"


def _run_class(lost_scale=(1.0, 1.0), into: str = "maps", bias: bool = False, visible_plain: bool = False,
               weigh_restored: bool = False):
    import math

    import fastslam.fastslam2 as f2
    from datasets.logfile import COALESCENCE_METHODS
    from datasets.se2 import integrate_segments
    from fastslam.fastslam2 import _FS2Run

    plain_associate = f2.associate
    base = _FS2Run
    if bias:  # benchmarks/mrclam_bias.py's Rao-Blackwellised turn-rate bias, its pooled fit
        from mrclam_bias import _run_class as bias_class

        base = bias_class()
        base.params = {"sd_b": 0.0097, "tau_b": 6.7, "s0": 0.0, "sd_s": 0.0, "tau_s": 30.0}

    class CoalescenceRun(base):
        """FS2 with the path lost to coalescence restored under ml association too (module docstring)."""

        def __init__(self, cfg, log, rng):
            super().__init__(cfg, log, rng)
            if self.ml and cfg.coalescence == "header" and log.header.get("coalescence") in COALESCENCE_METHODS:
                self.coalescence = True
                self.ck_t = [0]
                self.ck_a = np.zeros((1, self.M), dtype=np.int64)
                self.t_common = self.t_done = self.k_now = 0
                self.last_seen = np.full((self.M, max(self.N, 1)), -1, dtype=np.int64)
                self.mean_at = {}
                self.n_restored = 0
                # into = "association": the restored covariance per (particle, key), seen by the association only
                self.extra = np.zeros((self.M, max(self.N, 1), 3)) if into == "association" else None
            elif into == "association":  # known association: nothing associates, so nothing to restore into
                self.coalescence = False
            if self.coalescence:
                f = np.sqrt(np.asarray(lost_scale, dtype=float))  # (speed, turn rate) factors on the variances
                self.Q_lost = self.Q * np.outer(f, f)

        def scan_ml(self, k, sl, z):
            if self.coalescence and self.extra is not None:
                f2.associate = self.associate_restored
                try:
                    if weigh_restored:
                        self.scan_ml_weighed(sl, z)
                    else:
                        super().scan_ml(k, sl, z)
                finally:
                    f2.associate = plain_associate
            else:
                super().scan_ml(k, sl, z)
            if self.coalescence:
                self.k_now = k
                self.note_paired(k, self.history[-1][2])

        def scan_ml_weighed(self, sl, z):
            """FS2's scan_ml, the weights from the restored landmarks (the marginal likelihood with the
            lost path), the proposal from the unrestored ones."""
            R, Pv, xv, M = self.R, self.Pv, self.pose.copy(), self.M
            A = f2.associate(xv, None if self.pv_zero else Pv, self.maps, z, R, self.gate_d2, self.lp0,
                             self.max_range, self.fov, self.lm_index)
            vr_ = getattr(A, "vals_restored", A.vals)
            cols = np.arange(M)
            for j in range(z.shape[0]):
                mask = A.pick[j] >= 0
                if not mask.any():
                    self.logw += self.lp0
                    continue
                pick = np.where(mask, A.pick[j], 0)
                Lj, Lr = A.vals[pick, cols], vr_[pick, cols]
                for L in (Lj, Lr):
                    L[~mask, 0] = xv[~mask, 0] + 1e3
                    L[~mask, 1] = xv[~mask, 1]
                    L[~mask, 2:5] = (1.0, 0.0, 1.0)
                vr, vb, h, f, u0, u1, (s00, s01, s11) = f2._pose_innovation(xv, Pv, Lj, z[j], R)
                _, i00, i01, i11 = f2.gauss_loglik(vr, vb, s00, s01, s11)
                wr, wb, _, _, _, _, (t00, t01, t11) = f2._pose_innovation(xv, Pv, Lr, z[j], R)
                ll = f2.gauss_loglik(wr, wb, t00, t01, t11)[0]
                self.logw += np.where(mask, ll, self.lp0)
                m = mask[:, None]
                kr = np.where(m, u0 * i00[:, None] + u1 * i01[:, None], 0.0)
                kb = np.where(m, u0 * i01[:, None] + u1 * i11[:, None], 0.0)
                xv += kr * vr[:, None] + kb * vb[:, None]
                xv[:, 2] = f2.wrap_angle(xv[:, 2])
                Pn = f2._joseph(Pv, kr, kb, u0, u1, h, f)
                Pv = np.where(mask[:, None, None], 0.5 * (Pn + Pn.swapaxes(1, 2)), Pv)
            xs = self._sample_pose(xv, Pv)[0]
            _, record = f2.apply_association(self, xs, A, z, R)
            self.history.append(("scan", sl, record))
            self.Pv = np.zeros_like(Pv)
            self.pv_zero = True

        def associate_restored(self, pose, Pv, maps, z, R, gate_d2, lp0, max_range, fov, index):
            """The association with each entry's restored covariance added (the maps, and so the
            proposal, the weights and the updates, keep the unrestored one)."""
            keys = maps.keys_held()
            cap = self.extra.shape[1]
            if keys.size == 0:
                return plain_associate(pose, Pv, maps, z, R, gate_d2, lp0, max_range, fov, index)
            ent = maps.lookup(keys)
            kk, mm = np.nonzero(ent != 0)
            key = keys[kk]
            ex = np.where((key < cap)[:, None], self.extra[mm, np.minimum(key, cap - 1)], 0.0)
            e = ent[kk, mm]
            e, first = np.unique(e, return_index=True)  # an entry shared by particles has one restoration
            ex = ex[first]
            some = np.any(ex != 0.0, axis=1)
            e, ex = e[some], ex[some]
            if e.size == 0:
                return plain_associate(pose, Pv, maps, z, R, gate_d2, lp0, max_range, fov, index)
            saved = maps.ekf[e].copy()
            maps.ekf[e, 2:5] += ex
            try:
                A = plain_associate(pose, Pv, maps, z, R, gate_d2, lp0, max_range, fov, index)
            finally:
                maps.ekf[e] = saved
            A.vals_restored = A.vals  # the association's copies, restored covariance included
            A.vals = maps.ekf[A.ent]
            if visible_plain:  # the expected-in-view test (existence) with the unrestored landmarks
                scans, every = index.scans, index.refresh_every
                index.refresh_every = 1 << 62  # no refresh of the candidate boxes from the unrestored landmarks
                try:
                    B = plain_associate(pose, Pv, maps, z, R, gate_d2, lp0, max_range, fov, index)
                finally:
                    index.scans, index.refresh_every = scans, every
                cols = np.arange(self.M)
                seen = (B.keys * self.M + cols)[B.visible]  # (key, particle) pairs expected in view, unrestored
                vis = A.visible & np.isin(A.keys * self.M + cols, seen)
                self.n_visible_changed = getattr(self, "n_visible_changed", 0) + int(np.count_nonzero(vis != A.visible))
                A.visible = vis
            return A

        def note_paired(self, k, record):
            jj, mm = np.nonzero(record >= 0)
            if jj.size == 0:
                return
            keys = record[jj, mm]
            top, cap = int(keys.max()) + 1, self.last_seen.shape[1]
            if top > cap:
                grown = np.full((self.M, max(top, 2 * cap)), -1, dtype=np.int64)
                grown[:, :cap] = self.last_seen
                self.last_seen = grown
                if self.extra is not None:
                    ex = np.zeros((self.M, grown.shape[1], 3))
                    ex[:, :cap] = self.extra
                    self.extra = ex
            self.last_seen[mm, keys] = k
            if self.extra is not None:  # paired or new: anchored now, nothing lost since
                self.extra[mm, keys] = 0.0

        def resample_extra(self, idx):
            super().resample_extra(idx)
            if self.coalescence and self.ml:
                self.last_seen = self.last_seen[idx]
                if self.extra is not None:
                    self.extra = self.extra[idx]
                if self.t_common > self.t_done:
                    self.restore_all()
                    self.t_done = self.t_common

        def restore_all(self):
            maps, tc = self.maps, self.t_common
            keys = maps.keys_held()
            if keys.size == 0:
                return
            ent = maps.lookup(keys)  # (K, M)
            kk, mm = np.nonzero(ent != 0)
            key = keys[kk]
            cap = self.last_seen.shape[1]
            tl = np.where(key < cap, self.last_seen[mm, np.minimum(key, cap - 1)], -1)
            lost = (tl >= 0) & (tl < tc)
            if not lost.any():
                return
            kk, mm, key, tl = kk[lost], mm[lost], key[lost], tl[lost]
            starts, inv = np.unique(tl, return_inverse=True)
            bounds = np.stack([starts, np.full(starts.size, tc)], axis=1)
            _, sig = integrate_segments(self.model, self.log.controls, bounds, self.Q_lost)
            P = np.empty_like(sig)
            for u, t in enumerate(starts.tolist()):
                c, s = math.cos(self.mean_at[t][2]), math.sin(self.mean_at[t][2])
                J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                P[u] = J @ sig[u] @ J.T
            P = P[inv]
            pc = self.mean_at[tc]
            vals = maps.ekf[ent[kk, mm]].copy()  # (t, 6)
            rx, ry = vals[:, 0] - pc[0], vals[:, 1] - pc[1]
            add = np.stack([P[:, 0, 0] - 2.0 * ry * P[:, 0, 2] + ry * ry * P[:, 2, 2],
                            P[:, 0, 1] + rx * P[:, 0, 2] - ry * P[:, 1, 2] - rx * ry * P[:, 2, 2],
                            P[:, 1, 1] + 2.0 * rx * P[:, 1, 2] + rx * rx * P[:, 2, 2]], axis=1)
            if self.extra is None:
                vals[:, 2:5] += add
                maps.set(mm, key, vals)
            else:
                self.extra[mm, key] += add
                vals[:, 2:5] += self.extra[mm, key]
            self.lm_index.include(key, vals)  # the candidate boxes cover the restored covariance
            self.last_seen[mm, key] = tc
            self.n_restored += int(key.size)

    return CoalescenceRun


def _one(job):
    from datasets.mrclam import load_mrclam
    from fastslam import FastSLAM2
    from validation.metrics import compute_metrics

    data, robot, assoc, mode, seed, particles, extra, lost_scale, into, bias, visible_plain, weigh = job
    log = load_mrclam(data, robot)
    if mode == "odometry":
        log = log.replace(header={**log.header, "coalescence": "odometry"})
    elif mode == "header":
        pass  # the loader's own header decides
    params = {"n_particles": particles, "coalescence": "none" if mode == "none" else "header"}
    if assoc == "ml":
        params.update(association="ml", existence_miss="detection")
    params.update(extra)
    c0, t0 = time.process_time(), time.perf_counter()
    run_class = _run_class(lost_scale, into, bias, visible_plain, weigh)
    run = run_class(FastSLAM2(**params), log, np.random.default_rng([20261213, robot, seed]))
    est = run.execute()
    m = compute_metrics(log, est).scalars
    return {"robot": robot, "association": assoc, "mode": mode, "seed": seed, "ate": m["ate_raw"],
            "ate_aligned": m["ate_aligned"], "cpu_s": time.process_time() - c0,
            "wall_s": time.perf_counter() - t0, "backend": est.info.get("backend"),
            "n_restored": est.info.get("n_landmarks_restored", 0), "n_inits": est.info.get("n_landmark_inits")}


def revisits(data, robot: int, seed: int, particles: int) -> dict:
    """Where the common ancestor sits at the revisits (known association, the restoration on): per
    observation of a landmark last observed more than 5 s before, the gap, the part of it before the
    common ancestor (lost), the told model's heading standard deviation over each, and the RMS of the
    dead-reckoning heading drift (logged minus Vicon turn rate, integrated) over each."""
    from datasets.mrclam import load_mrclam
    from fastslam import FastSLAM2
    from fastslam.fastslam2 import _FS2Run

    log = load_mrclam(data, robot)
    log = log.replace(header={**log.header, "coalescence": "odometry"})
    rec, lags = [], []

    class Traced(_FS2Run):
        def restore_lost_path(self, k, keys):
            for t in self.last_seen[np.unique(keys)].tolist():
                if t >= 0:
                    rec.append((k, t, self.t_common))
            super().restore_lost_path(k, keys)

        def resample_extra(self, idx):
            super().resample_extra(idx)
            lags.append(self.k_now - self.t_common)

    Traced(FastSLAM2(n_particles=particles), log, np.random.default_rng([20261213, robot, seed])).execute()
    dt = log.dt
    rec = np.array(rec)
    rv = rec[(rec[:, 0] - rec[:, 1]) * dt > 5.0]
    gap = (rv[:, 0] - rv[:, 1]) * dt
    lost = np.maximum(rv[:, 2] - rv[:, 1], 0) * dt
    sg = float(np.sqrt(np.asarray(log.control_covariance)[1, 1]))
    cum = np.concatenate([[0.0], np.cumsum((log.controls[:, 1] - log.true_controls[:, 1]) * dt)])
    drift_gap = cum[rv[:, 0]] - cum[rv[:, 1]]
    drift_lost = (cum[rv[:, 2]] - cum[rv[:, 1]])[lost > 0]
    return {"robot": robot, "seed": seed, "n_resamples": len(lags),
            "lag_s_median": round(float(np.median(lags)) * dt, 1),
            "lag_s_p90": round(float(np.percentile(lags, 90)) * dt, 1),
            "n_revisits": int(rv.shape[0]), "gap_s_median": round(float(np.median(gap)), 1),
            "lost_s_median": round(float(np.median(lost)), 1),
            "lost_share_median": round(float(np.median(lost / gap)), 2),
            "share_nothing_lost": round(float(np.mean(lost == 0)), 2),
            "told_heading_sd_lost": round(float(np.median(sg * dt * np.sqrt(lost / dt))), 3),
            "told_heading_sd_gap": round(float(np.median(sg * dt * np.sqrt(gap / dt))), 3),
            "drift_rms_gap": round(float(np.sqrt(np.mean(drift_gap**2))), 3),
            "drift_rms_lost": round(float(np.sqrt(np.mean(drift_lost**2))), 3) if drift_lost.size else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--association", nargs="+", default=["known", "ml"], choices=["known", "ml"])
    ap.add_argument("--modes", nargs="+", default=["none", "odometry"], choices=["none", "odometry", "header"])
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--param", action="append", default=[], metavar="FIELD=VALUE",
                    help="a FastSLAM2 config field (JSON value), e.g. gate_probability=0.9999")
    ap.add_argument("--lost-scale", type=float, default=1.0,
                    help="factor on the odometry covariance counted as lost (default 1: the told one)")
    ap.add_argument("--lost-scale-v", type=float, default=None,
                    help="the factor for the speed variance alone (default: --lost-scale)")
    ap.add_argument("--bias", action="store_true",
                    help="on top of benchmarks/mrclam_bias.py's turn-rate bias per particle (its pooled fit)")
    ap.add_argument("--visible-plain", action="store_true",
                    help="with --into association: the existence rule's expected-in-view test without the restoration")
    ap.add_argument("--weigh-restored", action="store_true",
                    help="with --into association: the weights from the restored landmarks too")
    ap.add_argument("--into", choices=["maps", "association"], default="maps",
                    help="where ml's restored covariance goes: the maps (the method), or the association only")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--revisits", action="store_true",
                    help="instead: where the common ancestor sits at the revisits (known association, restored; "
                         "one JSON line per robot)")
    ap.add_argument("-o", "--output")
    args = ap.parse_args(argv)
    if not Path(args.data).is_dir():
        print(f"no dataset directory at {args.data}", file=sys.stderr)
        return 2
    if args.revisits:
        for r in args.robots:
            print(json.dumps(revisits(args.data, r, args.first_seed, args.particles)), flush=True)
        return 0
    extra = {}
    for item in args.param:
        key, _, value = item.partition("=")
        try:
            extra[key] = json.loads(value)
        except json.JSONDecodeError:
            extra[key] = value
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    if args.weigh_restored and args.bias:
        ap.error("--weigh-restored replaces FS2's scan_ml, which --bias needs: not both")
    scale_v = args.lost_scale if args.lost_scale_v is None else args.lost_scale_v
    if not (args.lost_scale > 0 and scale_v > 0):
        ap.error("--lost-scale and --lost-scale-v must be > 0")
    jobs = [(args.data, r, a, mo, s, args.particles, extra, (scale_v, args.lost_scale), args.into, args.bias,
             args.visible_plain, args.weigh_restored)
            for r in args.robots for a in args.association for mo in args.modes for s in seeds]
    print(f"load before: {os.getloadavg()}", file=sys.stderr)
    t0 = time.perf_counter()
    results = []
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            results = list(pool.map(_one, jobs))
    else:
        for job in jobs:
            r = _one(job)
            results.append(r)
            print(f"  robot {r['robot']} {r['association']:5s} {r['mode']:8s} seed {r['seed']}: ATE {r['ate']:.3f} m "
                  f"({r['cpu_s']:.1f} s CPU, {r['backend']}, restored {r['n_restored']})", file=sys.stderr, flush=True)
    cpu = sum(r["cpu_s"] for r in results)
    print(f"{len(results)} runs, {time.perf_counter() - t0:.0f} s wall, {cpu:.0f} s CPU (runs), "
          f"load after {os.getloadavg()}; seeds {seeds.start}-{seeds.stop - 1}; extra {extra}; "
          f"lost scale {args.lost_scale:g} (speed {scale_v:g}), restored into {args.into}"
          + ("; with the turn-rate bias" if args.bias else "")
          + ("; expected-in-view test unrestored" if args.visible_plain else "")
          + ("; weighed with the restored landmarks" if args.weigh_restored else ""))

    def stat(robot, assoc, mode):
        v = np.array([r["ate"] for r in results if (r["robot"], r["association"], r["mode"]) == (robot, assoc, mode)])
        return v.mean(), (v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else np.nan)

    print(f"\n| FS2-{args.particles} | " + " | ".join(f"robot {r}" for r in args.robots) + " | mean |")
    print("|---|" + "---|" * (len(args.robots) + 1))
    for a in args.association:
        for mo in args.modes:
            cells = [stat(r, a, mo) for r in args.robots]
            print(f"| {a}, {mo} | " + " | ".join(f"{m:.3f} +- {s:.3f}" for m, s in cells)
                  + f" | {np.mean([m for m, _ in cells]):.3f} |")
    if {"known", "ml"} <= set(args.association):
        for mo in args.modes:
            print(f"| ml / known, {mo} | "
                  + " | ".join(f"{stat(r, 'ml', mo)[0] / stat(r, 'known', mo)[0]:.2f}" for r in args.robots) + " | |")
        if "none" in args.modes:
            for mo in args.modes:
                if mo != "none":
                    print(f"| ml {mo} / known none | "
                          + " | ".join(f"{stat(r, 'ml', mo)[0] / stat(r, 'known', 'none')[0]:.2f}"
                                       for r in args.robots) + " | |")
    if args.output:
        Path(args.output).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
