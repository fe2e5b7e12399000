"""The search methods against independent oracles: one PI² update worked by hand, and PI² without
projection, roll-out re-use, PI^BB, PI²-CMA's covariance and the evosax strategies' fitness against
the NumPy loops of ``oracle.py`` (which imports nothing of the package). Float64, tiny shapes."""

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from conftest import make_search, search_params
from hypothesis import assume, example, given
from hypothesis import strategies as st

from twospace_jax import strategies

N_STEPS, N_DOFS, N_WEIGHTS = 6, 2, 3
# Drawn inputs (issue 34): seeds, temperatures, σ0 and σ_min never 1 or another unit value.
SEEDS = st.integers(0, 2**31 - 1)
TEMPERATURES = st.floats(2.0, 30.0)
SIGMAS = st.floats(0.3, 3.0).filter(lambda s: abs(s - 1.0) > 0.05)


@pytest.fixture(autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _problem(rng, n_rollouts, scale=1.0):
    """Random mean [D, M], eps [R, D, M], positive features [N, D, M] and raw costs [R, N] as large
    as Eq. 9's, with a terminal step that weighs as much as the rest."""
    mean = rng.normal(size=(N_DOFS, N_WEIGHTS))
    eps = scale * rng.normal(size=(n_rollouts, N_DOFS, N_WEIGHTS))
    feats = rng.uniform(0.1, 1.0, size=(N_STEPS, N_DOFS, N_WEIGHTS))
    costs = rng.exponential(size=(n_rollouts, N_STEPS)) * 1e9
    costs[:, -1] *= N_STEPS
    return mean, eps, feats, costs


def _update(search, params, mean, eps, costs, feats):
    state = search.init(jnp.asarray(mean), params)
    return search.update(state, jnp.asarray(eps), jnp.asarray(costs), jnp.asarray(feats), params)


def test_one_pi2_update_worked_by_hand():
    """2 roll-outs, 3 steps, 1 joint with 2 basis functions (their features B̄(s_t) given by hand),
    h = ln 3: every number below is worked out by hand from DESIGN §2 (PI² steps 4-7), with the
    projection M_t and the (N - t) weights.

    With two roll-outs the min-max normalised cost-to-go is 0 (the lower) and 1 (the higher), so
    P = (1, e^-h)/(1 + e^-h) = (3/4, 1/4) for the lower first, or (1/2, 1/2) on a tie.
    """
    feats = np.array([[[1.0, 0.0]], [[1.0, 1.0]], [[0.0, 1.0]]])  # g_0, g_1, g_2: [N=3, D=1, M=2]
    eps = np.array([[[2.0, 0.0]], [[0.0, 4.0]]])  # ε_A, ε_B
    costs = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 1.0]])
    # Cost-to-go S_A = (2, 2, 0), S_B = (2, 1, 1): P_A = (1/2, 1/4, 3/4), P_B = (1/2, 3/4, 1/4).
    # M_0 = diag(1, 0):  M_0 ε_A = (2, 0), M_0 ε_B = (0, 0);  δw_0 = (1, 0)
    # M_1 = [[1, 1], [1, 1]] / 2:  (1, 1) and (2, 2);  δw_1 = (1/4)(1, 1) + (3/4)(2, 2) = (7/4, 7/4)
    # M_2 = diag(0, 1):  (0, 0) and (0, 4);  δw_2 = (1/4)(0, 4) = (0, 1)
    # Temporal average, weights (N - t)|g_t,m| = (3, 2, 0) for m = 0 and (0, 2, 1) for m = 1:
    #   δw^(0) = (3 * 1 + 2 * 7/4) / 5 = 1.3,   δw^(1) = (2 * 7/4 + 1 * 1) / 3 = 1.5.
    mean = np.array([[0.5, -1.0]])
    search, params = make_search(n_rollouts=2, n_steps=3), search_params(temperature=np.log(3.0))
    state, info = _update(search, params, mean, eps, costs, feats)
    np.testing.assert_allclose(info.probabilities, [[0.5, 0.25, 0.75], [0.5, 0.75, 0.25]], rtol=1e-12)
    # The 1e-10 guards of M_t and of the average move the result by ~1e-10 only.
    np.testing.assert_allclose(state.mean, [[1.8, 0.5]], rtol=0, atol=1e-9)


