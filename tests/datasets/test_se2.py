"""datasets.se2, the one home of the pose geometry: Jacobians against central differences, the group
identities, frame conversions, the equivariance check (with negative controls), segment integration
against step-by-step integration, and the closed-form alignment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from datasets import BicycleModel, UnicycleModel, se2, wrap_angle

finite = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-3.1, 3.1, allow_nan=False)
pose = st.tuples(finite, finite, angle).map(np.array)


def _num_jac(f, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = h
        a, b = f(x + d), f(x - d)
        diff = a - b
        diff[2] = wrap_angle(diff[2])
        cols.append(diff / (2 * h))
    return np.stack(cols, axis=1)


@settings(max_examples=60, deadline=None)
@given(pose, pose)
def test_compose_jacobians_match_central_differences(p, q):
    Jp, Jq = se2.compose_jacobians(p, q)
    np.testing.assert_allclose(Jp, _num_jac(lambda x: se2.compose(x, q), p), atol=1e-5)
    np.testing.assert_allclose(Jq, _num_jac(lambda x: se2.compose(p, x), q), atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(pose, pose)
def test_group_identities(p, q):
    ident = se2.compose(p, se2.inverse(p))
    np.testing.assert_allclose(ident[:2], 0.0, atol=1e-9)
    assert abs(wrap_angle(ident[2])) < 1e-12
    back = se2.compose(p, se2.between(p, q))
    np.testing.assert_allclose(back[:2], q[:2], atol=1e-9)
    assert abs(wrap_angle(back[2] - q[2])) < 1e-12
    np.testing.assert_allclose(se2.between(p, q), se2.compose(se2.inverse(p), q), atol=1e-9)


def test_rotation_blocks_and_frames():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((5, 3, 3))
    P = A @ A.transpose(0, 2, 1)
    phi = rng.uniform(-3, 3, 5)
    J = se2.rot_block(phi)
    np.testing.assert_allclose(J[:, :2, :2], se2.rotation(phi))
    np.testing.assert_allclose(se2.body_to_world(P, phi), J @ P @ J.transpose(0, 2, 1), atol=1e-12)
    np.testing.assert_allclose(se2.world_to_body(se2.body_to_world(P, phi), phi), P, atol=1e-12)


class _Drift(BicycleModel):
    """A world-fixed drift: the values break the symmetry."""

    def step(self, pose, u):
        out = super().step(pose, u)
        out[..., 0] += 0.01 * np.asarray(pose)[..., 1]
        return out


class _BadJacobian(BicycleModel):
    """Correct values, but a Jacobian in world coordinates that does not rotate with the pose."""

    def jacobians(self, pose, u):
        F, G = super().jacobians(pose, u)
        G = G.copy()
        G[..., 0, 0] = self.dt
        return F, G


def test_is_equivariant_checks_values_and_jacobians():
    u = np.array([[3.0, 0.1], [3.0, -0.2]])
    assert se2.is_equivariant(BicycleModel(), u) and se2.is_equivariant(UnicycleModel(), u)
    assert not se2.is_equivariant(_Drift(), u)
    assert not se2.is_equivariant(_BadJacobian(), u)


@pytest.mark.parametrize("model", [BicycleModel(), UnicycleModel(dt=0.02)])
def test_segments_from_the_identity_compose_onto_any_start(model):
    rng = np.random.default_rng(4)
    controls = np.column_stack([rng.uniform(0.5, 3, 40), rng.uniform(-0.4, 0.4, 40)])
    Q = np.diag([0.3**2, 0.05**2])
    bounds = [(0, 8), (8, 16), (16, 21), (21, 40)]
    delta, Phi, Sig = se2.integrate_segments(model, controls, bounds, Q, with_phi=True)
    d2, S2 = se2.integrate_segments(model, controls, bounds, Q)
    np.testing.assert_array_equal(delta, d2)
    np.testing.assert_array_equal(Sig, S2)
    start = np.array([12.0, -3.0, 2.5])
    for i, (a, b) in enumerate(bounds):
        end, Phi_w, Sig_w = se2.integrate(model, start, controls[a:b], Q)
        got = se2.compose(start, delta[i])
        np.testing.assert_allclose(got[:2], end[:2], atol=1e-9)
        assert abs(wrap_angle(got[2] - end[2])) < 1e-12
        J = se2.rot_block(start[2])
        np.testing.assert_allclose(J @ Sig[i] @ J.T, Sig_w, atol=1e-12)
        np.testing.assert_allclose(se2.compose_jacobians(start, delta[i])[0], Phi_w, atol=1e-9)
        np.testing.assert_allclose(J @ Phi[i] @ J.T, Phi_w, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(angle, st.tuples(finite, finite).map(np.array), st.integers(0, 2**31 - 1))
def test_alignment_recovers_a_rigid_motion(theta, t, seed):
    q = np.random.default_rng(seed).uniform(-20, 20, (12, 2))
    p = se2.apply_se2(theta, t, q)
    th, tt = se2.align_se2(p, q)
    np.testing.assert_allclose(se2.apply_se2(th, tt, p), q, atol=1e-7)


def test_alignment_ignores_non_finite_points_and_degenerates_to_identity():
    assert se2.align_se2(np.full((3, 2), np.nan), np.zeros((3, 2)))[0] == 0.0
    q = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    p = q + [1.0, 1.0]
    p_bad = np.vstack([p, [np.inf, 0.0]])
    th, t = se2.align_se2(p_bad, np.vstack([q, [0.0, 0.0]]))
    np.testing.assert_allclose(se2.apply_se2(th, t, p), q, atol=1e-12)
