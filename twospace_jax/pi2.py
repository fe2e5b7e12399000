"""PI²: policy improvement with path integrals (Theodorou, Buchli and Schaal 2010; the paper's Eqs. 5-8).

A :class:`~twospace_jax.search.Search` (the interface every method shares, see
:mod:`~twospace_jax.search`): :func:`make` closes over the static choices and returns pure
functions over an explicit :class:`PI2State`; the traced numbers come in as a
``search.SearchParams`` pytree, so a sweep over them never recompiles.

Variants, one helper each: per-time-step PI² (projection M_t, (N - i)-weighted temporal average,
:func:`_per_step`), episodic PI^BB (:func:`_episodic`), PI²-CMA's covariance adaptation as Stulp and
Sigaud (2012) publish it (:func:`_adapted_cov`, :func:`covariance_weights`; optional eigenvalue
bounds), and importance re-use of the best roll-outs of the previous update
(:func:`_with_reused`, :func:`_best_rollouts`). Failed (non-finite) roll-outs get probability 0;
if all fail the mean stays where it is. The initial σ is read here only (:func:`_isotropic`).

A batch that mixes PI² and PI^BB, fixed and adapted covariance, LWR and iLWR or basis sizes is one
program (``SearchSpec.switchable``): each run's choices are traced (:class:`Switch`, in its
parameters), both variants are computed and one is selected (the update maths is tiny next to the
roll-outs), and the weights a run does not have (``Switch.weight_mask``) get no exploration, no
control cost and no update. Its noise is the dedicated program's (:func:`_masked_normal`).
"""

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Bool, Float, Int

from twospace_jax import sharding
from twospace_jax.search import (Search, SearchParams, UpdateInfo, constant_control, control_term, mask_of, scale_of,
                                 valid)

Schedule = Callable[[Array], Array]  # optax's signature: update count -> exploration std
METHODS = ("pi2", "pibb")
COVARIANCES = ("fixed", "adapt")  # of a SearchSpec
COVARIANCE_UPDATES = ("fixed", "decay", "adapt")  # Stulp & Sigaud's; "decay" is "fixed" on the exponential schedule
COVARIANCE_WEIGHTS = ("averaged", "start")  # PI²-CMA's P per roll-out, see covariance_weights
RANK_TOLERANCE = 1e-12  # PI²-CMA: eigenvalues below this fraction of the largest are the null space
SCHEDULES = ("constant", "exponential", "linear", "anneal", "anneal_ahead")  # of the noise, see noise_schedule
EXPLORATIONS = ("constant", "basis")  # pi2.exploration: the noise on every weight, or the 2010 reference's
REUSES = ("extra", "slots")  # pi2.reuse: the kept roll-outs join R fresh ones, or take R's slots (2010)


class PI2State(NamedTuple):
    mean: Float[Array, "dofs weights"]
    cov: Float[Array, "dofs weights weights"]  # exploration covariance per joint
    count: Int[Array, ""]  # updates done
    opt_state: optax.OptState  # of the step-size transformation of the mean update
    reuse_params: Float[Array, "reuse dofs weights"]  # mean + eps of the kept roll-outs
    reuse_costs: Float[Array, "reuse steps"]  # their per-step costs (inf: empty slot)
    weight_mask: Float[Array, "dofs weights"] | None = None  # Switch.weight_mask (None: all weights)
    scale: Float[Array, "dofs 1"] | None = None  # search.scale_of: Σ_j = σ² scale_j² I (None: 1)


# --------------------------------------------------------------------------------------------
# Noise schedules (optax signature). Built inside the traced program from traced values.


def noise_schedule(kind: str, noise, noise_min, decay, n_updates: int) -> Schedule:
    """Exploration std per update count: ``constant``, ``exponential`` max(σ_min, σ0·decay^u),
    ``linear`` (optax.linear_schedule from σ0 to σ_min over the run), ``anneal`` σ0·max(0.1, (U - u)/U)
    or ``anneal_ahead`` σ0·max(0.1, (U - u - 1)/U) (the 2010 reference's: its update u + 1 of U)."""
    if kind == "constant":
        return optax.constant_schedule(noise)
    if kind == "exponential":
        # Our own: optax.exponential_decay needs a Python decay rate, and decay is swept.
        return lambda count: jnp.maximum(noise_min, noise * decay**count)
    if kind == "linear":
        return optax.linear_schedule(noise, noise_min, n_updates)
    if kind == "anneal":
        return lambda count: noise * jnp.maximum(0.1, (n_updates - count) / n_updates)
    if kind == "anneal_ahead":
        return lambda count: noise * jnp.maximum(0.1, (n_updates - count - 1) / n_updates)
    raise ValueError(f"unknown noise schedule {kind!r}")


