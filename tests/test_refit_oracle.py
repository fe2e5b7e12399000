"""The basis refit piece by piece against the plain-NumPy loops of ``tests/oracle.py`` (issue 34).

Elite points and their weights at a drawn temperature, the E-step, the M-step with a drawn
covariance floor, K-means++'s draws (∝ w D², exactly: the same uniforms give the same centres,
and the draw frequencies pass a chi-square test), a whole fit, and the ``function`` refit's ridge
projection. Values are drawn by hypothesis, shapes are fixed, so each program compiles once;
everything runs in float64, where the loops and the vectorised code agree to rounding.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from conftest import nao_config
from hypothesis import example, given
from hypothesis import strategies as st
from scipy import stats

from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import gmm, learner, twospace
from twospace_jax import problem as problem_lib

SEEDS = st.integers(1, 2**31 - 1)
FLOORS = st.floats(1e-4, 0.3)  # never 0: a missing floor must show
P, C = 14, 3


@pytest.fixture(autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _mixture(rng, dim):
    """Proportions far from uniform, means apart, full covariances of unequal sizes."""
    proportions = rng.dirichlet(np.full(C, 2.0))
    means = rng.normal(0.0, 2.0, (C, dim))
    a = rng.normal(0.0, 1.0, (C, dim, dim))
    covs = np.einsum("cij,ckj->cik", a, a) + rng.uniform(0.2, 1.5, (C, 1, 1)) * np.eye(dim)
    return proportions, means, covs


E_STEP = jax.jit(lambda g, x: gmm._e_step(g, x))
M_STEP = jax.jit(lambda r, x, w, b, f: gmm._m_step(r, x, w, b, f))


@pytest.mark.parametrize("dim", [2, 3])  # the closed 2-D path and the Cholesky path
@given(seed=SEEDS)
@example(seed=7)
def test_e_step_equals_the_oracle(dim, seed):
    rng = np.random.default_rng(seed)
    proportions, means, covs = _mixture(rng, dim)
    x = rng.normal(0.0, 2.5, (P, dim))
    resp, log_p = E_STEP(gmm.GMM(*map(jnp.asarray, (proportions, means, covs))), jnp.asarray(x))
    want_resp, want_log_p = oracle.e_step(proportions, means, covs, x)
    np.testing.assert_allclose(resp, want_resp, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(log_p, want_log_p, rtol=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
@given(seed=SEEDS, cov_floor=FLOORS)
@example(seed=3, cov_floor=0.05)
def test_m_step_with_its_floor_equals_the_oracle(dim, seed, cov_floor):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 2.0, (P, dim))
    resp = rng.dirichlet(np.full(C, 0.7), P)
    w = rng.uniform(0.2, 3.0, P)
    w_norm = w / w.sum()  # the M-step's input: prepared weights sum to 1
    mixture, empty = M_STEP(jnp.asarray(resp), jnp.asarray(x), jnp.asarray(w_norm), jnp.zeros(P), cov_floor)
    want = oracle.m_step(resp, x, w, cov_floor)
    assert not np.any(empty)
    for got, expected in zip(mixture, want):
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


def _points(rng, n, dim=2, spread=0.6):
    """Three clusters with unequal positive weights, one point of weight 0; apart at the default
    ``spread``, overlapping (responsibilities far from 0 and 1) at 1.5."""
    centres = np.array([[-4.0, 0.5, 1.0], [3.0, -1.0, -0.5], [0.5, 4.5, 2.0]])[:, :dim]
    x = centres[np.arange(n) % 3] + rng.normal(0.0, spread, (n, dim))
    w = rng.uniform(0.3, 2.5, n)
    w[rng.integers(n)] = 0.0
    return x, w


KMEANS = jax.jit(gmm.kmeans_plus_plus, static_argnums=(2,), static_argnames=("n_local_trials",))


@pytest.mark.parametrize("trials", [1, None])  # one draw per centre; greedy (2 + log C trials)
@given(seed=SEEDS)
@example(seed=11)
def test_kmeans_plus_plus_equals_the_greedy_oracle(trials, seed):
    """The same uniforms through the oracle's w D² inverse CDF and greedy trials give the same
    centres: the seeding distribution is ∝ w D², not ∝ w D or ∝ D²."""
    rng = np.random.default_rng(seed)
    x, w = _points(rng, P)
    key = jax.random.key(seed)
    n_trials = 2 + int(np.log(C)) if trials is None else trials
    uniforms = np.asarray(jax.random.uniform(key, (C, n_trials), jnp.float64))
    got = KMEANS(key, jnp.asarray(x), C, jnp.asarray(w), n_local_trials=n_trials)
    np.testing.assert_array_equal(got, oracle.kmeans_plus_plus(x, w, uniforms))


def test_kmeans_plus_plus_draws_pass_a_chi_square_test_of_w_d_squared():
    """Over 6000 keys the pair (first, second centre) of a one-trial seeding of 5 points has the
    frequencies P(a) P(b | a) = w_a/Σw · w_b D²(b, a)/Σ w D²; a draw ∝ w D fails the same test."""
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.5], [3.5, 1.0], [-1.5, -2.0]])
    w = np.array([1.0, 2.5, 0.6, 1.7, 0.9])
    n = 6000
    keys = jax.random.split(jax.random.key(2024), n)
    centres = np.asarray(jax.jit(jax.vmap(lambda k: gmm.kmeans_plus_plus(k, x, 2, w, n_local_trials=1)))(keys))
    index = np.argmin(np.sum((centres[:, :, None, :] - x[None, None]) ** 2, axis=-1), axis=-1)  # [n, 2]
    observed = np.zeros((5, 5))
    np.add.at(observed, (index[:, 0], index[:, 1]), 1)

    def expected(power):
        first = oracle.seeding_probabilities(x, w, [])
        table = np.zeros((5, 5))
        for a in range(5):
            d = np.sum((x - x[a]) ** 2, axis=-1) ** (power / 2)
            table[a] = first[a] * w * d / np.sum(w * d)
        return n * table

    for power, passes in ((2, True), (1, False)):
        want = expected(power)
        cells = want > 0
        assert np.all(observed[~cells] == 0)
        p_value = stats.chisquare(observed[cells], want[cells]).pvalue
        assert (p_value > 1e-3) if passes else (p_value < 1e-6), (power, p_value)


FIT = jax.jit(gmm.fit_with_info, static_argnums=(2, 3))


@pytest.mark.parametrize("dim", [2, 3])
@given(seed=SEEDS, cov_floor=FLOORS)
@example(seed=5, cov_floor=0.02)
def test_a_whole_fit_equals_the_oracle_em(dim, seed, cov_floor):
    """Seeds, nearest-seed initialisation, one M-step, then 4 EM rounds, all of them the oracle's,
    on overlapping clusters (so every density term moves the responsibilities)."""
    rng = np.random.default_rng(seed)
    x, w = _points(rng, 30, dim, spread=1.5)
    key = jax.random.key(seed)
    uniforms = np.asarray(jax.random.uniform(key, (C, 2 + int(np.log(C))), jnp.float64))
    got, info = FIT(key, jnp.asarray(x), C, 4, jnp.asarray(w), cov_floor=cov_floor)
    assert int(info.n_empty) == 0
    for a, b in zip(got, oracle.fit_mixture(x, w, uniforms, 4, cov_floor)):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-10)


@pytest.fixture(scope="module")
def nao():
    with jax.enable_x64(True):
        return problem_lib.prepare(nao_config("twospace.n_phases=2", "twospace.n_elites=4", "dmp.dt=0.04",
                                              "dmp.n_steps=21", "task.via.time=0.5",
                                              "dmp.n_basis=4"))


ELITE_DATA = jax.jit(twospace.elite_data, static_argnums=(0, 4))


@pytest.mark.parametrize("weighted", [True, False])
@given(seed=SEEDS, temperature=st.floats(2.5, 40.0))
@example(seed=1, temperature=10.0)
def test_elite_points_and_weights_equal_the_oracle(nao, weighted, seed, temperature):
    """Elites of unequal costs (one slot empty: inf) at a drawn temperature."""
    rng = np.random.default_rng(seed)
    d = nao.spec.task.dmp
    feats = np.asarray(dmp_lib.features(d, nao.basis))
    n_steps, n_dofs, n_weights = feats.shape
    params = rng.normal(0.0, 3.0, (4, n_dofs, n_weights))
    costs = np.sort(rng.uniform(1.0, 9.0, 4))
    costs[-1] = np.inf
    points, weights = ELITE_DATA(d, nao.basis, learner.Elites(jnp.asarray(params), jnp.asarray(costs)),
                                 jnp.asarray(temperature), weighted)
    phases = np.asarray(dmp_lib.phase(d, dmp_lib.times(d)))
    want_points, want_weights = oracle.elite_points(phases, feats, params, costs, temperature, weighted)
    np.testing.assert_allclose(points, want_points, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(weights, want_weights, rtol=1e-10, atol=1e-15)


PROJECT = jax.jit(twospace.project_profile)


@given(seed=SEEDS, ridge=st.floats(1e-6, 0.1))
@example(seed=2, ridge=1e-3)
def test_function_refit_is_the_ridge_projection_of_the_profile(seed, ridge):
    """Drawn old and new features (24 steps, 2 joints, 5 -> 4 weights), weights and ridge."""
    rng = np.random.default_rng(seed)
    old, new = rng.uniform(0.0, 1.0, (24, 2, 5)), rng.uniform(0.0, 1.0, (24, 2, 4))
    weights = rng.normal(0.0, 4.0, (2, 5))
    got = PROJECT(jnp.asarray(old), jnp.asarray(weights), jnp.asarray(new), ridge)
    np.testing.assert_allclose(got, oracle.ridge_projection(old, weights, new, ridge), rtol=1e-7, atol=1e-9)


@pytest.fixture(scope="module")
def propose(nao):
    """``twospace.propose`` of the NAO problem, compiled once per refit mode."""
    return jax.jit(lambda key, refit_spec, hyper, state: twospace.propose(key, nao.spec, refit_spec, hyper, None,
                                                                          state), static_argnums=(1,))


@pytest.mark.parametrize("mode", ["function", "trajectory"])
@given(seed=SEEDS, temperature=st.floats(2.5, 40.0))
@example(seed=4, temperature=7.5)
def test_a_proposed_refit_is_the_oracles_pipeline(nao, propose, mode, seed, temperature):
    """``propose`` at a drawn temperature: each joint's mixture is the fit of the oracle's elite
    points and weights (its own key), the new basis that mixture's (sorted centres, floored widths),
    and the new weights the oracle's ridge projection of the best profile (``function``) or the
    oracle's iLWR fit to the best DMP trajectory's target forcing (``trajectory``)."""
    rng = np.random.default_rng(seed)
    d = nao.spec.task.dmp
    refit_spec = dataclasses.replace(nao.refit, mode=mode, n_iter=3, width_min=0.02, ridge=1e-4)
    hyper = nao.hyper._replace(search=nao.hyper.search._replace(temperature=jnp.asarray(temperature)))
    state = learner.init(jax.random.key(0), nao.spec, hyper, nao.basis, nao.weights)
    n_dofs, n_weights = nao.weights.shape
    params = np.asarray(nao.weights) + rng.normal(0.0, 20.0, (4, n_dofs, n_weights))
    costs = np.sort(rng.uniform(1.0, 9.0, 4))
    best = params[0]
    state = state._replace(elites=learner.Elites(jnp.asarray(params), jnp.asarray(costs)),
                           best_weights=jnp.asarray(best))
    key = jax.random.key(seed)
    basis, weights, _ = propose(key, refit_spec, hyper, state)

    s = np.asarray(dmp_lib.phase(d, dmp_lib.times(d)))
    old_feats = np.asarray(dmp_lib.features(d, nao.basis))
    points, point_weights = oracle.elite_points(s, old_feats, params, costs, temperature, True)
    keys = jax.random.split(key, n_dofs)
    for j in range(n_dofs):
        mixture = FIT(keys[j], jnp.asarray(points[j]), d.n_basis, 3, jnp.asarray(point_weights[j]),
                      cov_floor=refit_spec.cov_floor)[0]
        order = np.argsort(mixture.means[:, 0])
        np.testing.assert_allclose(basis.centres[j], mixture.means[order, 0], rtol=1e-9)
        np.testing.assert_allclose(basis.widths[j], np.maximum(0.02, np.sqrt(mixture.covariances[order, 0, 0])),
                                   rtol=1e-9)
    new_feats = np.asarray(dmp_lib.features(d, basis))
    if mode == "function":
        want = oracle.ridge_projection(old_feats, best, new_feats, 1e-4)
    else:
        start, goal = np.asarray(hyper.task.start), np.asarray(hyper.task.targets.goal)
        trajectory = np.asarray(dmp_lib.rollout(d, nao.basis, jnp.asarray(best), hyper.task.start,
                                                hyper.task.targets.goal).x)
        grid = np.vstack([start, trajectory])
        forcing = oracle.target_forcing(grid, goal, d.dt, d.duration, d.alpha_x)
        t = np.asarray(dmp_lib.times(d))
        gate = np.asarray(dmp_lib.gating(d, t))
        amplitude = np.asarray(dmp_lib.amplitude(start, goal, d.amplitude_floor))
        gamma = np.asarray(basis_lib.activations(basis, jnp.asarray(s)))
        want = oracle.ilwr_fit(gamma, s, gate, forcing, amplitude, 1e-4)
    np.testing.assert_allclose(weights, want, rtol=1e-6, atol=1e-8 * np.max(np.abs(want)))

