"""Behaviour of FastSLAM 1.0 / 2.0 on small logs: estimate contract, noise-free tracking, a unicycle
log, determinism, configuration checks, and the numerical building blocks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from datasets import (
    ConfigError,
    Log,
    Noise,
    UnicycleModel,
    config_dict,
    load_estimate,
    observe,
    save_estimate,
    validate_estimate,
    validate_log,
    wrap_angle,
)
from fastslam import FastSLAM1, FastSLAM2
from fastslam.core import NormalStream, pose_moments
from fastslam.fastslam2 import _propagate_shear, chol3, chol3_matrix, gauss3_logpdf_chol
from validation.registry import make_estimator
from validation.runner import run_estimator

FILTERS = [
    ("fs1", FastSLAM1),
    ("fs2-marginal", lambda **kw: FastSLAM2(weighting="marginal", **kw)),
    ("fs2-ratio", lambda **kw: FastSLAM2(weighting="ratio", **kw)),
]
IDS = [f[0] for f in FILTERS]


def pos_err(log, est):
    return np.hypot(*(est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]).T)


@pytest.mark.parametrize("name,make", FILTERS, ids=IDS)
def test_estimate_contract(log_small, tmp_path, name, make):
    log = log_small.head(800)
    est = make(n_particles=20).run(log, np.random.default_rng(1))
    validate_estimate(est)
    np.testing.assert_array_equal(est.epochs, log.epochs)
    assert est.log_sha256 == log.sha256
    assert est.estimator in ("fastslam1", "fastslam2")
    assert est.config["n_particles"] == 20
    assert np.all(np.isfinite(est.pose_mean)) and np.all(np.isfinite(est.pose_cov))
    assert np.all(np.abs(est.pose_mean[:, 2]) <= np.pi)
    assert np.all((est.ess >= 1 - 1e-9) & (est.ess <= 20 + 1e-9))
    assert est.n_resamples == est.info["n_resamples"] >= 1
    seen = np.unique(log.obs_landmark)
    np.testing.assert_array_equal(np.sort(est.landmark_ids), seen)
    assert est.nis_step.shape == est.nis_value.shape and est.nis_value.size > 50
    assert np.all(np.isin(est.nis_step, log.scan_steps)) and np.all(est.nis_value >= 0)
    # covariances symmetric PSD
    for C in (est.pose_cov, est.landmark_cov):
        np.testing.assert_allclose(C, C.swapaxes(1, 2), atol=1e-15)
        assert np.all(np.linalg.eigvalsh(C) > -1e-12)
    back = load_estimate(save_estimate(est, tmp_path / "e.npz"))
    np.testing.assert_array_equal(back.pose_mean, est.pose_mean)
    assert back.n_resamples == est.n_resamples


def test_run_through_the_registry(log_small):
    log = log_small.head(300)
    a = run_estimator("fastslam2", {"n_particles": 5, "weighting": "ratio"}, log, np.random.default_rng(3), seed=3)
    b = run_estimator("fastslam1", {"n_particles": 5, "resampler": "residual"}, log, np.random.default_rng(3), seed=3)
    assert a.config["weighting"] == "ratio" and b.config["resampler"] == "residual"
    assert a.seed == 3 and a.wall_time_s > 0


@pytest.mark.parametrize("name,make", FILTERS, ids=IDS)
def test_noise_free_log_tracks_truth_to_millimetres(log_small_noise_free, name, make):
    log = log_small_noise_free
    est = make(n_particles=10).run(log, np.random.default_rng(2))
    assert pos_err(log, est).max() < 1e-3
    head_err = np.abs(wrap_angle(est.pose_mean[:, 2] - log.true_poses[est.epochs, 2]))
    assert head_err.max() < 1e-4
    truth = log.landmarks[np.searchsorted(log.landmark_ids, est.landmark_ids)]
    assert np.hypot(*(est.landmark_mean - truth).T).max() < 1e-3


def test_seeded_runs_are_reproducible(log_small):
    log = log_small.head(400)
    for make in (FastSLAM1, FastSLAM2):
        a = make(n_particles=8).run(log, np.random.default_rng(7))
        b = make(n_particles=8).run(log, np.random.default_rng(7))
        c = make(n_particles=8).run(log, np.random.default_rng(8))
        np.testing.assert_array_equal(a.pose_mean, b.pose_mean)
        np.testing.assert_array_equal(a.nis_value, b.nis_value)
        assert not np.array_equal(a.pose_mean, c.pose_mean)


# --------------------------------------------------------------------------------- unicycle log


def unicycle_log(template: Log, seed=4, T=1600) -> Log:
    """A hand-built log with the unicycle model (odometry v, omega): a circle of radius 10 m
    around (0, 10) with landmarks inside and outside it."""
    rng = np.random.default_rng(seed)
    model = UnicycleModel(dt=0.02)
    noise = Noise(sigma_v=0.2, sigma_g=0.1, sigma_r=0.1, sigma_b=np.radians(1.0))
    true_u = np.tile([2.0, 0.2], (T, 1))
    poses = np.empty((T + 1, 3))
    poses[0] = 0.0
    for k in range(T):
        poses[k + 1] = model.step(poses[k], true_u[k])
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    lm = np.concatenate([np.c_[6 * np.cos(ang), 10 + 6 * np.sin(ang)],
                         np.c_[15 * np.cos(ang + 0.3), 10 + 15 * np.sin(ang + 0.3)]])
    ids = np.arange(50, 50 + len(lm))
    controls = true_u + rng.standard_normal((T, 2)) * [noise.sigma_v, noise.sigma_g]
    every = 10
    steps, lms, zs = [], [], []
    for k in range(0, T + 1, every):
        z = observe(poses[k], lm)
        vis = np.flatnonzero((z[:, 0] < 20.0) & (np.abs(z[:, 1]) < np.pi / 2))
        for i in vis:
            steps.append(k)
            lms.append(ids[i])
            zs.append(z[i] + rng.standard_normal(2) * [noise.sigma_r, noise.sigma_b])
    zs = np.array(zs)
    header = {**template.header, "vehicle": model.header(),
              "sensor": {"max_range": 20.0, "fov": np.pi, "observe_every": every},
              "true_noise": noise.as_dict(), "assumed_noise": noise.as_dict(), "course": "unicycle_circle"}
    log = Log(header=header, controls=controls, true_controls=true_u, true_poses=poses,
              obs_step=np.array(steps), obs_landmark=np.array(lms), obs_range=zs[:, 0],
              obs_bearing=wrap_angle(zs[:, 1]), landmark_ids=ids, landmarks=lm)
    return validate_log(log)


@pytest.mark.parametrize("name,make", FILTERS, ids=IDS)
def test_unicycle_log_runs_unchanged(log_small, name, make):
    log = unicycle_log(log_small)
    assert log.motion_model.name == "unicycle"
    est = make(n_particles=30).run(log, np.random.default_rng(5))
    validate_estimate(est)
    err = pos_err(log, est)
    dead = [log.start_pose]
    for u in log.controls:
        dead.append(log.motion_model.step(dead[-1], u))
    drift = np.hypot(*(np.array(dead)[:, :2] - log.true_poses[:, :2]).T).max()
    assert drift > 0.5  # dead reckoning with these controls drifts; the filters stay close
    assert np.median(err) < 0.2 and err.max() < 0.5 * drift


# ------------------------------------------------------------------------------- configuration


@pytest.mark.parametrize("bad", [
    {"n_particles": 0}, {"n_particles": 2.5}, {"n_particles": True}, {"resample_threshold": 1.5},
    {"resample_threshold": -0.1}, {"resample_threshold": "high"}, {"resampler": "bogus"},
])
def test_bad_config_refused(bad):
    for cls in (FastSLAM1, FastSLAM2):
        with pytest.raises(ValueError):
            cls(**bad)
    with pytest.raises(ConfigError):
        make_estimator("fastslam1", bad)


def test_fastslam2_options():
    # the recorded configuration (and so its hash and random stream) of known association is unchanged
    assert config_dict(FastSLAM2()) == {"n_particles": 100, "resample_threshold": 0.75,
                                        "resampler": "systematic", "weighting": "marginal", "proposal": True}
    assert config_dict(FastSLAM1()) == {"n_particles": 100, "resample_threshold": 0.75,
                                        "resampler": "systematic"}
    assert dataclasses.asdict(FastSLAM1())["association"] == "known"
    with pytest.raises(ValueError, match="weighting"):
        FastSLAM2(weighting="optimal")
    with pytest.raises(ValueError, match="proposal"):
        FastSLAM2(proposal="yes")
    with pytest.raises(ConfigError, match="unknown parameter"):
        make_estimator("fastslam1", {"weighting": "ratio"})


def test_threshold_zero_never_resamples_one_always(log_small):
    log = log_small.head(300)
    assert FastSLAM1(n_particles=10, resample_threshold=0.0).run(log, np.random.default_rng(0)).n_resamples == 0
    est = FastSLAM1(n_particles=10, resample_threshold=1.0).run(log, np.random.default_rng(0))
    n_weighted = np.count_nonzero(est.ess < 10 - 1e-9)
    assert est.n_resamples == n_weighted > 0


# ------------------------------------------------------------------------------ building blocks


def test_normal_stream_is_chunk_independent():
    a = NormalStream(np.random.default_rng(1), (4, 2), block_rows=7)
    b = NormalStream(np.random.default_rng(1), (4, 2), block_rows=1000)
    got_a = np.concatenate([a.take(n) for n in (3, 1, 9, 20, 2)])
    got_b = np.concatenate([b.take(n) for n in (8, 27)])
    np.testing.assert_array_equal(got_a, got_b)
    np.testing.assert_array_equal(got_a, np.random.default_rng(1).standard_normal((35, 4, 2)))


def test_chol3_matches_numpy_and_handles_zero():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((50, 3, 3))
    P = A @ A.swapaxes(1, 2) + 1e-3 * np.eye(3)
    L = chol3_matrix(P)
    np.testing.assert_allclose(L, np.linalg.cholesky(P), rtol=1e-12, atol=1e-12)
    assert np.all(chol3_matrix(np.zeros((2, 3, 3))) == 0)
    # a PSD rank-2 matrix still factors: L L^T = P
    v = rng.standard_normal((3, 2))
    P2 = (v @ v.T)[None]
    L2 = chol3_matrix(P2)
    np.testing.assert_allclose(L2 @ L2.swapaxes(1, 2), P2, atol=1e-12)
    d = rng.standard_normal((50, 3))
    ref = [(-0.5 * x @ np.linalg.solve(p, x) - 0.5 * np.log(np.linalg.det(p)) - 1.5 * np.log(2 * np.pi))
           for x, p in zip(d, P, strict=True)]
    np.testing.assert_allclose(gauss3_logpdf_chol(d, chol3(P)), ref, rtol=1e-10)


@pytest.mark.parametrize("model", ["bicycle", "unicycle"])
def test_closed_form_propagation_equals_the_recursion(log_small, model):
    rng = np.random.default_rng(3)
    m = log_small.motion_model if model == "bicycle" else UnicycleModel(dt=0.02)
    n, M = 8, 6
    poses = rng.standard_normal((n, M, 3)) * [5, 5, 2]
    u = np.c_[rng.uniform(0, 3, n), rng.uniform(-0.5, 0.5, n)][:, None, :]
    F, G = m.jacobians(poses, u)
    Q = np.array([[0.09, 0.001], [0.001, 0.003]])
    A = rng.standard_normal((M, 3, 3))
    P = A @ A.swapaxes(1, 2)
    ref = P.copy()
    for j in range(n):
        ref = F[j] @ ref @ F[j].swapaxes(1, 2) + G[j] @ Q @ G[j].swapaxes(1, 2)
    np.testing.assert_allclose(_propagate_shear(P, F, G, Q), ref, rtol=1e-11, atol=1e-13)


def test_pose_moments_circular_heading_and_spread():
    w = np.array([0.5, 0.5])
    pose = np.array([[0.0, 0.0, np.pi - 0.1], [2.0, 0.0, -np.pi + 0.1]])
    mean, cov = pose_moments(w, pose)
    assert abs(wrap_angle(mean[2] - np.pi)) < 1e-12
    assert mean[0] == pytest.approx(1.0)
    assert cov[0, 0] == pytest.approx(1.0)
    assert cov[2, 2] == pytest.approx(0.01)  # deviations wrapped about the circular mean
    extra = np.tile(np.eye(3) * 0.5, (2, 1, 1))
    _, cov2 = pose_moments(w, pose, extra)
    np.testing.assert_allclose(cov2 - cov, np.eye(3) * 0.5)


def test_simulated_log_is_used_with_its_assumed_noise(log_small):
    """Telling the filter a 10x larger sensor noise changes the result (R is read from the log)."""
    log = log_small.head(400)
    hdr = {**log.header, "assumed_noise": {**log.header["assumed_noise"],
                                           "sigma_r": 10 * log.header["assumed_noise"]["sigma_r"]}}
    a = FastSLAM2(n_particles=5).run(log, np.random.default_rng(0))
    b = FastSLAM2(n_particles=5).run(log.replace(header=hdr), np.random.default_rng(0))
    assert not np.allclose(a.pose_mean, b.pose_mean)
    assert np.mean(b.nis_value) < np.mean(a.nis_value)


@pytest.mark.parametrize("name,make", FILTERS, ids=IDS)
def test_generic_motion_path_equals_the_equivariant_one(log_small, monkeypatch, name, make):
    """Stepping every particle with the model at every step (the path for a model that is not
    SE(2)-equivariant) gives the same estimate as composing body-frame segments."""
    import fastslam.fastslam1 as f1
    import fastslam.fastslam2 as f2

    log = log_small.head(600)
    fast = make(n_particles=12).run(log, np.random.default_rng(9))
    monkeypatch.setattr(f1, "is_equivariant", lambda *a: False)
    monkeypatch.setattr(f2, "is_equivariant", lambda *a: False)
    slow = make(n_particles=12).run(log, np.random.default_rng(9))
    np.testing.assert_allclose(slow.pose_mean, fast.pose_mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(slow.pose_cov, fast.pose_cov, rtol=1e-8, atol=1e-13)
    np.testing.assert_allclose(slow.landmark_mean, fast.landmark_mean, rtol=1e-9, atol=1e-9)
    assert slow.n_resamples == fast.n_resamples


def test_equivariance_check():
    from datasets import BicycleModel
    from datasets.se2 import is_equivariant as se2_equivariant

    assert se2_equivariant(BicycleModel(), np.array([[3.0, 0.1]]))
    assert se2_equivariant(UnicycleModel(), np.array([[1.0, 0.3]]))

    class Drift(BicycleModel):  # a position-dependent drift breaks the symmetry
        def step(self, pose, u):
            out = super().step(pose, u)
            out[..., 0] += 0.01 * np.asarray(pose)[..., 1]
            return out

    assert not se2_equivariant(Drift(), np.array([[3.0, 0.1]]))


def test_disabling_the_proposal_degrades_fastslam2(tools):
    """proposal=False (sampling from the propagated motion only) is the deliberately degraded
    estimator: its importance weights are more uneven (lower mean ESS) on every seed."""
    from datasets import get_regime, simulate

    for seed in range(2):
        log = simulate(tools.small_course(), get_regime("high_motion"), loops=1,
                       rng=np.random.default_rng(3000 + seed), seed=seed)
        good = FastSLAM2(n_particles=20).run(log, np.random.default_rng(seed))
        bad = FastSLAM2(n_particles=20, proposal=False).run(log, np.random.default_rng(seed))
        assert bad.ess.mean() < 0.8 * good.ess.mean()
        assert bad.n_resamples > good.n_resamples


@pytest.mark.parametrize("regime", ["nominal", "very_high_motion"])
def test_ratio_and_marginal_weights_agree_without_resampling(tools, regime):
    """Independent check of both FastSLAM 2.0 weightings: without resampling the particle states do
    not depend on the weights, so both runs carry identical particles, and likelihood x prior /
    proposal at the sample must match the marginal likelihood up to linearisation error (exact for a
    linear-Gaussian model). Negative control: FastSLAM 1.0's weights on the same log do not."""
    from datasets import get_regime, simulate
    from fastslam.fastslam1 import _FS1Run
    from fastslam.fastslam2 import _FS2Run

    log = simulate(tools.small_course(), get_regime(regime), loops=1, rng=np.random.default_rng(11), seed=11).head(400)
    runs = {}
    for w in ("marginal", "ratio"):
        r = _FS2Run(FastSLAM2(n_particles=200, weighting=w, resample_threshold=0.0), log, np.random.default_rng(1))
        r.execute()
        runs[w] = r
    np.testing.assert_array_equal(runs["marginal"].pose, runs["ratio"].pose)
    a, b = runs["marginal"].logw, runs["ratio"].logw
    d = (a - b) - (a - b).mean()
    assert a.std() > 1.0  # the weights do differ between particles
    assert d.std() < 0.05 * a.std()
    assert np.corrcoef(a, b)[0, 1] > 0.999
    other = _FS1Run(FastSLAM1(n_particles=200, resample_threshold=0.0), log, np.random.default_rng(1))
    other.execute()
    assert abs(np.corrcoef(a, other.logw)[0, 1]) < 0.5


@pytest.mark.parametrize("name,make", FILTERS, ids=IDS)
def test_log_without_observations_is_dead_reckoning(log_small, name, make):
    log = log_small.head(200)
    none = log.replace(obs_step=log.obs_step[:0], obs_landmark=log.obs_landmark[:0],
                       obs_range=log.obs_range[:0], obs_bearing=log.obs_bearing[:0])
    est = make(n_particles=4).run(none, np.random.default_rng(0))
    validate_estimate(est)
    assert est.landmark_ids.size == 0 and est.landmark_mean.shape == (0, 2) and est.nis_value.size == 0
    assert est.n_resamples == 0 and np.all(est.ess == 4)
    assert est.info["n_weight_resets"] == 0
    # pose uncertainty grows without observations
    spread = np.trace(est.pose_cov[:, :2, :2], axis1=1, axis2=2)
    assert spread[-1] > spread[1] > 0
