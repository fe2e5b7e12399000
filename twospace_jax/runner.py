"""Entry point of a run: host code that prepares a problem, jits the scanned updates and reports.

Everything that can fail on bad input (config, demonstration, robot) happens in :func:`prepare`,
before anything is compiled or written. :func:`run` then compiles ONE program — the vmapped scan of
``chunk`` PI² updates over a batch of runs — times its compilation apart, and calls it repeatedly,
showing progress between calls.
"""

import dataclasses
import platform
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import cost as cost_lib
from twospace_jax import demo as demo_lib
from twospace_jax import imitation
from twospace_jax import learner
from twospace_jax import task as task_lib
from twospace_jax.config import Config


class Problem(NamedTuple):
    """Everything a run needs, validated and built on the host."""

    config: Config
    spec: task_lib.Spec
    hyper: task_lib.Hyper
    model: Any  # MJX model, or None for a kinematic joint-space task
    basis: basis_lib.Basis
    weights: jax.Array  # imitated weights [D, M]
    lfd_rmse: float
    demo: np.ndarray  # demonstration on the DMP grid [N + 1, D]


@dataclasses.dataclass
class Result:
    """What a run produced (host arrays), as written to the run directory."""

    config: Config
    metrics: dict[str, np.ndarray]  # per update: cost, components [U, 5], best_cost, sigma, n_failed, wall_time
    summary: dict
    trajectories: dict[str, np.ndarray]
    bases: dict[str, np.ndarray]
    state: learner.RunState


def prepare(cfg: Config) -> Problem:
    """Validate data files and build the problem: demo, initial basis, imitated weights, model."""
    spec = task_lib.spec_from_config(cfg)
    hyper = task_lib.hyper_from_config(cfg)
    dmp_spec = spec.dmp
    if cfg.demo.kind == "file":
        path = demo_lib.resolve(cfg.demo.file, cfg.base_dir)
        t, x = demo_lib.load(path, spec.n_dofs, dmp_spec.duration, 2 * dmp_spec.n_basis)
    else:
        t, x = demo_lib.minimum_jerk(cfg.task.start, cfg.task.goal, dmp_spec.duration, dmp_spec.n_steps + 1)
    demo = demo_lib.on_grid(t, x, dmp_spec.duration, dmp_spec.n_steps)
    basis = basis_lib.init(spec.n_dofs, dmp_spec.n_basis, dmp_spec.width_scale)
    weights, rmse = imitation.imitate(dmp_spec, basis, jnp.asarray(demo, task_lib.float_dtype()), cfg.dmp.ridge)
    return Problem(cfg, spec, hyper, make_model(cfg, spec), basis, weights, float(rmse), demo)


def make_model(cfg: Config, spec: task_lib.Spec):
    """The MJX model when the problem needs one (MJX backend or task-space via-points)."""
    if spec.backend == "kinematic" and not spec.task_space:
        return None
    from twospace_jax import robot as robot_lib
    from twospace_jax.sim import mjx as mjx_sim

    robot = robot_lib.spec(cfg.robot)
    mj_model = robot_lib.mj_model(
        robot,
        kp=task_lib.gain(robot, cfg, "kp"),
        kd=task_lib.gain(robot, cfg, "kd"),
        timestep=cfg.dmp.dt / cfg.sim.n_substeps,
        solver_iterations=cfg.sim.solver_iterations,
    )
    return mjx_sim.make_model(mj_model)


def chunk_length(n_updates: int, target_chunks: int = 20) -> int:
    """Updates per compiled call: a divisor of n_updates near n_updates / target_chunks, so one
    program serves every call and progress shows about target_chunks times."""
    want = max(1, n_updates // target_chunks)
    return max(d for d in range(1, want + 1) if n_updates % d == 0)


def batched_updates(spec: task_lib.Spec, n_updates: int) -> Callable:
    """jit(vmap(scan of n_updates PI² updates)) over a leading batch axis of (hyper, state)."""
    step = jax.vmap(
        lambda hyper, model, state: learner.run_updates(spec, n_updates, hyper, model, state),
        in_axes=(0, None, 0),
    )
    return jax.jit(step)


def _stack(tree, n: int):
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)


