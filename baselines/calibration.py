"""Noise calibration of a log without ground truth: variance components from the smoother's residuals.

Method (variance component estimation, Foerstner 1979; Helmert's estimator in its iterated form).
The factors of the batch smoother's graph (:class:`baselines.Smoother`) are split into groups, one
per noise axis: the odometry factors' three tangent-space axes (x, y, phi of GTSAM's between error,
``Logmap(measured^-1 (x_i^-1 x_{i+1}))``) and the bearing-range factors' two (bearing, range). Each
group g has one unknown variance sigma_g^2 (the log's noise model: one diagonal covariance for every
step, one for every observation). At the smoother's solution under the current sigmas, with ``e`` the
whitened residuals and ``J`` the whitened Jacobian, the expected sum of squares of group g is not its
row count m_g but its *redundancy* ``r_g = m_g - tr(H_gg)``, ``H = J (J^T J)^-1 J^T`` the hat
matrix (the fit absorbs ``tr(H_gg)`` of the group's noise). The update

    sigma_g^2  <-  sigma_g^2 * (sum_{i in g} e_i^2) / r_g

is iterated (the graph re-solved, warm-started, with the new sigmas) to a fixed point, where every
group's chi-square equals its redundancy: the restricted maximum-likelihood (REML) estimate of the
variance components. A group with almost no redundancy (below :data:`MIN_REDUNDANCY`, or below ten
standard errors of its trace estimate) is not determined by the data and keeps its start value
(marked ``determined: false`` in the history); on short windows of Victoria Park the lateral
odometry axis is such a group. Without the redundancy correction (the plain residual RMS) a group whose rows
are mostly absorbed by the fit, such as the odometry of a chain with few loop closures, would be
estimated far too small.

**Components that share rows** (``turn_sigma``): the heading axis can carry two variance components,
the constant sigma_phi^2 and ``sigma_turn^2 dtheta_i^2`` (a step's heading noise growing with its
turn, as a steering or gyro scale error does), row i's variance their sum s_i^2. Component c has the
share ``w_ic`` of each row's variance (sigma_phi^2 / s_i^2 and sigma_turn^2 dtheta_i^2 / s_i^2) and the
same update with weighted sums, ``theta_c <- theta_c (sum_i w_ic e_i^2) / (sum_i w_ic - sum_i w_ic H_ii)``
(Foerstner's estimator for several components; with one component per group, w = 1, it is the update
above). Components can be held at their start values (``fixed``) and the rest estimated given them.

``tr(H_gg)`` (and the weighted ``sum_i w_i H_ii``, probes ``+-sqrt(w_i)``) is estimated by Hutchinson's
method: ``E[v^T H v] = tr(H_gg)`` for a Rademacher vector
``v`` supported on the rows of g; ``probes`` vectors per group (default 64), the normal matrix factored
once per iteration (scipy's sparse LU). Its relative standard error is reported per group
(``trace_se``); with 64 probes it is below 1 % of the redundancy on Victoria Park. The probes come
from the ``rng`` given (a numpy Generator), so a calibration is reproducible.

The smoother's prior on the start pose is its own (tight) factor and not a group. Landmarks seen
fewer than the smoother's ``min_sightings`` are not in the graph (they carry no information).
This module imports ``datasets`` only (and gtsam, scipy); the loaders record its result as numbers
(``datasets.victoria.CALIBRATED_NOISE``), since ``datasets`` may not run the smoother.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np
import scipy.sparse as sp
from gtsam.symbol_shorthand import X
from scipy.sparse.linalg import splu

from .smoother import Smoother

#: A group whose redundancy is below this (or below 10 standard errors of its trace estimate) is not
#: determined by the data (the fit absorbs nearly all of its noise): its sigma keeps its start value.
MIN_REDUNDANCY = 5.0
ODOMETRY_AXES = ("x", "y", "phi")
OBSERVATION_AXES = ("bearing", "range")  # GTSAM's order of the bearing-range factor's error


@dataclass
class Calibration:
    """The result: sigmas per axis, and how they were found."""

    odometry_sigmas: tuple  # (x m, y m, phi rad) per step, GTSAM tangent space of the increment
    observation_sigmas: tuple  # (range m, bearing rad)
    iterations: int
    converged: bool
    history: list = field(default_factory=list)  # per iteration: sigmas, chi2 / redundancy per group
    wall_s: float = 0.0
    turn_sigma: float | None = None  # the heading's turn component (rad per rad turned), when estimated

    def as_dict(self) -> dict:
        ox, oy, op = self.odometry_sigmas
        r, b = self.observation_sigmas
        return {"odometry_sigma_x": ox, "odometry_sigma_y": oy, "odometry_sigma_phi": op,
                "odometry_turn_sigma": self.turn_sigma,
                "sigma_r": r, "sigma_b": b, "iterations": self.iterations, "converged": self.converged}


def _jacobian(graph, values):
    """The whitened Jacobian (sparse, rows in factor order) and residuals at ``values``, with each
    row's factor index and row-within-factor."""
    cols, offset = {}, 0
    for key in values.keys():
        cols[key] = offset
        offset += 3 if gtsam.Symbol(key).chr() == ord("x") else 2
    rows, cidx, data, b, fac, within = [], [], [], [], [], []
    r0 = 0
    for f in range(graph.size()):
        factor = graph.at(f)
        jf = factor.linearize(values)
        A, rhs = jf.jacobian()
        c0 = 0
        for key in jf.keys():
            d = 3 if gtsam.Symbol(key).chr() == ord("x") else 2
            block = A[:, c0:c0 + d]
            rr, cc = np.nonzero(block)
            rows.append(rr + r0)
            cidx.append(cc + cols[key])
            data.append(block[rr, cc])
            c0 += d
        n = A.shape[0]
        b.append(rhs)
        fac.append(np.full(n, f))
        within.append(np.arange(n))
        r0 += n
    J = sp.csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cidx))), shape=(r0, offset))
    return J, np.concatenate(b), np.concatenate(fac), np.concatenate(within)