# --------------------------------------------------------------------------------------------


def make(
    *, method: str, projection: bool, covariance: str, schedule: str, n_rollouts: int, n_reuse: int,
    n_updates: int, n_steps: int, switchable: bool = False, covariance_weights: str = "averaged",
    exploration: str = "constant", noise_until: int | None = None, reuse: str = "extra",
    control_steps: int | None = None,
) -> Search:
    """The search the static choices name; ``n_steps`` (N) sizes the re-use buffer.

    ``method``: ``pi2`` (per time step; ``projection`` applies M_t to the exploration, in the
    update and in the control cost) or ``pibb`` (episodic). ``covariance``: ``fixed`` (σ by the
    noise ``schedule`` over ``n_updates``) or ``adapt``. ``n_rollouts`` fresh roll-outs per update,
    the best ``n_reuse`` of them re-used in the next. ``switchable``: ``method`` and ``covariance``
    are read from ``SearchParams.switch`` (traced) instead. ``covariance_weights``: how PI²-CMA
    weighs per-step PI²'s roll-outs (:func:`covariance_weights`).

    The 2010 reference's options (docs/reference-runs.md): ``exploration`` / ``noise_until`` give
    eps a step axis (``learner.noise_mask``); ``reuse: slots`` and ``control_steps``: :func:`_slots`."""
    for what, value, known in (("PI² method", method, METHODS), ("covariance mode", covariance, COVARIANCES),
                               ("covariance weights", covariance_weights, COVARIANCE_WEIGHTS),
                               ("exploration", exploration, EXPLORATIONS), ("re-use", reuse, REUSES)):
        if value not in known:
            raise ValueError(f"unknown {what} {value!r}")
    steps = exploration != "constant" or noise_until is not None  # eps varies over the movement
    per_step = functools.partial(_per_step, projection=projection, steps=steps)
    projector = project_steps if steps else project

    def episodic(params: SearchParams):  # PI^BB? A Python bool (one variant compiled), traced where switchable
        return params.switch.episodic if switchable else method == "pibb"

    def adapt(params: SearchParams):
        return params.switch.adapt if switchable else covariance == "adapt"

    init = functools.partial(_initial_state, schedule=schedule, n_updates=n_updates, n_reuse=n_reuse,
                             buffer_steps=(n_steps,) if steps else (), n_steps=n_steps)

    def sample(key, state: PI2State, params: SearchParams):
        del params  # Σ is in the state
        return _sample(key, state, n_rollouts, isotropic=not switchable and covariance == "fixed")

    def control_cost(params: SearchParams, mean, eps, features):
        """Eq. 9's control term per step, charged for θ_t = w + M_t eps (or w + eps)."""
        constant = functools.partial(constant_control, params, mean, eps, features)

        def projected():
            return control_term(params.control, mean + projector(features, eps), mask_of(params))

        return _either(episodic(params), constant, projected) if projection else constant()

    def update(state: PI2State, eps, step_costs, features, params: SearchParams):
        def adapted(count, p, p_episode, all_eps, any_usable):
            weights = _either(episodic(params), lambda: p_episode,
                              lambda: covariance_weights_of(p, p_episode, covariance_weights))
            return _adapted_cov(state.cov, weights, all_eps, any_usable, params, state.scale)

        def scheduled(count, *_):
            sigma = noise_schedule(schedule, params.noise, params.noise_min, params.decay, n_updates)(count)
            return _isotropic(sigma, state.mean, state.scale)

        direction = functools.partial(_either, episodic(params), _episodic, per_step)
        covariance_after = functools.partial(_either, adapt(params), adapted, scheduled)
        if reuse == "slots":
            charged = functools.partial(_windowed_control, control_cost, params, features, control_steps)
            pool = functools.partial(_slots, charged=charged)
        else:
            pool = _with_reused
        return _update(state, eps, step_costs, features, params, direction, covariance_after, pool)

    return Search(init, sample, control_cost, update, exploration_std, moved)


