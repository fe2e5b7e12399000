"""The weight-space learner: updates of a DMP policy by a search method over an explicit :class:`RunState`.

Pure and unjitted. :func:`step` is one update — :func:`explore` (sample), :func:`roll_out` (R
noisy policies and the noise-free mean), :func:`learn` (the update) — written against the
:class:`~twospace_jax.search.Search` interface only, so the roll-out and scoring side never knows which
method runs; :func:`run_updates` ``lax.scan``s it. The batch's program (``twospace.iteration``, jitted
by ``runner``) calls the three pieces itself, so that one roll-out also scores a refit's candidate and
a run's final policy (:class:`Evaluation`).
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from twospace_jax import basis as basis_lib
from twospace_jax import cost as cost_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import methods
from twospace_jax import search as search_lib
from twospace_jax import task as task_lib
from twospace_jax.sim import dynamics as dynamics_lib
from twospace_jax.types import Hyper, Spec


class Elites(NamedTuple):
    """The E lowest-total-cost roll-outs since the last refit (inf cost: an empty slot)."""

    params: Float[Array, "elites dofs weights"]  # absolute weights mean + eps
    costs: Float[Array, "elites"]


class BestMean(NamedTuple):
    """The noise-free mean policy of lowest cost at an update (the learning curve's minimum; the
    first where several tie): its cost, weights and the basis they are in."""

    cost: Float[Array, ""]
    weights: Float[Array, "dofs weights"]
    basis: Any  # basis_lib.Basis (MaskedBasis in a widened batch)


class RunState(NamedTuple):
    pi2: Any  # the search method's state (pi2.PI2State, strategies.StrategyState, ...): has .mean
    basis: basis_lib.Basis
    key: jax.Array
    best_cost: Float[Array, ""]  # lowest total cost of any policy evaluated in the current basis
    best_weights: Float[Array, "dofs weights"]
    elites: Elites
    best_mean: BestMean  # what a run that ends worse than its best keeps (best_policy.npz)


class Evaluation(NamedTuple):
    """One noise-free roll-out as a run's summaries read it: its cost and its movement."""

    components: Float[Array, "steps components"]  # per-step cost components (Eq. 9) [N, 5]
    reference: Float[Array, "steps dofs"]  # the DMP's positions x at t_1..t_N
    q: Float[Array, "steps dofs"]  # the learned joints' positions and velocities
    qd: Float[Array, "steps dofs"]
    site: Float[Array, "steps 3"]  # the end-effector site


def evaluation(components, trajectory: dmp_lib.Trajectory, motion) -> Evaluation:
    """The :class:`Evaluation` of one roll-out from ``task.evaluate``'s outputs."""
    return Evaluation(components, trajectory.x, motion.q, motion.qd, motion.site)


def no_evaluation(spec: Spec, dtype) -> Evaluation:
    """An :class:`Evaluation` of zeros: a slot that no roll-out filled."""
    n, d = spec.task.dmp.n_steps, spec.task.n_dofs
    zeros = lambda *shape: jnp.zeros(shape, dtype)  # noqa: E731
    return Evaluation(zeros(n, len(cost_lib.COMPONENTS)), zeros(n, d), zeros(n, d), zeros(n, d), zeros(n, 3))


class UpdateLog(NamedTuple):
    """One update's log line (stacked over updates by the scan)."""

    cost: Float[Array, ""]  # of the noise-free mean policy, before the update
    components: Float[Array, "components"]
    best_cost: Float[Array, ""]
    sigma: Float[Array, ""]  # exploration std used by the update (rms over weights)
    n_failed: Int[Array, ""]


def search_method(spec: Spec) -> search_lib.Search:
    """The problem's search method (:mod:`~twospace_jax.methods` makes it from its static choices)."""
    return methods.make(spec.search, spec.task.dmp.n_steps)


def init(
    key: jax.Array,
    spec: Spec,
    hyper: Hyper,
    basis: basis_lib.Basis,
    weights: Float[Array, "dofs weights"],
) -> RunState:
    """Start from imitated weights, with the search's initial state and an empty elite buffer."""
    state = search_method(spec).init(weights, hyper.search)
    inf = jnp.asarray(jnp.inf, weights.dtype)
    elites = Elites(jnp.zeros((spec.n_elites,) + weights.shape, weights.dtype), jnp.full((spec.n_elites,), inf))
    return RunState(state, basis, key, inf, weights, elites, BestMean(inf, weights, basis))


