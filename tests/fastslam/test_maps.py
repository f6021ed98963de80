"""The copy-on-write particle maps (fastslam/maps.py) against a dense reference, and the filters
built on them against the dense implementation they replaced (tests/fastslam/dense_reference.py)."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from datasets import default_course, get_regime, simulate
from fastslam import FastSLAM1, FastSLAM2
from fastslam.maps import ParticleMaps

_spec = importlib.util.spec_from_file_location("dense_reference", Path(__file__).with_name("dense_reference.py"))
dense_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dense_reference)

M = 6
KEYS = 40  # keys drawn from 0..KEYS-1 (beyond the initial capacity: the tree grows)


class DenseMaps:
    """The reference: each particle's map a dense (KEYS, 5) array and a held mask."""

    def __init__(self):
        self.vals = np.zeros((M, KEYS + 8, 5))
        self.held = np.zeros((M, KEYS + 8), dtype=bool)

    def resample(self, idx):
        self.vals = self.vals[idx].copy()
        self.held = self.held[idx].copy()


def _pairs(data):
    rows = data.draw(st.lists(st.integers(0, M - 1), min_size=1, max_size=8))
    keys = data.draw(st.lists(st.integers(0, KEYS - 1), min_size=len(rows), max_size=len(rows)))
    pairs = sorted(set(zip(rows, keys, strict=True)))
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def _check(pm: ParticleMaps, ref: DenseMaps):
    keys = np.arange(KEYS + 8)
    vals, held = pm.get(keys)  # (K, M, 5), (K, M)
    np.testing.assert_array_equal(held.T, ref.held)
    np.testing.assert_array_equal(vals.swapaxes(0, 1)[ref.held], ref.vals[ref.held])
    np.testing.assert_array_equal(pm.count, ref.held.sum(axis=1))
    np.testing.assert_array_equal(pm.keys_held(), np.flatnonzero(ref.held.any(axis=0)))
    s = pm.stats()
    # memory: never more EKFs alive than particle-landmark pairs (sharing), never fewer than distinct values
    assert s["ekf_alive"] <= int(ref.held.sum())
    distinct = {tuple(v) for v in ref.vals[ref.held]}
    assert s["ekf_alive"] >= len(distinct)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), fanout=st.sampled_from([2, 3, 4, 16]))
def test_maps_match_dense_reference_on_random_operations(data, fanout):
    """Shared-key updates, per-particle writes, appends, deletions and resamplings, in random order,
    with tiny initial pools (collections and growth happen): every particle's map equals the dense
    reference after every operation, so writing one particle's landmark never changes another's."""
    pm = ParticleMaps(M, capacity=4, fanout=fanout, reserve=2)
    ref = DenseMaps()
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ops = data.draw(st.lists(st.sampled_from(["shared", "pairs", "append", "delete", "resample"]),
                             min_size=1, max_size=25))
    for op in ops:
        if op == "shared":  # known association: the same distinct keys in every particle
            keys = np.array(sorted(set(data.draw(st.lists(st.integers(0, KEYS - 1), min_size=1, max_size=6)))))
            keys = rng.permutation(keys)
            slot, ent = pm.prepare(keys)
            np.testing.assert_array_equal(ent != 0, ref.held[:, keys].T)
            new = rng.normal(size=(keys.size, M, 5))
            pm.store(slot, ent, new)
            ref.vals[:, keys] = new.swapaxes(0, 1)
            ref.held[:, keys] = True
        elif op == "pairs":
            rows, keys = _pairs(data)
            new = rng.normal(size=(rows.size, 5))
            pm.set(rows, keys, new)
            ref.vals[rows, keys] = new
            ref.held[rows, keys] = True
        elif op == "append":  # each particle adds a landmark of its own
            rows = np.array(sorted(set(data.draw(st.lists(st.integers(0, M - 1), min_size=1, max_size=M)))))
            new = rng.normal(size=(rows.size, 5))
            got = pm.append(rows, new)
            for r, k, v in zip(rows, got, new, strict=True):
                assert not ref.held[r, k]
                if k >= ref.held.shape[1]:
                    pytest.skip("append went past the reference's key range")
                ref.vals[r, k] = v
                ref.held[r, k] = True
        elif op == "delete":
            rows, keys = _pairs(data)
            pm.delete(rows, keys)
            ref.held[rows, keys] = False
        else:
            idx = rng.integers(0, M, size=M)
            pm.resample(idx)
            ref.resample(idx)
        _check(pm, ref)


def test_resampling_shares_and_writes_copy():
    """After resampling every particle from particle 0, one EKF per landmark is alive; an update of
    every particle then gives each its own copy, and particle 0's old values survive nowhere else."""
    pm = ParticleMaps(5, capacity=100, fanout=4)
    keys = np.arange(50)
    vals = np.arange(250.0).reshape(50, 5)
    pm.assign_shared(keys, vals)
    assert pm.stats()["ekf_alive"] == 50
    slot, ent = pm.prepare(np.array([7, 3]))
    new = np.arange(2 * 5 * 5, dtype=float).reshape(2, 5, 5) + 1000
    pm.store(slot, ent, new)
    assert pm.stats()["ekf_alive"] == 50 + 2 * 5 - 2  # the two old EKFs of keys 3 and 7 are garbage now
    pm.resample(np.zeros(5, dtype=int))
    assert pm.stats()["ekf_alive"] == 50
    got, held = pm.get(np.array([7, 3, 8]))
    assert held.all()
    np.testing.assert_array_equal(got[:2], np.broadcast_to(new[:, :1], (2, 5, 5)))
    np.testing.assert_array_equal(got[2], np.broadcast_to(vals[8], (5, 5)))
    pm.set(np.array([2]), np.array([8]), np.full((1, 5), -1.0))  # one particle writes
    got, _ = pm.get(np.array([8]))
    np.testing.assert_array_equal(got[0, 2], -1.0)
    np.testing.assert_array_equal(got[0, [0, 1, 3, 4]], np.broadcast_to(vals[8], (4, 5)))