def _initial_state(mean, params: SearchParams, *, schedule: str, n_updates: int, n_reuse: int,
                   buffer_steps: tuple[int, ...], n_steps: int) -> PI2State:
    """Initial state: Σ_j = σ0² scale_j² I (σ0² I in weight units), an empty re-use buffer of
    ``n_reuse`` parameters (per step where ``buffer_steps`` = (N,)) and their costs [n_reuse, N]."""
    sigma = params.noise
    if schedule == "anneal_ahead":  # its first update's noise is already annealed
        sigma = noise_schedule(schedule, params.noise, params.noise_min, params.decay, n_updates)(0)
    return PI2State(
        mean=mean,
        cov=_isotropic(sigma, mean, scale_of(params, mean)),
        count=jnp.zeros((), jnp.int32),
        opt_state=_optimizer(params).init(mean),
        reuse_params=jnp.zeros((n_reuse,) + buffer_steps + mean.shape, mean.dtype),
        reuse_costs=jnp.full((n_reuse, n_steps), jnp.inf, mean.dtype),
        weight_mask=mask_of(params),
        scale=scale_of(params, mean),
    )


def _windowed_control(control_cost, params: SearchParams, features, control_steps: int | None, mean, eps_r):
    """The control term [R, N] each roll-out of ``eps_r`` is charged around ``mean``, zero from step
    ``control_steps`` on (``cost.horizon``; None: every step)."""
    c = jax.vmap(lambda e: control_cost(params, mean, e, features))(eps_r)
    return c if control_steps is None else jnp.where(jnp.arange(c.shape[-1]) < control_steps, c, 0.0)


def covariance_weights_of(p: Float[Array, "rollouts steps"], p_episode: Float[Array, "rollouts"],
                          kind: str) -> Float[Array, "rollouts"]:
    """Per-step PI²'s weight of each roll-out in PI²-CMA's covariance.

    ``averaged`` (Stulp and Sigaud 2012, Table 1): Σ = Σ_i (N - i) Σ_i / Σ_l (N - l) with
    Σ_i = Σ_r P_i,r ε_r ε_rᵀ, i.e. P_r = Σ_i (N - i) P_i,r / Σ_l (N - l) for noise constant over the
    movement; ``start``: P at t = 0 (this project's first rule, kept for its runs).
    """
    if kind == "start":
        return p_episode
    n_steps = p.shape[-1]
    decay = (n_steps - jnp.arange(n_steps)).astype(p.dtype)
    return p @ decay / jnp.sum(decay)


def _either(flag, if_true: Callable, if_false: Callable, *args):
    """``if_true(*args)`` where ``flag``, else ``if_false(*args)``: a Python bool calls one of them
    (a dedicated program), a traced one computes both and selects (a switchable batch)."""
    if isinstance(flag, bool):
        return if_true(*args) if flag else if_false(*args)
    return jax.tree.map(lambda a, b: jnp.where(flag, a, b), if_true(*args), if_false(*args))


def _optimizer(params: SearchParams) -> optax.GradientTransformation:
    """The transformation the mean update passes through: a step size (1 is plain PI²)."""
    return optax.scale(params.step_size)


def _isotropic(sigma: Float[Array, ""], mean: Float[Array, "dofs weights"],
               scale: Float[Array, "dofs 1"]) -> Float[Array, "dofs weights weights"]:
    """Σ_j = σ² scale_j² I per joint, for the weights ``mean`` [D, M] (σ0 at the start, σ_u on a
    schedule; scale = 1 in weight units, exploration.scale's c_j in trajectory units)."""
    n_dofs, n_weights = mean.shape
    eye = jnp.eye(n_weights, dtype=mean.dtype)
    return jnp.broadcast_to((sigma**2 * scale**2)[..., None] * eye, (n_dofs, n_weights, n_weights))


