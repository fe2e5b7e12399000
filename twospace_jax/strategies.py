"""Black-box evolution strategies from evosax on the DMP weights, as a :class:`~twospace_jax.search.Search`.

The strategy searches the same weights [D, M] (flattened by evosax) with ``n_rollouts`` as its
population, on the episodic cost: a roll-out's fitness is its total cost (the sum of its per-step
costs, control term included). Its state is the evosax state (a flax struct dataclass whose
leaves are arrays, so ``vmap`` over runs and the orbax checkpoints see plain arrays) next to the
mean as DMP weights. The search's traced numbers come from :class:`~twospace_jax.search.SearchParams`:
``noise`` is the initial std, ``noise_min`` CMA's floor on it; the rest is evosax's defaults.

The strategy searches the normalised weights u = w / c (c: ``SearchParams.scale`` per joint, 1 in
weight units), so its std is in σ's units whatever ``pi2.noise_units`` says (exploration.py, E2);
the state's ``mean`` and the eps it hands out are DMP weights.

Failed (non-finite) roll-outs rank last; if every roll-out failed the state stays. Roll-outs a
sweep pads past ``n_valid`` also rank last (the population size is static).
"""

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax import search

METHODS = ("cma_es", "sep_cma_es", "snes")
_CLASSES = {"cma_es": "CMA_ES", "sep_cma_es": "Sep_CMA_ES", "snes": "SNES"}
# evosax's init and tell take a key that these strategies never use; ask's is the sampling key.
_UNUSED_KEY = 0


class StrategyState(NamedTuple):
    mean: Float[Array, "dofs weights"]  # the strategy's mean as DMP weights (the noise-free policy)
    inner: Any  # the evosax state, over the normalised weights u = w / c


@functools.lru_cache(maxsize=None)
def algorithm(method: str, n_rollouts: int, shape: tuple[int, ...], dtype: str):
    """The evosax strategy ``method`` with population ``n_rollouts`` over weights of ``shape``.

    evosax is imported here, not at the top: config validation reads :data:`METHODS` only. The
    strategy is cached and built outside any trace (its constructor computes arrays it keeps).
    """
    if method not in METHODS:
        raise ValueError(f"unknown evosax strategy {method!r}")
    from evosax import algorithms  # lazy: evosax (and flax) load only for its strategies

    with jax.ensure_compile_time_eval():
        return getattr(algorithms, _CLASSES[method])(population_size=n_rollouts, solution=jnp.zeros(shape, dtype))


def strategy_params(algo, params: search.SearchParams):
    """evosax's default parameters with our initial std (and CMA's std floor) in them."""
    es = algo.default_params.replace(std_init=params.noise)
    if hasattr(es, "std_min"):
        es = es.replace(std_min=params.noise_min)
    return es


def make(*, method: str, n_rollouts: int, **unused) -> search.Search:
    """The evosax strategy ``method`` as a :class:`~twospace_jax.search.Search`; the PI²-only static
    choices (projection, covariance, schedule, re-use) do not apply and are ignored."""
    algo_of = lambda mean: algorithm(method, n_rollouts, mean.shape, jnp.dtype(mean.dtype).name)  # noqa: E731

    def init(mean, params: search.SearchParams) -> StrategyState:
        algo = algo_of(mean)
        inner = algo.init(jax.random.key(_UNUSED_KEY), mean / search.scale_of(params, mean),
                          strategy_params(algo, params))
        return StrategyState(mean, _strong(inner))

    def sample(key, state: StrategyState, params: search.SearchParams):
        algo = algo_of(state.mean)
        population, _ = algo.ask(key, state.inner, strategy_params(algo, params))
        scale = search.scale_of(params, state.mean)
        return scale * (population - state.mean / scale)

    def update(state: StrategyState, eps, step_costs, features, params: search.SearchParams):
        del features  # episodic: a roll-out is scored by its total cost
        algo = algo_of(state.mean)
        es = strategy_params(algo, params)
        valid = search.valid(params, eps.shape[0])
        fitness = jnp.where(valid, jnp.sum(step_costs, axis=-1), jnp.inf)
        usable = jnp.isfinite(fitness)
        # ask's change of the state (CMA's eigendecomposition of C) does not depend on its key:
        # re-deriving it here lets sample keep PI²'s signature (tests/test_strategies.py checks).
        _, asked = algo.ask(jax.random.key(_UNUSED_KEY), state.inner, es)
        scale = search.scale_of(params, state.mean)
        inner, _ = algo.tell(jax.random.key(_UNUSED_KEY), (state.mean + eps) / scale, fitness, asked, es)
        new = StrategyState(scale * algo.get_mean(inner), _strong(inner))
        keep = jnp.any(usable)  # every roll-out failed: the state stays
        state = jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, state)
        info = search.UpdateInfo(n_failed=jnp.sum(valid & ~usable), probabilities=_uniform(usable, step_costs))
        return state, info

    def moved(state: StrategyState, mean, params: search.SearchParams, reset_noise: bool) -> StrategyState:
        """The strategy re-centred at the refit weights; ``reset_noise`` restarts it there (σ0,
        no paths, identity covariance)."""
        if reset_noise:
            return init(mean, params)
        inner = state.inner.replace(mean=algo_of(mean)._ravel_solution(mean / search.scale_of(params, mean)))
        return StrategyState(mean, inner)

    return search.Search(init, sample, search.constant_control, update, std, moved)


def std(state: StrategyState) -> Float[Array, ""]:
    """The exploration std of the next sample in σ's units, rms over the weights (σ·sqrt(diag C)
    for CMA)."""
    inner = state.inner
    variance = jnp.square(inner.std)
    if hasattr(inner, "C"):  # CMA: a matrix, sep-CMA: its diagonal
        variance = variance * (jnp.diagonal(inner.C) if inner.C.ndim == 2 else inner.C)
    return jnp.sqrt(jnp.mean(variance))


def _uniform(usable, step_costs) -> Float[Array, "rollouts steps"]:
    """Uniform probabilities over the usable roll-outs, per step (evosax weighs them by rank)."""
    p = usable / jnp.maximum(jnp.sum(usable), 1)
    return jnp.broadcast_to(p[:, None], step_costs.shape).astype(step_costs.dtype)


def _strong(tree):
    """The evosax state with every leaf a strongly typed array (its init leaves Python numbers,
    which a jit returns weakly typed; a ``lax.scan`` carry and a restored checkpoint must not
    change type)."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)
