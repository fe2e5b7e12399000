"""A learning problem: what is static (:class:`Spec`), what is traced (:class:`Hyper`), and how one
policy is scored (:func:`evaluate`).

``Spec`` holds every value that fixes shapes or code paths (hashable, a static jit argument).
``Hyper`` holds every number a sweep may vary (arrays, so changing them never recompiles).
:func:`evaluate` is written for ONE roll-out; callers ``vmap`` it over roll-outs.
"""

from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from twospace_jax import basis as basis_lib
from twospace_jax import cost as cost_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import pi2 as pi2_lib
from twospace_jax import robot as robot_lib
from twospace_jax.config import Config
from twospace_jax.sim import Motion
from twospace_jax.sim import mjx as mjx_sim


@dataclass(frozen=True)
class Spec:
    """Static part of a problem (a jit static argument)."""

    dmp: dmp_lib.DMPSpec
    n_dofs: int
    backend: str = "kinematic"  # kinematic | mjx
    task_space: bool = False
    joint_index: tuple[int, ...] = ()  # learned joints inside the robot's joint vector
    ranges: tuple[tuple[float, float], ...] = ()  # of the learned joints (references are clipped)
    n_joints: int = 0  # all joints of the robot
    n_substeps: int = 1  # physics steps per DMP step
    n_rollouts: int = 10
    n_reuse: int = 0
    method: str = "pi2"
    projection: bool = True
    covariance: str = "fixed"
    schedule: str = "exponential"
    n_updates: int = 100  # of the whole run (the noise schedules' horizon)
    n_elites: int = 0  # elite buffer of the basis refit (0: no two-space learning)


class Hyper(NamedTuple):
    """Traced numbers of a problem: one run's hyperparameters and task (batchable over runs)."""

    noise: Float[Array, ""]
    noise_min: Float[Array, ""]
    decay: Float[Array, ""]
    temperature: Float[Array, ""]
    step_size: Float[Array, ""]
    n_valid: Int[Array, ""]  # roll-outs that count (the rest are padding of a sweep)
    tolerance: Float[Array, ""]  # a refit is kept if its cost <= (1 + tolerance) x the best cost
    start: Float[Array, "dofs"]
    targets: cost_lib.Targets
    weights: cost_lib.CostWeights
    kp: Float[Array, "joints"]  # PD gains of every robot joint (mjx)
    kd: Float[Array, "joints"]


def spec_from_config(cfg: Config) -> Spec:
    robot = robot_lib.spec(cfg.robot)
    d = cfg.dmp
    return Spec(
        dmp=dmp_lib.DMPSpec(
            n_steps=d.n_steps, dt=d.dt, forcing=d.forcing, n_basis=d.n_basis, alpha_x=d.alpha_x,
            phase=d.phase, alpha_s=d.alpha_s, gating=d.gating, alpha_h=d.alpha_h,
            width_scale=d.width_scale, n_substeps=d.n_substeps,
        ),
        n_dofs=len(cfg.task.joints),
        backend=cfg.sim.backend,
        task_space=cfg.task.via.space == "task",
        joint_index=robot_lib.joint_indices(robot, cfg.task.joints),
        ranges=tuple(robot.ranges[i] for i in robot_lib.joint_indices(robot, cfg.task.joints)),
        n_joints=len(robot.joints),
        n_substeps=cfg.sim.n_substeps,
        n_rollouts=cfg.pi2.n_rollouts,
        n_reuse=cfg.pi2.n_reuse,
        method=cfg.pi2.method,
        projection=cfg.pi2.projection,
        covariance=cfg.pi2.covariance,
        schedule=cfg.pi2.schedule,
        n_updates=cfg.n_updates,
        n_elites=cfg.twospace.n_elites if cfg.twospace.n_phases > 1 else 0,
    )


