"""Dynamic Movement Primitives: canonical phase, gating and the transformation system.

One DMP per joint, all sharing one phase (the paper's Eq. 2). First-order form, per joint,

    tau v' = alpha_x (beta_x (g - x) - v) + a_f(t),    tau x' = v,    beta_x = alpha_x / 4,

with the forcing term ``a_f(t) = h(t) (g - x0) B̄(s_t)^T w`` (Eq. 4). Where g = x0 for a joint the
factor (g - x0) would switch its forcing off; it is replaced by 1 so the joint can still learn
(``dmp.scaling: span``, the paper's). ``dmp.scaling: floored`` bounds |g - x0| below by a share of
the joint's range instead (:func:`amplitude`), so the amplitude is continuous in g - x0.

Time grid: the movement lasts T = N dt. The forcing and phase of step n (n = 0..N-1) are evaluated
at t_n = n dt; the recorded state of step n is the state *after* it, at t_{n+1}. So ``s[0] = 0``
(for LWR the features vanish there) and ``x[N-1]`` is the state at T.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax import basis as basis_lib
from twospace_jax.types import DMPSpec

PHASES = ("linear", "exponential")
INTEGRATORS = ("semi_implicit", "explicit")  # dmp.integrator, see integrate
PHASE_STEPS = ("exact", "euler")  # dmp.phase_steps, see phase
SCALINGS = ("span", "floored")  # dmp.scaling: the amplitude of the forcing term, see amplitude
FLOOR_SHARE = 0.1  # dmp.scaling floored: |A_j| >= this share of joint j's range
GATINGS = ("sigmoid", "phase", "none")


class Trajectory(NamedTuple):
    """A DMP roll-out: positions x, velocities x' = v / tau, accelerations x'' and forcing a_f."""

    x: Float[Array, "steps dofs"]
    xd: Float[Array, "steps dofs"]
    xdd: Float[Array, "steps dofs"]
    forcing: Float[Array, "steps dofs"]


def times(spec: DMPSpec) -> Float[Array, "steps"]:
    """t_n = n dt, n = 0..N-1: the times at which forcing and phase of each step are evaluated."""
    return jnp.arange(spec.n_steps) * spec.dt


def phase(spec: DMPSpec, t: Float[Array, "steps"]) -> Float[Array, "steps"]:
    """Canonical system: ``linear`` s = min(t/T, 1) (the paper's) or ``exponential`` exp(-alpha_s t/tau);
    with ``dmp.phase_steps: euler`` the exponential by Euler steps of dt, s_n = (1 - alpha_s dt/tau)^n
    (the 2010 reference's canonical system; between steps the same power of t/dt)."""
    if spec.phase == "linear":
        return jnp.minimum(t / spec.duration, 1.0)
    if spec.phase == "exponential" and spec.phase_steps == "euler":
        return (1.0 - spec.alpha_s * spec.dt / spec.duration) ** (t / spec.dt)
    if spec.phase == "exponential":
        return jnp.exp(-spec.alpha_s * t / spec.duration)
    raise ValueError(f"dmp.phase must be one of {PHASES}, got {spec.phase!r}")


def gating(spec: DMPSpec, t: Float[Array, "steps"]) -> Float[Array, "steps"]:
    """Gate h(t): ``sigmoid`` 1/(1 + exp(alpha_h (t - T)/T)) (Eq. 2), ``phase`` h = s, or ``none``."""
    if spec.gating == "sigmoid":
        return jax.nn.sigmoid(-spec.alpha_h * (t - spec.duration) / spec.duration)
    if spec.gating == "phase":
        return phase(spec, t)
    if spec.gating == "none":
        return jnp.ones_like(t)
    raise ValueError(f"dmp.gating must be one of {GATINGS}, got {spec.gating!r}")


def amplitude(start: Float[Array, "dofs"], goal: Float[Array, "dofs"], floor: tuple[float, ...] = ()
              ) -> Float[Array, "dofs"]:
    """The forcing's amplitude A: (g - x0), with 1 where g = x0 so that such a joint keeps a forcing
    term (``floor`` empty: ``dmp.scaling: span``, the paper's; A jumps from ~0 to 1 at g = x0); or,
    with a per-joint ``floor`` (``floored``), A = ±max(|g - x0|, floor_j) (+ at g = x0), whose
    magnitude is continuous in g - x0 (a floor of 0: 1 where g = x0, as ``span``)."""
    span = goal - start
    if not floor:
        return jnp.where(span == 0.0, 1.0, span)
    magnitude = jnp.maximum(jnp.abs(span), jnp.asarray(floor, span.dtype))
    magnitude = jnp.where(magnitude == 0.0, 1.0, magnitude)
    return jnp.where(span < 0.0, -magnitude, magnitude)


def features(spec: DMPSpec, basis: basis_lib.Basis) -> Float[Array, "steps dofs weights"]:
    """B̄(s_t) on the step grid."""
    return basis_lib.features(basis, phase(spec, times(spec)), spec.forcing)


def forcing(
    spec: DMPSpec,
    basis: basis_lib.Basis,
    weights: Float[Array, "dofs weights"],
    start: Float[Array, "dofs"],
    goal: Float[Array, "dofs"],
) -> Float[Array, "steps dofs"]:
    """a_f(t_n) = h(t_n) (g - x0) B̄(s_n)^T w for every step (Eq. 4); ``weights`` [D, M], or
    [N, D, M] for weights that change over the movement (per-step exploration, ``pi2.exploration``)."""
    t = times(spec)
    profile = jnp.einsum("ndm,dm->nd" if weights.ndim == 2 else "ndm,ndm->nd", features(spec, basis), weights)
    return gating(spec, t)[:, None] * amplitude(start, goal, spec.amplitude_floor) * profile


def integrate(
    spec: DMPSpec,
    forcing_term: Float[Array, "steps dofs"],
    start: Float[Array, "dofs"],
    goal: Float[Array, "dofs"],
) -> Trajectory:
    """Semi-implicit Euler of the transformation system from rest at ``start`` (``dmp.integrator:
    explicit``: x from the old v, x_{n+1} = x_n + h v_n / tau, as the 2010 reference's dcp.m).

    Each DMP step is split into ``spec.n_substeps`` equal Euler steps with the forcing held.
    x'' is the mean acceleration over the step, (x'_{n+1} - x'_n) / dt.
    """
    tau = spec.duration
    beta_x = spec.alpha_x / 4.0
    h = spec.dt / spec.n_substeps

    def step(carry, f):
        x, v = carry
        v_before = v
        for _ in range(spec.n_substeps):  # static and small: unrolled
            v_old = v
            v = v + h / tau * (spec.alpha_x * (beta_x * (goal - x) - v) + f)
            x = x + h / tau * (v_old if spec.integrator == "explicit" else v)
        xdd = (v - v_before) / (tau * spec.dt)
        return (x, v), (x, v / tau, xdd)

    _, (x, xd, xdd) = jax.lax.scan(step, (start, jnp.zeros_like(start)), forcing_term)
    return Trajectory(x, xd, xdd, forcing_term)


def rollout(
    spec: DMPSpec,
    basis: basis_lib.Basis,
    weights: Float[Array, "dofs weights"],
    start: Float[Array, "dofs"],
    goal: Float[Array, "dofs"],
) -> Trajectory:
    """One DMP roll-out of all joints: forcing (Eq. 4) then the transformation system (Eq. 2)."""
    return integrate(spec, forcing(spec, basis, weights, start, goal), start, goal)