def run(
    cfg: Config,
    *,
    problem: Problem | None = None,
    progress: Callable[[str], None] | None = None,
) -> Result:
    """Run the config's PI² learning; ``progress`` receives one-line status messages."""
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    problem = problem or prepare(cfg)
    spec, model = problem.spec, problem.model
    hyper = _stack(problem.hyper, 1)
    key = jax.random.key(cfg.seed)
    state = jax.vmap(lambda k: learner.init(spec, problem.hyper, k, problem.basis, problem.weights))(key[None])

    n_updates = spec.n_updates
    length = chunk_length(n_updates)
    say(f"compiling {length} updates of {spec.n_rollouts} roll-outs ({spec.backend}) ...")
    t0 = time.perf_counter()
    compiled = batched_updates(spec, length).lower(hyper, model, state).compile()
    compile_time = time.perf_counter() - t0

    chunks, wall = [], []
    t0 = time.perf_counter()
    for done in range(0, n_updates, length):
        state, metrics = compiled(hyper, model, state)
        metrics = jax.tree.map(lambda x: np.asarray(x[0]), metrics)  # host: one run of the batch
        chunks.append(metrics)
        wall.append(np.full(length, time.perf_counter() - t0))
        say(
            f"update {done + length}/{n_updates}  cost {metrics.cost[-1]:.4g}  "
            f"best {metrics.best_cost[-1]:.4g}  sigma {metrics.sigma[-1]:.3g}"
        )
    run_time = time.perf_counter() - t0

    final_state = jax.tree.map(lambda x: x[0], state)
    metrics = {name: np.concatenate([getattr(c, name) for c in chunks]) for name in learner.Metrics._fields}
    metrics["wall_time"] = np.concatenate(wall)
    final = _final_report(problem, final_state)
    summary = {
        **final.pop("summary"),
        "lfd_rmse": problem.lfd_rmse,
        "method": method_name(cfg),
        "n_updates": n_updates,
        "n_phases": 1,
        "n_rollouts_total": n_updates * spec.n_rollouts,
        "best_cost": float(min(final_state.best_cost, final["final_cost"])),
        "compile_time_s": compile_time,
        "run_time_s": run_time,
        "wall_time_s": time.perf_counter() - started,
        "device": device_name(),
        "versions": versions(),
        "seed": cfg.seed,
    }
    summary["final_cost"] = final.pop("final_cost")
    bases = {f"phase0_{k}": np.asarray(v) for k, v in problem.basis._asdict().items()}
    return Result(cfg, metrics, summary, final.pop("trajectories"), bases, final_state)


def _final_report(problem: Problem, state: learner.RunState) -> dict:
    """Evaluate the imitated and the final policy; errors at via-point and goal."""
    spec, hyper, model = problem.spec, problem.hyper, problem.model
    evaluate = jax.jit(learner.evaluate_mean, static_argnums=0)
    final_components, final_traj, final_motion = evaluate(spec, hyper, model, state.basis, state.pi2.mean)
    _, init_traj, init_motion = evaluate(spec, hyper, model, problem.basis, problem.weights)
    totals = np.asarray(cost_lib.totals(final_components))
    via_steps = np.asarray(hyper.targets.via_steps).argmax(axis=-1)
    reached = np.asarray(final_motion.site if spec.task_space else final_motion.q)[via_steps]
    via_error = np.abs(reached - np.asarray(hyper.targets.via_points))
    q = np.asarray(final_motion.q)
    summary = {
        "cost_components": {name: float(v) for name, v in zip(cost_lib.COMPONENTS, totals)},
        "via_error": via_error[0].tolist() if via_error.shape[0] == 1 else via_error.tolist(),
        "terminal_error": np.abs(q[-1] - np.asarray(hyper.targets.goal)).tolist(),
        "terminal_velocity": np.abs(np.asarray(final_motion.qd)[-1]).tolist(),
    }
    times = np.arange(1, spec.dmp.n_steps + 1) * spec.dmp.dt
    trajectories = {
        "time": np.concatenate([[0.0], times]),
        "demo": problem.demo,
        "initial": _with_start(hyper, init_motion.q),
        "initial_reference": _with_start(hyper, init_traj.x),
        "final": _with_start(hyper, final_motion.q),
        "final_reference": _with_start(hyper, final_traj.x),
        "final_site": np.asarray(final_motion.site),
        "initial_site": np.asarray(init_motion.site),
    }
    return {"summary": summary, "final_cost": float(totals.sum()), "trajectories": trajectories}


def _with_start(hyper, x) -> np.ndarray:
    """Prepend the start state (t = 0) to a recorded trajectory (t_1..t_N)."""
    return np.concatenate([np.asarray(hyper.start)[None], np.asarray(x)], axis=0)


def method_name(cfg: Config) -> str:
    forcing = {"lwr": "LWR", "ilwr": "iLWR"}[cfg.dmp.forcing]
    algorithm = {"pi2": "PI²", "pibb": "PI^BB"}[cfg.pi2.method]
    suffix = "-CMA" if cfg.pi2.covariance == "adapt" else ""
    return f"{forcing}-{algorithm}{suffix}"


def device_name() -> str:
    device = jax.devices()[0]
    return f"{device.platform}:{getattr(device, 'device_kind', '')}".rstrip(":")


def versions() -> dict:
    import mujoco
    import optax

    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jax.lib.__version__ if hasattr(jax.lib, "__version__") else jax.__version__,
        "mujoco": mujoco.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
    }
