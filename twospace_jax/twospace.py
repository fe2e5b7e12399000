"""Learning in two spaces (the paper's Sect. 4): the basis refit and one whole two-space iteration.

When PI² stalls in weight space, the elite roll-outs become data points (phase s, forcing value y)
per joint; K-means++ seeds an EM fit of a Gaussian mixture to them; its components become the new
basis (centres, widths, log-priors) and its regression (GMR) the new iLWR slopes/offsets; then the
weights are refit to the best policy so far under the new basis. The refit is kept only if that
policy is not worse than (1 + tolerance) x the best cost — a traced decision (``jnp.where``).

:func:`iteration` = ``n_updates`` PI² updates followed by one refit (:func:`propose`, the candidate
scored in the same batched roll-out as the updates, :func:`accept`) in one ``lax.scan``, whose last
round in a run's last phase scores the final policy instead: pure, unjitted, and compiled once by
the entry point for every phase of a run (plain PI²: for every chunk of updates).
"""

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import gmm as gmm_lib
from twospace_jax import imitation, learner
from twospace_jax import pi2 as pi2_lib
from twospace_jax import sharding
from twospace_jax.types import Hyper, RefitSpec, Spec


class RefitInfo(NamedTuple):
    accepted: Bool[Array, ""]
    cost_before: Float[Array, ""]  # best cost in the old basis
    cost_after: Float[Array, ""]  # cost of the refit policy in the new basis
    degenerate: Bool[Array, ""]  # some joint's mixture fit met degenerate data
    n_empty: Int[Array, ""]  # mixture components re-seeded (empty), summed over the joints


def elite_data(
    spec: dmp_lib.DMPSpec, basis: basis_lib.Basis, elites: learner.Elites, temperature, weighted: bool
) -> tuple[Float[Array, "dofs points 2"], Float[Array, "dofs points"]]:
    """Points (s_t, y_t = B̄(s_t)^T w_elite) per joint, and the EM point weights of them (elite
    probabilities, or 1 with ``weighted`` off).

    Empty elite slots (infinite cost) get point weight 0, so they have no influence on the mixture.
    """
    s = dmp_lib.phase(spec, dmp_lib.times(spec))  # [N]
    feats = dmp_lib.features(spec, basis)  # [N, D, M]
    y = jnp.einsum("ndm,edm->den", feats, elites.params)  # [D, E, N]
    n_dofs, n_elites, n_steps = y.shape
    if weighted:
        p, _ = pi2_lib.probabilities(elites.costs, temperature, jnp.isfinite(elites.costs))
    else:
        p = jnp.isfinite(elites.costs).astype(y.dtype)
    points = jnp.stack([jnp.broadcast_to(s, y.shape), y], axis=-1).reshape(n_dofs, n_elites * n_steps, 2)
    point_weights = jnp.broadcast_to(p[None, :, None], y.shape).reshape(n_dofs, n_elites * n_steps)
    return points, point_weights


def project_profile(
    old_features: Float[Array, "steps dofs weights"],
    weights: Float[Array, "dofs weights"],
    new_features: Float[Array, "steps dofs new_weights"],
    ridge: float,
    mask: Float[Array, "dofs new_weights"] | None = None,
) -> Float[Array, "dofs new_weights"]:
    """``function`` mode: ridge least squares of the new B̄ against the profile B̄_old(s_t)^T w.

    A projection in function space; gating and (g - x0) are common to both bases, so matching the
    profile matches the forcing term. The ridge is relative to the mean diagonal of the Gram matrix
    (over the run's own weights: ``mask``, a masked basis's; its masked features are 0).
    """
    target = jnp.einsum("ndm,dm->dn", old_features, weights)  # [D, N]
    phi = jnp.moveaxis(new_features, 0, 1)  # [D, N, M']
    n_weights = phi.shape[-1]
    # Ridge as extra rows [sqrt(λ) I | 0], solved by SVD (lstsq): the normal equations would
    # square the condition number, which float32 cannot afford.
    gram_diagonal = jnp.sum(phi**2, axis=1)  # [D, M']
    mean_diagonal = (jnp.mean(gram_diagonal, axis=-1) if mask is None
                     else jnp.sum(gram_diagonal * mask, axis=-1) / jnp.sum(mask, axis=-1))
    scale = jnp.sqrt(ridge * mean_diagonal)[:, None, None]
    rows = jnp.concatenate([phi, scale * jnp.eye(n_weights, dtype=phi.dtype)], axis=1)
    rhs = jnp.concatenate([target, jnp.zeros(target.shape[:1] + (n_weights,), target.dtype)], axis=1)
    return jax.vmap(sharding.one_by_one(lambda a, b: jnp.linalg.lstsq(a, b)[0]))(rows, rhs)


