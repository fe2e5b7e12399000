"""The kinematic backend: the robot does exactly what the DMP asks (no dynamics).

Its motion is the DMP trajectory itself; the end-effector site comes from MJX forward kinematics
when the task needs it (task-space via-points), else it is zeros.
"""

from typing import Any

import jax.numpy as jnp

from twospace_jax.sim import mjx as mjx_sim
from twospace_jax.types import Motion, SimParams, SimSpec


def follow(spec: SimSpec, params: SimParams, model: Any, trajectory, start, sites: bool) -> Motion:
    """The motion of a ``dmp.Trajectory`` [N, D] (``start`` is its first state already); ``model``
    (MJX) is used only when ``sites`` (the joints that are not learned stand at ``params.hold``)."""
    del start
    x = trajectory.x
    if sites:
        qpos = mjx_sim.configuration(model, mjx_sim.full_joints(spec, x, params.hold), spec.qpos_index)
        site = mjx_sim.site_positions(model, qpos, spec.site)
    else:
        site = jnp.zeros(x.shape[:1] + (3,))
    return Motion(x, trajectory.xd, trajectory.xdd, site)
