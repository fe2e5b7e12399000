"""Exploration in the movement's units (``pi2.noise_units: trajectory``, issue 28).

A search explores the weights with one σ. In weight units a joint's exploration in the movement is
proportional to its amplitude A_j (``dmp.amplitude``: g - x0, 1 where g = x0), so a joint that moves
little can hardly change. In trajectory units σ is the std of the exploration's effect on the
movement (rad, m for a slide joint) at its peak over time, the same for every joint. This module
gives the per-joint factor c_j [D] that turns one into the other: the search samples joint j's
weights with std c_j σ (``search.SearchParams.scale``).

A perturbation ε_j [M] of joint j's weights, constant over the movement, changes its forcing by
δa_f(t_n) = h(t_n) A_j B̄_j(s_n)^T ε_j (Eq. 4); the transformation system (Eq. 2, semi-implicit
Euler) is linear in the forcing and the same for every joint, so its positions change by

    δx_j = A_j G diag(h) B̄_j ε_j = A_j L_j ε_j,    L_j = G diag(h) B̄_j   [N, M],        (E1)

A_j from ``dmp.amplitude`` (the config's ``dmp.scaling``), G [N, N] the discrete impulse response
(x at t_{k+1} after a unit forcing at step n, from rest at x0 = g = 0: :func:`impulse_response`).
With ε_j ~ N(0, σ_w² I): std δx_j(t_{k+1}) = |A_j| σ_w ‖L_j[k]‖₂. Its peak over the movement is σ where

    σ_w,j = c_j σ,    c_j = 1 / (|A_j| max_k ‖L_j[k]‖₂).                                   (E2)

c_j is computed once per run from the initial basis (a two-space refit keeps it: see
docs/methods.md#exploration-in-the-movements-units for what a refit's basis does to it). With
weight units c_j = 1. Pure and unjitted; the host builds c from a config (``problem``).
"""

import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax.types import DMPSpec

UNITS = ("weights", "trajectory")  # pi2.noise_units


def impulse_response(spec: DMPSpec) -> Float[Array, "steps steps"]:
    """G [N, N]: G[k, n] is x at t_{k+1} after a unit forcing at step n alone, from rest at 0 with
    goal 0 (the columns are N independent one-dimensional DMPs; G is lower triangular)."""
    n = spec.n_steps
    zeros = jnp.zeros((n,))
    return dmp_lib.integrate(spec, jnp.eye(n), zeros, zeros).x


def peak_gain(spec: DMPSpec, basis: basis_lib.Basis) -> Float[Array, "dofs"]:
    """max_k ‖L_j[k]‖₂ of (E1) per joint: the peak std of δx_j per unit weight noise at A_j = 1."""
    t = dmp_lib.times(spec)
    effect = jnp.einsum("kn,n,ndm->kdm", impulse_response(spec), dmp_lib.gating(spec, t),
                        dmp_lib.features(spec, basis))  # L [N, D, M]
    return jnp.max(jnp.sqrt(jnp.sum(effect**2, axis=-1)), axis=0)


def scale(spec: DMPSpec, basis: basis_lib.Basis, start: Float[Array, "dofs"], goal: Float[Array, "dofs"],
          units: str) -> Float[Array, "dofs"]:
    """c [D] of (E2) for ``units`` ``trajectory`` (ones for ``weights``): the weight-space std of
    joint j per unit σ."""
    if units not in UNITS:
        raise ValueError(f"noise units must be one of {UNITS}, got {units!r}")
    if units == "weights":
        return jnp.ones_like(start)
    return 1.0 / (jnp.abs(dmp_lib.amplitude(start, goal, spec.amplitude_floor)) * peak_gain(spec, basis))


def movement_std(spec: DMPSpec, basis: basis_lib.Basis, start: Float[Array, "dofs"], goal: Float[Array, "dofs"],
                 sigma: float, units: str) -> Float[Array, "dofs"]:
    """[D] the peak std of the exploration's effect on each joint's movement (rad, m) for σ = ``sigma``
    in ``units``, by (E2): σ itself in trajectory units, σ / c_j in weight units (|A_j| σ max_k ‖L_j[k]‖₂)."""
    return sigma * scale(spec, basis, start, goal, units) / scale(spec, basis, start, goal, "trajectory")


def too_wide(sigma: float, units: str, std, joints, ranges, joint_units) -> str | None:
    """The line saying σ = ``sigma`` moves some learned joint by a peak std ``std`` [D] wider than its
    range (``ranges``: (lo, hi) per joint of ``joints``, ``joint_units``: rad or m), for the joint
    where it is widest against its range, with the largest σ that stays within every range; None
    when every finite range holds it."""
    ratios = [(s / (hi - lo), name, lo, hi, s, u) for s, name, (lo, hi), u in zip(std, joints, ranges, joint_units)
              if hi - lo > 0 and abs(hi - lo) < float("inf")]
    if not ratios or max(ratios)[0] <= 1.0:
        return None
    ratio, name, lo, hi, s, u = max(ratios)
    given = f"{sigma:g} {u} of movement (trajectory units)" if units == "trajectory" else f"{sigma:g} in weight units"
    return (f"pi2.noise: σ0 {given} explores joint {name!r} with a movement std of {float(s):.3g} {u} at its "
            f"peak, wider than its range [{lo:g}, {hi:g}] ({hi - lo:.3g} {u}); the roll-outs will mostly sit "
            f"at the limits: lower pi2.noise (at most {sigma / ratio:.3g} keeps every learned joint within its range)")
