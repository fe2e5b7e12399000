"""The kinematic backend: the robot does exactly what the DMP asks (no dynamics).

Its motion is the DMP trajectory itself; the end-effector site comes from MJX forward kinematics
when the task needs it (task-space via-points), else it is zeros.
"""

from typing import Any

import jax.numpy as jnp

from twospace_jax import sim
from twospace_jax.sim import mjx as mjx_sim


def follow(spec: sim.SimSpec, params: sim.SimParams, model: Any, trajectory, sites: bool) -> sim.Motion:
    """The motion of a ``dmp.Trajectory`` [N, D]; ``model`` (MJX) is used only when ``sites``
    (the joints that are not learned stand at ``params.hold``)."""
    x = trajectory.x
    if sites:
        qpos = mjx_sim.configuration(model, sim.full_joints(spec, x, params.hold), spec.qpos_index)
        site = mjx_sim.site_positions(model, qpos, spec.site)
    else:
        site = jnp.zeros(x.shape[:1] + (3,))
    return sim.Motion(x, trajectory.xd, trajectory.xdd, site)
