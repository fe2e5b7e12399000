"""A whole learning problem built from the app's :class:`~twospace_jax.config.Config`: its static
``types.Spec`` and traced ``types.Hyper`` (the records live in :mod:`.types`; this module is the
one place the maths modules' inputs meet a config).

* ``Spec`` (hashable, the compiled program's static argument): the task (DMP, joints, simulator),
  the search method's choices, and the size of the refit's elite buffer.
* ``Hyper`` (arrays, so changing them never recompiles): the task's numbers (start, targets, cost
  weights), the search's (noise, temperature, step size, ...), the refit's and the simulator's
  (PD gains), batched together over the runs of a sweep for the ``vmap``.
* ``Problem`` (host side): a validated config with its spec, hyperparameters, initial basis and
  imitated weights, and the MJX model, built by :func:`prepare` before anything is compiled.
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import demonstration as demo_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import exploration, footprint, programs, reach
from twospace_jax import robot as robot_lib
from twospace_jax import sim as sim_lib
from twospace_jax import types
from twospace_jax.config import Config
from twospace_jax.search import SearchParams, SearchSpec
from twospace_jax.sim import mjx as mjx_sim


def spec_from_config(cfg: Config) -> types.Spec:
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    d, p = cfg.dmp, cfg.pi2
    joint_index = robot_lib.joint_indices(robot, cfg.task.joints)
    sim = types.SimSpec(
        backend=cfg.sim.backend,
        joint_index=joint_index,
        ranges=tuple(robot.ranges[i] for i in joint_index),
        n_joints=len(robot.joints),
        n_substeps=robot_lib.n_substeps(cfg),
        qpos_index=robot.qpos_index,
        dof_index=robot.dof_index,
        site=robot.site,
    )
    dmp = types.DMPSpec(
        n_steps=d.n_steps, dt=d.dt, forcing=d.forcing, n_basis=d.n_basis, alpha_x=d.alpha_x,
        phase=d.phase, alpha_s=d.alpha_s, gating=d.gating, alpha_h=d.alpha_h,
        width_scale=d.width_scale, n_substeps=d.n_substeps, amplitude_floor=amplitude_floor(d.scaling, sim.ranges),
    )
    search = SearchSpec(
        method=p.method, projection=p.projection, covariance=p.covariance, schedule=p.schedule,
        n_rollouts=p.n_rollouts, n_reuse=p.n_reuse, n_updates=cfg.n_updates,
    )
    return types.Spec(
        task=types.TaskSpec(dmp=dmp, n_dofs=len(cfg.task.joints), task_space=cfg.task.via.space == "task", sim=sim),
        search=search,
        n_elites=cfg.twospace.n_elites if cfg.twospace.n_phases > 1 else 0,
    )


def amplitude_floor(scaling: str, ranges) -> tuple[float, ...]:
    """``DMPSpec.amplitude_floor``: () for ``span``; for ``floored`` FLOOR_SHARE x each learned
    joint's range (0 for an unbounded one: 1 where its g = x0, as ``span``)."""
    if scaling == "span":
        return ()
    widths = [hi - lo for lo, hi in ranges]
    return tuple(float(dmp_lib.FLOOR_SHARE * w) if np.isfinite(w) else 0.0 for w in widths)


def hyper_from_config(cfg: Config, dtype=None) -> types.Hyper:
    """Traced values of a config; ``dtype`` defaults to JAX's float (float64 under x64)."""
    dtype = dtype or types.float_dtype()
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    p, task, c = cfg.pi2, cfg.task, cfg.cost
    n_steps = cfg.dmp.n_steps
    via_steps = [int(np.clip(round(v.time / cfg.dmp.dt) - 1, 0, n_steps - 1)) for v in task.vias]
    scalar = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    targets = types.Targets(
        goal=jnp.asarray(task.goal, dtype),
        via_points=jnp.asarray([v.point for v in task.vias], dtype),
        via_steps=jnp.asarray(np.eye(n_steps)[via_steps], dtype),
    )
    cost_weights = types.CostWeights(*(scalar(getattr(c, name)) for name in types.CostWeights._fields))
    search = SearchParams(
        noise=scalar(p.noise), noise_min=scalar(p.noise_min), decay=scalar(p.decay),
        temperature=scalar(p.temperature), step_size=scalar(p.step_size),
        n_valid=jnp.asarray(p.n_rollouts, jnp.int32), control=scalar(c.control),
        scale=noise_scale(cfg, dtype),
    )
    kp, kd = robot_lib.pd_gains(robot, cfg.sim.kp, cfg.sim.kd, robot_lib.start_pose(cfg))
    sim = types.SimParams(kp=jnp.asarray(kp, dtype), kd=jnp.asarray(kd, dtype),
                          hold=jnp.asarray(hold(cfg, robot), dtype))
    return types.Hyper(
        task=types.TaskParams(start=jnp.asarray(task.start, dtype), targets=targets, cost_weights=cost_weights),
        search=search,
        refit=types.RefitParams(tolerance=scalar(cfg.twospace.tolerance), enabled=jnp.asarray(cfg.twospace.refit)),
        sim=sim,
    )


