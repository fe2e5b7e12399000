"""Every random draw checked for its distribution, not only its range (issue 34).

Deterministic statistical tests at fixed keys: each threshold passes at the key and each test also
shows its power, by rejecting the plausible wrong distribution (uniform for log-uniform, a delay that
never reaches its top, noise of covariance Σ² or Σ^½ for Σ) on the same draws. The exact
transforms of the uniforms (the quantile functions) are properties over drawn ranges.
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import make_search, search_params
from hypothesis import example, given
from hypothesis import strategies as st
from scipy import stats

from twospace_jax import pi2
from twospace_jax.sim import dynamics
from twospace_jax.types import RANDOMIZED, Ranges

N_ELEMENTS = 3000
MODEL = SimpleNamespace(body_mass=jnp.zeros(N_ELEMENTS), nbody=N_ELEMENTS, nv=N_ELEMENTS, ngeom=N_ELEMENTS,
                        nu=N_ELEMENTS)
Q = {name: i for i, name in enumerate(RANDOMIZED)}


def _ranges(**spans):
    """Ranges of the named quantities: name=(low, high, log); the others fixed at (1, 1)."""
    low, high, log = np.ones(len(RANDOMIZED)), np.ones(len(RANDOMIZED)), np.zeros(len(RANDOMIZED), bool)
    for name, (lo, hi, lg) in spans.items():
        low[Q[name]], high[Q[name]], log[Q[name]] = lo, hi, lg
    return Ranges(jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32), jnp.asarray(log),
                  jnp.asarray(0.5, jnp.float32), jnp.asarray(False))


NAMES = ("mass", "damping", "delay")
DRAW = jax.jit(lambda key, ranges: dynamics.draw(key, ranges, MODEL, NAMES))
DRAWS = jax.jit(lambda key, ranges: dynamics.draws(key, ranges, MODEL, ("delay",), (4000,)))


def _ks(values, cdf):
    return stats.kstest(np.asarray(values, float), cdf).pvalue


def test_a_log_uniform_factor_is_log_uniform_and_a_uniform_one_uniform():
    """3000 elements of one model: log(mass factor) uniform on [log 0.3, log 2.6], damping factor
    uniform on [0.45, 1.9] (KS p > 1e-3); each rejected as the other's distribution (p < 1e-6)."""
    lo, hi, dlo, dhi = 0.3, 2.6, 0.45, 1.9
    d = DRAW(jax.random.key(17), _ranges(mass=(lo, hi, True), damping=(dlo, dhi, False), delay=(0, 0, False)))
    log_uniform = stats.loguniform(lo, hi).cdf
    assert _ks(d.mass, log_uniform) > 1e-3
    assert _ks(d.mass, stats.uniform(lo, hi - lo).cdf) < 1e-6
    assert _ks(d.damping, stats.uniform(dlo, dhi - dlo).cdf) > 1e-3
    assert _ks(d.damping, stats.loguniform(dlo, dhi).cdf) < 1e-6


def test_a_delay_is_uniform_over_its_whole_steps_both_ends_included():
    """4000 models' delays over 1..4 steps: each value a quarter of the draws (chi-square
    p > 1e-3), the top one included; rounded draws (ends half as likely) or 0..4 fail the test."""
    delays = np.asarray(DRAWS(jax.random.key(5), _ranges(delay=(1, 4, False))).delay).ravel()
    assert set(np.unique(delays)) == {1.0, 2.0, 3.0, 4.0}
    counts = np.array([np.sum(delays == v) for v in (0, 1, 2, 3, 4)])
    assert stats.chisquare(counts[1:]).pvalue > 1e-3
    n = counts.sum()
    rounded = n * np.array([1, 2, 2, 1]) / 6  # round(lo + u (hi - lo)): the ends half as likely
    assert stats.chisquare(counts[1:], rounded).pvalue < 1e-6
    assert stats.chisquare(counts, np.full(5, n / 5)).pvalue < 1e-6  # 0..4


@given(seed=st.integers(0, 2**31 - 1), lo=st.floats(0.05, 0.9), width=st.floats(0.2, 3.0),
       dlo=st.integers(0, 3), dwidth=st.integers(1, 6))
@example(seed=3, lo=0.5, width=1.5, dlo=1, dwidth=3)
def test_each_factor_is_its_quantile_function_of_its_own_uniform(seed, lo, width, dlo, dwidth):
    """The documented transforms of quantity q's uniforms u (subkey q of the model's key):
    log-uniform exp(log lo + u (log hi - log lo)), uniform lo + u (hi - lo), delay
    min(floor(lo + u (hi - lo + 1)), hi), over drawn ranges."""
    key = jax.random.key(seed)
    hi = lo + width
    d = DRAW(key, _ranges(mass=(lo, hi, True), damping=(lo, hi, False), delay=(dlo, dlo + dwidth, False)))
    keys = jax.random.split(key, len(RANDOMIZED) + 1)
    u = {n: np.asarray(jax.random.uniform(keys[Q[n]], (N_ELEMENTS if n != "delay" else 1,)), float)
         for n in NAMES}
    lo32, hi32 = float(np.float32(lo)), float(np.float32(hi))
    np.testing.assert_allclose(d.mass, np.exp(np.log(lo32) + u["mass"] * (np.log(hi32) - np.log(lo32))), rtol=2e-6)
    np.testing.assert_allclose(d.damping, lo32 + u["damping"] * (hi32 - lo32), rtol=2e-6)
    np.testing.assert_array_equal(d.delay, np.minimum(np.floor(dlo + u["delay"] * (dwidth + 1)), dlo + dwidth))