def exploration_std(state: PI2State) -> Float[Array, ""]:
    """The exploration std of a state in σ's units, rms over joints and weights (σ for
    Σ_j = σ² scale_j² I); over the run's own weights only in a switchable batch."""
    variances = jnp.diagonal(state.cov, axis1=-2, axis2=-1)
    if state.scale is not None:
        variances = variances / state.scale**2
    if state.weight_mask is None:
        return jnp.sqrt(jnp.mean(variances))
    return jnp.sqrt(jnp.sum(variances * state.weight_mask) / jnp.sum(state.weight_mask))


def moved(state: PI2State, mean: Float[Array, "dofs weights"], params: SearchParams, reset_noise: bool) -> PI2State:
    """The state once its mean moved to another basis (the two-space refit).

    Re-used roll-outs were scored in the old basis: they no longer apply. ``reset_noise`` restarts
    the exploration at Σ_j = σ0² scale_j² I and the update count (the schedules' clock) at 0. The
    scale stays the run's (exploration.scale, from the initial basis).
    """
    state = state._replace(mean=mean, reuse_costs=jnp.full_like(state.reuse_costs, jnp.inf))
    if reset_noise:
        state = state._replace(cov=_isotropic(params.noise, mean, state.scale), count=jnp.zeros_like(state.count))
    return state


def _sample(key: jax.Array, state: PI2State, n_rollouts: int,
            isotropic: bool) -> Float[Array, "rollouts dofs weights"]:
    """ε_r ~ N(0, Σ) per roll-out and joint (Eq. 5's exploration), constant over the movement.

    Roll-out r draws from ``fold_in(key, r)``, so its noise does not depend on ``n_rollouts``: a
    sweep that pads R to a larger count (and masks the rest) sees the same first R samples as an
    unpadded run, whatever ``jax_threefry_partitionable`` says. ``isotropic`` (a fixed covariance,
    not switchable): Σ = σ² I, whose root σ I needs no eigendecomposition in every update (the
    same noise).
    """
    n_dofs, n_weights = state.mean.shape
    mask = state.weight_mask
    draw = lambda r: jax.random.normal(jax.random.fold_in(key, r), (n_dofs, n_weights), state.mean.dtype)  # noqa: E731
    if mask is not None:
        draw = lambda r: _masked_normal(jax.random.fold_in(key, r), mask, state.mean.dtype)  # noqa: E731
    z = jax.vmap(draw)(jnp.arange(n_rollouts))
    if isotropic:
        return jnp.sqrt(jnp.diagonal(state.cov, axis1=-2, axis2=-1)) * z
    # The symmetric square root V √Λ V^T, by eigendecomposition, not Cholesky: PI²-CMA's adapted
    # covariance has rank <= R and zero eigenvalues when its floor noise_min² is 0, where Cholesky
    # returns NaN (every roll-out would fail). Symmetric, because it is unique: V √Λ alone depends
    # on which eigenvectors eigh picks for a repeated eigenvalue (the clipped ones repeat), so the
    # noise of a seed changed with the batch it ran in, and a masked (block-diagonal) Σ mixed its
    # active weights with masked ones. For Σ = σ² I the root is σ I.
    values, vectors = jax.vmap(sharding.one_by_one(lambda c: jnp.linalg.eigh(c)))(state.cov)
    root = jnp.einsum("dmk,dk,dnk->dmn", vectors, jnp.sqrt(jnp.clip(values, 0.0)), vectors)
    eps = jnp.einsum("dmk,rdk->rdm", root, z)
    return eps if mask is None else eps * mask


def _masked_normal(key: jax.Array, mask: Float[Array, "dofs weights"], dtype) -> Float[Array, "dofs weights"]:
    """The standard normals a dedicated program of the run's own weights draws from ``key``,
    placed at its weights' positions in the wider layout (0 elsewhere).

    With ``jax_threefry_partitionable`` (JAX's default) a draw of n values starts with the values of
    any shorter draw from the same key, row-major: the first D x M_own of a D x M draw are the
    dedicated [D, M_own] ones, and the own weights keep their order in the wider layout. (For an
    adapted covariance of a run with fewer weights than the layout, Σ's eigenvectors may still
    differ: that run's noise is then statistically equal, not identical.)
    """
    active = mask > 0
    flat = jax.random.normal(key, (mask.size,), dtype)
    own = jnp.sum(active, axis=-1)  # [D] weights of the run per joint
    index = (jnp.cumsum(own) - own)[:, None] + jnp.cumsum(active, axis=-1) - 1
    return jnp.where(active, flat[jnp.clip(index, 0, mask.size - 1)], 0.0)


