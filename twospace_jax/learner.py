"""The weight-space learner: PI² updates of a DMP policy over an explicit :class:`RunState`.

Pure and unjitted. :func:`pi2_step` is one update (sample, roll out R noisy policies and the
noise-free mean, update); :func:`run_updates` ``lax.scan``s it. The entry point jits the latter.
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, Int

from twospace_jax import basis as basis_lib
from twospace_jax import cost as cost_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import pi2 as pi2_lib
from twospace_jax import task as task_lib


class Elites(NamedTuple):
    """The E lowest-total-cost roll-outs since the last refit (inf cost: an empty slot)."""

    params: Float[Array, "elites dofs weights"]  # absolute weights mean + eps
    costs: Float[Array, "elites"]


class RunState(NamedTuple):
    pi2: pi2_lib.PI2State
    basis: basis_lib.Basis
    key: jax.Array
    best_cost: Float[Array, ""]  # lowest total cost of any policy evaluated in the current basis
    best_weights: Float[Array, "dofs weights"]
    elites: Elites


class Metrics(NamedTuple):
    """One update's log line (stacked over updates by the scan)."""

    cost: Float[Array, ""]  # of the noise-free mean policy, before the update
    components: Float[Array, "components"]
    best_cost: Float[Array, ""]
    sigma: Float[Array, ""]  # exploration std used by the update (rms over weights)
    n_failed: Int[Array, ""]


def optimizer(hyper: task_lib.Hyper) -> optax.GradientTransformation:
    """The transformation the mean update passes through: a step size (1 is plain PI²)."""
    return optax.scale(hyper.step_size)


def init(
    spec: task_lib.Spec,
    hyper: task_lib.Hyper,
    key: jax.Array,
    basis: basis_lib.Basis,
    weights: Float[Array, "dofs weights"],
) -> RunState:
    """Start from imitated weights with exploration Σ = noise² I."""
    state = pi2_lib.init(weights, hyper.noise, spec.n_reuse, spec.dmp.n_steps, optimizer(hyper))
    inf = jnp.asarray(jnp.inf, weights.dtype)
    elites = Elites(jnp.zeros((spec.n_elites,) + weights.shape, weights.dtype), jnp.full((spec.n_elites,), inf))
    return RunState(state, basis, key, inf, weights, elites)


def empty_elites(elites: Elites) -> Elites:
    return Elites(jnp.zeros_like(elites.params), jnp.full_like(elites.costs, jnp.inf))


def keep_elites(elites: Elites, params, costs) -> Elites:
    """Merge new roll-outs (params [R, D, M], total costs [R], inf = unusable) into the buffer."""
    all_params = jnp.concatenate([elites.params, params], axis=0)
    all_costs = jnp.concatenate([elites.costs, costs], axis=0)
    order = jnp.argsort(all_costs)[: elites.costs.shape[0]]
    return Elites(all_params[order], all_costs[order])


def _evaluate_many(spec, hyper, model, basis, mean, eps):
    """vmap of task.evaluate over the roll-out axis of eps [R, D, M]: the one place it is batched."""
    evaluate = jax.vmap(task_lib.evaluate, in_axes=(None, None, None, None, None, 0))
    components, _, _ = evaluate(spec, hyper, model, basis, mean, eps)
    return components


def pi2_step(spec: task_lib.Spec, hyper: task_lib.Hyper, model: Any, state: RunState) -> tuple[RunState, Metrics]:
    """One PI² update: R noisy roll-outs plus the noise-free mean, then the update of Eqs. 5-8."""
    key, sample_key = jax.random.split(state.key)
    mean = state.pi2.mean
    eps = pi2_lib.sample(sample_key, state.pi2, spec.n_rollouts)
    with_mean = jnp.concatenate([jnp.zeros_like(eps[:1]), eps], axis=0)
    components = _evaluate_many(spec, hyper, model, state.basis, mean, with_mean)  # [R+1, N, 5]
    step_costs = jnp.sum(components, axis=-1)
    valid = jnp.arange(spec.n_rollouts) < hyper.n_valid
    pi2_state, info = pi2_lib.update(
        state.pi2, eps, step_costs[1:], dmp_lib.features(spec.dmp, state.basis),
        temperature=hyper.temperature, noise_schedule=task_lib.noise_schedule(spec, hyper),
        optimizer=optimizer(hyper), valid=valid, method=spec.method,
        projection=spec.projection, covariance=spec.covariance,
        # PI²-CMA's eigenvalues stay within [max(σ_min, σ0/10)², σ0²]: with no floor the
        # covariance collapses after a few updates and the search stalls (measured: 3e8 vs 1e6).
        cov_bounds=(jnp.maximum(hyper.noise_min, 0.1 * hyper.noise) ** 2, hyper.noise**2),
    )
    totals = jnp.sum(step_costs, axis=-1)
    totals = jnp.where(jnp.concatenate([jnp.ones((1,), bool), valid]), totals, jnp.inf)
    best = jnp.argmin(totals)
    improved = totals[best] < state.best_cost
    best_cost = jnp.where(improved, totals[best], state.best_cost)
    best_weights = jnp.where(improved, mean + with_mean[best], state.best_weights)
    elites = keep_elites(state.elites, mean + with_mean, totals)
    metrics = Metrics(
        cost=totals[0],
        components=cost_lib.totals(components[0]),
        best_cost=best_cost,
        sigma=jnp.sqrt(jnp.mean(jnp.diagonal(state.pi2.cov, axis1=-2, axis2=-1))),
        n_failed=info.n_failed,
    )
    return RunState(pi2_state, state.basis, key, best_cost, best_weights, elites), metrics


def run_updates(
    spec: task_lib.Spec, n_updates: int, hyper: task_lib.Hyper, model: Any, state: RunState
) -> tuple[RunState, Metrics]:
    """``n_updates`` PI² updates in one ``lax.scan``; metrics are stacked [n_updates, ...]."""
    return jax.lax.scan(lambda s, _: pi2_step(spec, hyper, model, s), state, None, length=n_updates)


def evaluate_mean(spec: task_lib.Spec, hyper: task_lib.Hyper, model: Any, basis, weights):
    """Cost components [N, 5], DMP trajectory and motion of a noise-free policy."""
    return task_lib.evaluate(spec, hyper, model, basis, weights, jnp.zeros_like(weights))
