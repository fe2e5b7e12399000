"""Tests for twospace_jax.gmm: EM against a known mixture and NumPy, invariances, GMR, bad data.

Compiled functions are module-scoped fixtures and most tests share shapes, so each XLA program is
compiled once (compilation dominates the run time of this file on CPU).
"""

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


# Compilation dominates this file's run time, so nearly every fit goes through one of two
# programs: float32 with P32 points and C32 components, float64 with P64 points and C64
# components, always with explicit weights and an explicit (traced) cov_floor.
P32, C32 = 3000, 3
P64, C64 = 500, 5
FLOOR = 1e-6


@pytest.fixture(scope="module")
def fit_jit():
    return jax.jit(gmm.fit_with_info, static_argnums=(2, 3))


@pytest.fixture(scope="module")
def fit32(fit_jit):
    def fit(key, x, w, cov_floor=FLOOR):
        assert x.shape == (P32, 2) and x.dtype == np.float32
        return fit_jit(key, x, C32, N_ITER, w.astype(np.float32), cov_floor=cov_floor)

    return fit


@pytest.fixture(scope="module")
def fit64(fit_jit):
    def fit(key, x, w):
        assert x.shape == (P64, 2) and x.dtype == np.float64
        return fit_jit(key, x, C64, N_ITER, w, cov_floor=FLOOR)

    return fit


@pytest.fixture(scope="module")
def data32() -> np.ndarray:
    return _sample(np.random.default_rng(0), P32).astype(np.float32)


@pytest.fixture(scope="module")
def data64() -> np.ndarray:
    return _sample(np.random.default_rng(1), P64)


@pytest.fixture(scope="module")
def fitted32(fit32, data32):
    return fit32(jax.random.key(0), data32, np.ones(P32))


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


def test_em_never_lowers_log_likelihood(fitted32, fit32, data32):
    _, info = fitted32
    assert np.all(np.diff(info.log_likelihood) >= -1e-6)
    w = np.random.default_rng(4).uniform(0.0, 3.0, P32)
    w[::7] = 0.0
    _, info_w = fit32(jax.random.key(1), data32, w)
    assert int(info_w.n_empty) == 0
    assert np.all(np.diff(info_w.log_likelihood) >= -1e-6)
    assert info_w.log_likelihood[-1] >= info_w.log_likelihood[0] - 1e-6  # converges within an iteration or two


def test_em_never_lowers_log_likelihood_float64(x64, fit64, data64):
    w = np.random.default_rng(5).uniform(0.0, 1.0, P64)
    g, info = fit64(jax.random.key(2), data64, w)
    assert g.means.dtype == jnp.float64 and info.log_likelihood.dtype == jnp.float64
    assert np.all(np.diff(info.log_likelihood) >= -1e-12)
    ll = gmm.log_likelihood(g, data64, w)
    np.testing.assert_allclose(info.log_likelihood[-1], ll, rtol=1e-12)


def test_jit_equals_no_jit(fitted32, data32):
    g_jit, info_jit = fitted32
    # weights=None is the same as equal weights.
    g, info = gmm.fit_with_info(jax.random.key(0), data32, C32, N_ITER)
    for a, b in zip((*g, *info), (*g_jit, *info_jit)):
        # Bitwise equal on CPU today; a small tolerance leaves XLA free to fuse differently.
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


N_KEYS = 8


@pytest.fixture(scope="module")
def batched32():
    """Fits and K-means++ seeds for N_KEYS keys at once: one program for both tests below."""

    def fit_and_seeds(key, x, w):
        return (
            gmm.fit_with_info(key, x, C32, N_ITER, w, cov_floor=FLOOR),
            gmm.kmeans_plus_plus(key, x, C32, w),
        )

    return jax.jit(jax.vmap(fit_and_seeds, in_axes=(0, None, None)))


def test_vmap_over_keys_equals_loop(batched32, fit32, data32):
    keys = jax.random.split(jax.random.key(10), N_KEYS)
    w = np.ones(P32, np.float32)
    (g_b, info_b), _ = batched32(keys, data32, w)
    assert g_b.means.shape == (N_KEYS, 3, 2)
    for i in range(N_KEYS):
        g, info = fit32(keys[i], data32, w)
        for a, b in zip((*g, *info), (*g_b, *info_b)):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-5)
        # Every seed finds the three clusters (greedy K-means++ seeding).
        np.testing.assert_allclose(g.means[_match(g.means, TRUE_MEANS)], TRUE_MEANS, atol=0.1)


def _with_zero_weight_tail(data32, centre, scale, seed):
    """The last 500 points replaced by a far-away cluster, all of weight 0."""
    x = data32.copy()
    x[-500:] = np.random.default_rng(seed).normal(centre, scale, (500, 2))
    return x, np.concatenate([np.ones(P32 - 500), np.zeros(500)]).astype(np.float32)


