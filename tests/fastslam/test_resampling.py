"""Resampling schemes: unbiased offspring counts, exact cases, sizes, Neff, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fastslam.resampling import (
    RESAMPLERS,
    effective_sample_size,
    effective_sample_size_log,
    get_resampler,
)

SCHEMES = sorted(RESAMPLERS)
LOW_VARIANCE = ["residual", "stratified", "systematic"]


@pytest.mark.parametrize("name", SCHEMES)
@pytest.mark.parametrize("m", [10, 7, 25])
def test_offspring_counts_unbiased(name, m):
    """Mean offspring count of every parent over many draws is m w_i within a few standard errors.

    Ten parents per case, so the per-parent bound is Bonferroni-adjusted: |z| <= 4 (family-wise false
    alarm ~6e-4, where 3 SE per parent would fail ~3% of cases by chance), and the sum of z^2 within
    the 0.999 chi-square quantile (10 dof); the typical parent is well within 3 SE."""
    rng = np.random.default_rng(100 + m)
    w = rng.dirichlet(np.full(10, 0.7))
    scheme = get_resampler(name)
    reps = 4000
    counts = np.empty((reps, w.size))
    for r in range(reps):
        idx = scheme(w, rng, m)
        counts[r] = np.bincount(idx, minlength=w.size)
    mean = counts.mean(axis=0)
    se = counts.std(axis=0, ddof=1) / np.sqrt(reps)
    expected = m * w
    z = (mean - expected) / np.maximum(se, 1e-12)
    assert np.all(np.abs(z) <= 4.0), (name, z)
    assert np.sum(z**2) <= chi2.ppf(0.999, w.size), (name, z)
    assert np.median(np.abs(z)) <= 3.0
    assert np.all(counts.sum(axis=1) == m)


@pytest.mark.parametrize("name", LOW_VARIANCE)
@pytest.mark.parametrize("n", [1, 3, 10, 49, 100, 1000])
def test_equal_weights_give_every_index_once(name, n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        idx = get_resampler(name)(np.full(n, 1.0 / n), rng)
        np.testing.assert_array_equal(idx, np.arange(n))
    # unnormalised equal weights too
    np.testing.assert_array_equal(get_resampler(name)(np.full(n, 3.0), rng), np.arange(n))


@pytest.mark.parametrize("name", SCHEMES)
def test_one_hot_gives_all_the_same(name):
    rng = np.random.default_rng(3)
    for hot in (0, 4, 9):
        w = np.zeros(10)
        w[hot] = 1.0
        for m in (1, 10, 33):
            idx = get_resampler(name)(w, rng, m)
            assert idx.shape == (m,)
            assert np.all(idx == hot)


@pytest.mark.parametrize("name", SCHEMES)
def test_size_dtype_range_and_order(name):
    rng = np.random.default_rng(4)
    w = rng.random(50)
    for m in (1, 2, 50, 51, 500):
        idx = get_resampler(name)(w, rng, m)
        assert idx.shape == (m,)
        assert idx.dtype.kind == "i"
        assert idx.min() >= 0 and idx.max() < 50
        assert np.all(np.diff(idx) >= 0)


def test_systematic_draws_one_uniform_stratified_m():
    """The documented draws: systematic consumes one uniform per call, stratified m."""
    w = np.random.default_rng(0).random(20)
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    get_resampler("systematic")(w, a)
    b.random()
    assert a.random() == b.random()
    get_resampler("stratified")(w, a)
    b.random(20)
    assert a.random() == b.random()


def test_low_variance_schemes_bound_the_counts():
    """Systematic and residual give floor(m w_i) or more copies (never fewer)."""
    rng = np.random.default_rng(8)
    w = rng.dirichlet(np.ones(30))
    for name in ("systematic", "residual"):
        for _ in range(200):
            c = np.bincount(get_resampler(name)(w, rng), minlength=30)
            assert np.all(c >= np.floor(30 * w) - 1e-9)
            if name == "systematic":
                assert np.all(c <= np.ceil(30 * w))


def test_effective_sample_size():
    assert effective_sample_size(np.full(8, 0.125)) == pytest.approx(8.0)
    assert effective_sample_size(np.full(8, 5.0)) == pytest.approx(8.0)
    assert effective_sample_size(np.eye(5)[2]) == pytest.approx(1.0)
    w = np.array([0.5, 0.25, 0.25])
    assert effective_sample_size(w) == pytest.approx(1.0 / (0.25 + 0.0625 + 0.0625))
    lw = np.log(w) + 1000.0  # large offsets do not overflow
    assert effective_sample_size_log(lw) == pytest.approx(effective_sample_size(w))
    assert 1.0 <= effective_sample_size(np.random.default_rng(1).random(100)) <= 100.0


@pytest.mark.parametrize("bad", [[], [0.0, 0.0], [1.0, -0.1], [1.0, np.nan], [[0.5, 0.5]]])
def test_bad_weights_refused(bad):
    with pytest.raises(ValueError):
        get_resampler("systematic")(np.array(bad, dtype=float), np.random.default_rng(0))


def test_bad_size_and_name_refused():
    with pytest.raises(ValueError):
        get_resampler("systematic")(np.ones(3), np.random.default_rng(0), 0)
    with pytest.raises(ValueError, match="unknown resampler"):
        get_resampler("bogus")