def hat_traces(J, groups: dict, rng: np.random.Generator, probes: int = 64, weights: dict | None = None) -> dict:
    """Hutchinson estimates of ``tr(H_gg)`` for each group of rows (name -> row indices):
    name -> (trace, standard error). With ``weights`` (name -> one weight per row of the group) the
    weighted trace ``sum_i w_i H_ii`` (probes ``+-sqrt(w_i)``)."""
    N = (J.T @ J).tocsc()
    lu = splu(N)
    out = {}
    for name, idx in groups.items():
        V = np.zeros((J.shape[0], probes))
        V[idx] = rng.choice([-1.0, 1.0], size=(idx.size, probes))
        if weights is not None and name in weights:
            V[idx] *= np.sqrt(np.asarray(weights[name], float))[:, None]
        W = J.T @ V
        Y = lu.solve(W)
        q = np.einsum("ij,ij->j", W, Y)  # v^T J N^-1 J^T v per probe
        out[name] = (float(q.mean()), float(q.std(ddof=1) / math.sqrt(probes)))
    return out


def _start_values(log, prob, dr, est):
    """Initial values from an estimate of the same epochs (landmarks it lacks: dead reckoning's)."""
    if not np.array_equal(est.epochs, prob.epochs):
        raise ValueError("start: an estimate of other epochs")
    values = gtsam.Values()
    for i, p in enumerate(est.pose_mean):
        values.insert(X(i), gtsam.Pose2(*map(float, p)))
    lm = dict(zip(est.landmark_ids.tolist(), est.landmark_mean, strict=True))
    for key in dr.keys():
        if gtsam.Symbol(key).chr() == ord("l"):
            lid = int(log.landmark_ids[gtsam.Symbol(key).index()])
            values.insert(key, np.asarray(lm[lid], float) if lid in lm else dr.atPoint2(key))
    return values