def empty_elites(elites: Elites) -> Elites:
    return Elites(jnp.zeros_like(elites.params), jnp.full_like(elites.costs, jnp.inf))


def keep_elites(elites: Elites, params, costs) -> Elites:
    """Merge new roll-outs (params [R, D, M], total costs [R], inf = unusable) into the buffer."""
    all_params = jnp.concatenate([elites.params, params], axis=0)
    all_costs = jnp.concatenate([elites.costs, costs], axis=0)
    order = jnp.argsort(all_costs)[: elites.costs.shape[0]]
    return Elites(all_params[order], all_costs[order])


def track_best(best_cost, best_weights, policies, totals) -> tuple[Float[Array, ""], Float[Array, "dofs weights"]]:
    """Best-so-far: the lowest of ``totals`` [R] (inf: unusable) if it beats ``best_cost``, with
    its weights from ``policies`` [R, D, M]; else the old pair."""
    best = jnp.argmin(totals)
    improved = totals[best] < best_cost
    return jnp.where(improved, totals[best], best_cost), jnp.where(improved, policies[best], best_weights)


def noise_mask(spec: Spec, basis: basis_lib.Basis) -> Float[Array, "steps dofs weights"] | None:
    """Where the exploration acts at each step, ε_t = mask_t ⊙ ε (None: everywhere, held over the
    movement, the default). ``pi2.exploration: basis`` (the 2010 reference's "basis noise"): at step
    n only the weights of the basis function most active at the phase of step max(n - 1, 0) (the
    reference reads the activation its previous step stored), so each basis function's noise is
    held while it stays the most active; ``pi2.noise_until``: no noise from that step on."""
    search, dmp = spec.search, spec.task.dmp
    if search.exploration == "constant" and search.noise_until is None:
        return None
    n_steps = dmp.n_steps
    shape = (n_steps, spec.task.n_dofs, dmp.n_weights)
    mask = jnp.ones(shape)
    if search.exploration == "basis":
        s = dmp_lib.phase(dmp, dmp_lib.times(dmp))
        s_before = jnp.concatenate([s[:1], s[:-1]])
        active = jnp.argmax(basis_lib.activations(basis, s_before), axis=-1)  # [N, D]
        mask = jax.nn.one_hot(active, dmp.n_basis)
        if dmp.forcing == "ilwr":  # a basis function's slope and offset
            mask = jnp.concatenate([mask, mask], axis=-1)
    if search.noise_until is not None:
        mask = mask * (jnp.arange(n_steps) < search.noise_until)[:, None, None]
    return mask.astype(basis.centres.dtype)


def _score_many(spec, hyper, model, basis, search, features, mean, eps, key=None):
    """Cost components [R, N, 5] of the policies mean + eps[r] (eps [R, D, M]; with a
    :func:`noise_mask`, mean + mask_t ⊙ eps[r] at step t), each charged the search's control cost,
    and the :class:`Evaluation` of the first: the one place task.evaluate is batched over roll-outs.
    With ``randomize`` (``SimSpec.per_update`` K > 0 and a quantity ``randomized``) every roll-out
    runs on K models drawn with ``key``, the same K for all roll-outs (``draw = "update"``: common
    random numbers, cost differences are the policies'; a model all of them diverge on is left out,
    ``dynamics.informative``) or its own, and is scored by ``dynamics.score`` over them (its
    Evaluation: its first model's)."""
    mask = noise_mask(spec, basis)
    sim = spec.task.sim
    n_models = sim.per_update if sim.randomized else 0  # nothing varies: the nominal program, whatever K

    def one(e, drawn):
        e = e if mask is None else mask * e
        control = search.control_cost(hyper.search, mean, e, features)

        def on(dynamics):
            components, trajectory, motion = task_lib.evaluate(
                spec.task, hyper.task, hyper.sim._replace(dynamics=dynamics), model, basis, mean + e, control)
            return components, evaluation(components, trajectory, motion)

        if not n_models:
            return on(None)
        if n_models == 1:  # no axis of models: the nominal program's shapes
            return on(jax.tree.map(lambda x: x[0], drawn))
        components, evaluations = jax.vmap(on)(drawn)
        return components, jax.tree.map(lambda x: x[0], evaluations)

    shared = sim.draw == "update"
    drawn = None if not n_models else dynamics_lib.draws(
        key, hyper.sim.ranges, model, sim.randomized, (n_models,) if shared else (eps.shape[0], n_models))
    components, evaluations = jax.vmap(one, in_axes=(0, None if shared else 0))(eps, drawn)
    if n_models > 1:  # [R, K, N, 5] -> each roll-out's score over its models
        counted = dynamics_lib.informative(components) if shared else None
        components = jax.vmap(lambda c: dynamics_lib.score(c, hyper.sim.ranges, counted))(components)
    return components, jax.tree.map(lambda x: x[0], evaluations)


