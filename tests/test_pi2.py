"""PI²: against the NumPy reference, scan = loop, determinism, learning, failures and masks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import make_search, nao_config, search_params

from twospace_jax import basis as basis_lib
from twospace_jax import batch, learner, pi2
from twospace_jax import problem as problem_lib
from twospace_jax import programs, runner


def _problem(*overrides):
    return problem_lib.prepare(nao_config(*overrides))


def test_one_update_equals_numpy_reference():
    with jax.enable_x64(True):
        rng = np.random.default_rng(0)
        n_steps, dofs, k = 30, 2, 5
        basis = basis_lib.init(dofs, k, 0.5)
        s = np.arange(n_steps) / n_steps
        for forcing in ("lwr", "ilwr"):
            feats = np.asarray(basis_lib.features(basis, jnp.asarray(s), forcing))
            ref_feats = reference.features(*(np.asarray(a) for a in basis), s, forcing)
            np.testing.assert_allclose(feats, ref_feats, rtol=1e-12, atol=1e-14)
            m = feats.shape[-1]
            mean = rng.normal(size=(dofs, m))
            eps = 3.0 * rng.normal(size=(7, dofs, m))
            costs = rng.exponential(size=(7, n_steps)) * 1e9  # raw costs as large as Eq. 9's
            search, params = make_search(n_rollouts=7, n_steps=n_steps), search_params(noise=3.0)
            state = search.init(jnp.asarray(mean), params)
            new, _ = search.update(state, jnp.asarray(eps), jnp.asarray(costs), jnp.asarray(feats), params)
            expected = reference.pi2_update(mean, eps, costs, feats, h=10.0)
            np.testing.assert_allclose(np.asarray(new.mean), expected, rtol=0, atol=1e-10)


def test_kinematic_rollout_and_cost_equal_numpy_reference():
    """The NAO task's roll-out and per-step cost equal the NumPy reference's, every expected input
    taken from the config and DESIGN: the phase grid s_n = n/N, the maximum-entropy basis (K centres
    over [0, 1], width 1/(K - 1)) and the via step whose state is at the via time."""
    with jax.enable_x64(True):
        cfg = nao_config("pi2.n_updates=1")
        problem = problem_lib.prepare(cfg)
        assert problem.weights.dtype == jnp.float64
        weights = problem.weights + 5.0
        components, traj, _ = learner.evaluate_mean(problem.spec, problem.hyper, None, problem.basis, weights)
        n_steps, dt, k = cfg.dmp.n_steps, cfg.dmp.dt, cfg.dmp.n_basis
        dofs = len(cfg.task.joints)
        centres = np.broadcast_to(np.linspace(0.0, 1.0, k), (dofs, k))
        widths = np.full((dofs, k), cfg.dmp.width_scale / (k - 1))
        feats = reference.features(centres, widths, np.zeros((dofs, k)), np.arange(n_steps) / n_steps, "ilwr")
        start, goal = np.array(cfg.task.start), np.array(cfg.task.goal)
        ref = reference.rollout(feats, np.asarray(weights), start, goal, dt=dt)
        np.testing.assert_allclose(np.asarray(traj.x), ref["x"], atol=1e-10)
        # State n of a roll-out is the one after step n, at t_{n+1} = (n + 1) dt.
        via = cfg.task.via
        via_step = round(via.time / dt) - 1
        w = {name: getattr(cfg.cost, name) for name in ("acc", "force", "via", "terminal")}
        q = reference.step_costs(ref, goal, np.array(via.point), via_step, w)
        np.testing.assert_allclose(np.asarray(components.sum(-1)), q, rtol=1e-10)


@pytest.fixture(scope="module")
def short_run():
    """A jitted 6-update scan and its problem (reused by several tests)."""
    problem = _problem("pi2.n_updates=6")
    iteration = programs.batched_iteration(problem.spec, None, 6)
    state = programs.initial_state(problem, batch.seed_keys(3, 1))
    hyper = batch.stack(problem.hyper, 1)
    return problem, iteration, hyper, state


def _updates(iteration, hyper, model, state):
    state, (metrics, refit_info, _) = iteration(hyper, model, state, True)
    assert refit_info is None  # plain PI²
    return state, metrics


def test_scan_equals_python_loop_of_single_updates(short_run):
    problem, step, hyper, state = short_run
    scanned, metrics = _updates(step, hyper, problem.model, state)
    single = jax.jit(jax.vmap(lambda h, s: learner.step(problem.spec, h, None, s)))
    looped, costs = state, []
    for _ in range(6):
        looped, m = single(hyper, looped)
        costs.append(m.cost)
    np.testing.assert_allclose(scanned.pi2.mean, looped.pi2.mean, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(metrics.cost[0], np.stack(costs)[:, 0], rtol=1e-5)


def test_same_seed_gives_identical_results(short_run):
    problem, step, hyper, state = short_run
    a, ma = _updates(step, hyper, problem.model, state)
    b, mb = _updates(step, hyper, problem.model, state)
    np.testing.assert_array_equal(a.pi2.mean, b.pi2.mean)
    np.testing.assert_array_equal(ma.cost, mb.cost)
    c, _ = _updates(step, hyper, problem.model, programs.initial_state(problem, batch.seed_keys(4, 1)))
    assert not np.array_equal(a.pi2.mean, c.pi2.mean)


def test_changing_noise_does_not_recompile(short_run):
    """σ0 is a traced number: the initial state and the schedule read it from the parameters."""
    problem, step, hyper, _ = short_run
    keys = batch.seed_keys(3, 1)
    means = []
    for noise in (1.0, 5.0, 40.0):
        search = hyper.search
        louder = hyper._replace(search=search._replace(noise=jnp.full_like(search.noise, noise)))
        state = jax.vmap(lambda k, h: learner.init(k, problem.spec, h, problem.basis, problem.weights))(keys, louder)
        out, metrics = _updates(step, louder, problem.model, state)
        decay = float(search.decay[0])  # the config's exponential schedule: σ_u = σ0 decay^u
        np.testing.assert_allclose(metrics.sigma[0], noise * decay ** np.arange(6), rtol=1e-5)
        means.append(np.asarray(out.pi2.mean))
    assert not np.allclose(means[0], means[2])  # the noise did change the search
    assert step._cache_size() == 1


@pytest.fixture(scope="module")
def nao_runs():
    return {
        method: runner.run(nao_config(f"pi2.method={method}", "pi2.decay=0.98"))
        for method in ("pi2", "pibb")
    }


def test_pi2_solves_the_nao_via_point_task(nao_runs):
    result = nao_runs["pi2"]
    initial, final = result.summary["initial_cost"], result.summary["final_cost"]
    assert final < initial / 100
    assert max(result.summary["via_error"]) < 0.01  # rad, every joint
    assert result.summary["n_rollouts_total"] == 100 * 10
    assert np.all(result.metrics["n_failed"] == 0)
    assert result.metrics["cost"].shape == (1, 100)


def test_pibb_also_improves(nao_runs):
    result = nao_runs["pibb"]
    assert result.summary["final_cost"] < result.summary["initial_cost"] / 10
    assert result.summary["method"] == "iLWR-PI^BB"


def _toy_state(search=None, noise=1.0):
    return (search or make_search()).init(jnp.zeros((2, 4)), search_params(noise=noise))


def _toy_update(state, eps, costs, search=None, params=None):
    """One update of 2 joints x 4 weights over 5 steps; features all ones (M_t = identity)."""
    search = search or make_search(n_rollouts=eps.shape[0], n_reuse=state.reuse_params.shape[0])
    return search.update(state, eps, costs, jnp.ones((5, 2, 4)), params or search_params())


def test_failed_rollouts_get_zero_probability_and_are_counted():
    eps = jnp.stack([jnp.full((2, 4), v) for v in (1.0, -1.0, 100.0)])
    costs = jnp.array([[1.0] * 5, [2.0] * 5, [0.0, 0.0, jnp.nan, 0.0, 0.0]])
    state, info = _toy_update(_toy_state(), eps, costs)
    assert int(info.n_failed) == 1
    np.testing.assert_array_equal(info.probabilities[2], 0.0)
    assert np.all(np.isfinite(state.mean)) and np.all(state.mean > 0)  # pulled towards roll-out 0


def test_all_rollouts_failing_leaves_the_mean_unchanged():
    eps = jnp.ones((3, 2, 4))
    state, info = _toy_update(_toy_state(), eps, jnp.full((3, 5), jnp.inf))
    assert int(info.n_failed) == 3
    np.testing.assert_array_equal(state.mean, 0.0)


def test_masked_rollouts_change_nothing():
    eps = jnp.stack([jnp.full((2, 4), v) for v in (1.0, -1.0, 7.0)])
    costs = jnp.array([[1.0] * 5, [2.0] * 5, [-50.0] * 5])  # the padded one would win
    masked, _ = _toy_update(_toy_state(), eps, costs, params=search_params(n_valid=2))
    plain, _ = _toy_update(_toy_state(), eps[:2], costs[:2])
    np.testing.assert_allclose(masked.mean, plain.mean, rtol=1e-6)


def test_reuse_keeps_the_best_rollouts_relative_to_the_new_mean():
    eps = jnp.stack([jnp.full((2, 4), v) for v in (1.0, -1.0, 3.0)])
    costs = jnp.array([[2.0] * 5, [1.0] * 5, [3.0] * 5])
    state, _ = _toy_update(_toy_state(make_search(n_reuse=2)), eps, costs)
    np.testing.assert_allclose(state.reuse_params[:, 0, 0], [-1.0, 1.0])  # best two, absolute
    np.testing.assert_allclose(state.reuse_costs[:, 0], [1.0, 2.0])
    # Next update: every fresh roll-out is worse, so the kept ones decide: the new mean is their
    # probability-weighted average (features are all ones, so projection is the identity).
    after, _ = _toy_update(state, eps, jnp.full((3, 5), 10.0))
    p = np.exp(-10.0 * (np.array([10.0, 10.0, 10.0, 1.0, 2.0]) - 1.0) / 9.0)
    p /= p.sum()
    theta = np.array([1.0, -1.0, 3.0]) + float(state.mean[0, 0])
    expected = p @ np.concatenate([theta, [-1.0, 1.0]])
    np.testing.assert_allclose(after.mean[0, 0], expected, rtol=1e-5)


def test_covariance_adaptation_stays_within_bounds():
    key = jax.random.key(0)
    search = make_search(n_rollouts=8, covariance="adapt")
    params = search_params(noise=2.0, noise_min=0.5, cov_bounds=(0.1, 1.0))
    state = search.init(jnp.zeros((2, 4)), params)
    for i in range(5):
        eps = search.sample(jax.random.fold_in(key, i), state, params)
        costs = jnp.sum(eps**2, axis=(1, 2))[:, None] * jnp.ones((1, 5))
        state, _ = _toy_update(state, eps, costs, search, params)
        values = np.linalg.eigvalsh(np.asarray(state.cov))
        # Bounds [max(σ_min, σ0/10)², σ0²] = [0.25, 4].
        assert values.min() >= 0.25 - 1e-5 and values.max() <= 4.0 + 1e-5
    assert np.all(np.isfinite(state.mean))


@pytest.mark.parametrize("kind", ["constant", "exponential", "linear", "anneal"])
def test_noise_schedules(kind):
    sched = pi2.noise_schedule(kind, jnp.asarray(10.0), jnp.asarray(1.0), jnp.asarray(0.9), 50)
    values = np.array([float(sched(jnp.asarray(u))) for u in (0, 10, 25, 50)])
    assert values[0] == pytest.approx(10.0)
    expected = {
        "constant": [10, 10, 10, 10],
        "exponential": [10, 10 * 0.9**10, max(1.0, 10 * 0.9**25), 1.0],
        "linear": [10, 8.2, 5.5, 1.0],
        "anneal": [10, 8, 5, 1.0],
    }[kind]
    np.testing.assert_allclose(values, expected, rtol=1e-5)


def test_spec_and_hyper_split_static_from_traced(nao_kinematic):
    spec = problem_lib.spec_from_config(nao_kinematic)
    hash(spec)  # a static jit argument
    hyper = problem_lib.hyper_from_config(nao_kinematic)
    assert all(isinstance(x, jax.Array) for x in jax.tree.leaves(hyper))


def test_an_adapted_covariance_seed_runs_the_same_in_any_batch():
    """PI²-CMA's noise comes from the symmetric root of Σ, which is unique: seed 0 alone and seed 0
    of a 3-seed batch agree to rounding after updates whose Σ has repeated (clipped) eigenvalues.
    With the root V √Λ, eigh's choice of eigenvectors for the repeated eigenvalues differed with the
    batch, and so did the noise (1e-3 relative after 2 updates)."""
    problem = problem_lib.prepare(nao_config("pi2.n_updates=6", "pi2.covariance=adapt"))
    iteration = programs.batched_iteration(problem.spec, None, 6)
    means = []
    for seeds in (1, 3):
        state = programs.initial_state(problem, batch.seed_keys(0, seeds))
        out, _ = _updates(iteration, batch.stack(problem.hyper, seeds), problem.model, state)
        means.append(np.asarray(out.pi2.mean[0]))
    np.testing.assert_allclose(means[0], means[1], rtol=1e-4, atol=1e-4 * np.abs(means[0]).max())