def calibrate(load, odometry_sigmas, observation_sigmas, rng: np.random.Generator, *, smoother: Smoother | None = None,
              max_iterations: int = 20, tol: float = 0.005, probes: int = 64, turn_sigma: float | None = None,
              fixed=(), start=None, progress=None) -> Calibration:
    """Iterate the variance components to a fixed point (see the module documentation).

    ``load(odometry_sigmas, observation_sigmas)`` returns the log with that noise (every step's
    odometry covariance ``diag(sigmas^2)`` in the increment's tangent space, range and bearing
    sigmas); the start values are the sigmas given. With ``turn_sigma`` (a start value for the turn
    component, rad per rad turned) the heading axis has two components, the constant sigma_phi^2 and
    ``turn_sigma^2 dtheta^2`` (the step's heading change), and the log comes from
    ``load(odometry_sigmas, observation_sigmas, turn_sigma)``. Components named in ``fixed`` ("x",
    "y", "phi", "phi_turn", "bearing", "range") keep their start values (the others are estimated
    given them). ``start``: an estimate of the same steps (e.g. a smoother's under other noise) whose
    poses and landmark means start the first solve instead of dead reckoning. Stops when no sigma
    changes by more than ``tol`` (relative) or by more than twice its standard error from the trace
    estimate, or after ``max_iterations``."""
    t0 = time.perf_counter()
    sm = smoother or Smoother(restart="none")
    odo = np.asarray(odometry_sigmas, float)
    obs = np.asarray(observation_sigmas, float)  # (range, bearing)
    turn = None if turn_sigma is None else float(turn_sigma)
    fixed = set(fixed)
    history, values, converged, it = [], None, False, 0
    for it in range(1, max_iterations + 1):
        log = load(tuple(odo), tuple(obs)) if turn is None else load(tuple(odo), tuple(obs), turn)
        prob, graph, dr = sm.graph(log)
        if values is None and start is not None:
            values = _start_values(log, prob, dr, start)
        result, _ = sm._optimize(graph, dr if values is None else values)
        values = result
        J, e, fac, within = _jacobian(graph, result)
        n_odo = len(prob.delta)
        is_odo = (fac >= 1) & (fac <= n_odo)  # factor 0 is the start prior
        is_obs = fac > n_odo
        groups = {**{a: np.flatnonzero(is_odo & (within == i)) for i, a in enumerate(ODOMETRY_AXES)},
                  **{a: np.flatnonzero(is_obs & (within == i)) for i, a in enumerate(OBSERVATION_AXES)}}
        old = {"x": odo[0], "y": odo[1], "phi": odo[2], "bearing": obs[1], "range": obs[0]}
        # each component's share of its rows' variance (1 for a group with one component)
        shares = {name: np.ones(idx.size) for name, idx in groups.items()}
        if turn is not None:
            rows = groups["phi"]
            t2 = np.asarray(prob.delta, float)[fac[rows] - 1, 2] ** 2
            total = odo[2] ** 2 + turn**2 * t2
            shares["phi"] = odo[2] ** 2 / total
            shares["phi_turn"] = turn**2 * t2 / total
            groups["phi_turn"] = rows
            old["phi_turn"] = turn
        traces = hat_traces(J, groups, rng, probes, weights=shares)
        new, row = {}, {}
        for name, idx in groups.items():
            w = shares[name]
            chi2 = float(np.sum(w * e[idx] ** 2))
            red = float(np.sum(w)) - traces[name][0]
            determined = name not in fixed and red >= max(MIN_REDUNDANCY, 10.0 * traces[name][1])
            new[name] = old[name] * math.sqrt(chi2 / red) if determined and red > 0 else old[name]
            row[name] = {"sigma": old[name], "chi2": chi2, "rows": int(idx.size), "redundancy": red,
                         "trace_se": traces[name][1], "determined": bool(determined)}
        history.append(row)
        if progress:
            progress(it, row)
        # converged when every change is below tol or below twice the sigma's own standard error from
        # the trace estimate (relative se of sigma = se(trace) / (2 redundancy))
        small = all(abs(new[k] / old[k] - 1.0) < max(tol, row[k]["trace_se"] / max(row[k]["redundancy"], 1e-12))
                    for k in new)
        odo = np.array([new["x"], new["y"], new["phi"]])
        obs = np.array([new["range"], new["bearing"]])
        turn = new.get("phi_turn", turn)
        if small:
            converged = True
            break
    return Calibration(tuple(float(v) for v in odo), tuple(float(v) for v in obs), it, converged, history,
                       time.perf_counter() - t0, turn_sigma=turn)
