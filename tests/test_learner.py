"""The learner: best-so-far tracking, its initial state, and a scoring side that no search method changes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import nao_config

from twospace_jax import dmp as dmp_lib
from twospace_jax import learner
from twospace_jax import problem as problem_lib
from twospace_jax import sim

INF = float("inf")


@pytest.mark.parametrize("best, totals, expected", [
    (5.0, [3.0, 1.0, INF], (1.0, 1)),  # the lowest roll-out beats the old best
    (0.5, [3.0, 1.0, INF], (0.5, None)),  # nothing beats it: the old pair stays
    (5.0, [INF, INF, INF], (5.0, None)),  # unusable roll-outs never win
], ids=["improves", "keeps", "ignores-unusable"])
def test_track_best(best, totals, expected):
    policies = jnp.arange(3.0)[:, None, None] * jnp.ones((3, 2, 4))
    old_weights = jnp.full((2, 4), -1.0)
    cost, weights = learner.track_best(jnp.asarray(best), old_weights, policies, jnp.asarray(totals))
    assert float(cost) == expected[0]
    np.testing.assert_array_equal(weights, old_weights if expected[1] is None else policies[expected[1]])


@pytest.fixture(scope="module")
def problems():
    """The kinematic NAO task under two search methods (control cost on, so it is scored)."""
    common = ("pi2.n_updates=4", "pi2.n_rollouts=3", "cost.control=0.001")
    return {m: problem_lib.prepare(nao_config(*common, *o)) for m, o in {"pi2": (), "pibb": ("pi2.method=pibb",)}.items()}


def test_init_takes_the_key_first_and_starts_from_the_imitated_weights(problems):
    p = problems["pi2"]
    key = jax.random.key(7)
    state = learner.init(key, p.spec, p.hyper, p.basis, p.weights)
    assert jax.random.key_data(state.key).tolist() == jax.random.key_data(key).tolist()
    np.testing.assert_array_equal(state.pi2.mean, p.weights)
    np.testing.assert_array_equal(state.best_weights, p.weights)
    assert float(state.best_cost) == INF and state.elites.costs.shape == (p.spec.n_elites,)
    sigma = float(p.hyper.search.noise)
    np.testing.assert_allclose(state.pi2.cov[0], sigma**2 * np.eye(p.weights.shape[-1]))


def test_the_mean_policy_is_scored_alike_under_every_search_method(problems):
    """The first update logs the imitated policy's cost: the same whatever the method (to float32
    rounding: XLA fuses each method's program its own way), and equal to evaluate_mean's."""
    logs = {}
    for method, p in problems.items():
        state = learner.init(jax.random.key(0), p.spec, p.hyper, p.basis, p.weights)
        _, log = jax.jit(lambda s, p=p: learner.run_updates(p.spec, 1, p.hyper, None, s))(state)
        logs[method] = log
    p = problems["pi2"]
    components, _, _ = jax.jit(learner.evaluate_mean, static_argnums=0)(p.spec, p.hyper, None, p.basis, p.weights)
    for log in logs.values():
        np.testing.assert_allclose(log.components[0], logs["pi2"].components[0], rtol=1e-6)
        np.testing.assert_allclose(log.cost[0], jnp.sum(components), rtol=1e-6)
    assert float(logs["pi2"].components[0, -1]) > 0  # the control cost is charged


def test_the_kinematic_backend_returns_the_reference(problems):
    p = problems["pi2"]
    trajectory = dmp_lib.rollout(p.spec.task.dmp, p.basis, p.weights, p.hyper.task.start, p.hyper.task.targets.goal)
    motion = sim.simulate(p.spec.task.sim, p.hyper.sim, None, trajectory, p.hyper.task.start, sites=False)
    for got, want in zip(motion[:3], (trajectory.x, trajectory.xd, trajectory.xdd)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(motion.site, 0.0)
    with pytest.raises(ValueError, match="unknown sim.backend"):
        sim.simulate(sim.SimSpec(backend="bullet"), p.hyper.sim, None, trajectory, p.hyper.task.start, False)
