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
from twospace_jax import exploration, footprint, methods, programs, reach
from twospace_jax import robot as robot_lib
from twospace_jax import sim as sim_lib
from twospace_jax import start as start_lib
from twospace_jax import types
from twospace_jax.config import Config
from twospace_jax.search import SearchParams, SearchSpec
from twospace_jax.sim import mjx as mjx_sim


def spec_from_config(cfg: Config) -> types.Spec:
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    d, p = cfg.dmp, cfg.pi2
    joint_index = robot_lib.joint_indices(robot, cfg.task.joints)
    backend = sim_lib.resolve(cfg.sim.backend, methods.get(p.method).gradient)
    sim = types.SimSpec(
        backend=backend,
        joint_index=joint_index,
        ranges=tuple(robot.ranges[i] for i in joint_index),
        n_joints=len(robot.joints),
        n_substeps=robot_lib.n_substeps(cfg),
        qpos_index=robot.qpos_index,
        dof_index=robot.dof_index,
        site=robot.site,
        dt=d.dt if sim_lib.get(backend).needs_dt else 0.0,
        **randomization(cfg.randomize),
    )
    dmp = types.DMPSpec(
        n_steps=d.n_steps, dt=d.dt, forcing=d.forcing, n_basis=d.n_basis, alpha_x=d.alpha_x,
        phase=d.phase, alpha_s=d.alpha_s, gating=d.gating, alpha_h=d.alpha_h,
        width_scale=d.width_scale, n_substeps=d.n_substeps, amplitude_floor=amplitude_floor(d.scaling, sim.ranges),
        integrator=d.integrator, phase_steps=d.phase_steps,
    )
    # Stulp and Sigaud's "decay" (Σ <- λΣ, λ = pi2.decay²) is the exponential noise schedule.
    covariance, schedule = ("fixed", "exponential") if p.covariance == "decay" else (p.covariance, p.schedule)
    search = SearchSpec(
        method=p.method, projection=p.projection, covariance=covariance, schedule=schedule,
        n_rollouts=p.n_rollouts, n_reuse=p.n_reuse, n_updates=cfg.n_updates,
        covariance_weights=p.covariance_weights, exploration=p.exploration,
        noise_until=steps_of(p.noise_until, d.dt), reuse=p.reuse, control_steps=steps_of(cfg.cost.horizon, d.dt),
    )
    return types.Spec(
        task=types.TaskSpec(dmp=dmp, n_dofs=len(cfg.task.joints), task_space=cfg.task.via.space == "task", sim=sim,
                            horizon=steps_of(cfg.cost.horizon, d.dt)),
        search=search,
        n_elites=cfg.twospace.n_elites if cfg.twospace.n_phases > 1 else 0,
    )


def steps_of(seconds: float | None, dt: float) -> int | None:
    """A time (cost.horizon, pi2.noise_until) as a number of DMP steps; None stays None."""
    return None if seconds is None else int(round(seconds / dt))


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
        cov_lower=scalar(p.covariance_min),
        cov_upper=scalar(np.inf if p.covariance_max is None else p.covariance_max),
    )
    kp, kd = robot_lib.pd_gains(robot, cfg.sim.kp, cfg.sim.kd, robot_lib.start_pose(cfg))
    sim = types.SimParams(kp=jnp.asarray(kp, dtype), kd=jnp.asarray(kd, dtype),
                          hold=jnp.asarray(hold(cfg, robot), dtype), ranges=ranges(cfg.randomize, dtype))
    return types.Hyper(
        task=types.TaskParams(start=jnp.asarray(task.start, dtype), targets=targets, cost_weights=cost_weights),
        search=search,
        refit=types.RefitParams(tolerance=scalar(cfg.twospace.tolerance), enabled=jnp.asarray(cfg.twospace.refit)),
        sim=sim,
    )


def randomization(randomize) -> dict:
    """The static ``SimSpec`` fields of ``randomize`` (a ``config.RandomizeConfig``; None: none)."""
    if randomize is None:
        return {}
    delay = randomize.delay.bounds[1] if randomize.delay is not None else 0
    return {"per_update": randomize.per_update, "randomized": randomize.randomized(), "draw": randomize.draw,
            "delay_max": int(delay)}


def ranges(randomize, dtype) -> types.Ranges | None:
    """The traced distributions of ``randomize`` (a ``config.RandomizeConfig``; None: none)."""
    if randomize is None:
        return None
    low, high, log = zip(*randomize.bounds())
    q = randomize.quantile
    return types.Ranges(low=jnp.asarray(low, dtype), high=jnp.asarray(high, dtype), log=jnp.asarray(log),
                        quantile=jnp.asarray(0.5 if q is None else q, dtype), use_quantile=jnp.asarray(q is not None))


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
    weights: jax.Array  # the start point [D, M]: imitated weights (init: imitate), zeros or a file's
    lfd_rmse: float  # NaN without a demonstration
    demo: np.ndarray  # demonstration on the DMP grid [N + 1, D] (NaN without one)
    demo_time_scale: float = 1.0  # > 1: a demonstration shorter than the movement was stretched to T


_BUILD = object()  # prepare()'s default: build the model


