"""Tests for twospace_jax.gmm: EM against a known mixture and NumPy, invariances, GMR, bad data.

Compiled functions are module-scoped fixtures and most tests share shapes, so each XLA program is
compiled once (compilation dominates the run time of this file on CPU).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from twospace_jax import basis as basis_lib
from twospace_jax import gmm

TRUE_WEIGHTS = np.array([0.3, 0.5, 0.2])
TRUE_MEANS = np.array([[-1.5, 0.0], [1.5, 0.5], [0.0, 2.0]])
TRUE_COVS = np.array(
    [[[0.20, 0.05], [0.05, 0.10]], [[0.10, -0.03], [-0.03, 0.15]], [[0.15, 0.0], [0.0, 0.05]]]
)
N_ITER = 100


def _sample(rng: np.random.Generator, n: int) -> np.ndarray:
    labels = rng.choice(3, n, p=TRUE_WEIGHTS)
    noise = rng.standard_normal((n, 2))
    chol = np.linalg.cholesky(TRUE_COVS)
    return TRUE_MEANS[labels] + np.einsum("nij,nj->ni", chol[labels], noise)


def _np_log_prob(weights, means, covs, x) -> np.ndarray:
    """Mixture log-density by the textbook formula (explicit inverse and determinant), float64."""
    dens = np.zeros(len(x))
    for w, m, c in zip(weights, means, covs):
        diff = x - m
        maha = np.einsum("ni,ij,nj->n", diff, np.linalg.inv(c), diff)
        dens += w * np.exp(-0.5 * maha) / np.sqrt((2 * np.pi) ** len(m) * np.linalg.det(c))
    return np.log(dens)


def _match(fitted_means, true_means) -> np.ndarray:
    """For each true component, the index of the fitted one with the nearest mean."""
    dist = np.linalg.norm(true_means[:, None] - np.asarray(fitted_means)[None], axis=-1)
    return np.argmin(dist, axis=1)


def _assert_finite(tree) -> None:
    for leaf in jax.tree.leaves(tree):
        assert np.all(np.isfinite(np.asarray(leaf))), tree


@pytest.fixture
def x64():
    """Float64 for one test only (jax_enable_x64 is never switched on globally)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def fit_jit():
    return jax.jit(gmm.fit_with_info, static_argnums=(2, 3))


@pytest.fixture(scope="module")
def data32() -> np.ndarray:
    return _sample(np.random.default_rng(0), 3000).astype(np.float32)


@pytest.fixture(scope="module")
def data64() -> np.ndarray:
    return _sample(np.random.default_rng(1), 500)


@pytest.fixture(scope="module")
def fitted32(fit_jit, data32):
    return fit_jit(jax.random.key(0), data32, 3, N_ITER)


# --- reference comparisons --------------------------------------------------------------------


def test_fit_recovers_known_mixture(fitted32, data32):
    g, info = fitted32
    assert g.weights.shape == (3,) and g.means.shape == (3, 2) and g.covariances.shape == (3, 2, 2)
    assert all(leaf.dtype == jnp.float32 for leaf in g)
    assert info.log_likelihood.shape == (N_ITER,)
    assert int(info.n_empty) == 0 and not bool(info.degenerate)
    match = _match(g.means, TRUE_MEANS)
    assert sorted(match) == [0, 1, 2]
    # Tolerances for 3000 samples, unit-scale separation, component std 0.2-0.45.
    np.testing.assert_allclose(g.means[match], TRUE_MEANS, atol=0.1)
    np.testing.assert_allclose(g.weights[match], TRUE_WEIGHTS, atol=0.03)
    np.testing.assert_allclose(g.covariances[match], TRUE_COVS, atol=0.03)
    np.testing.assert_allclose(np.sum(g.weights), 1.0, rtol=1e-6)
    true = gmm.GMM(*(jnp.asarray(a, jnp.float32) for a in (TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)))
    ll_true = float(gmm.log_likelihood(true, data32))
    ll_fit = float(gmm.log_likelihood(g, data32))
    assert abs(ll_fit - ll_true) <= 0.01 * abs(ll_true)
    np.testing.assert_allclose(info.log_likelihood[-1], ll_fit, rtol=1e-6)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_log_likelihood_matches_numpy(dtype):
    x = _sample(np.random.default_rng(2), 400)
    lw = np.random.default_rng(3).uniform(0.0, 2.0, 400)
    ref = _np_log_prob(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS, x)
    rtol = 1e-5 if dtype == "float32" else 1e-12
    with jax.enable_x64(dtype == "float64"):
        true = gmm.GMM(*(jnp.asarray(a, dtype) for a in (TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)))
        xj = jnp.asarray(x, dtype)
        assert gmm.log_prob(true, xj).dtype == dtype
        np.testing.assert_allclose(gmm.log_prob(true, xj), ref, rtol=rtol)
        np.testing.assert_allclose(gmm.log_likelihood(true, xj), ref.mean(), rtol=rtol)
        weighted = np.sum(lw * ref) / np.sum(lw)
        np.testing.assert_allclose(gmm.log_likelihood(true, xj, lw), weighted, rtol=rtol)
        # No positive weight: a value (-inf), not NaN.
        assert gmm.log_likelihood(true, xj, np.zeros(400)) == -np.inf