@pytest.mark.parametrize("projection", [True, False], ids=["projected", "unprojected"])
@given(seed=SEEDS, h=TEMPERATURES)
@example(seed=0, h=10.0)
def test_pi2_update_equals_the_loop_oracle(projection, seed, h):
    """Per-step PI², with M_t and with the plain ε_r (``projection: false``), at a drawn h."""
    mean, eps, feats, costs = _problem(np.random.default_rng(seed), 5)
    search = make_search(n_rollouts=5, n_steps=N_STEPS, projection=projection)
    state, info = _update(search, search_params(temperature=h), mean, eps, costs, feats)
    dw, p = oracle.pi2_step(eps, costs, feats, h=h, projection=projection)
    np.testing.assert_allclose(info.probabilities, p, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(state.mean, mean + dw, rtol=0, atol=1e-10)


@given(seed=SEEDS, h=TEMPERATURES)
@example(seed=1, h=10.0)
def test_pibb_update_equals_the_loop_oracle(seed, h):
    """PI^BB: one probability per roll-out from its whole cost, the terminal step included."""
    mean, eps, feats, costs = _problem(np.random.default_rng(seed), 5)
    search = make_search(n_rollouts=5, n_steps=N_STEPS, method="pibb")
    state, info = _update(search, search_params(temperature=h), mean, eps, costs, feats)
    dw, p = oracle.pibb_step(eps, costs, h=h)
    np.testing.assert_allclose(info.probabilities, np.broadcast_to(p[:, None], costs.shape), rtol=1e-10)
    np.testing.assert_allclose(state.mean, mean + dw, rtol=0, atol=1e-10)


def test_pibb_ranks_by_the_terminal_step_too():
    """Two roll-outs whose costs differ only at the last step: the cheaper one gets P = 3/4 (h = ln 3),
    so the mean moves by (3/4) ε_cheap + (1/4) ε_dear."""
    costs = np.ones((2, N_STEPS))
    costs[0, -1] = 10.0  # roll-out 0 misses the goal
    eps = np.stack([np.full((N_DOFS, N_WEIGHTS), 4.0), np.full((N_DOFS, N_WEIGHTS), -4.0)])
    search = make_search(n_rollouts=2, n_steps=N_STEPS, method="pibb")
    state, _ = _update(search, search_params(temperature=np.log(3.0)), np.zeros((N_DOFS, N_WEIGHTS)), eps, costs,
                       np.ones((N_STEPS, N_DOFS, N_WEIGHTS)))
    np.testing.assert_allclose(state.mean, -2.0, rtol=1e-12)  # (1/4) 4 + (3/4)(-4)


@given(seed=SEEDS, h=TEMPERATURES)
@example(seed=2, h=10.0)
def test_rollout_reuse_equals_the_loop_oracle(seed, h):
    """Three updates re-using the 2 best roll-outs: the kept roll-outs enter relative to the new mean
    with their old costs, and the buffer holds the 2 lowest totals of fresh and kept ones."""
    rng = np.random.default_rng(seed)
    mean, _, feats, _ = _problem(rng, 3)
    n_updates, n_rollouts, n_reuse = 3, 3, 2
    eps = rng.normal(size=(n_updates, n_rollouts, N_DOFS, N_WEIGHTS))
    costs = rng.exponential(size=(n_updates, n_rollouts, N_STEPS))
    costs[1] *= 3.0  # the second update's roll-outs are worse: the first's stay in the buffer
    params = search_params(temperature=h)
    search = make_search(n_rollouts=n_rollouts, n_steps=N_STEPS, n_reuse=n_reuse)
    state = search.init(jnp.asarray(mean), params)
    for u in range(n_updates):
        state, _ = search.update(state, jnp.asarray(eps[u]), jnp.asarray(costs[u]), jnp.asarray(feats), params)
    expected_mean, kept = oracle.pi2_with_reuse(mean, eps, costs, feats, h, n_reuse)
    np.testing.assert_allclose(state.mean, expected_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(state.reuse_params, np.stack([theta for theta, _ in kept]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(state.reuse_costs, np.stack([c for _, c in kept]), rtol=1e-12)


@given(seed=SEEDS, sigma0=SIGMAS, floor=st.floats(0.1, 0.4), lower=st.floats(0.05, 0.3),
       upper=st.floats(0.6, 1.5).filter(lambda u: abs(u - 1.0) > 0.05), h=TEMPERATURES)
@example(seed=3, sigma0=1.0, floor=0.2, lower=0.1, upper=1.0, h=10.0)  # the first rule itself
def test_bounded_pi2_cma_covariance_equals_the_loop_oracle(seed, sigma0, floor, lower, upper, h):
    """This project's first rule, ``covariance_min``/``_max`` (drawn l, u) and ``covariance_weights: start``:
    Σ = Σ_r P_r ε_r ε_rᵀ per joint (P from the total cost), its eigenvalues clipped to
    [max(σ_min, l σ0)², (u σ0)²]; 3 roll-outs in 3 weights at a drawn σ0 and σ_min = floor σ0, with ε
    large enough that eigenvalues fall on both sides of the bounds (cases that do not are redrawn)."""
    mean, eps, feats, costs = _problem(np.random.default_rng(seed), 3, scale=2.0 * sigma0)
    search = make_search(n_rollouts=3, n_steps=N_STEPS, covariance="adapt", covariance_weights="start")
    sigma_min = floor * sigma0
    params = search_params(noise=sigma0, noise_min=sigma_min, cov_bounds=(lower, upper), temperature=h)
    p = oracle.probabilities(costs.sum(axis=1), h)
    unclipped = np.linalg.eigvalsh(oracle.cma_covariance(p, eps, None))
    low, high = oracle.cma_bounds(sigma0, sigma_min, lower, upper)
    assume(unclipped.min() < low and unclipped.max() > high)  # the case exercises both bounds
    state, _ = _update(search, params, mean, eps, costs, feats)
    np.testing.assert_allclose(state.cov, oracle.cma_covariance(p, eps, (low, high)), rtol=0, atol=1e-10)


@given(seed=SEEDS, sigma0=SIGMAS, scales=st.tuples(st.floats(0.05, 0.6), st.floats(1.6, 8.0)), h=TEMPERATURES)
@example(seed=3, sigma0=1.0, scales=(0.3, 2.5), h=10.0)
def test_cma_bounds_in_trajectory_units_scale_with_each_joint(seed, sigma0, scales, h):
    """Options in combination: PI²-CMA's bounds with ``noise_units: trajectory``'s per-joint scales
    c_j (drawn, one below 1 and one above): joint j's Σ starts at σ0² c_j² I and its eigenvalues
    are clipped to c_j² [max(σ_min, l σ0)², (u σ0)²], each joint to its own bounds."""
    c = np.asarray(scales)
    mean, eps, feats, costs = _problem(np.random.default_rng(seed), 3, scale=2.0 * sigma0)
    eps = eps * c[None, :, None]
    search = make_search(n_rollouts=3, n_steps=N_STEPS, covariance="adapt", covariance_weights="start")
    params = search_params(noise=sigma0, noise_min=0.2 * sigma0, cov_bounds=(0.1, 1.0), temperature=h)._replace(
        scale=jnp.asarray(c))
    state = search.init(jnp.asarray(mean), params)
    np.testing.assert_allclose(state.cov, sigma0**2 * c[:, None, None] ** 2 * np.eye(N_WEIGHTS), rtol=1e-12)
    state, _ = search.update(state, jnp.asarray(eps), jnp.asarray(costs), jnp.asarray(feats), params)
    p = oracle.probabilities(costs.sum(axis=1), h)
    low, high = oracle.cma_bounds(sigma0, 0.2 * sigma0)
    for j in range(N_DOFS):
        want = oracle.cma_covariance(p, eps[:, j:j + 1], (low * c[j] ** 2, high * c[j] ** 2))[0]
        np.testing.assert_allclose(state.cov[j], want, rtol=0, atol=1e-10 * c[j] ** 2)


@pytest.mark.parametrize("method", ["pi2", "pibb"])
@given(seed=SEEDS, sigma0=SIGMAS, h=TEMPERATURES)
@example(seed=4, sigma0=1.0, h=10.0)
def test_published_pi2_cma_covariance_equals_the_loop_oracle(method, seed, sigma0, h):
    """The default (Stulp and Sigaud 2012): Σ = Σ_r P_r ε_r ε_rᵀ with per-step PI²'s P averaged
    over time with weights N - i (PI^BB: P of the total cost), bounded below by σ_min² only: with
    large ε it grows beyond σ0² (the case checks that); drawn σ0 (σ_min = σ0/5) and h."""
    mean, eps, feats, costs = _problem(np.random.default_rng(seed), 3, scale=2.0 * sigma0)
    search = make_search(n_rollouts=3, n_steps=N_STEPS, covariance="adapt", method=method)
    sigma_min = 0.2 * sigma0
    params = search_params(noise=sigma0, noise_min=sigma_min, temperature=h)
    state, _ = _update(search, params, mean, eps, costs, feats)
    if method == "pi2":
        _, p_steps = oracle.pi2_step(eps, costs, feats, h)
        p = oracle.cma_weights(p_steps)
    else:
        p = oracle.probabilities(costs.sum(axis=1), h)
    expected = oracle.cma_covariance(p, eps, oracle.cma_bounds(sigma0, sigma_min, lower=0.0, upper=float("inf")))
    assume(np.linalg.eigvalsh(expected).max() > sigma0**2)  # it grew
    np.testing.assert_allclose(state.cov, expected, rtol=0, atol=1e-10)


@pytest.mark.parametrize("method", strategies.METHODS)
def test_a_strategy_ranks_by_every_cost_term(method):
    """An evosax strategy's fitness is the roll-out's whole cost: the same totals charged at the
    first step instead give the same state, and the mean moves towards the roll-out of lowest total
    (which the terminal step decides: without it the order would be reversed)."""
    n_rollouts = 8
    search, params = strategies.make(method=method, n_rollouts=n_rollouts), search_params()
    state = search.init(jnp.zeros((N_DOFS, N_WEIGHTS)), params)
    eps = np.asarray(search.sample(jax.random.key(0), state, params))
    costs = np.zeros((n_rollouts, N_STEPS))
    for r in range(n_rollouts):
        costs[r, :-1] = r  # the running costs rank roll-out 0 first ...
        costs[r, -1] = 100.0 * (n_rollouts - r)  # ... the terminal step ranks it last
    totals = np.array([sum(row) for row in costs])
    at_start = np.zeros_like(costs)
    at_start[:, 0] = totals
    after, _ = search.update(state, jnp.asarray(eps), jnp.asarray(costs), None, params)
    same, _ = search.update(state, jnp.asarray(eps), jnp.asarray(at_start), None, params)
    jax.tree.map(np.testing.assert_array_equal, after, same)
    best, worst = eps[np.argmin(totals)], eps[np.argmax(totals)]
    assert np.linalg.norm(after.mean - best) < np.linalg.norm(after.mean - worst)
