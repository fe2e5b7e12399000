"""The point-mass backend: a unit mass per learned joint that integrates the DMP's acceleration plus PD.

The 2010 PI² reference's simulation (Schaal's ``runPI2Learning``): inverse dynamics of a unit point
mass plus a PD law on the DMP's reference, per joint and DMP step n,

    q''_n = y''_n + kp (y_{n+1} - q_n) + kd (y'_n - q'_n),   q'_{n+1} = q'_n + dt q''_n,
    q_{n+1} = q_n + dt q'_{n+1}                                                  (semi-implicit Euler),

from rest at the start, with y_{n+1} the DMP's position after step n, y'_n its velocity before it and
y''_n the step's acceleration (what ``dcp('run')`` returns), kp and kd the learned joints' ``sim.kp``,
``sim.kd`` (the reference: 1 and 2). It needs no MJX model: the end-effector site is computed only
when the task needs it, as for ``kinematic``.
"""

from typing import Any

import jax
import jax.numpy as jnp

from twospace_jax.sim import mjx as mjx_sim
from twospace_jax.types import Motion, SimParams, SimSpec


def follow(spec: SimSpec, params: SimParams, model: Any, trajectory, start, sites: bool) -> Motion:
    """The point mass's motion [N, D] when driven by a ``dmp.Trajectory`` from rest at ``start`` [D]."""
    dt = spec.dt
    index = jnp.asarray(spec.joint_index, jnp.int32) if spec.joint_index else slice(None)
    kp, kd = params.kp[index], params.kd[index]
    y_before = jnp.concatenate([jnp.zeros_like(trajectory.xd[:1]), trajectory.xd[:-1]])  # y'_n

    def step(carry, ref):
        q, qd = carry
        y_after, yd_before, ydd = ref
        qdd = ydd + kp * (y_after - q) + kd * (yd_before - qd)
        qd = qd + dt * qdd
        q = q + dt * qd
        return (q, qd), (q, qd, qdd)

    _, (q, qd, qdd) = jax.lax.scan(step, (start, jnp.zeros_like(start)),
                                   (trajectory.x, y_before, trajectory.xdd))
    if sites:
        qpos = mjx_sim.configuration(model, mjx_sim.full_joints(spec, q, params.hold), spec.qpos_index)
        site = mjx_sim.site_positions(model, qpos, spec.site)
    else:
        site = jnp.zeros(q.shape[:1] + (3,))
    return Motion(q, qd, qdd, site)