def test_zero_weights_are_ignored(fit32, data32):
    x_a, w = _with_zero_weight_tail(data32, [8.0, -6.0], 0.3, 7)
    x_b, _ = _with_zero_weight_tail(data32, [-30.0, 40.0], 5.0, 8)
    key = jax.random.key(4)
    g_a, info_a = fit32(key, x_a, w)
    g_b, info_b = fit32(key, x_b, w)
    # Inverse-CDF seeding and weighted sums make weight-0 points invisible: equal, not just close.
    for a, b in zip((*g_a, *info_a), (*g_b, *info_b)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(g_a.means[_match(g_a.means, TRUE_MEANS)], TRUE_MEANS, atol=0.1)
    assert np.min(np.linalg.norm(np.asarray(g_a.means) - [8.0, -6.0], axis=-1)) > 5.0


def test_kmeans_plus_plus_never_seeds_weight_zero_points(batched32, data32):
    # The weight-0 cluster is far away, so D² sampling would love it if it had any weight.
    x, w = _with_zero_weight_tail(data32, [8.0, -6.0], 0.3, 7)
    _, centres = batched32(jax.random.split(jax.random.key(5), N_KEYS), x, w)
    centres = np.asarray(centres)
    assert centres.shape == (N_KEYS, C32, 2)
    # Every centre is a positive-weight data point.
    dist = np.linalg.norm(centres[:, :, None] - x[None, None, : P32 - 500], axis=-1)
    assert np.all(np.min(dist, axis=-1) == 0.0)


def test_vmap_over_joints_equals_loop(x64, fit64, data64):
    rng = np.random.default_rng(6)
    xs = np.stack([data64, data64[::-1] * 0.5 + 1.0, data64 @ np.array([[0.0, 1.0], [1.0, 0.0]])])
    ws = rng.uniform(0.1, 1.0, xs.shape[:2])
    # The refit's shape: one mixture per joint, data [D, P, 2] and weights [D, P].
    per_joint = jax.jit(
        jax.vmap(lambda k, x, w: gmm.fit_with_info(k, x, C64, N_ITER, w), in_axes=(None, 0, 0))
    )
    key = jax.random.key(3)
    g_b, info_b = per_joint(key, xs, ws)
    assert g_b.covariances.shape == (3, C64, 2, 2)
    for j in range(3):
        g, info = fit64(key, xs[j], ws[j])
        for a, b in zip((*g, *info), (*g_b, *info_b)):
            np.testing.assert_allclose(a, b[j], rtol=1e-9, atol=1e-12)


# --- GMR and the basis ------------------------------------------------------------------------


def test_gmr_recovers_a_line(x64, fit64):
    s = np.linspace(0.0, 1.0, P64)
    x = np.stack([s, 2.0 * s - 0.5], axis=-1)  # noise-free points on f = 2 s - 0.5
    g, _ = fit64(jax.random.key(6), x, np.ones(P64))
    s_test = np.linspace(0.0, 1.0, 57)
    pred = gmm.gmr(g, s_test)
    assert pred.shape == (57,) and pred.dtype == jnp.float64
    # The covariance floor biases each local slope by a factor Var(s) / (Var(s) + floor) ~ 1e-4.
    assert np.max(np.abs(pred - (2.0 * s_test - 0.5))) < 1e-3


def _basis_forcing(centres, widths, log_priors, slopes, offsets, s):
    """sum_k softmax_k(l_k - (s - c_k)² / (2 sigma_k²)) (A_k s + B_k), written out."""
    s = s[:, None]
    gamma = jax.nn.softmax(log_priors - (s - centres) ** 2 / (2.0 * widths**2), axis=-1)
    return jnp.sum(gamma * (slopes * s + offsets), axis=-1)


def test_to_basis_equals_gmr(x64, fit64):
    rng = np.random.default_rng(9)
    s = rng.uniform(0.0, 1.0, P64)
    x = np.stack([s, np.sin(2.0 * np.pi * s) + 0.05 * rng.standard_normal(P64)], axis=-1)
    g, _ = fit64(jax.random.key(7), x, np.ones(P64))
    b = gmm.to_basis(g, 0.0)
    centres, widths, log_priors, slopes, offsets = b  # a plain tuple too
    assert all(a.shape == (C64,) and a.dtype == jnp.float64 for a in b)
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
    np.testing.assert_allclose(centres, g.means[order, 0])
    np.testing.assert_allclose(slopes, (g.covariances[:, 1, 0] / g.covariances[:, 0, 0])[order])
    np.testing.assert_allclose(offsets, g.means[order, 1] - slopes * centres)
    # Floored widths: max(width_min, sqrt(Sigma_ss)), log-priors use the floored width.
    floored = gmm.to_basis(g, 0.5)
    np.testing.assert_allclose(floored.widths, 0.5)
    np.testing.assert_allclose(floored.log_priors, np.log(g.weights[order]) - np.log(0.5))


# --- degenerate data --------------------------------------------------------------------------


def _degenerate_cases(n: int, rng: np.random.Generator):
    """(name, x [n, 2], weights [n], expected degenerate flag)."""
    point = np.array([0.3, -0.7])
    equal = np.tile(point, (n, 1))
    two = np.where(np.arange(n)[:, None] % 2 == 0, point, [1.0, 2.0])
    ones = np.ones(n)
    normal = rng.normal(size=(n, 2))
    nonfinite = normal.copy()
    nonfinite[:5] = [np.nan, 1.0]
    nonfinite[5:8] = np.inf
    bad_weights = ones.copy()
    bad_weights[8:12] = [-1.0, np.nan, np.inf, 0.0]
    return [
        ("all equal", equal, ones, True),
        ("two distinct", two, ones, True),
        ("no weight", normal, np.zeros(n), True),
        ("one weighted point", normal, np.eye(n)[3], True),
        ("non-finite points and weights", nonfinite, bad_weights, False),
    ]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_degenerate_data_is_finite_and_flagged(fit32, fit64, dtype):
    n, fit = (P32, fit32) if dtype == "float32" else (P64, fit64)
    atol = 1e-6 if dtype == "float32" else 1e-12
    with jax.enable_x64(dtype == "float64"):
        for name, x, w, expect in _degenerate_cases(n, np.random.default_rng(11)):
            g, info = fit(jax.random.key(8), x.astype(dtype), w)
            _assert_finite((g, info))
            assert g.means.dtype == dtype, name
            assert bool(info.degenerate) == expect, name
            np.testing.assert_allclose(np.sum(g.weights), 1.0, rtol=1e-6, err_msg=name)
            assert np.all(np.linalg.eigvalsh(np.asarray(g.covariances, np.float64)) > 0), name
            if name == "all equal":
                np.testing.assert_allclose(g.means, np.broadcast_to(x[0], g.means.shape), atol=atol)
                cov = np.broadcast_to(FLOOR * np.eye(2), g.covariances.shape)
                np.testing.assert_allclose(g.covariances, cov, atol=1e-3 * FLOOR)
                # The duplicate seeds had no points at initialisation: re-seeded, counted.
                assert int(info.n_empty) == g.weights.shape[0] - 1
            if name == "two distinct":
                dist = np.linalg.norm(np.asarray(g.means)[:, None] - x[None, :2], axis=-1)
                # Every mean sits on a data point (float32: summation error over P points).
                assert np.all(np.min(dist, axis=1) < (1e-4 if dtype == "float32" else 1e-10))
                assert set(np.argmin(dist, axis=1)) == {0, 1}  # and both points are covered
            if name == "one weighted point":
                np.testing.assert_allclose(g.means, np.broadcast_to(x[3], g.means.shape), atol=atol)


def test_cov_floor_is_traced_no_recompile(fit_jit, fit32):
    # Same shapes as the other float32 fits: only the floor changes, so nothing is compiled again.
    x = np.tile([0.3, -0.7], (P32, 1)).astype(np.float32)
    w = np.ones(P32)
    fit32(jax.random.key(8), x, w)
    size = fit_jit._cache_size()
    for floor in (1e-4, 1e-2):
        g, _ = fit32(jax.random.key(8), x, w, cov_floor=floor)
        cov = np.broadcast_to(floor * np.eye(2), (C32, 2, 2))
        np.testing.assert_allclose(g.covariances, cov, rtol=1e-4, atol=1e-3 * floor)
    assert fit_jit._cache_size() == size


def test_fewer_points_than_components(fit_jit):
    two = np.array([[0.0, 1.0], [2.0, 3.0]], np.float32)
    g, info = fit_jit(jax.random.key(9), two, 3, 10)
    _assert_finite((g, info))
    assert bool(info.degenerate)
    dist = np.linalg.norm(np.asarray(g.means)[:, None] - two[None], axis=-1)
    assert np.all(np.min(dist, axis=1) < 1e-5)  # every mean sits on one of the two points
    assert set(np.argmin(dist, axis=1)) == {0, 1}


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
    # Only the re-seeding iteration may lower the likelihood; plain EM iterations never do.
    assert np.all(np.diff(info.log_likelihood[1:]) >= -1e-6)


def test_largest_equals_top_k_with_ties():
    score = jnp.array([0.5, 2.0, -1.0, 2.0, jnp.finfo(jnp.float32).min, 0.5, 3.0], jnp.float32)
    for k in (1, 4, 7):
        np.testing.assert_array_equal(gmm._largest(score, k), jax.lax.top_k(score, k)[1])


def test_two_dimensional_m_step_equals_general_path(data32):
    # The closed-form 2-D covariances against the same M-step on the data embedded in 3-D.
    resp = jax.nn.softmax(jax.random.normal(jax.random.key(4), (data32.shape[0], 3)), axis=-1)
    w = jnp.full(data32.shape[0], 1.0 / data32.shape[0])
    floor = jnp.asarray(1e-6, jnp.float32)
    g2, _ = gmm._m_step(resp, data32, w, jnp.zeros_like(w), floor)
    x3 = jnp.concatenate([data32, jnp.zeros_like(data32[:, :1])], axis=1)
    g3, _ = gmm._m_step(resp, x3, w, jnp.zeros_like(w), floor)
    np.testing.assert_allclose(g2.covariances, g3.covariances[:, :2, :2], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(g2.means, g3.means[:, :2], rtol=1e-5, atol=1e-7)