# --- EM properties ----------------------------------------------------------------------------


def test_em_never_lowers_log_likelihood(fitted32, fit_jit, data32):
    _, info = fitted32
    assert np.all(np.diff(info.log_likelihood) >= -1e-6)
    w = np.random.default_rng(4).uniform(0.0, 3.0, len(data32)).astype(np.float32)
    w[::7] = 0.0
    _, info_w = fit_jit(jax.random.key(1), data32, 3, N_ITER, w)
    assert int(info_w.n_empty) == 0
    assert np.all(np.diff(info_w.log_likelihood) >= -1e-6)
    assert info_w.log_likelihood[-1] > info_w.log_likelihood[0]


def test_em_never_lowers_log_likelihood_float64(x64, fit_jit, data64):
    w = np.random.default_rng(5).uniform(0.0, 1.0, len(data64))
    g, info = fit_jit(jax.random.key(2), data64, 3, N_ITER, w)
    assert g.means.dtype == jnp.float64 and info.log_likelihood.dtype == jnp.float64
    assert int(info.n_empty) == 0
    assert np.all(np.diff(info.log_likelihood) >= -1e-12)
    np.testing.assert_allclose(info.log_likelihood[-1], gmm.log_likelihood(g, data64, w), rtol=1e-12)


def test_jit_equals_no_jit(fitted32, data32):
    g_jit, info_jit = fitted32
    g, info = gmm.fit_with_info(jax.random.key(0), data32, 3, N_ITER)
    for a, b in zip((*g, *info), (*g_jit, *info_jit)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_vmap_over_keys_equals_loop(fit_jit, data32):
    keys = jax.random.split(jax.random.key(10), 4)
    batched = jax.jit(jax.vmap(gmm.fit_with_info, in_axes=(0, None, None, None)), static_argnums=(2, 3))
    g_b, info_b = batched(keys, data32, 3, N_ITER)
    assert g_b.means.shape == (4, 3, 2)
    for i in range(4):
        g, info = fit_jit(keys[i], data32, 3, N_ITER)
        for a, b in zip((*g, *info), (*g_b, *info_b)):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-5)
        # Every seed finds the three clusters (greedy K-means++ seeding).
        np.testing.assert_allclose(g.means[_match(g.means, TRUE_MEANS)], TRUE_MEANS, atol=0.1)


def test_vmap_over_joints_equals_loop(x64, fit_jit, data64):
    rng = np.random.default_rng(6)
    xs = np.stack([data64, data64[::-1] * 0.5 + 1.0, data64 @ np.array([[0.0, 1.0], [1.0, 0.0]])])
    ws = rng.uniform(0.1, 1.0, xs.shape[:2])
    per_joint = jax.jit(
        jax.vmap(gmm.fit_with_info, in_axes=(None, 0, None, None, 0)), static_argnums=(2, 3)
    )
    key = jax.random.key(3)
    g_b, info_b = per_joint(key, xs, 3, N_ITER, ws)
    assert g_b.covariances.shape == (3, 3, 2, 2)
    for j in range(3):
        g, info = fit_jit(key, xs[j], 3, N_ITER, ws[j])
        for a, b in zip((*g, *info), (*g_b, *info_b)):
            np.testing.assert_allclose(a, b[j], rtol=1e-9, atol=1e-12)