# --- exploration noise: ε ~ N(0, Σ_j) per joint, for an adapted (full, non-isotropic) Σ and for
# the isotropic σ² scale_j² I of trajectory units.

R, D, M = 6000, 2, 3
SAMPLE = jax.jit(pi2._sample, static_argnums=(2, 3))


def _state(cov, scale=None):
    mean = jnp.zeros(cov.shape[:2], jnp.float32)
    return pi2.PI2State(mean, jnp.asarray(cov, jnp.float32), jnp.asarray(0), None, None, None, None, scale)


def _whitened_covariance(eps, cov):
    """The sample covariance of Σ^-½ ε per joint [D, M, M] (I for noise of covariance Σ)."""
    out = []
    for d in range(cov.shape[0]):
        values, vectors = np.linalg.eigh(cov[d])
        inv_root = vectors @ np.diag(values**-0.5) @ vectors.T
        z = np.asarray(eps[:, d], float) @ inv_root
        out.append(z.T @ z / len(z))
    return np.array(out)


def _adapted_cov(seed=0):
    """Per joint a full Σ with eigenvalues from 0.04 to 6 (neither 1 nor isotropic)."""
    rng = np.random.default_rng(seed)
    covs = []
    for values in ([0.04, 0.7, 6.0], [0.3, 1.8, 2.9]):
        q, _ = np.linalg.qr(rng.normal(size=(M, M)))
        covs.append(q @ np.diag(values) @ q.T)
    return np.array(covs)


def test_adapted_exploration_noise_has_the_adapted_covariance():
    """6000 roll-outs: whitened by Σ_j^-½ the noise has covariance I within 0.1 entrywise (about
    5 standard errors) and mean 0; the same draws whitened by Σ_j^-1 or Σ_j^-¼ do not."""
    cov = _adapted_cov()
    eps = np.asarray(SAMPLE(jax.random.key(8), _state(cov), R, False))
    assert np.max(np.abs(_whitened_covariance(eps, cov) - np.eye(M))) < 0.1
    assert np.max(np.abs(eps.mean(axis=0))) < 5 * np.sqrt(6.0 / R)
    values, vectors = np.linalg.eigh(cov)
    for power in (2.0, 0.5):  # noise of covariance Σ² (Σ taken for its root) or Σ^½ (a root too many)
        wrong = np.einsum("dmk,dk,dnk->dmn", vectors, values**power, vectors)
        assert np.max(np.abs(_whitened_covariance(eps, wrong) - np.eye(M))) > 0.3, power


@pytest.mark.parametrize("isotropic", [True, False])  # the σ-only shortcut and the eigen-root
def test_trajectory_units_noise_has_variance_sigma_squared_scale_squared(isotropic):
    """Σ_j = σ² c_j² I with σ = 0.37 and c = (2.3, 0.41): each weight's sample variance within 8 %
    of σ² c_j² (chi-square bounds of 6000 draws are ± 4 %), off-diagonals ~ 0."""
    sigma, scale = 0.37, np.array([[2.3], [0.41]])
    cov = sigma**2 * scale[:, :, None] ** 2 * np.eye(M)
    eps = np.asarray(SAMPLE(jax.random.key(9), _state(cov, jnp.asarray(scale, jnp.float32)), R, isotropic))
    variance = eps.var(axis=0)  # [D, M]
    np.testing.assert_allclose(variance, np.broadcast_to(sigma**2 * scale**2, (D, M)), rtol=0.08)
    assert np.max(np.abs(_whitened_covariance(eps, cov) - np.eye(M))) < 0.1


SEARCH = make_search(n_rollouts=R, n_steps=5)
SEARCH_SAMPLE = jax.jit(lambda key, params: SEARCH.sample(key, SEARCH.init(jnp.zeros((D, M), jnp.float32), params),
                                                          params))


@given(sigma=st.floats(0.05, 3.0).filter(lambda s: abs(s - 1) > 0.05))
@example(sigma=0.25)
def test_a_search_samples_its_sigma_not_its_variance(sigma):
    """The public sampler of a fixed-covariance PI² search at a drawn σ0 (never 1): the sample
    std of 6000 × 2 × 3 draws is σ0 within 3 %."""
    eps = np.asarray(SEARCH_SAMPLE(jax.random.key(4), search_params(noise=sigma)))
    assert np.std(eps) == pytest.approx(sigma, rel=0.03)