def draw_key(key: jax.Array) -> jax.Array:
    """The key an update's models are drawn with (``randomize``), from its sample key: folded, not
    split, so the run's own stream of keys is the nominal run's."""
    return jax.random.fold_in(key, 1)


def roll_out(
    spec: Spec, hyper: Hyper, model: Any, search: search_lib.Search, basis: basis_lib.Basis,
    mean: Float[Array, "dofs weights"], with_mean: Float[Array, "rollouts dofs weights"], key: jax.Array | None = None,
) -> tuple[Float[Array, "rollouts steps 5"], Float[Array, "dofs weights"] | None, Evaluation]:
    """The roll-outs of one update: cost components [R+1, N, 5] of the policies mean + with_mean[r]
    (row 0 is zero: the noise-free mean), for a gradient method (with_mean [1, D, M]) the gradient
    [D, M] of the mean's cost (None otherwise), and row 0's :class:`Evaluation`. The one simulation
    of a program: a refit's candidate and a run's final policy are scored through it too
    (``twospace.iteration``). ``key``: what the roll-outs' models are drawn with under
    ``randomize`` (:func:`draw_key`; unread without)."""
    if search.gradient:
        evaluated, grad = cost_gradient(spec, hyper, model, basis, mean)
        return evaluated.components[None], grad, evaluated
    features = dmp_lib.features(spec.task.dmp, basis)
    components, evaluated = _score_many(spec, hyper, model, basis, search, features, mean, with_mean, key)
    return components, None, evaluated


def no_roll_out(spec: Spec, search: search_lib.Search, mean, with_mean):
    """Zeros shaped as :func:`roll_out`'s outputs, made without tracing the simulation (a round
    that rolls nothing out: its program must hold one simulation only)."""
    empty = no_evaluation(spec, mean.dtype)
    rows = 1 if search.gradient else with_mean.shape[0]
    grad = jnp.zeros_like(mean) if search.gradient else None
    return jnp.zeros((rows,) + empty.components.shape, mean.dtype), grad, empty


def explore(spec: Spec, hyper: Hyper, state: RunState, key: jax.Array):
    """An update's exploration eps [R, D, M] (a gradient method: [0, D, M]) drawn with ``key``,
    and with_mean [R+1, D, M]: eps after a zero row for the noise-free mean."""
    eps = search_method(spec).sample(key, state.pi2, hyper.search)
    return eps, jnp.concatenate([jnp.zeros_like(state.pi2.mean)[None], eps], axis=0)


def step(spec: Spec, hyper: Hyper, model: Any, state: RunState) -> tuple[RunState, UpdateLog]:
    """One update: R noisy roll-outs plus the noise-free mean (:func:`roll_out`), then the
    search's update (:func:`learn`)."""
    key, sample_key = jax.random.split(state.key)
    eps, with_mean = explore(spec, hyper, state, sample_key)
    components, grad, _ = roll_out(spec, hyper, model, search_method(spec), state.basis, state.pi2.mean, with_mean,
                                   draw_key(sample_key))
    return learn(spec, hyper, state._replace(key=key), eps, with_mean, components, grad)