def test_zero_weights_are_ignored(x64, fit_jit, data64):
    outliers = np.random.default_rng(7).normal([8.0, -6.0], 0.3, (100, 2))
    x_aug = np.concatenate([data64, outliers])
    w_aug = np.concatenate([np.ones(len(data64)), np.zeros(len(outliers))])
    key = jax.random.key(4)
    g_aug, info_aug = fit_jit(key, x_aug, 3, N_ITER, w_aug)
    g, info = fit_jit(key, data64, 3, N_ITER, np.ones(len(data64)))
    # Inverse-CDF seeding makes weight-0 points invisible, so this is the same fit, not just close.
    for a, b in zip((*g, *info), (*g_aug, *info_aug)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert np.min(np.linalg.norm(np.asarray(g_aug.means) - [8.0, -6.0], axis=-1)) > 5.0


def test_kmeans_plus_plus_never_seeds_weight_zero_points():
    x = np.random.default_rng(8).normal(size=(100, 2)).astype(np.float32)
    x[:50] += 20.0  # far away, so D² sampling would love them if they had any weight
    w = np.concatenate([np.zeros(50), np.ones(50)]).astype(np.float32)
    seeds = jax.jit(jax.vmap(gmm.kmeans_plus_plus, in_axes=(0, None, None, None)), static_argnums=2)
    centres = np.asarray(seeds(jax.random.split(jax.random.key(5), 64), x, 4, w))
    assert centres.shape == (64, 4, 2)
    # Every centre is a positive-weight data point.
    dist = np.linalg.norm(centres[:, :, None] - x[None, None, 50:], axis=-1)
    assert np.all(np.min(dist, axis=-1) == 0.0)


# --- GMR and the basis ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fit5_jit():
    return jax.jit(gmm.fit, static_argnums=(2, 3))


def test_gmr_recovers_a_line(x64, fit5_jit):
    s = np.linspace(0.0, 1.0, 200)
    x = np.stack([s, 2.0 * s - 0.5], axis=-1)  # noise-free points on f = 2 s - 0.5
    g = fit5_jit(jax.random.key(6), x, 5, N_ITER)
    s_test = np.linspace(0.0, 1.0, 57)
    pred = gmm.gmr(g, s_test)
    assert pred.shape == (57,)
    # The covariance floor biases each local slope by a factor Var(s) / (Var(s) + floor) ~ 1e-4.
    assert np.max(np.abs(pred - (2.0 * s_test - 0.5))) < 1e-3


def _basis_forcing(centres, widths, log_priors, slopes, offsets, s):
    """sum_k softmax_k(l_k - (s - c_k)² / (2 sigma_k²)) (A_k s + B_k), straight from the formula."""
    s = s[:, None]
    gamma = jax.nn.softmax(log_priors - (s - centres) ** 2 / (2.0 * widths**2), axis=-1)
    return jnp.sum(gamma * (slopes * s + offsets), axis=-1)


def test_to_basis_equals_gmr(x64, fit5_jit):
    rng = np.random.default_rng(9)
    s = rng.uniform(0.0, 1.0, 200)
    x = np.stack([s, np.sin(2.0 * np.pi * s) + 0.05 * rng.standard_normal(200)], axis=-1)
    g = fit5_jit(jax.random.key(7), x, 5, N_ITER)
    b = gmm.to_basis(g, 0.0)
    centres, widths, log_priors, slopes, offsets = b  # a plain tuple too
    assert all(a.shape == (5,) and a.dtype == jnp.float64 for a in b)
    assert np.all(np.diff(centres) >= 0.0)
    s_test = np.linspace(-0.1, 1.1, 301)
    expected = gmm.gmr(g, s_test)
    np.testing.assert_allclose(_basis_forcing(*b, s_test), expected, atol=1e-6)
    # The same through basis.py's iLWR features: [gamma s, gamma] @ [slopes, offsets].
    basis = basis_lib.Basis(centres[None], widths[None], log_priors[None])
    feats = basis_lib.features(basis, jnp.asarray(s_test), "ilwr")[:, 0]
    np.testing.assert_allclose(feats @ jnp.concatenate([slopes, offsets]), expected, atol=1e-6)
    # Sorting permutes all five arrays together: each centre keeps its own slope and offset.
    order = np.argsort(np.asarray(g.means[:, 0]))
    np.testing.assert_allclose(slopes, (g.covariances[:, 1, 0] / g.covariances[:, 0, 0])[order])
    # Floored widths: max(width_min, sqrt(Sigma_ss)), finite everywhere.
    floored = gmm.to_basis(g, 0.5)
    np.testing.assert_allclose(floored.widths, 0.5)
    np.testing.assert_allclose(floored.log_priors, np.log(g.weights[order]) - np.log(0.5))


# --- degenerate data --------------------------------------------------------------------------

N_DEGEN = 60


def _degenerate_cases(rng: np.random.Generator):
    """(name, x [60, 2], weights [60], expected degenerate flag): one shape, so one compile."""
    point = np.array([0.3, -0.7])
    equal = np.tile(point, (N_DEGEN, 1))
    two = np.where(np.arange(N_DEGEN)[:, None] % 2 == 0, point, [1.0, 2.0])
    ones = np.ones(N_DEGEN)
    normal = rng.normal(size=(N_DEGEN, 2))
    nonfinite = normal.copy()
    nonfinite[:5] = [np.nan, 1.0]
    nonfinite[5:8] = np.inf
    bad_weights = ones.copy()
    bad_weights[8:12] = [-1.0, np.nan, np.inf, 0.0]
    return [
        ("all equal", equal, ones, True),
        ("two distinct", two, ones, True),
        ("no weight", normal, np.zeros(N_DEGEN), True),
        ("one weighted point", normal, np.eye(N_DEGEN)[3], True),
        ("non-finite points", nonfinite, bad_weights, False),
    ]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_degenerate_data_is_finite_and_flagged(fit_jit, dtype):
    with jax.enable_x64(dtype == "float64"):
        for name, x, w, expect in _degenerate_cases(np.random.default_rng(11)):
            g, info = fit_jit(jax.random.key(8), x.astype(dtype), 3, 20, w.astype(dtype), cov_floor=1e-6)
            _assert_finite((g, info))
            assert g.means.dtype == dtype, name
            assert bool(info.degenerate) == expect, name
            np.testing.assert_allclose(np.sum(g.weights), 1.0, rtol=1e-6, err_msg=name)
            assert np.all(np.linalg.eigvalsh(np.asarray(g.covariances, np.float64)) > 0), name
            if name == "all equal":
                np.testing.assert_allclose(g.means, np.broadcast_to(x[0], (3, 2)), rtol=1e-6)
                np.testing.assert_allclose(g.covariances, np.broadcast_to(1e-6 * np.eye(2), (3, 2, 2)), rtol=1e-3)
                assert int(info.n_empty) == 2  # the duplicate seeds had no points at initialisation
            if name == "two distinct":
                dist = np.linalg.norm(np.asarray(g.means)[:, None] - x[None, :2], axis=-1)
                assert np.all(np.min(dist, axis=1) < 1e-5)  # every mean sits on a data point
                assert set(np.argmin(dist, axis=1)) == {0, 1}  # and both points are covered
            if name == "non-finite points":
                assert np.all(np.isfinite(info.log_likelihood))


def test_cov_floor_is_traced_no_recompile(fit_jit):
    # Same shapes as the degenerate cases: only the floor changes, so nothing is compiled again.
    x = np.tile([0.3, -0.7], (N_DEGEN, 1)).astype(np.float32)
    w = np.ones(N_DEGEN, np.float32)
    fit_jit(jax.random.key(8), x, 3, 20, w, cov_floor=1e-6)
    size = fit_jit._cache_size()
    for floor in (1e-4, 1e-2):
        g, _ = fit_jit(jax.random.key(8), x, 3, 20, w, cov_floor=floor)
        np.testing.assert_allclose(g.covariances, np.broadcast_to(floor * np.eye(2), (3, 2, 2)), rtol=1e-4)
    assert fit_jit._cache_size() == size


def test_fewer_points_than_components_and_single_component(fit_jit):
    g, info = fit_jit(jax.random.key(9), np.array([[0.0, 1.0], [2.0, 3.0]], np.float32), 3, 10)
    _assert_finite((g, info))
    assert bool(info.degenerate)
    g1, info1 = fit_jit(jax.random.key(9), np.ones((N_DEGEN, 2), np.float32), 1, 10)
    _assert_finite((g1, info1))
    assert bool(info1.degenerate)  # all points equal, even with one component
    np.testing.assert_allclose(g1.means, [[1.0, 1.0]])


def test_empty_component_is_reseeded(data32):
    # One component starts far from all data: it gets no responsibility and must be re-seeded.
    init = gmm.GMM(
        jnp.array([0.45, 0.45, 0.1]),
        jnp.array([[-1.5, 0.0], [1.5, 0.5], [50.0, 50.0]]),
        jnp.tile(0.1 * jnp.eye(2), (3, 1, 1)),
    )
    g, info = jax.jit(gmm.em, static_argnums=2)(init, data32, N_ITER)
    _assert_finite((g, info))
    assert int(info.n_empty) == 1 and not bool(info.degenerate)
    # Re-seeded at the worst-explained point, it goes on to find the third cluster.
    np.testing.assert_allclose(g.means[_match(g.means, TRUE_MEANS)], TRUE_MEANS, atol=0.1)
    assert np.all(np.diff(info.log_likelihood[1:]) >= -1e-6)
