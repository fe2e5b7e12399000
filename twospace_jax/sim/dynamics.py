"""Randomised dynamics (config ``randomize``): models drawn from traced ranges, applied to an MJX
model and to the PD law's commands, and a roll-out's score over the K models it was run on.

A drawn model is a :class:`~twospace_jax.types.Dynamics` record: per-element scale factors (one per
body, dof, geom, actuator) of the quantities ``SimSpec.randomized`` names, drawn from the traced
:class:`~twospace_jax.types.Ranges` (a sweep over them compiles nothing new), a control delay and
the noise on the state the PD law sees. A quantity left at the file's value is None, so a
randomize section whose ranges all have zero width varies nothing and runs the nominal program
itself, bit for bit. :func:`apply` multiplies the model's arrays by the factors
(``mjx.Model.replace``: the model stays an argument, never a closure); ``sim.mjx.rollout`` scales
the PD gains and passes its commands through :func:`commands`. The derived constants MuJoCo
computes when it compiles a model (``mj_setConst``: ``body_invweight0``, ...) stay the file's, as
they do in MuJoCo C when the same fields of an ``MjModel`` are set. A quantity the file sets to 0
(a joint without damping) stays 0.

Pure and unjitted; one model is written for one roll-out and the learner vmaps it.
"""

import jax
import jax.numpy as jnp
import mujoco
from jaxtyping import Array, Bool, Float

from twospace_jax.types import ABSOLUTE, FACTORS, RANDOMIZED, Dynamics, Ranges

# Which MJX model field each factor scales, and how many elements it has (the model's size name);
# the delay and the noise are one number per model.
SIZES = {"mass": "nbody", "damping": "nv", "frictionloss": "nv", "armature": "nv", "friction": "ngeom",
         "kp": "nu", "kd": "nu", "force": "nu"}
assert tuple(SIZES) == FACTORS
NOISES = ("position_noise", "velocity_noise")


def _size(model, name: str) -> int:
    return getattr(model, SIZES[name]) if name in SIZES else 1


def draw(key: jax.Array, ranges: Ranges, model, names: tuple[str, ...]) -> Dynamics:
    """One model: the quantities ``names`` (of :data:`RANDOMIZED`) drawn, the rest None. A factor's
    elements are i.i.d. uniform in [low_q, high_q] or log-uniform (``log_q``); the delay is a whole
    number of steps, uniform over low..high; each quantity has its own subkey, so widening one
    range leaves the others' draws."""
    dtype = model.body_mass.dtype
    keys = jax.random.split(key, len(RANDOMIZED) + 1)

    def one(q, name):
        lo, hi = (jnp.asarray(x[q], dtype) for x in (ranges.low, ranges.high))
        u = jax.random.uniform(keys[q], (_size(model, name),), dtype)
        if name == "delay":
            return jnp.minimum(jnp.floor(lo + u * (hi - lo + 1)), hi)
        # Safe logs: the branch not taken must stay finite (a uniform range may start at 0).
        log_lo, log_hi = (jnp.log(jnp.where(ranges.log[q], x, 1.0)) for x in (lo, hi))
        return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))

    fields = {name: one(q, name) for q, name in enumerate(RANDOMIZED) if name in names}
    if any(n in NOISES for n in names):
        fields["noise_key"] = keys[-1]
    return Dynamics(**fields)


def draws(key: jax.Array, ranges: Ranges, model, names: tuple[str, ...], shape: tuple[int, ...]) -> Dynamics:
    """Models [*shape] (leading axes on every field), each from its own key of ``key``."""
    keys = jax.random.split(key, shape)
    one = lambda k: draw(k, ranges, model, names)  # noqa: E731
    for _ in shape:
        one = jax.vmap(one)
    return one(keys)


# The model fields a drawn factor scales: {field: (factor, scaled value)}; NumPy or JAX arrays
# alike (MJX's model is replaced, MuJoCo C's copy written in place: ``sim.mjc``).
SCALED = {
    "body_mass": ("mass", lambda x, f: x * f),
    "body_inertia": ("mass", lambda x, f: x * f[:, None]),
    "dof_damping": ("damping", lambda x, f: x * f),
    "dof_frictionloss": ("frictionloss", lambda x, f: x * f),
    "dof_armature": ("armature", lambda x, f: x * f),
    "geom_friction": ("friction", lambda x, f: x * f[:, None]),
    "actuator_forcerange": ("force", lambda x, f: x * f[:, None]),
}


def scaled(model, dynamics: Dynamics) -> dict:
    """{field: the model's value times the drawn factor} for the factors ``dynamics`` draws."""
    return {field: scale(getattr(model, field), getattr(dynamics, name))
            for field, (name, scale) in SCALED.items() if getattr(dynamics, name) is not None}