def test_memory_does_not_scale_with_particles_times_landmarks():
    """10,000 shared landmarks in 1000 particles: memory of about one EKF per landmark, not M x N."""
    pm = ParticleMaps(1000, capacity=10_000, fanout=16)
    pm.assign_shared(np.arange(10_000), np.ones((10_000, 5)))
    for t in range(20):  # scans of 5 landmarks each, with resampling in between
        keys = np.arange(5) + 5 * t
        slot, ent = pm.prepare(keys)
        pm.store(slot, ent, np.full((5, 1000, 5), float(t)))
        pm.resample(np.sort(np.random.default_rng(t).integers(0, 1000, 1000)))
    s = pm.stats()
    assert s["ekf_alive"] <= 10_000 + 20 * 5 * 1000
    assert pm.nbytes() < 0.1 * 1000 * 10_000 * 5 * 8


# ----------------------------------------------------------------------- filters vs the dense code

CFGS = [FastSLAM1(n_particles=1), FastSLAM1(n_particles=100), FastSLAM2(n_particles=100),
        FastSLAM2(n_particles=30, weighting="ratio"), FastSLAM2(n_particles=10, proposal=False),
        FastSLAM1(n_particles=20, resampler="residual", resample_threshold=0.9)]


@pytest.fixture(scope="module", params=["nominal", "very_high_motion"])
def ci_log(request):
    """A log like the ci profile's: one loop of the default course (its first 2000 steps)."""
    log = simulate(default_course(), get_regime(request.param), loops=1, rng=np.random.default_rng(2), seed=2)
    return log.head(2000)


@pytest.mark.parametrize("cfg", CFGS, ids=lambda c: f"{type(c).__name__}-{c.n_particles}")
def test_filters_equal_the_dense_implementation(ci_log, cfg):
    run_cls = dense_reference.DenseFS2Run if isinstance(cfg, FastSLAM2) else dense_reference.DenseFS1Run
    ref = run_cls(cfg, ci_log, np.random.default_rng(3)).execute()
    est = cfg.run(ci_log, np.random.default_rng(3))
    assert est.n_resamples == ref.n_resamples
    for f in ("pose_mean", "pose_cov", "ess", "nis_value", "nis_step", "landmark_ids"):
        np.testing.assert_array_equal(getattr(est, f), getattr(ref, f), err_msg=f)
    for f in ("landmark_mean", "landmark_cov"):  # the moments' sums may associate differently
        np.testing.assert_allclose(getattr(est, f), getattr(ref, f), rtol=1e-12, atol=1e-12, err_msg=f)


def test_repeated_landmark_in_one_scan_is_sequential(log_small):
    """A scan observing a landmark twice: the second observation sees the first's update, as in
    the dense code (the filters split such scans into runs of distinct landmarks)."""
    log = log_small.head(600)
    steps = log.obs_step.copy()
    dup = np.flatnonzero(np.diff(steps) == 0)[::7]  # repeat some observations within their scan
    order = np.sort(np.concatenate([np.arange(steps.size), dup]))
    log2 = replace(log, obs_step=log.obs_step[order], obs_landmark=log.obs_landmark[order],
                   obs_range=log.obs_range[order], obs_bearing=log.obs_bearing[order])
    for cfg in (FastSLAM1(n_particles=8), FastSLAM2(n_particles=8), FastSLAM2(n_particles=8, weighting="ratio")):
        run_cls = dense_reference.DenseFS2Run if isinstance(cfg, FastSLAM2) else dense_reference.DenseFS1Run
        ref = run_cls(cfg, log2, np.random.default_rng(4)).execute()
        est = cfg.run(log2, np.random.default_rng(4))
        np.testing.assert_array_equal(est.pose_mean, ref.pose_mean)
        np.testing.assert_array_equal(est.nis_value, ref.nis_value)
        np.testing.assert_allclose(est.landmark_mean, ref.landmark_mean, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("cfg", [FastSLAM1(n_particles=50), FastSLAM2(n_particles=50, weighting="ratio")],
                         ids=["FastSLAM1", "FastSLAM2-ratio"])
def test_filters_equal_the_dense_implementation_with_a_deep_tree(ci_log, cfg, monkeypatch):
    """The same with narrow nodes (fanout 4: three levels for the 35 landmarks), so that path
    copying through several levels is exercised by the filters too."""
    import fastslam.core

    monkeypatch.setattr(fastslam.core, "DENSE_MAX", 0)
    monkeypatch.setattr(fastslam.core, "FANOUT", 4)
    run_cls = dense_reference.DenseFS2Run if isinstance(cfg, FastSLAM2) else dense_reference.DenseFS1Run
    ref = run_cls(cfg, ci_log, np.random.default_rng(3)).execute()
    est = cfg.run(ci_log, np.random.default_rng(3))
    assert est.n_resamples == ref.n_resamples > 0
    for f in ("pose_mean", "pose_cov", "ess", "nis_value"):
        np.testing.assert_array_equal(getattr(est, f), getattr(ref, f), err_msg=f)
    np.testing.assert_allclose(est.landmark_mean, ref.landmark_mean, rtol=1e-12, atol=1e-12)
