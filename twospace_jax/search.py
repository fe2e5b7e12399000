"""The search-method interface: what every method (PI² and its variants, the evosax strategies,
Adam through the simulator) is, as pure functions over an explicit state, shaped like an
``optax.GradientTransformation`` or an evosax strategy::

    search = methods.make(spec.search, n_steps=N)                  # a Search (see methods.py)
    state = search.init(mean, params)
    eps = search.sample(key, state, params)                        # [R, D, M], constant over the movement
    control = search.control_cost(params, mean, eps[r], features)  # [N]: Eq. 9's control term, roll-out r
    ... roll out mean + eps[r], add the task's per-step costs: q [R, N] ...
    state, info = search.update(state, eps, q, features, params)
    sigma = search.std(state)                                      # the log's σ
    state = search.moved(state, new_mean, params, reset_noise)     # the two-space refit

A gradient method (``Search.gradient``) samples no roll-outs; its update takes the cost's gradient
at the mean, [1, D, M], in the place of eps. The static choices are a :class:`SearchSpec`, the
traced numbers a :class:`SearchParams` pytree, so a sweep over them never recompiles; the helpers
below (roll-outs that count, the control cost) are every method's. A leaf: it imports nothing of
the package. A new method is one module that returns a :class:`Search` and one line in
:mod:`.methods`.
"""

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


@dataclass(frozen=True)
class SearchSpec:
    """Static choices of the search (hashable: part of a jit static argument); see ``methods.make``."""

    method: str = "pi2"  # a name of methods.REGISTRY
    projection: bool = True
    covariance: str = "fixed"  # fixed (a noise schedule) | adapt (PI²-CMA)
    covariance_weights: str = "averaged"  # PI²-CMA's roll-out weights: averaged (published) | start
    schedule: str = "exponential"
    n_rollouts: int = 10
    n_reuse: int = 0
    n_updates: int = 100  # of the whole run (the noise schedules' horizon)
    switchable: bool = False  # method (pi2|pibb) and covariance are traced: SearchParams.switch
    # The 2010 reference's options (pi2.py's make): the exploration over the movement (constant |
    # basis), the steps it lasts (None: all), how re-used roll-outs join (extra | slots) and the
    # control term's window in steps (cost.horizon) for re-scoring kept ones.
    exploration: str = "constant"
    noise_until: int | None = None
    reuse: str = "extra"
    control_steps: int | None = None


class Switch(NamedTuple):
    """Traced choices of one run of a switchable batch (``pi2``: a batch mixing PI² and PI^BB, fixed and adapted covariance)."""

    episodic: Bool[Array, ""]  # PI^BB (else PI²)
    adapt: Bool[Array, ""]  # PI²-CMA covariance (else the noise schedule)
    weight_mask: Float[Array, "dofs weights"]  # 1: a weight of the run in the batch's layout


class SearchParams(NamedTuple):
    """Traced numbers of the search (batchable over runs)."""

    noise: Float[Array, ""]  # initial exploration std σ0
    noise_min: Float[Array, ""]
    decay: Float[Array, ""]
    temperature: Float[Array, ""]
    step_size: Float[Array, ""]
    n_valid: Int[Array, ""]  # roll-outs that count (the rest are padding of a sweep)
    control: Float[Array, ""]  # weight of the control cost (R_c = control x I)
    cov_lower: Float[Array, ""]  # PI²-CMA's bounds on its std, as multiples of σ0 (pi2.covariance_min, _max)
    cov_upper: Float[Array, ""]  # (inf: unbounded above, as published)
    # Per joint, the weight-space std per unit σ (exploration.scale: 1 in weight units, c_j of
    # (E2) in trajectory units); None: 1. Joint j's weights explore with std scale_j σ.
    scale: Float[Array, "dofs"] | None = None
    switch: Switch | None = None  # a switchable batch's choices (None: the static ones)


class UpdateInfo(NamedTuple):
    n_failed: Int[Array, ""]  # non-finite roll-outs of this update (valid ones only)
    probabilities: Float[Array, "rollouts steps"]


class Search(NamedTuple):
    """A search method as pure functions (see the module docstring for their signatures)."""

    init: Callable[..., Any]  # (mean [D, M], params) -> state
    sample: Callable[..., Array]  # (key, state, params) -> eps [R, D, M]
    control_cost: Callable[..., Array]  # (params, mean [D, M], eps [D, M], features [N, D, M]) -> [N]
    update: Callable[..., tuple[Any, UpdateInfo]]  # (state, eps, step_costs [R, N], features, params)
    std: Callable[..., Array]  # (state) -> the exploration std the next sample uses (rms over weights)
    moved: Callable[..., Any]  # (state, mean [D, M], params, reset_noise) -> state (a basis refit)
    gradient: bool = False  # update takes the gradient of the cost at the mean instead of eps


def valid(params: SearchParams, n_rollouts: int) -> Bool[Array, "rollouts"]:
    """Which of the ``n_rollouts`` fresh roll-outs count (the rest pad a sweep to its largest R)."""
    return jnp.arange(n_rollouts) < params.n_valid


def scale_of(params: SearchParams, mean: Float[Array, "dofs weights"]) -> Float[Array, "dofs 1"]:
    """The run's per-joint noise scale as a column [D, 1] (ones where ``params.scale`` is None)."""
    if params.scale is None:
        return jnp.ones(mean.shape[:1] + (1,), mean.dtype)
    return params.scale[:, None]


def mask_of(params: SearchParams) -> Float[Array, "dofs weights"] | None:
    """The run's weight mask in a switchable batch (None: every weight is the run's)."""
    return None if params.switch is None else params.switch.weight_mask


def control_term(
    weight: Float[Array, ""], theta: Float[Array, "steps dofs weights"], mask: Float[Array, "dofs weights"] | None = None
) -> Float[Array, "steps"]:
    """Eq. 9's control cost per step, weight x 1/2 θ_t^T θ_t summed over joints (R_c = weight x I),
    for the parameters θ_t [N, D, M] a step is charged for (a noise-free policy: w at every step);
    ``mask`` (:func:`mask_of`): only the run's own weights are charged."""
    if mask is not None:
        theta = theta * mask
    return weight * (0.5 * jnp.sum(theta**2, axis=(-2, -1)))


def constant_control(params: SearchParams, mean, eps, features) -> Float[Array, "steps"]:
    """Eq. 9's control term per step for a policy held at θ = w + eps over the whole movement
    (episodic methods: PI^BB, the evosax strategies, the noise-free gradient method)."""
    theta = jnp.broadcast_to(mean + eps, (features.shape[0],) + mean.shape)
    return control_term(params.control, theta, mask_of(params))