def propose(
    key: jax.Array,
    spec: Spec,
    refit_spec: RefitSpec,
    hyper: Hyper,
    model: Any,
    state: learner.RunState,
) -> tuple[basis_lib.Basis, Float[Array, "dofs weights"], gmm_lib.FitInfo]:
    """New basis from a mixture fit to the elites, the best policy's weights in it, and the fit's
    info per joint (``FitInfo`` batched over joints [D])."""
    d = spec.task.dmp
    points, point_weights = elite_data(d, state.basis, state.elites, hyper.search.temperature, refit_spec.weighted)
    keys = jax.random.split(key, spec.task.n_dofs)
    active = basis_lib.function_mask(state.basis)  # a masked basis: the run's own functions [D, K]
    fit = jax.vmap(lambda k, x, w, a: gmm_lib.fit_with_info(k, x, d.n_basis, refit_spec.n_iter, w,
                                                             cov_floor=refit_spec.cov_floor, active=a))
    mixtures, info = fit(keys, points, point_weights, active)
    gmr = jax.vmap(lambda g, a: gmm_lib.to_basis(g, refit_spec.width_min, a))(mixtures, active)
    new_basis = state.basis._replace(centres=gmr.centres, widths=gmr.widths, log_priors=gmr.log_priors)
    new_features = dmp_lib.features(d, new_basis)
    mask = basis_lib.weight_mask(state.basis)

    def refit_weights():
        if refit_spec.mode == "function":
            return project_profile(dmp_lib.features(d, state.basis), state.best_weights, new_features,
                                   refit_spec.ridge, mask)
        # trajectory: the paper's literal LfD on the best DMP trajectory so far (no simulation)
        start, goal = hyper.task.start, hyper.task.targets.goal
        best = dmp_lib.rollout(d, state.basis, state.best_weights, start, goal)
        grid = jnp.concatenate([start[None], best.x], axis=0)
        target = imitation.target_forcing(d, grid, goal=goal)
        return imitation.fit(d, new_basis, target, start, goal, refit_spec.ridge)

    if refit_spec.weight_source == "gmr" and d.forcing == "ilwr":
        weights = jnp.concatenate([gmr.slopes, gmr.offsets], axis=-1)
        if mask is not None:  # a masked basis: a run without offsets (LWR) refits its weights
            weights = jnp.where(jnp.any(mask[..., d.n_basis:] > 0), weights, refit_weights())
    else:
        weights = refit_weights()
    return new_basis, basis_lib.masked(new_basis, weights), info


def refit(
    spec: Spec,
    refit_spec: RefitSpec,
    hyper: Hyper,
    model: Any,
    state: learner.RunState,
    enabled: Bool[Array, ""] = True,
) -> tuple[learner.RunState, RefitInfo]:
    """The basis-space step on its own: propose, score the candidate, accept (see :func:`accept`).

    ``enabled`` (traced) switches the refit off without another program. A phase does not call
    this: :func:`iteration` scores the candidate in the phase's batched roll-out instead.
    """
    key, fit_key = jax.random.split(state.key)
    new_basis, weights, fit = propose(fit_key, spec, refit_spec, hyper, model, state)
    search = learner.search_method(spec)
    components, _, _ = learner.roll_out(spec, hyper, model, search, new_basis, weights,
                                        jnp.zeros_like(weights)[None], learner.draw_key(fit_key))
    return accept(spec, refit_spec, hyper, state._replace(key=key), (new_basis, weights, fit), components[0], enabled)


def accept(
    spec: Spec,
    refit_spec: RefitSpec,
    hyper: Hyper,
    state: learner.RunState,
    proposal: tuple[basis_lib.Basis, Float[Array, "dofs weights"], gmm_lib.FitInfo],
    components: Float[Array, "steps 5"],
    enabled: Bool[Array, ""],
) -> tuple[learner.RunState, RefitInfo]:
    """Keep a proposal (:func:`propose`) whose policy, scored ``components`` [N, 5], costs at most
    (1 + tolerance) x the best cost, and ``enabled`` (traced): the last phase of a run computes a
    refit but never accepts it. A kept refit moves the search's mean and empties the elites."""
    new_basis, weights, fit = proposal
    cost = jnp.sum(components)
    accepted = enabled & jnp.isfinite(cost) & (cost <= (1.0 + hyper.refit.tolerance) * state.best_cost)
    choose = lambda new, old: jax.tree.map(lambda a, b: jnp.where(accepted, a, b), new, old)  # noqa: E731

    moved = learner.search_method(spec).moved(state.pi2, weights, hyper.search, refit_spec.reset_noise)
    new_state = state._replace(
        pi2=choose(moved, state.pi2),
        basis=choose(new_basis, state.basis),
        best_cost=jnp.where(accepted, cost, state.best_cost),
        best_weights=choose(weights, state.best_weights),
        # Elites are collected anew after every accepted refit (old ones live in the old basis).
        elites=choose(learner.empty_elites(state.elites), state.elites),
    )
    return new_state, RefitInfo(accepted, state.best_cost, cost, jnp.any(fit.degenerate), jnp.sum(fit.n_empty))


class Ends(NamedTuple):
    """The noise-free roll-outs at the two ends of a call of :func:`iteration`."""

    start: learner.Evaluation  # of the mean the call starts from (a run's first call: the imitated policy)
    end: learner.Evaluation  # in a run's ``last`` call, of the mean it ends with (the final policy); else unread


