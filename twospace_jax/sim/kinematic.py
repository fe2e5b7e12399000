"""The kinematic backend: the robot does exactly what the DMP asks (no dynamics).

Its motion is the DMP trajectory itself; the end-effector site comes from MJX forward kinematics
when the task needs it (task-space via-points), else it is zeros.
"""

from typing import Any

import jax.numpy as jnp

from twospace_jax import sim
from twospace_jax.sim import mjx as mjx_sim


def follow(spec: sim.SimSpec, model: Any, trajectory, sites: bool) -> sim.Motion:
    """The motion of a ``dmp.Trajectory`` [N, D]; ``model`` (MJX) is used only when ``sites``."""
    x = trajectory.x
    site = mjx_sim.site_positions(model, sim.full_joints(spec, x)) if sites else jnp.zeros(x.shape[:1] + (3,))
    return sim.Motion(x, trajectory.xd, trajectory.xdd, site)
