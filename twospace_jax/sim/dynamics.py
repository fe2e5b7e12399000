"""Randomised dynamics (config ``randomize``): models drawn as traced scale factors of the file's
values, applied to an MJX model, and a roll-out's score over the K models it was run on.

A drawn model is a :class:`~twospace_jax.types.Dynamics` record of per-element factors (one per
body, dof, geom, actuator) drawn from the traced :class:`~twospace_jax.types.Ranges`, so a sweep
over the ranges compiles nothing new, and a zero-width range (low = high = 1) gives factors of
exactly 1: the nominal model, bit for bit. :func:`apply` multiplies the model's arrays by them
(``mjx.Model.replace``: the model stays an argument, never a closure); ``sim.mjx.rollout`` scales
the PD gains. The derived constants MuJoCo computes when it compiles a model (``mj_setConst``:
``body_invweight0``, ...) stay the file's, as they do in MuJoCo C when the same fields of an
``MjModel`` are set. A quantity the file sets to 0 (a joint without damping) stays 0.

Pure and unjitted; one model is written for one roll-out and the learner vmaps it.
"""

import jax
import jax.numpy as jnp
import mujoco
from jaxtyping import Array, Float

from twospace_jax.types import RANDOMIZED, Dynamics, Ranges

# Which MJX model field each factor scales, and how many elements it has (the model's size name).
SIZES = {"mass": "nbody", "damping": "nv", "frictionloss": "nv", "armature": "nv", "friction": "ngeom",
         "kp": "nu", "kd": "nu", "force": "nu"}
assert tuple(SIZES) == RANDOMIZED


def nominal(model, dtype) -> Dynamics:
    """Factors of 1: the file's model."""
    return Dynamics(*(jnp.ones((getattr(model, SIZES[name]),), dtype) for name in RANDOMIZED))


def draw(key: jax.Array, ranges: Ranges, model) -> Dynamics:
    """One model's factors: quantity q's elements i.i.d. uniform in [low_q, high_q], or log-uniform
    (``log_q``); each quantity from its own subkey, so widening one range leaves the others' draws."""
    dtype = model.body_mass.dtype
    keys = jax.random.split(key, len(RANDOMIZED))

    def one(k, q, name):
        lo, hi = (jnp.asarray(x[q], dtype) for x in (ranges.low, ranges.high))
        u = jax.random.uniform(k, (getattr(model, SIZES[name]),), dtype)
        # Safe logs: the branch not taken must stay finite (a uniform range may start at 0).
        log_lo, log_hi = (jnp.log(jnp.where(ranges.log[q], x, 1.0)) for x in (lo, hi))
        return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))

    return Dynamics(*(one(keys[q], q, name) for q, name in enumerate(RANDOMIZED)))


def draws(key: jax.Array, ranges: Ranges, model, shape: tuple[int, ...]) -> Dynamics:
    """Models [*shape] (leading axes on every field), each from its own key of ``key``."""
    keys = jax.random.split(key, shape)
    one = lambda k: draw(k, ranges, model)  # noqa: E731
    for _ in shape:
        one = jax.vmap(one)
    return one(keys)


def apply(model, dynamics: Dynamics):
    """The MJX model with the drawn factors applied (the PD gains are the roll-out's, see
    ``sim.mjx.rollout``)."""
    d = dynamics
    return model.replace(
        body_mass=model.body_mass * d.mass,
        body_inertia=model.body_inertia * d.mass[:, None],
        dof_damping=model.dof_damping * d.damping,
        dof_frictionloss=model.dof_frictionloss * d.frictionloss,
        dof_armature=model.dof_armature * d.armature,
        geom_friction=model.geom_friction * d.friction[:, None],
        actuator_forcerange=model.actuator_forcerange * d.force[:, None],
    )


def score(components: Float[Array, "models steps components"], ranges: Ranges) -> Float[Array, "steps components"]:
    """A roll-out's per-step cost components from its K models': their mean, or (``use_quantile``)
    the components of the model whose total cost is the ``quantile`` of the K totals (nearest
    rank: sorted position round(q (K - 1)); a non-finite total sorts last), so the per-step
    decomposition PI² needs stays one model's. K = 1: that model's components, bit for bit."""
    n_models = components.shape[0]
    mean = jnp.mean(components, axis=0)
    totals = jnp.sum(components, axis=(1, 2))
    totals = jnp.where(jnp.isnan(totals), jnp.inf, totals)
    rank = jnp.clip(jnp.round(ranges.quantile * (n_models - 1)).astype(jnp.int32), 0, n_models - 1)
    picked = components[jnp.argsort(totals)[rank]]
    return jnp.where(ranges.use_quantile, picked, mean)


def labels(mj_model) -> list[str]:
    """A name for every factor of a drawn model, in the order of :func:`flat` (``mass:link1``, ...);
    ``mj_model`` a ``mujoco.MjModel`` (unnamed elements by index)."""
    objects = {"nbody": mujoco.mjtObj.mjOBJ_BODY, "ngeom": mujoco.mjtObj.mjOBJ_GEOM,
               "nu": mujoco.mjtObj.mjOBJ_ACTUATOR}
    out = []
    for name in RANDOMIZED:
        size = SIZES[name]
        for i in range(getattr(mj_model, size)):
            if size == "nv":
                element = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, int(mj_model.dof_jntid[i]))
            else:
                element = mujoco.mj_id2name(mj_model, objects[size], i)
            out.append(f"{name}:{element or i}")
    return out


def flat(dynamics: Dynamics) -> Float[Array, "... factors"]:
    """Every factor of a drawn model (leading axes kept) in one vector, in :data:`RANDOMIZED` order."""
    return jnp.concatenate(list(dynamics), axis=-1)