def iteration(
    spec: Spec,
    refit_spec: RefitSpec | None,
    n_updates: int,
    hyper: Hyper,
    model: Any,
    state: learner.RunState,
    last: Bool[Array, ""] = False,
    report: Callable[[Int[Array, ""], Any], None] | None = None,
) -> tuple[learner.RunState, tuple[learner.UpdateLog, RefitInfo | None, Ends]]:
    """One phase: ``n_updates`` updates, then (unless ``refit_spec`` is None) one basis refit,
    kept only if ``hyper.refit.enabled``; a run's ``last`` phase (traced) fits no refit but scores
    its final policy in that place (:class:`Ends`), so a run needs no second program to score it.

    ONE ``lax.scan`` of n_updates + 1 rounds (:func:`_round`): every round rolls out through the
    same batched roll-out (the program holds one simulation), the last one the refit's candidate
    or, in a ``last`` phase, the final policy (plain PI²: nothing, except in a ``last`` call).
    Returns the state and the logs [n_updates], the refit's info (None without a refit) and the ends.
    ``report(i, state)``, if given, is called in round ``i`` after its state (the host's progress
    from inside the call, ``programs.reporting``); it changes no number.
    """
    zeros = learner.no_evaluation(spec, state.pi2.mean.dtype)

    def one(carry, i):
        s, ends = carry
        s, (log, info, evaluated) = _round(spec, refit_spec, n_updates, hyper, model, s, last, i)
        pick = lambda at, new, old: jax.tree.map(lambda a, b: jnp.where(at, a, b), new, old)  # noqa: E731
        ends = Ends(pick(i == 0, evaluated, ends.start), pick(i == n_updates, evaluated, ends.end))
        if report is not None:
            report(i, s)
        return (s, ends), (log, info)

    (state, ends), (logs, infos) = jax.lax.scan(one, (state, Ends(zeros, zeros)), jnp.arange(n_updates + 1))
    info = None if refit_spec is None else jax.tree.map(lambda x: x[-1], infos)
    return state, (jax.tree.map(lambda x: x[:n_updates], logs), info, ends)


def _round(spec, refit_spec, n_updates, hyper, model, state, last, i):
    """Round ``i`` of a phase: an update (i < n_updates), else the refit or, in a ``last`` phase,
    the current policy's noise-free roll-out (plain PI²: that roll-out in a ``last`` call, else
    nothing: the state as it is).

    Every round rolls out through :func:`learner.roll_out`, the last one with every row its
    candidate or its current policy (only row 0 is read); what differs around it sits in
    ``lax.cond``s on the round index and ``last``, which are not batched, so under ``vmap`` only
    the taken branch runs (the EM fit once per phase, none in a ``last`` one). Returns the state, an
    update log (zeros in the last round), a refit info (zeros in updates; None without a refit)
    and row 0's evaluation.
    """
    search = learner.search_method(spec)
    updating = i < n_updates
    key, sub = jax.random.split(state.key)  # sub: an update's sample key, or the refit's fit key
    eps, with_mean = learner.explore(spec, hyper, state, sub)
    basis, mean = state.basis, state.pi2.mean
    if refit_spec is not None:
        fitting = jnp.logical_not(updating | last)
        proposed = lambda: propose(sub, spec, refit_spec, hyper, model, state)  # noqa: E731
        proposal = jax.lax.cond(fitting, proposed, lambda: _idle(proposed))
        basis = jax.tree.map(lambda a, b: jnp.where(fitting, a, b), proposal[0], basis)
        mean = jnp.where(fitting, proposal[1], mean)
    rolled = lambda: learner.roll_out(spec, hyper, model, search, basis, mean,  # noqa: E731
                                      jnp.where(updating, with_mean, 0.0), learner.draw_key(sub))
    if refit_spec is None:  # plain PI²: the last round rolls out in a run's last call alone
        idle = lambda: learner.no_roll_out(spec, search, mean, with_mean)  # noqa: E731
        components, grad, evaluated = jax.lax.cond(updating | last, rolled, idle)
        closed = lambda: (state, None)  # noqa: E731
    else:
        components, grad, evaluated = rolled()
        enabled = jnp.logical_not(last) & hyper.refit.enabled
        closed = lambda: accept(spec, refit_spec, hyper, state._replace(key=key), proposal,  # noqa: E731
                                components[0], enabled)
    learned = lambda: learner.learn(spec, hyper, state._replace(key=key), eps, with_mean,  # noqa: E731
                                    components, grad)
    new_state, log, info = jax.lax.cond(
        updating,
        lambda: (*learned(), _idle(closed)[1]),
        lambda: (closed()[0], _idle(learned)[1], closed()[1]),
    )
    return new_state, (log, info, evaluated)


def _idle(f):
    """Zeros shaped as the output of ``f()`` (traced abstractly, never run): a cond's idle value."""
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(f))