def learn(
    spec: Spec, hyper: Hyper, state: RunState, eps, with_mean, components, grad,
) -> tuple[RunState, UpdateLog]:
    """The search's update from an update's roll-outs (:func:`roll_out`: components [R+1, N, 5],
    the gradient for a gradient method), the best-so-far and elites, and the update's log line."""
    search = search_method(spec)
    mean = state.pi2.mean
    features = dmp_lib.features(spec.task.dmp, state.basis)
    step_costs = jnp.sum(components, axis=-1)
    if search.gradient:
        pi2_state, info = search.update(state.pi2, grad[None], step_costs, features, hyper.search)
    else:
        mask = noise_mask(spec, state.basis)
        per_step = eps if mask is None else mask * eps[:, None]  # [R, N, D, M]: ε_t of each roll-out
        pi2_state, info = search.update(state.pi2, per_step, step_costs[1:], features, hyper.search)
    totals = jnp.sum(step_costs, axis=-1)
    counted = jnp.concatenate([jnp.ones((1,), bool), search_lib.valid(hyper.search, eps.shape[0])])
    totals = jnp.where(counted, totals, jnp.inf)
    policies = mean + with_mean
    best_cost, best_weights = track_best(state.best_cost, state.best_weights, policies, totals)
    elites = keep_elites(state.elites, policies, totals)
    lower = totals[0] < state.best_mean.cost  # the noise-free mean's cost, as the learning curve logs it
    best_mean = jax.tree.map(lambda new, old: jnp.where(lower, new, old), BestMean(totals[0], mean, state.basis),
                             state.best_mean)
    log = UpdateLog(
        cost=totals[0],
        components=cost_lib.totals(components[0]),
        best_cost=best_cost,
        sigma=search.std(state.pi2),
        n_failed=info.n_failed,
    )
    return RunState(pi2_state, state.basis, state.key, best_cost, best_weights, elites, best_mean), log


def cost_gradient(spec: Spec, hyper: Hyper, model: Any, basis, weights):
    """The :class:`Evaluation` of the noise-free policy ``weights`` (as :func:`evaluate_mean`
    scores it) and the gradient [D, M] of its total cost with respect to the weights, through the
    DMP, the simulator (kinematic or MJX) and the cost."""

    def total(w):
        evaluated = evaluation(*evaluate_mean(spec, hyper, model, basis, w))
        return jnp.sum(evaluated.components), evaluated

    (_, evaluated), grad = jax.value_and_grad(total, has_aux=True)(weights)
    return evaluated, grad


def run_updates(
    spec: Spec, n_updates: int, hyper: Hyper, model: Any, state: RunState
) -> tuple[RunState, UpdateLog]:
    """``n_updates`` updates in one ``lax.scan``; the logs are stacked [n_updates, ...]."""
    return jax.lax.scan(lambda s, _: step(spec, hyper, model, s), state, None, length=n_updates)


def evaluate_mean(spec: Spec, hyper: Hyper, model: Any, basis, weights):
    """Cost components [N, 5], DMP trajectory and motion of a noise-free policy (whatever the
    search method: with no exploration every method charges the control cost of w itself)."""
    eps = jnp.zeros_like(weights)
    theta = jnp.broadcast_to(weights + eps, (spec.task.dmp.n_steps,) + weights.shape)
    control = search_lib.control_term(hyper.search.control, theta, search_lib.mask_of(hyper.search))
    return task_lib.evaluate(spec.task, hyper.task, hyper.sim, model, basis, weights + eps, control)


def evaluate_on_models(spec: Spec, n_models: int, hyper: Hyper, model: Any, basis, weights, key: jax.Array):
    """A noise-free policy (as :func:`evaluate_mean` scores it) on ``n_models`` models drawn with
    ``key`` from ``hyper.sim.ranges``: the :class:`Evaluation` of each [n_models, ...] and the
    drawn models (``types.Dynamics`` [n_models, ...]). ``tsjax eval --randomize`` replays with it."""
    drawn = dynamics_lib.draws(key, hyper.sim.ranges, model, spec.task.sim.randomized, (n_models,))

    def on(dynamics):
        scored = evaluate_mean(spec, hyper._replace(sim=hyper.sim._replace(dynamics=dynamics)), model, basis, weights)
        return evaluation(*scored)

    return jax.vmap(on)(drawn), drawn
