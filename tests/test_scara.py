"""SCARA in MuJoCo MJX: a few PI² updates of configs/scara.yaml lower the cost of its task-space
via-point, and the via error is that of the end-effector site, checked by MuJoCo's own kinematics."""

import mujoco
import numpy as np
import pytest
from conftest import CONFIGS

from twospace_jax import config as config_lib
from twospace_jax import robot as robot_lib
from twospace_jax import runner


@pytest.fixture(scope="module")
def result():
    """The shipped SCARA task on MJX (it ships with sim.backend: auto), 4 updates of 4 roll-outs (the physics step stays 10 ms), as plain
    PI² (one phase: 4 updates leave the shipped two phases too few roll-outs for their elites; the
    refit has tests of its own)."""
    cfg = config_lib.load_config(CONFIGS / "scara.yaml", ["sim.backend=mjx", "pi2.n_updates=4", "pi2.n_rollouts=4",
                                                          "twospace.n_phases=1"])
    assert cfg.sim.backend == "mjx" and cfg.task.via.space == "task"
    return runner.run(cfg)


@pytest.mark.smoke
def test_a_few_mjx_updates_lower_the_cost(result):
    s, cost = result.summary, result.metrics["cost"][0]
    assert s["status"] == "ok" and np.all(result.metrics["n_failed"] == 0)
    assert np.all(np.isfinite(cost)) and cost.shape == (4,)
    # The mean policy (no exploration) is scored: its cost fell, not only that of one lucky roll-out.
    assert s["final_cost"] < s["initial_cost"] == pytest.approx(cost[0])
    assert cost[1:].min() < cost[0]
    assert s["best_cost"] <= s["final_cost"]


def _site(model: mujoco.MjModel, joints: list[int], q: np.ndarray) -> np.ndarray:
    """The end-effector site's world position for learned-joint values q (the others at 0)."""
    data = mujoco.MjData(model)
    data.qpos[joints] = q
    mujoco.mj_kinematics(model, data)
    return data.site("ee").xpos.copy()


def test_the_via_error_is_measured_on_the_end_effector_site(result):
    cfg, tr = result.config, result.trajectories
    spec = robot_lib.spec(cfg.robot)
    model = mujoco.MjModel.from_xml_path(str(spec.path))
    joints = list(robot_lib.joint_indices(spec, cfg.task.joints))
    step = int(round(cfg.task.via.time / cfg.dmp.dt))  # trajectories start at t = 0
    assert tr["time"][step] == pytest.approx(cfg.task.via.time)
    site = _site(model, joints, tr["final"][0, step])  # where MJX's arm really was, by MuJoCo on the CPU
    np.testing.assert_allclose(tr["final_site"][0, step - 1], site, atol=1e-5)  # sites start at t_1
    error = np.asarray(result.summary["via_error"])
    assert error.shape == (3,)  # x, y, z of the site; the arm has 4 joints
    np.testing.assert_allclose(error, np.abs(site - np.asarray(cfg.task.via.point)), atol=1e-5)
