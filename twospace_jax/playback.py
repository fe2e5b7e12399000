"""A learned policy played back in MuJoCo C: the force that reached each driven joint at every
physics step, and where the simulation blew up, the joint that diverged first. Host code.

MuJoCo C, not the learning program's MJX: the program keeps only what the cost needs (no force
per physics step), and C flags the step at which the state went bad (``mjWARN_BADQACC`` ...). The
play-back follows :func:`twospace_jax.sim.mjx.track` step for step: the same model
(:func:`twospace_jax.robot.build`), references, holds, controls and start state.
"""

import functools
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

from twospace_jax import contacts as contacts_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import robot as robot_lib
from twospace_jax.sim import mjx as mjx_sim

SATURATED = 1e-6  # relative: a force this close to its limit is at the limit


class Divergence(NamedTuple):
    """Where a play-back blew up: physics step (0-based), time [s] and the joint MuJoCo named."""

    step: int
    time: float
    joint: str


class Playback(NamedTuple):
    force: np.ndarray  # [physics steps, J] qfrc_actuator at each driven joint (until a divergence)
    qpos: np.ndarray  # [N + 1, nq] the whole configuration at t_0..t_N (NaN after a divergence)
    diverged: Divergence | None


def play(problem, weights, basis) -> Playback:
    """Play the policy (``weights`` [D, M] on ``basis``) of a problem whose robot is a user's MJCF."""
    cfg, task, hyper = problem.config, problem.spec.task, problem.hyper
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    model = robot_lib.build(cfg)
    start, goal = hyper.task.start, hyper.task.targets.goal
    trajectory = dmp_lib.rollout(task.dmp, basis, jnp.asarray(weights, start.dtype), start, goal)
    lo, hi = (jnp.asarray(r, start.dtype) for r in zip(*task.sim.ranges))
    q_ref = mjx_sim.full_joints(task.sim, jnp.clip(trajectory.x, lo, hi), hyper.sim.hold)
    qd_ref = mjx_sim.full_joints(task.sim, trajectory.xd, fill=0.0)
    q0 = mjx_sim.full_joints(task.sim, start[None], hyper.sim.hold)[0]
    controls = mjx_sim.controls(q0, q_ref, qd_ref, hyper.sim.kp, hyper.sim.kd, task.sim.n_substeps,
                                damping=mjx_sim.joint_damping(model, robot.dof_index))
    controls = np.asarray(controls, np.float64).reshape(-1, robot.n_joints)
    data = mujoco.MjData(model)
    data.qpos[:] = robot_lib.qpos(robot, model, np.asarray(q0, np.float64))
    dofs, substeps = list(robot.dof_index), task.sim.n_substeps
    force = np.zeros(controls.shape)
    configurations = np.full((task.dmp.n_steps + 1, model.nq), np.nan)
    configurations[0] = data.qpos
    for k, u in enumerate(controls):
        data.ctrl[:] = u
        before = data.qvel.copy()
        mujoco.mj_step(model, data)
        joint = _diverged(model, data, before)
        if joint is not None:
            return Playback(force[:k], configurations, Divergence(k, (k + 1) * model.opt.timestep, joint))
        force[k] = data.qfrc_actuator[dofs]
        if (k + 1) % substeps == 0:
            configurations[(k + 1) // substeps] = data.qpos
    return Playback(force, configurations, None)


def _diverged(model: mujoco.MjModel, data: mujoco.MjData, before: np.ndarray) -> str | None:
    """None while MuJoCo found no bad position, velocity or acceleration (it then resets the
    state); else the joint that moved fastest just before (``before``: qvel [nv] of the step's
    start): in a coupled blow-up every dof goes bad at once and MuJoCo names the lowest one, the
    joint that runs away first is the fastest. Without motion before, the one MuJoCo named."""
    bad = [w for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                       mujoco.mjtWarning.mjWARN_BADQACC) if data.warning[w].number]
    if not bad:
        return None
    if np.all(np.isfinite(before)) and np.abs(before).max() > 0:
        return model.joint(model.dof_jntid[int(np.argmax(np.abs(before)))]).name
    index = data.warning[bad[0]].lastinfo  # a qpos address for BADQPOS, else a dof
    joint = (np.searchsorted(model.jnt_qposadr, index, side="right") - 1 if bad[0] == mujoco.mjtWarning.mjWARN_BADQPOS
             else model.dof_jntid[index])
    return model.joint(int(joint)).name


def actuators(robot: robot_lib.RobotSpec, force: np.ndarray) -> dict:
    """``summary.json``'s ``actuators``: per driven joint its ``peak_force`` (max |force|), its
    ``limit`` (the larger |bound|; None where unlimited), the ``saturated_fraction`` of physics
    steps at a bound, and the ``unit``."""
    out = {}
    for i, (name, (lo, hi)) in enumerate(zip(robot.joints, robot.force_limit)):
        f = force[:, i]
        at = (f >= hi - SATURATED * abs(hi)) | (f <= lo + SATURATED * abs(lo))
        limit = max(abs(lo), abs(hi))
        out[name] = {
            "peak_force": float(np.abs(f).max()) if f.size else 0.0,
            "limit": float(limit) if np.isfinite(limit) else None,
            "saturated_fraction": float(at.mean()) if f.size else 0.0,
            "unit": "N" if robot.kinds[i] == "slide" else "N m",
        }
    return out


def dropped_touched(problem, qpos: np.ndarray) -> list[str]:
    """The body pairs that the played-back configurations ``qpos`` [N + 1, nq]
    (:attr:`Playback.qpos`) penetrate with the file's full meshes and that MJX did not simulate
    touching, as ``"a–b"``: dropped by ``sim.contacts: task`` (the task's envelope was too narrow
    for the learned movement), or touching beyond a hull that ``sim.mesh_hull`` capped
    (:func:`twospace_jax.contacts.touched`)."""
    if problem.config.sim.contacts == "off":
        return []
    return contacts_lib.touched(*_with_and_without_dropped(problem.config), qpos)


@functools.lru_cache(maxsize=4)
def _with_and_without_dropped(cfg) -> tuple[mujoco.MjModel, mujoco.MjModel]:
    """(the model with the file's full meshes and, for ``sim.contacts: task``, without dropped
    contacts (``robot``); the simulated one), built once per config, not once per seed."""
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    model = robot_lib.build(cfg)
    everything = "robot" if cfg.sim.contacts == "task" else cfg.sim.contacts
    return robot_lib.mj_model(robot, timestep=model.opt.timestep, contacts=everything), model


def warnings(summary: dict) -> list[str]:
    """One line per joint that reached its force limit in a run's final policy, and one when that
    policy touches contacts the run did not simulate."""
    lines = []
    pairs = sorted({p for s in summary.get("seeds", [summary]) for p in s.get("contacts_touched", ())})
    if pairs:
        lines.append(f"the final movement touches {len(pairs)} body pair(s) that MJX did not simulate touching "
                     f"({', '.join(pairs[:3])}{', ...' if len(pairs) > 3 else ''}: dropped by sim.contacts: task, "
                     "or beyond the hulls sim.mesh_hull capped); set sim.contacts: robot (and sim.mesh_hull: 0) "
                     "to simulate them")
    for name, a in summary.get("actuators", {}).items():
        if a["saturated_fraction"] > 0:
            lines.append(f"joint {name!r} is at its force limit {a['limit']:.4g} {a['unit']} in "
                         f"{100 * a['saturated_fraction']:.1f} % of the final policy's physics steps")
    return lines