def hyper_from_config(cfg: Config, dtype=None) -> Hyper:
    """Traced values of a config; ``dtype`` defaults to JAX's float (float64 under x64)."""
    dtype = dtype or float_dtype()
    robot = robot_lib.spec(cfg.robot)
    p, task, c = cfg.pi2, cfg.task, cfg.cost
    n_steps = cfg.dmp.n_steps
    via_steps = [int(np.clip(round(v.time / cfg.dmp.dt) - 1, 0, n_steps - 1)) for v in task.vias]
    scalar = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return Hyper(
        noise=scalar(p.noise),
        noise_min=scalar(p.noise_min),
        decay=scalar(p.decay),
        temperature=scalar(p.temperature),
        step_size=scalar(p.step_size),
        n_valid=jnp.asarray(p.n_rollouts, jnp.int32),
        tolerance=scalar(cfg.twospace.tolerance),
        start=jnp.asarray(task.start, dtype),
        targets=cost_lib.Targets(
            goal=jnp.asarray(task.goal, dtype),
            via_points=jnp.asarray([v.point for v in task.vias], dtype),
            via_steps=jnp.asarray(np.eye(n_steps)[via_steps], dtype),
        ),
        weights=cost_lib.CostWeights(*(scalar(getattr(c, name)) for name in cost_lib.COMPONENTS)),
        kp=jnp.asarray(robot_lib.gains(robot, gain(robot, cfg, "kp"), "sim.kp"), dtype),
        kd=jnp.asarray(robot_lib.gains(robot, gain(robot, cfg, "kd"), "sim.kd"), dtype),
    )


def float_dtype():
    """JAX's default float: float32, or float64 when x64 is enabled."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def gain(robot: robot_lib.RobotSpec, cfg: Config, name: str):
    """sim.kp / sim.kd as given (one value or one per joint), else the robot's default."""
    value = getattr(cfg.sim, name)
    if value is None:
        return getattr(robot, name)
    return value[0] if len(value) == 1 else value


def noise_schedule(spec: Spec, hyper: Hyper) -> pi2_lib.Schedule:
    return pi2_lib.schedule(spec.schedule, hyper.noise, hyper.noise_min, hyper.decay, spec.n_updates)


# --------------------------------------------------------------------------------------------


def simulate(spec: Spec, hyper: Hyper, model: Any, trajectory: dmp_lib.Trajectory) -> Motion:
    """What the robot did when asked to follow the DMP: the DMP itself (``kinematic``) or an MJX
    roll-out of PD tracking (``mjx``). ``model`` is the MJX model (or None when not needed)."""
    if spec.backend == "kinematic":
        site = _sites(spec, model, trajectory.x) if spec.task_space else jnp.zeros(trajectory.x.shape[:1] + (3,))
        return Motion(trajectory.x, trajectory.xd, trajectory.xdd, site)
    if spec.backend == "mjx":
        lo, hi = (jnp.asarray(r, trajectory.x.dtype) for r in zip(*spec.ranges))
        q_ref = _full(spec, jnp.clip(trajectory.x, lo, hi))
        qd_ref = _full(spec, trajectory.xd, fill=0.0)
        q0 = _full(spec, hyper.start[None])[0]
        motion = mjx_sim.rollout(model, q0, q_ref, qd_ref, hyper.kp, hyper.kd, spec.n_substeps)
        idx = jnp.asarray(spec.joint_index)
        return Motion(motion.q[:, idx], motion.qd[:, idx], motion.qdd[:, idx], motion.site)
    raise ValueError(f"unknown sim.backend {spec.backend!r}")


def _full(spec: Spec, learned, fill: float = 0.0):
    """Learned-joint values [N, D] -> all robot joints [N, J]; the other joints are held at 0."""
    out = jnp.full(learned.shape[:-1] + (spec.n_joints,), fill, learned.dtype)
    return out.at[..., jnp.asarray(spec.joint_index)].set(learned)


def _sites(spec: Spec, model, q):
    return mjx_sim.site_positions(model, _full(spec, q))


def evaluate(
    spec: Spec,
    hyper: Hyper,
    model: Any,
    basis: basis_lib.Basis,
    mean: Float[Array, "dofs weights"],
    eps: Float[Array, "dofs weights"],
) -> tuple[Float[Array, "steps components"], dmp_lib.Trajectory, Motion]:
    """Score one roll-out of the policy mean + eps: per-step cost components (Eq. 9) [N, 5]."""
    goal = hyper.targets.goal
    trajectory = dmp_lib.rollout(spec.dmp, basis, mean + eps, hyper.start, goal)
    motion = simulate(spec, hyper, model, trajectory)
    if spec.projection and spec.method == "pi2":
        theta = mean + pi2_lib.project(dmp_lib.features(spec.dmp, basis), eps)
    else:
        theta = jnp.broadcast_to(mean + eps, (spec.dmp.n_steps,) + mean.shape)
    components = cost_lib.step_costs(
        motion, trajectory.forcing, hyper.targets, hyper.weights, spec.task_space, cost_lib.control_cost(theta)
    )
    # A diverged simulation is a failed roll-out: an infinite cost, never a NaN that spreads.
    components = jnp.where(jnp.isfinite(components), components, jnp.inf)
    return components, trajectory, motion