def prepare(cfg: Config, model: Any = _BUILD) -> Problem:
    """Validate data files and build the problem: demo, initial basis, the start point's weights
    (imitated, zeros or read: ``init``), model.

    ``model``: reuse a model that :func:`make_model` built for an equal robot and simulation
    setting (a sweep's problems share one; ``mjx.put_model`` is slow); by default it is built here.
    A config of which one run cannot fit in memory is refused first (see :mod:`footprint`).
    """
    footprint.check_run(cfg)
    reach.check(cfg)  # an unreachable task-space via-point is refused before anything is built
    spec = spec_from_config(cfg)
    hyper = hyper_from_config(cfg)
    dmp_spec = spec.task.dmp
    basis = basis_lib.init(spec.task.n_dofs, dmp_spec.n_basis, dmp_spec.width_scale)
    if cfg.init == "imitate":
        demo, scale = _demonstration(cfg, spec)
        weights, rmse = programs.imitator()(dmp_spec, basis, jnp.asarray(demo, types.float_dtype()), cfg.dmp.ridge)
    else:  # no demonstration: its trajectory is NaN (plots leave it out), the imitation RMSE too
        demo, scale, rmse = np.full((dmp_spec.n_steps + 1, spec.task.n_dofs), np.nan), 1.0, np.nan
        basis, weights = _start_point(cfg, spec, basis)
    if model is _BUILD:
        model = make_model(cfg, spec)
    return Problem(cfg, spec, refit_spec(cfg), hyper, model, basis, weights, float(rmse), demo, scale)


def _demonstration(cfg: Config, spec: types.Spec) -> tuple[np.ndarray, float]:
    """The demonstration on the DMP grid [N + 1, D] and its time scale (> 1: stretched to T)."""
    dmp_spec, scale = spec.task.dmp, 1.0
    if cfg.demo.kind == "file":
        path = demo_lib.resolve(cfg.demo.file, cfg.base_dir)
        t, x = demo_lib.load(path, spec.task.n_dofs, 2 * dmp_spec.n_basis, cfg.task.joints)
        demo_lib.check_ranges(path, x, cfg.task.joints, spec.task.sim.ranges)
        demo_lib.check_seconds(path, t, dmp_spec.duration)
        t, scale = demo_lib.fit_duration(t, dmp_spec.duration, dmp_spec.dt)
    else:
        t, x = demo_lib.minimum_jerk(cfg.task.start, cfg.task.goal, dmp_spec.duration, dmp_spec.n_steps + 1)
    return demo_lib.on_grid(t, x, dmp_spec.duration, dmp_spec.n_steps), scale


def _start_point(cfg: Config, spec: types.Spec, basis: basis_lib.Basis) -> tuple[basis_lib.Basis, jax.Array]:
    """The basis and weights [D, M] of ``init: zeros`` (the initial basis) or of a file (its
    basis where it has one, see :mod:`.start`)."""
    dtype = types.float_dtype()
    dmp_spec = spec.task.dmp
    if cfg.init_path is None:
        return basis, jnp.zeros((spec.task.n_dofs, dmp_spec.n_weights), dtype)
    weights, read_basis = start_lib.read(cfg.init_path, cfg.task.joints, dmp_spec.n_weights, dmp_spec.n_basis)
    if read_basis is not None:
        basis = basis_lib.Basis(*(jnp.asarray(x, dtype) for x in read_basis))
    return basis, jnp.asarray(weights, dtype)


def noise_note(cfg: Config) -> str:
    """The run's exploration as its header line says it: σ0 and its units."""
    p = cfg.pi2
    if p.noise_units == "trajectory":
        return f"exploration σ0 {p.noise:g} rad (m) of movement (pi2.noise_units: trajectory)"
    return f"exploration σ0 {p.noise:g} in weight units"


def backend_note(cfg: Config) -> str:
    """The simulator as the run's header and summary.json say it: ``mjx``, or for ``auto`` the
    engine it picked and why (``mujoco (auto: JAX's default device is the CPU)``)."""
    return sim_lib.why(cfg.sim.backend, methods.get(cfg.pi2.method).gradient)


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
    """What the simulator's model depends on (None: no model). PD gains are traced, not part of it."""
    if not sim_lib.needs_model(spec.task.sim.backend, spec.task.task_space):
        return None
    return (cfg.robot, cfg.dmp.dt / robot_lib.n_substeps(cfg), cfg.sim.solver_iterations, cfg.sim.limits,
            cfg.sim.contacts, spec.task.sim.backend, cfg.sim.threads)


def make_model(cfg: Config, spec: types.Spec):
    """The simulator's model when the problem needs one (``sim.needs_model``): the backend's
    (``sim.Backend.model``), else MJX's for a task-space via-point's kinematics."""
    if model_key(cfg, spec) is None:
        return None
    backend = sim_lib.get(spec.task.sim.backend)
    # MuJoCo C collides a user's meshes as the file has them: sim.mesh_hull caps them for MJX's sake.
    model = robot_lib.build(cfg, site_sensor=backend.host, mesh_hull=0 if backend.host else None)
    if backend.physical and robot_lib.spec(cfg.robot, cfg.base_dir).user:
        robot_lib.check_stable(cfg, model)  # before anything is compiled
    if not backend.physical:  # the kinematics of a task-space via-point
        return mjx_sim.make_model(model)
    return backend.model(model, spec.task.sim.site, cfg.sim.threads)