def noise_scale(cfg: Config, dtype) -> jax.Array:
    """[D] the weight-space std per unit σ of each joint (``exploration.scale``: 1 in weight units,
    (E2) of the initial basis and the task's amplitude in trajectory units)."""
    dmp = spec_from_config(cfg).task.dmp
    basis = basis_lib.init(len(cfg.task.joints), dmp.n_basis, dmp.width_scale)
    start, goal = jnp.asarray(cfg.task.start, dtype), jnp.asarray(cfg.task.goal, dtype)
    return exploration.scale(dmp, basis, start, goal, cfg.pi2.noise_units)


def hold(cfg: Config, robot: robot_lib.RobotSpec) -> np.ndarray:
    """[J] where the robot's joints that are not learned are held: task.hold, else the model's
    qpos0 (0 for the shipped robots)."""
    return robot_lib.held(robot, cfg.task.hold)


# --------------------------------------------------------------------------------------------
# The host side: config -> Problem.


class Problem(NamedTuple):
    """Everything a run needs, validated and built on the host."""

    config: Config
    spec: types.Spec
    refit: types.RefitSpec | None  # None: plain PI² (one phase)
    hyper: types.Hyper
    model: Any  # MJX model, or None for a kinematic joint-space task
    basis: basis_lib.Basis
    weights: jax.Array  # imitated weights [D, M]
    lfd_rmse: float
    demo: np.ndarray  # demonstration on the DMP grid [N + 1, D]
    demo_time_scale: float = 1.0  # > 1: a demonstration shorter than the movement was stretched to T


_BUILD = object()  # prepare()'s default: build the model


def prepare(cfg: Config, model: Any = _BUILD) -> Problem:
    """Validate data files and build the problem: demo, initial basis, imitated weights, model.

    ``model``: reuse a model that :func:`make_model` built for an equal robot and simulation
    setting (a sweep's problems share one; ``mjx.put_model`` is slow); by default it is built here.
    A config of which one run cannot fit in memory is refused first (see :mod:`footprint`).
    """
    footprint.check_run(cfg)
    reach.check(cfg)  # an unreachable task-space via-point is refused before anything is built
    spec = spec_from_config(cfg)
    hyper = hyper_from_config(cfg)
    dmp_spec = spec.task.dmp
    scale = 1.0
    if cfg.demo.kind == "file":
        path = demo_lib.resolve(cfg.demo.file, cfg.base_dir)
        t, x = demo_lib.load(path, spec.task.n_dofs, 2 * dmp_spec.n_basis, cfg.task.joints)
        demo_lib.check_ranges(path, x, cfg.task.joints, spec.task.sim.ranges)
        demo_lib.check_seconds(path, t, dmp_spec.duration)
        t, scale = demo_lib.fit_duration(t, dmp_spec.duration, dmp_spec.dt)
    else:
        t, x = demo_lib.minimum_jerk(cfg.task.start, cfg.task.goal, dmp_spec.duration, dmp_spec.n_steps + 1)
    demo = demo_lib.on_grid(t, x, dmp_spec.duration, dmp_spec.n_steps)
    basis = basis_lib.init(spec.task.n_dofs, dmp_spec.n_basis, dmp_spec.width_scale)
    weights, rmse = programs.imitator()(dmp_spec, basis, jnp.asarray(demo, types.float_dtype()), cfg.dmp.ridge)
    if model is _BUILD:
        model = make_model(cfg, spec)
    return Problem(cfg, spec, refit_spec(cfg), hyper, model, basis, weights, float(rmse), demo, scale)


def noise_note(cfg: Config) -> str:
    """The run's exploration as its header line says it: σ0 and its units."""
    p = cfg.pi2
    if p.noise_units == "trajectory":
        return f"exploration σ0 {p.noise:g} rad (m) of movement (pi2.noise_units: trajectory)"
    return f"exploration σ0 {p.noise:g} in weight units"


def demo_note(problem: Problem) -> str | None:
    """The line that says a demonstration was time-scaled (None if it was not)."""
    if problem.demo_time_scale == 1.0:
        return None
    duration = problem.config.dmp.duration
    return (f"demo.file: the {duration / problem.demo_time_scale:g} s demonstration is time-scaled "
            f"x{problem.demo_time_scale:.4g} to the movement's T = {duration:g} s (dmp.n_steps * dmp.dt)")


def refit_spec(cfg: Config) -> types.RefitSpec | None:
    """The basis refit's static settings (None: one phase, plain PI²)."""
    t = cfg.twospace
    if t.n_phases == 1:
        return None
    return types.RefitSpec(
        n_iter=t.em_iters, mode=t.mode, weight_source=t.weights, weighted=t.weighted, width_min=t.width_min,
        ridge=cfg.dmp.ridge, reset_noise=t.reset_noise,
    )


def model_key(cfg: Config, spec: types.Spec) -> tuple | None:
    """What the MJX model depends on (None: no model). PD gains are traced, not part of it."""
    if not sim_lib.needs_model(spec.task.sim.backend, spec.task.task_space):
        return None
    return (cfg.robot, cfg.dmp.dt / robot_lib.n_substeps(cfg), cfg.sim.solver_iterations, cfg.sim.limits,
            cfg.sim.contacts)


def make_model(cfg: Config, spec: types.Spec):
    """The MJX model when the problem needs one (``sim.needs_model``)."""
    if model_key(cfg, spec) is None:
        return None
    model = robot_lib.build(cfg)
    if spec.task.sim.backend == "mjx" and robot_lib.spec(cfg.robot, cfg.base_dir).user:
        robot_lib.check_stable(cfg, model)  # before MJX compiles anything
    return mjx_sim.make_model(model)
