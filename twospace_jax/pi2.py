"""PI²: policy improvement with path integrals (Theodorou, Buchli and Schaal 2010; the paper's Eqs. 5-8).

Pure functions over an explicit :class:`PI2State`, in the optax/evosax manner:

    state = init(mean, noise, ...)
    eps = sample(key, state, n_rollouts, schedule)      # [R, D, M], constant over the movement
    ... roll out mean + eps, get per-step costs [R, N] ...
    state, info = update(state, eps, step_costs, features, ...)

Variants: per-time-step PI² (projection M_t, (N - i)-weighted temporal average), episodic PI^BB,
PI²-CMA-style covariance adaptation, and importance re-use of the best roll-outs of the previous
update. Failed (non-finite) roll-outs get probability 0; if all fail the mean stays where it is.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Bool, Float, Int

Schedule = Callable[[Array], Array]  # optax's signature: update count -> exploration std


class PI2State(NamedTuple):
    mean: Float[Array, "dofs weights"]
    cov: Float[Array, "dofs weights weights"]  # exploration covariance per joint
    count: Int[Array, ""]  # updates done
    opt_state: optax.OptState  # of the step-size transformation of the mean update
    reuse_params: Float[Array, "reuse dofs weights"]  # mean + eps of the kept roll-outs
    reuse_costs: Float[Array, "reuse steps"]  # their per-step costs (inf: empty slot)


class UpdateInfo(NamedTuple):
    n_failed: Int[Array, ""]  # non-finite roll-outs of this update (valid ones only)
    probabilities: Float[Array, "rollouts steps"]


# --------------------------------------------------------------------------------------------
# Noise schedules (optax signature). Built inside the traced program from traced values.


def schedule(kind: str, noise, noise_min, decay, n_updates: int) -> Schedule:
    """Exploration std per update count: ``constant``, ``exponential`` max(σ_min, σ0·decay^u),
    ``linear`` (optax.linear_schedule from σ0 to σ_min over the run) or the reference's
    ``anneal`` σ0·max(0.1, (U - u)/U)."""
    if kind == "constant":
        return optax.constant_schedule(noise)
    if kind == "exponential":
        # Our own: optax.exponential_decay needs a Python decay rate, and decay is swept.
        return lambda count: jnp.maximum(noise_min, noise * decay**count)
    if kind == "linear":
        return optax.linear_schedule(noise, noise_min, n_updates)
    if kind == "anneal":
        return lambda count: noise * jnp.maximum(0.1, (n_updates - count) / n_updates)
    raise ValueError(f"unknown noise schedule {kind!r}")


# --------------------------------------------------------------------------------------------


def init(
    mean: Float[Array, "dofs weights"],
    noise: Float[Array, ""],
    n_reuse: int,
    n_steps: int,
    optimizer: optax.GradientTransformation,
) -> PI2State:
    """Initial state: Σ = noise² I, an empty re-use buffer."""
    n_dofs, n_weights = mean.shape
    eye = jnp.eye(n_weights, dtype=mean.dtype)
    cov = jnp.broadcast_to(noise**2 * eye, (n_dofs, n_weights, n_weights))
    return PI2State(
        mean=mean,
        cov=cov,
        count=jnp.zeros((), jnp.int32),
        opt_state=optimizer.init(mean),
        reuse_params=jnp.zeros((n_reuse, n_dofs, n_weights), mean.dtype),
        reuse_costs=jnp.full((n_reuse, n_steps), jnp.inf, mean.dtype),
    )


def sample(key: jax.Array, state: PI2State, n_rollouts: int) -> Float[Array, "rollouts dofs weights"]:
    """ε_r ~ N(0, Σ) per roll-out and joint (Eq. 5's exploration), constant over the movement.

    Roll-out r draws from ``fold_in(key, r)``, so its noise does not depend on ``n_rollouts``: a
    sweep that pads R to a larger count (and masks the rest) sees the same first R samples as an
    unpadded run, whatever ``jax_threefry_partitionable`` says.
    """
    n_dofs, n_weights = state.mean.shape
    draw = lambda r: jax.random.normal(jax.random.fold_in(key, r), (n_dofs, n_weights), state.mean.dtype)  # noqa: E731
    z = jax.vmap(draw)(jnp.arange(n_rollouts))
    # Square root by eigendecomposition, not Cholesky: PI²-CMA's adapted covariance has rank <= R
    # and zero eigenvalues when its floor noise_min² is 0, where Cholesky returns NaN (every
    # roll-out would fail). For Σ = σ² I the root is σ I, as Cholesky's.
    values, vectors = jnp.linalg.eigh(state.cov)
    root = vectors * jnp.sqrt(jnp.clip(values, 0.0))[..., None, :]
    return jnp.einsum("dmk,rdk->rdm", root, z)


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
    along = jnp.einsum("ndm,...dm->...nd", features, eps)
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


def update(
    state: PI2State,
    eps: Float[Array, "rollouts dofs weights"],
    step_costs: Float[Array, "rollouts steps"],
    features: Float[Array, "steps dofs weights"],
    *,
    temperature,
    noise_schedule: Schedule,
    optimizer: optax.GradientTransformation,
    valid: Bool[Array, "rollouts"] | None = None,
    method: str = "pi2",
    projection: bool = True,
    covariance: str = "fixed",
    cov_bounds: tuple = (0.0, jnp.inf),
) -> tuple[PI2State, UpdateInfo]:
    """One PI² update from R fresh roll-outs (plus the re-use buffer of the state).

    eps: the roll-outs' exploration [R, D, M]; step_costs: their per-step costs q_t [R, N];
    features: B̄(s_t) [N, D, M]. ``valid`` masks padded roll-outs (a sweep over roll-out counts):
    a masked roll-out changes nothing. ``cov_bounds`` bounds the adapted covariance's eigenvalues.
    """
    n_fresh = eps.shape[0]
    if valid is None:
        valid = jnp.ones((n_fresh,), bool)
    failed = ~jnp.all(jnp.isfinite(step_costs), axis=-1)
    n_failed = jnp.sum(valid & failed)
    # A roll-out that diverged anywhere has failed as a whole: no step of it gets probability.
    step_costs = jnp.where(failed[:, None], jnp.inf, step_costs)

    # Importance re-use: old samples enter relative to the current mean, with their old costs.
    all_eps = jnp.concatenate([eps, state.reuse_params - state.mean], axis=0)
    all_costs = jnp.concatenate([step_costs, state.reuse_costs], axis=0)
    all_valid = jnp.concatenate([valid, jnp.isfinite(state.reuse_costs[:, 0])], axis=0)

    if method == "pi2":
        p, _ = probabilities(cost_to_go(all_costs), temperature, all_valid)  # [R', N]
        if projection:
            dw_t = jnp.einsum("rn,rndm->ndm", p, project(features, all_eps))  # Eq. 7
        else:
            dw_t = jnp.einsum("rn,rdm->ndm", p, all_eps)
        dw = time_average(dw_t, features)  # Eq. 8
        p_episode = p[:, 0]
    elif method == "pibb":
        p_episode, _ = probabilities(jnp.sum(all_costs, axis=-1), temperature, all_valid)
        dw = jnp.einsum("r,rdm->dm", p_episode, all_eps)
        p = jnp.broadcast_to(p_episode[:, None], all_costs.shape)
    else:
        raise ValueError(f"unknown PI² method {method!r}")

    any_usable = jnp.any(p_episode > 0)
    dw = jnp.where(any_usable, dw, 0.0)  # every roll-out failed: skip the update
    step, opt_state = optimizer.update(dw, state.opt_state, state.mean)
    mean = optax.apply_updates(state.mean, step)
    count = state.count + 1

    if covariance == "adapt":
        # PI²-CMA: Σ <- Σ_r P_r ε_r ε_r^T, eigenvalues bounded so it neither collapses nor explodes.
        cov = jnp.einsum("r,rdm,rdk->dmk", p_episode, all_eps, all_eps)
        values, vectors = jnp.linalg.eigh(cov)
        values = jnp.clip(values, cov_bounds[0], cov_bounds[1])
        cov = jnp.einsum("dmk,dk,dnk->dmn", vectors, values, vectors)
        cov = jnp.where(any_usable, cov, state.cov)
    elif covariance == "fixed":
        sigma = noise_schedule(count)
        cov = sigma**2 * jnp.broadcast_to(jnp.eye(mean.shape[-1], dtype=mean.dtype), state.cov.shape)
    else:
        raise ValueError(f"unknown covariance mode {covariance!r}")

    reuse_params, reuse_costs = _best_rollouts(
        state.mean + all_eps, all_costs, all_valid, state.reuse_params.shape[0]
    )
    state = PI2State(mean, cov, count, opt_state, reuse_params, reuse_costs)
    return state, UpdateInfo(n_failed=n_failed, probabilities=p[:n_fresh])


def _best_rollouts(params, step_costs, valid, n_keep: int):
    """The n_keep lowest-total-cost usable roll-outs (params are absolute: mean + eps)."""
    totals = jnp.where(valid, jnp.sum(step_costs, axis=-1), jnp.inf)
    totals = jnp.where(jnp.isfinite(totals), totals, jnp.inf)
    order = jnp.argsort(totals)[:n_keep]
    kept_costs = jnp.where(jnp.isfinite(totals[order])[:, None], step_costs[order], jnp.inf)
    return params[order], kept_costs