def apply(model, dynamics: Dynamics):
    """The MJX model with the drawn factors applied (the PD gains, the delay and the noise are the
    roll-out's, see ``sim.mjx.rollout`` and :func:`commands`)."""
    return model.replace(**scaled(model, dynamics))


def commands(
    u: Float[Array, "steps substeps joints"], rest: Float[Array, "joints"], kp: Float[Array, "joints"],
    kd: Float[Array, "joints"], dynamics: Dynamics, delay_max: int,
) -> Float[Array, "steps substeps joints"]:
    """The commands [N, S, J] the actuators receive under a drawn model's delay and noise.

    The delay: physics step k gets command k - d (d <= ``delay_max``, static: the delay line's
    length), and before the movement the command ``rest`` that held the robot at rest, as
    MuJoCo's actuator ``delay`` of d time steps does (the feedback on the state is the actuator's
    own and not delayed). The noise: the PD law sees q + n_q and qd + n_qd, n ~ N(0, σ²) i.i.d.
    per physics step and joint, so the command loses kp n_q + kd n_qd (``kp``, ``kd`` [J]: the
    drawn gains)."""
    n_steps, n_substeps, n_joints = u.shape
    if dynamics.delay is not None:
        line = jnp.concatenate([jnp.broadcast_to(rest, (delay_max, n_joints)), u.reshape(-1, n_joints)])
        start = delay_max - jnp.clip(dynamics.delay[0], 0, delay_max).astype(jnp.int32)
        u = jax.lax.dynamic_slice_in_dim(line, start, n_steps * n_substeps).reshape(u.shape)
    if dynamics.noise_key is not None:
        for name, gain, key in zip(NOISES, (kp, kd), jax.random.split(dynamics.noise_key)):
            std = getattr(dynamics, name)
            if std is not None:
                u = u - gain * std[0] * jax.random.normal(key, u.shape, u.dtype)
    return u


def score(components: Float[Array, "models steps components"], ranges: Ranges,
          counted: Bool[Array, "models"] | None = None) -> Float[Array, "steps components"]:
    """A roll-out's per-step cost components from its K models': their mean, or (``use_quantile``)
    the components of the model whose total cost is the ``quantile`` of the K totals (nearest
    rank: sorted position round(q (K' - 1)); a non-finite total sorts last), so the per-step
    decomposition PI² needs stays one model's. ``counted`` [K]: the models the score is over
    (None: all; K' of them), the others left out. K = 1: that model's components, bit for bit."""
    n_models = components.shape[0]
    counted = jnp.ones((n_models,), bool) if counted is None else counted
    n_counted = jnp.sum(counted)
    weight = counted.astype(components.dtype)[:, None, None]
    mean = jnp.sum(jnp.where(counted[:, None, None], components, 0.0), axis=0) / jnp.sum(weight, axis=0)
    totals = jnp.sum(components, axis=(1, 2))
    totals = jnp.where(jnp.isnan(totals) | ~counted, jnp.inf, totals)
    rank = jnp.clip(jnp.round(ranges.quantile * (n_counted - 1)).astype(jnp.int32), 0, n_models - 1)
    picked = components[jnp.argsort(totals)[rank]]
    return jnp.where(ranges.use_quantile, picked, mean)


def informative(components: Float[Array, "rollouts models steps components"]) -> Bool[Array, "models"]:
    """The shared models some roll-out stays finite on: a model every roll-out diverges on (an
    unstable draw) says nothing about the policies and is left out of their scores."""
    return jnp.any(jnp.isfinite(jnp.sum(components, axis=(2, 3))), axis=0)


def labels(mj_model, names: tuple[str, ...]) -> list[str]:
    """A name for every number of a drawn model of ``names``, in the order of :func:`flat`
    (``mass:link1``, ..., ``delay``); ``mj_model`` a ``mujoco.MjModel`` (unnamed elements by index)."""
    objects = {"nbody": mujoco.mjtObj.mjOBJ_BODY, "ngeom": mujoco.mjtObj.mjOBJ_GEOM,
               "nu": mujoco.mjtObj.mjOBJ_ACTUATOR}
    out = []
    for name in (n for n in RANDOMIZED if n in names):
        if name in ABSOLUTE:
            out.append(name)
            continue
        size = SIZES[name]
        for i in range(getattr(mj_model, size)):
            if size == "nv":
                element = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, int(mj_model.dof_jntid[i]))
            else:
                element = mujoco.mj_id2name(mj_model, objects[size], i)
            out.append(f"{name}:{element or i}")
    return out


def flat(dynamics: Dynamics) -> Float[Array, "... numbers"]:
    """Every drawn number of a model (leading axes kept) in one vector, in :data:`RANDOMIZED` order."""
    return jnp.concatenate([getattr(dynamics, n) for n in RANDOMIZED if getattr(dynamics, n) is not None], axis=-1)