def probabilities(
    costs: Float[Array, "rollouts ..."], temperature, valid: Bool[Array, "rollouts"]
) -> tuple[Float[Array, "rollouts ..."], Bool[Array, "rollouts ..."]]:
    """P = softmax_r(-h (S - min S)/(max S - min S)) over the roll-out axis.

    Min and max run over usable roll-outs (valid and finite); unusable ones get P = 0. A zero
    range gives uniform P over the usable ones. Returns P and the usable mask (broadcast).
    """
    valid = valid.reshape(valid.shape + (1,) * (costs.ndim - 1))
    usable = valid & jnp.isfinite(costs)
    low = jnp.min(jnp.where(usable, costs, jnp.inf), axis=0)
    high = jnp.max(jnp.where(usable, costs, -jnp.inf), axis=0)
    span = high - low
    safe_span = jnp.where(span > 0, span, 1.0)
    normalised = jnp.where(usable, (costs - low) / safe_span, 0.0)
    logits = jnp.where(usable, -temperature * normalised, -jnp.inf)
    any_usable = jnp.any(usable, axis=0)
    p = jax.nn.softmax(jnp.where(any_usable, logits, 0.0), axis=0)
    return jnp.where(usable, p, 0.0), usable


def project(
    features: Float[Array, "steps dofs weights"], eps: Float[Array, "... dofs weights"]
) -> Float[Array, "... steps dofs weights"]:
    """M_t eps with M_t = R_c^-1 g_t g_t^T / (g_t^T R_c^-1 g_t + 1e-10), g_t = B̄(s_t) per joint (Eq. 7).

    R_c = I: with an isotropic control cost the projection does not depend on its weight. The
    1e-10 guard matters: for LWR g_0 = 0 (s = 0), and without it every update would be NaN.
    """
    return _along(features, jnp.einsum("ndm,...dm->...nd", features, eps))


def project_steps(
    features: Float[Array, "steps dofs weights"], eps: Float[Array, "... steps dofs weights"]
) -> Float[Array, "... steps dofs weights"]:
    """M_t eps_t for an exploration that changes over the movement (eps_t per step): :func:`project`
    step by step."""
    return _along(features, jnp.einsum("ndm,...ndm->...nd", features, eps))


def _along(features: Float[Array, "steps dofs weights"], along: Float[Array, "... steps dofs"]):
    """g_t (g_tᵀ eps) / (g_tᵀ g_t + 1e-10) from ``along`` = g_tᵀ eps: the projection's common end."""
    norm = jnp.sum(features * features, axis=-1) + 1e-10  # [N, D]
    return (along / norm)[..., None] * features


def cost_to_go(step_costs: Float[Array, "rollouts steps"]) -> Float[Array, "rollouts steps"]:
    """S_t = Σ_{j>=t} q_j (Eq. 5), a reverse cumulative sum."""
    return jnp.flip(jnp.cumsum(jnp.flip(step_costs, -1), -1), -1)


def time_average(
    dw_t: Float[Array, "steps dofs weights"], features: Float[Array, "steps dofs weights"]
) -> Float[Array, "dofs weights"]:
    """Eq. 8: δw^(m) = Σ_t (N - t)|B̄_m(s_t)| δw_t^(m) / Σ_t (N - t)|B̄_m(s_t)|."""
    n_steps = features.shape[0]
    weight = (n_steps - jnp.arange(n_steps))[:, None, None] * jnp.abs(features)
    return jnp.sum(weight * dw_t, axis=0) / (jnp.sum(weight, axis=0) + 1e-10)


