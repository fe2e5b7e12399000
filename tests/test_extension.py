"""The two extension points (issue 23): a search method and a simulator backend are each one
module plus one registry line. Here both are written in the test and registered from it, and a
whole run (config validation, the batched program, the summary) uses them with nothing else
changed in the package."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import nao_config

from twospace_jax import learner, methods
from twospace_jax import problem as problem_lib
from twospace_jax import runner, search, sim
from twospace_jax.errors import ConfigError
from twospace_jax.types import Motion


class HillState(NamedTuple):
    mean: jax.Array  # [D, M]
    sigma: jax.Array  # []


def make_hill_climber(*, n_rollouts: int, **unused) -> search.Search:
    """A toy (1, R) hill climber: R Gaussian perturbations of the mean at a fixed σ, and the mean
    moves to the best of them (the learner's best-so-far keeps the best policy seen)."""

    def init(mean, params):
        return HillState(mean, params.noise)

    def sample(key, state, params):
        return state.sigma * jax.random.normal(key, (n_rollouts,) + state.mean.shape, state.mean.dtype)

    def update(state, eps, step_costs, features, params):
        totals = jnp.where(search.valid(params, eps.shape[0]), jnp.sum(step_costs, axis=-1), jnp.inf)
        usable = jnp.isfinite(totals)
        best = jnp.argmin(totals)
        mean = jnp.where(jnp.any(usable), state.mean + eps[best], state.mean)
        info = search.UpdateInfo(n_failed=jnp.sum(~usable & search.valid(params, eps.shape[0])),
                                 probabilities=jnp.zeros_like(step_costs).at[best].set(1.0))
        return HillState(mean, state.sigma), info

    def moved(state, mean, params, reset_noise):
        return state._replace(mean=mean)

    return search.Search(init, sample, search.constant_control, update, lambda s: s.sigma, moved)


def lagging(spec, params, model, trajectory, start, sites) -> Motion:
    """A toy backend: the robot follows the reference one DMP step late (from rest at ``start``)."""
    q = jnp.concatenate([start[None], trajectory.x[:-1]])
    qd = jnp.concatenate([jnp.zeros_like(start)[None], trajectory.xd[:-1]])
    qdd = jnp.concatenate([jnp.zeros_like(start)[None], trajectory.xdd[:-1]])
    return Motion(q, qd, qdd, jnp.zeros(q.shape[:1] + (3,), q.dtype))


@pytest.fixture(scope="module")
def registered():
    methods.register("hill", methods.Method(make_hill_climber, "hill climber"))
    sim.register("lagging", sim.Backend(lagging, fix="lower pi2.noise"))
    yield
    del methods.REGISTRY["hill"], sim.BACKENDS["lagging"]


def test_a_registered_method_and_backend_run_a_whole_learning(registered):
    cfg = nao_config("pi2.method=hill", "sim.backend=lagging", "pi2.n_updates=6", "pi2.n_rollouts=5",
                     "pi2.noise=5")
    s = runner.run(cfg).summary
    assert s["status"] == "ok" and "hill climber" in s["method"]
    assert s["best_cost"] < s["initial_cost"]  # the hill climber found better weights
    # The toy backend simulated the run: the scored motion lags the DMP's reference by one step.
    problem = problem_lib.prepare(cfg)
    _, trajectory, motion = learner.evaluate_mean(problem.spec, problem.hyper, None, problem.basis, problem.weights)
    np.testing.assert_array_equal(motion.q[1:], trajectory.x[:-1])


def test_an_unregistered_name_is_refused_naming_the_registry():
    with pytest.raises(ConfigError, match=r"pi2.method: expected one of \[.*'adam'.*\], got 'climb'"):
        nao_config("pi2.method=climb")
