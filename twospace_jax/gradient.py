"""Adam on the DMP weights with the gradient of the task cost through the roll-out, in PI²'s
:class:`~twospace_jax.search.Search` shape (``gradient=True``).

Noise-free: it samples no roll-outs; the learner differentiates the total cost of the mean policy
(DMP, simulator — kinematic or MJX — and cost) and hands the gradient [1, D, M] to :func:`make`'s
update in the place of eps. One update = one gradient evaluation (a forward and a reverse pass of
one roll-out). ``pi2.step_size`` is Adam's learning rate. Where the cost or its gradient is not
finite (a diverged roll-out) the step is skipped and counted in ``n_failed``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, Int

from twospace_jax import search

METHODS = ("adam",)


class GradientState(NamedTuple):
    mean: Float[Array, "dofs weights"]
    opt_state: optax.OptState  # Adam's moments and count
    count: Int[Array, ""]  # steps taken (skipped ones not included)


def _optimizer(params: search.SearchParams) -> optax.GradientTransformation:
    return optax.adam(params.step_size)


def make(*, method: str, **unused) -> search.Search:
    """Adam through the simulator as a :class:`~twospace_jax.search.Search`; the sampling choices
    (roll-outs, projection, covariance, schedule, re-use) do not apply and are ignored."""
    if method not in METHODS:
        raise ValueError(f"unknown gradient method {method!r}")

    def init(mean, params: search.SearchParams) -> GradientState:
        return GradientState(mean, _optimizer(params).init(mean), jnp.zeros((), jnp.int32))

    def sample(key, state: GradientState, params: search.SearchParams):
        del key, params  # noise-free: no roll-outs besides the mean
        return jnp.zeros((0,) + state.mean.shape, state.mean.dtype)

    def update(state: GradientState, grads, step_costs, features, params: search.SearchParams):
        """One Adam step on ``grads`` [1, D, M], the gradient of the mean's cost ``step_costs`` [1, N]."""
        del features
        grad = grads[0]
        finite = jnp.all(jnp.isfinite(grad)) & jnp.all(jnp.isfinite(step_costs))
        grad = jnp.where(finite, grad, 0.0)  # keeps NaNs out of the discarded branch's moments
        step, opt_state = _optimizer(params).update(grad, state.opt_state, state.mean)
        new = GradientState(optax.apply_updates(state.mean, step), opt_state, state.count + 1)
        state = jax.tree.map(lambda a, b: jnp.where(finite, a, b), new, state)
        info = search.UpdateInfo(n_failed=(~finite).astype(jnp.int32), probabilities=jnp.ones_like(step_costs))
        return state, info

    def moved(state: GradientState, mean, params: search.SearchParams, reset_noise: bool) -> GradientState:
        """At the refit weights with fresh moments (the old ones are statistics of the old basis)."""
        del reset_noise  # no noise to reset
        return GradientState(mean, _optimizer(params).init(mean), state.count)

    return search.Search(init, sample, search.constant_control, update, std, moved, gradient=True)


def std(state: GradientState) -> Float[Array, ""]:
    """No exploration: σ = 0."""
    return jnp.zeros((), state.mean.dtype)
