"""A batch of runs as ONE program's data: problems widened to the batch's spec, stacked over
seeds, their seed keys and initial states, and the vmapped two-space iteration.

The choices a comparison varies are data (:mod:`.layout` decides which): for PI² and PI^BB the
forcing, the basis size, the method and the covariance. A batch that mixes them is *widened*
here, and only here (:func:`widen`): its spec is the superset (``layout.widest``), each run's
masks and switches live in its traced parameters (``search.Switch``, ``basis.MaskedBasis``), and
:func:`narrow_state` / :func:`narrow_metrics` map a run's results back to its own shapes. A batch
of one choice keeps its dedicated program. ``twospace.refit`` (on/off) is traced anyway
(``RefitParams.enabled``). Pure and unjitted (``programs`` jits); the problems are
``problem.Problem`` records, read for their fields only.
"""

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import learner, twospace
from twospace_jax.errors import ConfigError
from twospace_jax.search import Switch
from twospace_jax.types import SEED_LIMIT, DMPSpec, Hyper, RefitSpec, Spec


def weight_index(own: DMPSpec, wide: DMPSpec) -> np.ndarray:
    """Where a run's own weights [M] sit in the wider layout of ``wide`` (slopes, then offsets)."""
    slopes = np.arange(own.n_basis)
    return slopes if own.forcing == "lwr" else np.concatenate([slopes, wide.n_basis + slopes])


def widen(problem: Any, spec: Spec) -> Any:
    """The problem in the batch's spec: unchanged for a dedicated one; for a switchable one its
    basis masked and padded, its weights placed (:func:`weight_index`), its choices in its
    ``Hyper`` (``search.Switch``)."""
    if not spec.search.switchable:
        return problem
    own, wide = problem.spec.task.dmp, spec.task.dmp
    dtype = np.asarray(problem.weights).dtype
    n_dofs = problem.spec.task.n_dofs
    index = weight_index(own, wide)
    mask = np.zeros((n_dofs, wide.n_weights), dtype)
    mask[:, index] = 1.0
    pad = lambda x, value: jnp.pad(x, ((0, 0), (0, wide.n_basis - own.n_basis)), constant_values=value)  # noqa: E731
    b = problem.basis
    basis = basis_lib.MaskedBasis(pad(b.centres, 0.0), pad(b.widths, 1.0), pad(b.log_priors, 0.0), jnp.asarray(mask))
    weights = jnp.zeros((n_dofs, wide.n_weights), dtype).at[:, index].set(problem.weights)
    search = problem.spec.search
    switch = Switch(episodic=jnp.asarray(search.method == "pibb"),
                            adapt=jnp.asarray(search.covariance == "adapt"), weight_mask=jnp.asarray(mask))
    hyper = problem.hyper._replace(search=problem.hyper.search._replace(switch=switch))
    return problem._replace(spec=spec, hyper=hyper, basis=basis, weights=weights)


def narrow_state(state: learner.RunState, own: Spec, spec: Spec) -> learner.RunState:
    """A run's state (batched over its seeds) in the batch's ``spec`` mapped back to its ``own``
    spec's shapes: its weights, covariances and basis functions only (unchanged if dedicated)."""
    if not spec.search.switchable:
        return state
    index = weight_index(own.task.dmp, spec.task.dmp)
    take = lambda x: x[..., index]  # noqa: E731
    n_basis = own.task.dmp.n_basis
    pi2 = state.pi2._replace(mean=take(state.pi2.mean), cov=take(state.pi2.cov[..., index, :]),
                             reuse_params=take(state.pi2.reuse_params), weight_mask=None)
    basis = basis_lib.Basis(*(x[..., :n_basis] for x in state.basis[:3]))
    best = state.best_mean
    best = best._replace(weights=take(best.weights), basis=basis_lib.Basis(*(x[..., :n_basis] for x in best.basis[:3])))
    return state._replace(pi2=pi2, basis=basis, best_weights=take(state.best_weights),
                          elites=state.elites._replace(params=take(state.elites.params)), best_mean=best)


def narrow_metrics(metrics: dict, own: Spec, spec: Spec) -> dict:
    """A run's record in the batch's ``spec`` with its phases' bases cut to its own functions."""
    if not spec.search.switchable:
        return metrics
    n_basis = own.task.dmp.n_basis
    return {k: v[..., :n_basis] if k.startswith("phase_") else v for k, v in metrics.items()}


def stack(tree, n: int):
    """Repeat a pytree along a new leading batch axis."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)


def concatenate(trees: list) -> Any:
    """Batched pytrees joined along their leading axis."""
    return jax.tree.map(lambda *x: jnp.concatenate(x), *trees)


def seed_keys(seed: int, n_seeds: int) -> jax.Array:
    """Seeds seed, seed + 1, ..., each its own typed key (seed alone reproduces the single run).

    The seeds are int32: a seed beyond would wrap onto another run's key, so it is refused."""
    if not 0 <= seed <= seed + n_seeds - 1 < SEED_LIMIT:
        raise ConfigError(f"seed: expected seeds seed .. seed + N - 1 in [0, 2^31), "
                          f"got {seed} .. {seed + n_seeds - 1}")
    return jax.vmap(jax.random.key)(jnp.arange(seed, seed + n_seeds))


def initial_states(spec: Spec, hyper: Hyper, basis, weights,
                   keys: jax.Array) -> learner.RunState:
    """The learner's initial state of one problem, one per key [S]. Unjitted: ``programs.initial_state``
    jits it (run op by op, its ~20 device operations would each be compiled by a cold run)."""
    return jax.vmap(lambda k: learner.init(k, spec, hyper, basis, weights))(keys)


def stacked(problems: list, seeds: int, spec: Spec | None = None,
            init: Callable = initial_states) -> tuple[Hyper, learner.RunState]:
    """(hyper, initial state) of the whole batch [len(problems) x seeds], problem-major, in the
    batch's ``spec`` (``layout.spec_of``; None: the problems' own); ``init``: :func:`initial_states`
    or its jitted form."""
    if spec is not None:
        problems = [widen(p, spec) for p in problems]
    hyper = concatenate([stack(p.hyper, seeds) for p in problems])
    state = concatenate([init(p.spec, p.hyper, p.basis, p.weights, seed_keys(p.config.seed, seeds))
                         for p in problems])
    return hyper, state


def iteration(spec: Spec, refit: RefitSpec | None, n_updates: int, report: Callable | None = None) -> Callable:
    """vmap(two-space iteration) over a leading batch axis of (hyper, state); the model and the
    call's ``last`` switch (the runs' last call: no refit, the final policies scored) are shared;
    ``report``: see ``twospace.iteration``. Unjitted: the host loop (``programs.batched_iteration``) jits it."""

    def one(hyper, model, state, last):
        return twospace.iteration(spec, refit, n_updates, hyper, model, state, last, report)

    return jax.vmap(one, in_axes=(0, None, 0, None))
