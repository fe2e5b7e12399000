"""Simulators: what the robot actually did when asked to follow a DMP reference.

Every backend turns the DMP's joint trajectory into a :class:`Motion`, the arrays the task cost
needs and nothing more: ``kinematic`` (:mod:`.kinematic`) returns the reference itself; ``mjx``
(:mod:`.mjx`) tracks it with the robot's PD actuators in MuJoCo MJX. :func:`simulate` picks one
by the static :class:`SimSpec`; the traced :class:`SimParams` (PD gains) never recompile.
"""

from dataclasses import dataclass
from typing import Any, NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float

BACKENDS = ("kinematic", "mjx")  # see simulate


class Motion(NamedTuple):
    """Joint states of the learned joints at t_1..t_N and the end-effector site position."""

    q: Float[Array, "steps dofs"]
    qd: Float[Array, "steps dofs"]
    qdd: Float[Array, "steps dofs"]
    site: Float[Array, "steps 3"]


@dataclass(frozen=True)
class SimSpec:
    """Static simulation settings (hashable: part of a jit static argument)."""

    backend: str = "kinematic"  # kinematic | mjx
    joint_index: tuple[int, ...] = ()  # learned joints inside the robot's joint vector
    ranges: tuple[tuple[float, float], ...] = ()  # of the learned joints (references are clipped)
    n_joints: int = 0  # all PD-driven joints of the robot
    n_substeps: int = 1  # physics steps per DMP step
    # Where the robot's joints live in the model (empty: joint i is qpos i and qvel i, as in the
    # shipped robots) and the end-effector site.
    qpos_index: tuple[int, ...] = ()
    dof_index: tuple[int, ...] = ()
    site: str = "ee"


class SimParams(NamedTuple):
    """Traced simulation numbers (a gain sweep never recompiles)."""

    kp: Float[Array, "joints"]  # PD gains of every robot joint (mjx)
    kd: Float[Array, "joints"]
    hold: Float[Array, "joints"]  # where the joints that are not learned are held (task.hold)


def full_joints(spec: SimSpec, learned: Float[Array, "... dofs"], fill=0.0) -> Float[Array, "... joints"]:
    """Learned-joint values [..., D] -> all robot joints [..., J]; the other joints are held at
    ``fill`` (a number or [J] values, e.g. ``SimParams.hold``)."""
    out = jnp.broadcast_to(jnp.asarray(fill, learned.dtype), learned.shape[:-1] + (spec.n_joints,))
    return out.at[..., jnp.asarray(spec.joint_index)].set(learned)


# The backends import the types above, so they are imported after them.
from twospace_jax.sim import kinematic, mjx  # noqa: E402


def simulate(
    spec: SimSpec, params: SimParams, model: Any, trajectory, start: Float[Array, "dofs"], sites: bool
) -> Motion:
    """What the robot did when asked to follow ``trajectory`` (a ``dmp.Trajectory``) from ``start``.

    ``model`` is the MJX model (None when not needed); ``sites``: whether the kinematic backend must
    compute the end-effector site (task-space via-points; MJX always records it).
    """
    if spec.backend == "kinematic":
        return kinematic.follow(spec, params, model, trajectory, sites)
    if spec.backend == "mjx":
        return mjx.track(spec, params, model, trajectory, start)
    raise ValueError(f"unknown sim.backend {spec.backend!r}")
