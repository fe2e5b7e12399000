"""Whether the end-effector site can reach a task's task-space via-points at all. Host code.

The site's forward kinematics (MuJoCo C) is sampled over the learned joints' ranges (an unbounded
joint over one turn; the other joints held at ``task.hold``), and from the samples nearest each
via-point a few damped least-squares steps (the site Jacobian, clipped to the ranges) find the
nearest point the site reaches. Farther than :data:`REFUSE` is refused before learning; farther
than :data:`WARN` is a warning (the point is at the edge of the workspace). Holding joints do not
move, so contacts and the dynamics play no part: this is kinematic reach only.
"""

import functools
import math

import mujoco
import numpy as np

from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError

N_SAMPLES = 4096
N_STARTS = 8  # refined from the samples nearest each via-point
N_ITERATIONS = 30
REFUSE = 0.01  # m: a via-point this far from every reachable point is refused
WARN = 0.001  # m: ... and this far, warned


def _ranges(spec: robot_lib.RobotSpec, joints) -> np.ndarray:
    """[D, 2] the learned joints' ranges, an unbounded one over (-pi, pi]."""
    out = np.array([spec.ranges[spec.joints.index(j)] for j in joints], float)
    return np.where(np.isfinite(out), out, [-math.pi, math.pi])


def nearest(model: mujoco.MjModel, site: int, qpos0: np.ndarray, address: list[int], ranges: np.ndarray,
            target: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """(distance [m] from ``target`` to the nearest point the site reaches, the reach: the largest
    sampled distance of the site from the first joint's anchor) for the joints at qpos ``address`` [D]."""
    data = mujoco.MjData(model)
    samples = rng.uniform(ranges[:, 0], ranges[:, 1], (N_SAMPLES, len(address)))
    points = np.empty((N_SAMPLES, 3))
    for k, q in enumerate(samples):
        data.qpos[:] = qpos0
        data.qpos[address] = q
        mujoco.mj_kinematics(model, data)
        points[k] = data.site_xpos[site]
    joints = [int(np.searchsorted(model.jnt_qposadr, a, side="right")) - 1 for a in address]
    reach = float(np.linalg.norm(points - data.xanchor[joints[0]], axis=1).max())
    dofs = [int(model.jnt_dofadr[j]) for j in joints]
    jac = np.zeros((3, model.nv))
    best = math.inf
    for q in samples[np.argsort(np.linalg.norm(points - target, axis=1))[:N_STARTS]]:
        for _ in range(N_ITERATIONS):  # damped least squares towards the target, inside the ranges
            data.qpos[:] = qpos0
            data.qpos[address] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            error = target - data.site_xpos[site]
            mujoco.mj_jacSite(model, data, jac, None, site)
            j = jac[:, dofs]
            q = np.clip(q + j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), error), ranges[:, 0], ranges[:, 1])
        data.qpos[address] = q
        mujoco.mj_kinematics(model, data)
        best = min(best, float(np.linalg.norm(target - data.site_xpos[site])))
    return best, reach


@functools.lru_cache(maxsize=8)
def check(cfg) -> str | None:
    """ConfigError naming the via-point when the site cannot reach a task-space via-point of the
    config (distance and reach); the warning line when one is only marginally reachable; else None."""
    if cfg.task.via.space != "task":
        return None
    spec = robot_lib.spec(cfg.robot, cfg.base_dir)
    model = robot_lib.mj_model(spec, timestep=cfg.dmp.dt, contacts="off")  # kinematics only
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site)
    qpos0 = robot_lib.qpos(spec, model, robot_lib.start_pose(cfg)) if spec.user else robot_lib.start_pose(cfg)
    address = list(robot_lib.qpos_indices(spec, cfg.task.joints))
    rng = np.random.default_rng(0)
    notes = []
    for i, via in enumerate(cfg.task.vias):
        key = "task.via" if i == 0 else f"task.extra_vias[{i - 1}]"
        distance, reach = nearest(model, site, qpos0, address, _ranges(spec, cfg.task.joints), np.asarray(via.point),
                                  rng)
        where = (f"{key}.point: {list(via.point)} is {distance:.3g} m from the nearest point the site "
                 f"{spec.site!r} reaches (at most {reach:.3g} m from {cfg.task.joints[0]}'s axis, over the "
                 "ranges of task.joints)")
        if distance > REFUSE:
            raise ConfigError(f"{where}; expected a reachable point")
        if distance > WARN:
            notes.append(f"{where}: marginal")
    return "; ".join(notes) or None