def _update(state: PI2State, eps, step_costs, features, params: SearchParams, direction, covariance_after,
            pool=None):
    """One update from R fresh roll-outs (plus the re-use buffer of the state).

    eps: the roll-outs' exploration [R, D, M]; step_costs: their per-step costs q_t [R, N];
    features: B̄(s_t) [N, D, M]. Roll-outs past ``params.n_valid`` are padding: they change nothing.
    ``direction`` is the variant's mean step (:func:`_per_step` or :func:`_episodic`);
    ``covariance_after(count, p, p_episode, all_eps, any_usable)`` gives the next Σ; ``pool`` how the
    kept roll-outs join the fresh ones and which are kept (:func:`_with_reused`, the default, or
    :func:`_slots`).
    """
    n_fresh = eps.shape[0]
    fresh_valid = valid(params, n_fresh)
    failed = ~jnp.all(jnp.isfinite(step_costs), axis=-1)
    n_failed = jnp.sum(fresh_valid & failed)
    # A roll-out that diverged anywhere has failed as a whole: no step of it gets probability.
    step_costs = jnp.where(failed[:, None], jnp.inf, step_costs)
    pool = pool or _with_reused
    all_eps, all_costs, all_valid, keep = pool(state, eps, step_costs, fresh_valid)

    dw, p, p_episode = direction(all_eps, all_costs, all_valid, features, params.temperature)
    any_usable = jnp.any(p_episode > 0)
    dw = jnp.where(any_usable, dw, 0.0)  # every roll-out failed: skip the update
    step, opt_state = _optimizer(params).update(dw, state.opt_state, state.mean)
    mean = optax.apply_updates(state.mean, step)
    count = state.count + 1
    cov = covariance_after(count, p, p_episode, all_eps, any_usable)
    reuse_params, reuse_costs = keep(all_costs, all_valid)
    state = PI2State(mean, cov, count, opt_state, reuse_params, reuse_costs, state.weight_mask, state.scale)
    return state, UpdateInfo(n_failed=n_failed, probabilities=p[:n_fresh])


def _with_reused(state: PI2State, eps, step_costs, fresh_valid):
    """Importance re-use: the fresh roll-outs followed by the kept ones, which enter relative to
    the current mean with their old costs. Returns eps [R', D, M], costs [R', N], valid [R'] and
    ``keep(costs, valid)``: the buffer's next (parameters, costs), the lowest-total-cost ones."""
    all_eps = jnp.concatenate([eps, state.reuse_params - state.mean], axis=0)
    all_costs = jnp.concatenate([step_costs, state.reuse_costs], axis=0)
    all_valid = jnp.concatenate([fresh_valid, jnp.isfinite(state.reuse_costs[:, 0])], axis=0)

    def keep(costs, usable):
        return _best_rollouts(state.mean + all_eps, costs, usable, state.reuse_params.shape[0])

    return all_eps, all_costs, all_valid, keep


def _slots(state: PI2State, eps, step_costs, fresh_valid, *, charged):
    """The 2010 reference's re-use (``pi2.reuse: slots``): R slots; once roll-outs are kept, the
    first n_reuse slots are theirs, re-scored with the current mean (their task costs plus the control
    term ``charged(mean, eps)`` [R, N] of θ - w), and the last n_reuse fresh ones do not count. The
    kept ones for the next update are the first n_reuse slots after :func:`_slot_order` (the first
    update keeps slots 0..n_reuse-1 as they are, as the reference does). Buffers hold absolute
    parameters and task costs (control excluded)."""
    n_keep, n_slots = state.reuse_params.shape[0], eps.shape[0]
    kept = jnp.all(jnp.isfinite(state.reuse_costs[:, 0]))
    kept_eps = state.reuse_params - state.mean
    fresh_task = step_costs - charged(state.mean, eps)
    kept_costs = state.reuse_costs + charged(state.mean, kept_eps)
    join = lambda old, new: jnp.where(kept, jnp.concatenate([old, new[: n_slots - n_keep]]), new)  # noqa: E731
    all_eps = join(kept_eps, eps)
    all_costs = join(kept_costs, step_costs)
    all_task = join(state.reuse_costs, fresh_task)
    all_valid = join(jnp.ones((n_keep,), bool), fresh_valid)

    def keep(costs, usable):
        totals = jnp.where(usable, jnp.sum(costs, axis=-1), jnp.inf)
        order = jnp.where(kept, _slot_order(jnp.argsort(totals), n_keep), jnp.arange(n_slots))[:n_keep]
        return (state.mean + all_eps)[order], jnp.where(usable[order, None], all_task[order], jnp.inf)

    return all_eps, all_costs, all_valid, keep


