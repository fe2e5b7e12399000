"""Learning from demonstration: LWR and iLWR fits of the forcing term (the paper's Sect. 2).

The demonstration is given on the DMP grid, ``demo[n]`` at t_n = n dt for n = 0..N. Its
derivatives come from central finite differences, and the forcing it needs is

    a_f*(t) = tau^2 x_d'' - alpha_x (beta_x (g - x_d) - tau x_d'),   y*(t) = a_f* / (h(t) (g - x0)).

Each basis function then gets its own locally weighted regression with weights gamma_i(s_t):
LWR fits y = w_i s through the origin, iLWR fits y = A_i s + B_i (a 2x2 ridge least squares).
A masked basis (``basis.MaskedBasis``) fits each run's own forcing and leaves its masked weights 0.
"""

import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib

# Gate values below this carry no information about the forcing (y* = a_f / h blows up).
_MIN_GATE = 1e-3


def target_forcing(
    spec: dmp_lib.DMPSpec, demo: Float[Array, "steps_plus_1 dofs"], goal: Float[Array, "dofs"] | None = None
) -> Float[Array, "steps dofs"]:
    """a_f*(t_n) for n = 0..N-1 from a trajectory on the grid (central differences).

    ``goal`` defaults to the trajectory's last sample (a demonstration ends at its goal).
    """
    tau = spec.duration
    xd = jnp.gradient(demo, spec.dt, axis=0)
    xdd = jnp.gradient(xd, spec.dt, axis=0)
    goal = demo[-1] if goal is None else goal
    beta_x = spec.alpha_x / 4.0
    a_f = tau**2 * xdd - spec.alpha_x * (beta_x * (goal - demo) - tau * xd)
    return a_f[:-1]


def fit(
    spec: dmp_lib.DMPSpec,
    basis: basis_lib.Basis,
    forcing_term: Float[Array, "steps dofs"],
    start: Float[Array, "dofs"],
    goal: Float[Array, "dofs"],
    ridge: float = 1e-6,
) -> Float[Array, "dofs weights"]:
    """Locally weighted regression of the weights to a forcing profile a_f(t_n)."""
    t = dmp_lib.times(spec)
    s = dmp_lib.phase(spec, t)
    h = dmp_lib.gating(spec, t)
    usable = h > _MIN_GATE * jnp.max(h)
    y = forcing_term / (jnp.where(usable, h, 1.0)[:, None] * dmp_lib.amplitude(start, goal, spec.amplitude_floor))
    gamma = basis_lib.activations(basis, s) * usable[:, None, None]  # [N, D, K]
    y = y[:, :, None]
    s = s[:, None, None]
    lwr = lambda: jnp.sum(gamma * s * y, axis=0) / (jnp.sum(gamma * s**2, axis=0) + ridge)  # noqa: E731
    if spec.forcing == "lwr":
        return basis_lib.masked(basis, lwr())
    # iLWR: normal equations [[Σγs², Σγs], [Σγs, Σγ]] [A, B] = [Σγsy, Σγy] per basis.
    a = jnp.sum(gamma * s**2, axis=0) + ridge
    b = jnp.sum(gamma * s, axis=0)
    c = jnp.sum(gamma, axis=0) + ridge
    p = jnp.sum(gamma * s * y, axis=0)
    q = jnp.sum(gamma * y, axis=0)
    det = a * c - b * b
    slopes = (c * p - b * q) / det
    offsets = (a * q - b * p) / det
    mask = basis_lib.weight_mask(basis)
    if mask is not None:  # a masked basis (basis.MaskedBasis): LWR where the run has no offsets
        has_offsets = mask[..., slopes.shape[-1]:] > 0
        slopes, offsets = jnp.where(has_offsets, slopes, lwr()), jnp.where(has_offsets, offsets, 0.0)
    return basis_lib.masked(basis, jnp.concatenate([slopes, offsets], axis=-1))


def imitate(
    spec: dmp_lib.DMPSpec,
    basis: basis_lib.Basis,
    demo: Float[Array, "steps_plus_1 dofs"],
    ridge: float = 1e-6,
) -> tuple[Float[Array, "dofs weights"], Float[Array, ""]]:
    """Fit the weights to a demonstration; returns them and the imitation RMSE (rad).

    The RMSE compares the demonstration with the fitted DMP's own roll-out from the demo's start
    to the demo's goal, over t_1..t_N.
    """
    start, goal = demo[0], demo[-1]
    weights = fit(spec, basis, target_forcing(spec, demo), start, goal, ridge)
    trajectory = dmp_lib.rollout(spec, basis, weights, start, goal)
    rmse = jnp.sqrt(jnp.mean((trajectory.x - demo[1:]) ** 2))
    return weights, rmse
