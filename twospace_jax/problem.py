"""A whole learning problem: its static :class:`Spec` and traced :class:`Hyper`, grouped by
concern, and how both are built from the app's :class:`~twospace_jax.config.Config` (the one place
the maths modules meet it).

* ``Spec`` (hashable, the compiled program's static argument): the task (DMP, joints, simulator),
  the search method's choices, and the size of the refit's elite buffer.
* ``Hyper`` (arrays, so changing them never recompiles): the task's numbers (start, targets, cost
  weights), the search's (noise, temperature, step size, ...), the refit's and the simulator's
  (PD gains), batched together over the runs of a sweep for the ``vmap``.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from twospace_jax import cost as cost_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import pi2 as pi2_lib
from twospace_jax import robot as robot_lib
from twospace_jax import sim as sim_lib
from twospace_jax import task as task_lib
from twospace_jax.config import Config


@dataclasses.dataclass(frozen=True)
class Spec:
    """Static part of a problem (a jit static argument)."""

    task: task_lib.Spec
    search: pi2_lib.SearchSpec = pi2_lib.SearchSpec()
    n_elites: int = 0  # elite buffer of the basis refit (0: no two-space learning)

    def with_rollouts(self, n_rollouts: int) -> "Spec":
        """The same problem with another roll-out count (a sweep pads to its largest)."""
        return dataclasses.replace(self, search=dataclasses.replace(self.search, n_rollouts=n_rollouts))


class RefitParams(NamedTuple):
    """Traced numbers of the basis refit."""

    tolerance: Float[Array, ""]  # a refit is kept if its cost <= (1 + tolerance) x the best cost


class Hyper(NamedTuple):
    """Traced numbers of a problem: one run's hyperparameters and task (batchable over runs)."""

    task: task_lib.TaskParams
    search: pi2_lib.SearchParams
    refit: RefitParams
    sim: sim_lib.SimParams


def spec_from_config(cfg: Config) -> Spec:
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    d, p = cfg.dmp, cfg.pi2
    joint_index = robot_lib.joint_indices(robot, cfg.task.joints)
    sim = sim_lib.SimSpec(
        backend=cfg.sim.backend,
        joint_index=joint_index,
        ranges=tuple(robot.ranges[i] for i in joint_index),
        n_joints=len(robot.joints),
        n_substeps=cfg.sim.n_substeps,
        qpos_index=robot.qpos_index,
        dof_index=robot.dof_index,
        site=robot.site,
    )
    dmp = dmp_lib.DMPSpec(
        n_steps=d.n_steps, dt=d.dt, forcing=d.forcing, n_basis=d.n_basis, alpha_x=d.alpha_x,
        phase=d.phase, alpha_s=d.alpha_s, gating=d.gating, alpha_h=d.alpha_h,
        width_scale=d.width_scale, n_substeps=d.n_substeps,
    )
    search = pi2_lib.SearchSpec(
        method=p.method, projection=p.projection, covariance=p.covariance, schedule=p.schedule,
        n_rollouts=p.n_rollouts, n_reuse=p.n_reuse, n_updates=cfg.n_updates,
    )
    return Spec(
        task=task_lib.Spec(dmp=dmp, n_dofs=len(cfg.task.joints), task_space=cfg.task.via.space == "task", sim=sim),
        search=search,
        n_elites=cfg.twospace.n_elites if cfg.twospace.n_phases > 1 else 0,
    )


def hyper_from_config(cfg: Config, dtype=None) -> Hyper:
    """Traced values of a config; ``dtype`` defaults to JAX's float (float64 under x64)."""
    dtype = dtype or float_dtype()
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    p, task, c = cfg.pi2, cfg.task, cfg.cost
    n_steps = cfg.dmp.n_steps
    via_steps = [int(np.clip(round(v.time / cfg.dmp.dt) - 1, 0, n_steps - 1)) for v in task.vias]
    scalar = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    targets = cost_lib.Targets(
        goal=jnp.asarray(task.goal, dtype),
        via_points=jnp.asarray([v.point for v in task.vias], dtype),
        via_steps=jnp.asarray(np.eye(n_steps)[via_steps], dtype),
    )
    cost_weights = cost_lib.CostWeights(*(scalar(getattr(c, name)) for name in cost_lib.CostWeights._fields))
    search = pi2_lib.SearchParams(
        noise=scalar(p.noise), noise_min=scalar(p.noise_min), decay=scalar(p.decay),
        temperature=scalar(p.temperature), step_size=scalar(p.step_size),
        n_valid=jnp.asarray(p.n_rollouts, jnp.int32), control=scalar(c.control),
    )
    kp, kd = robot_lib.pd_gains(robot, cfg.sim.kp, cfg.sim.kd)
    sim = sim_lib.SimParams(kp=jnp.asarray(kp, dtype), kd=jnp.asarray(kd, dtype),
                            hold=jnp.asarray(hold(cfg, robot), dtype))
    return Hyper(
        task=task_lib.TaskParams(start=jnp.asarray(task.start, dtype), targets=targets, cost_weights=cost_weights),
        search=search,
        refit=RefitParams(tolerance=scalar(cfg.twospace.tolerance)),
        sim=sim,
    )


def hold(cfg: Config, robot: robot_lib.RobotSpec) -> np.ndarray:
    """[J] where the robot's joints that are not learned are held: task.hold, else the model's
    qpos0 (0 for the shipped robots)."""
    return np.asarray(cfg.task.hold or robot.qpos0 or np.zeros(robot.n_joints), float)


def float_dtype():
    """JAX's default float: float32, or float64 when x64 is enabled."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)