def _slot_order(ranked: Int[Array, "slots"], n_keep: int) -> Int[Array, "slots"]:
    """The slots' contents after the reference's swaps: for j < n_keep, swap slot j with slot
    ``ranked[j]`` (its index before any swap), in turn; mostly the n_keep best come first, but not
    always (a slot swapped away earlier is not followed)."""
    slots = jnp.arange(ranked.shape[0])
    for j in range(n_keep):  # static and small: unrolled
        here, there = slots[j], slots[ranked[j]]
        slots = slots.at[j].set(there).at[ranked[j]].set(here)
    return slots


def _per_step(all_eps, all_costs, all_valid, features, temperature, *, projection: bool, steps: bool = False):
    """Per-time-step PI²: P_t from the cost-to-go, δw_t = Σ_r P_t,r M_t ε_r (Eq. 7), then the
    temporal average (Eq. 8). Returns δw [D, M], P [R', N] and the episode's P [R'] (P at t = 0).
    ``steps``: all_eps [R', N, D, M] is per step (ε_t,r)."""
    p, _ = probabilities(cost_to_go(all_costs), temperature, all_valid)  # [R', N]
    if projection:
        dw_t = jnp.einsum("rn,rndm->ndm", p, (project_steps if steps else project)(features, all_eps))  # Eq. 7
    else:
        dw_t = jnp.einsum("rn,rndm->ndm" if steps else "rn,rdm->ndm", p, all_eps)
    return time_average(dw_t, features), p, p[:, 0]  # Eq. 8


def _episodic(all_eps, all_costs, all_valid, features, temperature):
    """PI^BB: one probability per roll-out from its total cost, δw = Σ_r P_r ε_r."""
    del features  # the episodic update has no time structure
    p_episode, _ = probabilities(jnp.sum(all_costs, axis=-1), temperature, all_valid)
    dw = jnp.einsum("r,rdm->dm", p_episode, all_eps)
    return dw, jnp.broadcast_to(p_episode[:, None], all_costs.shape), p_episode


def _adapted_cov(cov, weights, all_eps, any_usable, params: SearchParams, scale):
    """PI²-CMA (Stulp and Sigaud 2012): Σ <- Σ_r P_r ε_r ε_rᵀ, the probability-weighted covariance
    of the perturbations about the old mean; it may grow as well as shrink.

    Its eigenvalues are bounded to [max(σ_min, l σ0)², (u σ0)²] in σ's units, scale_j² times that for
    joint j's weights (``scale`` [D, 1], see ``exploration``), with l, u = ``params.cov_lower``,
    ``params.cov_upper`` (pi2.covariance_min, _max; the published rule: 0, inf, so only σ_min). This
    project's first rule is 0.1, 1: it can only shrink. Every roll-out failed: Σ stays.
    """
    low = jnp.maximum(params.noise_min, params.cov_lower * params.noise) ** 2 * scale**2
    high = jnp.where(jnp.isinf(params.cov_upper), jnp.inf, (params.cov_upper * params.noise) ** 2 * scale**2)
    adapted = jnp.einsum("r,rdm,rdk->dmk", weights, all_eps, all_eps)
    values, vectors = jax.vmap(sharding.one_by_one(lambda c: jnp.linalg.eigh(c)))(adapted)
    # Σ has rank <= R': its null space's eigenvalues are rounding (1e-16 of the largest), whose
    # square roots in the sampling would be 1e-8 and differ with the program. They are 0.
    values = jnp.where(values > RANK_TOLERANCE * jnp.max(values, axis=-1, keepdims=True), values, 0.0)
    values = jnp.clip(values, low, high)
    adapted = jnp.einsum("dmk,dk,dnk->dmn", vectors, values, vectors)
    return jnp.where(any_usable, adapted, cov)


def _best_rollouts(policies, step_costs, usable, n_keep: int):
    """The n_keep lowest-total-cost usable roll-outs (policies are absolute: mean + eps)."""
    totals = jnp.where(usable, jnp.sum(step_costs, axis=-1), jnp.inf)
    totals = jnp.where(jnp.isfinite(totals), totals, jnp.inf)
    order = jnp.argsort(totals)[:n_keep]
    kept_costs = jnp.where(jnp.isfinite(totals[order])[:, None], step_costs[order], jnp.inf)
    return policies[order], kept_costs
