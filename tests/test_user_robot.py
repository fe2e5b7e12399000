"""Your own robot: MJCF files from the config, learned through MJX, and their bad inputs.

Four MJX programs are compiled here (learning runs on the 7-DoF arm with limits and a table, on
the planar arm and on gymnasium's reacher, loaded unedited, and one roll-out of the planar arm
against MuJoCo C); everything else is host code or the kinematic backend.
"""

import dataclasses
import importlib.util
import json
import shutil
from pathlib import Path

import jax
import mujoco
import numpy as np
import oracle
import pytest
import yaml
from badinput import call, refused
from conftest import CONFIGS
from test_mjx import c_rollout

from twospace_jax import actuation
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax import runner
from twospace_jax.sim import mjx as sim_mjx

MODELS = Path(__file__).parent / "models"
ARM7 = CONFIGS / "arm7.yaml"
# Few updates of a short movement; a larger noise and temperature than the NAO task's make 20
# updates enough for a tenfold cost drop (kinematic: ~1000x).
QUICK = ("pi2.n_updates=20", "pi2.n_rollouts=8", "pi2.noise_units=weights", "pi2.noise=60", "pi2.temperature=30", "dmp.n_steps=25",
         "dmp.dt=0.08", "sim.n_substeps=4")
ARM7_TASK = ("task.joints=[j2, j4, j6]", "task.start=[0.3, -1.2, 1.2]", "task.goal=[0.8, -1.6, 1.0]",
             "task.via.point=[0.9, -0.9, 1.5]", "task.via.time=1.0", "task.hold=[0.4, 0, -0.3, 0, 0.2, 0, 0.1]")
PLANAR = {
    "robot": {"model": "planar2.xml", "joints": ["shoulder", "elbow"], "site": "bob_tip"},
    "sim": {"backend": "kinematic", "n_substeps": 4},
    "dmp": {"n_steps": 25, "dt": 0.08, "n_basis": 6},
    "demo": {"kind": "minimum_jerk"},
    "task": {"joints": ["shoulder", "elbow"], "start": [-1.0, 1.5], "goal": [1.0, 0.5], "hold": [0, 0, 0.5],
             "via": {"point": [0.5, 1.8], "time": 1.0}},
    "pi2": {"n_updates": 4, "n_rollouts": 4},
}


def _reacher() -> Path:
    """gymnasium's reacher.xml, as the package ships it (the test extra installs gymnasium)."""
    spec = importlib.util.find_spec("gymnasium")
    assert spec is not None, "gymnasium is in the test extra (pyproject.toml)"
    return Path(spec.submodule_search_locations[0]) / "envs" / "mujoco" / "assets" / "reacher.xml"


def _write(folder: Path, raw: dict, name: str = "task.yaml") -> Path:
    """A config file in ``folder`` with planar2.xml beside it (found relative to the config)."""
    shutil.copy(MODELS / "planar2.xml", folder / "planar2.xml")
    path = folder / name
    path.write_text(yaml.safe_dump(raw))
    return path


def _with(raw: dict, section: str, **values) -> dict:
    return {**raw, section: {**raw.get(section, {}), **values}}


def _ten_fold(result) -> None:
    assert result.summary["final_cost"] < result.summary["initial_cost"] / 10, result.summary
    assert np.all(result.metrics["n_failed"] == 0)


# --- learning through MJX -------------------------------------------------------------------


def test_arm7_learns_a_via_point_through_mjx_with_limits_and_contacts():
    cfg = config_lib.load_config(ARM7, ("sim.backend=mjx",) + QUICK + ARM7_TASK)
    problem = problem_lib.prepare(cfg)
    mj = robot_lib.build(cfg)
    off = mujoco.mjtDisableBit.mjDSBL_LIMIT | mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert mj.opt.disableflags & off == 0 and mj.jnt_limited.all()  # limits and contacts kept
    assert problem.model.opt.disableflags & off == 0
    _ten_fold(runner.run(cfg, problem=problem))


def test_gymnasium_reacher_learns_unedited_through_mjx(tmp_path):
    reacher = _reacher()
    before = reacher.read_bytes()
    raw = {
        "robot": {"model": str(reacher), "joints": ["joint0", "joint1"], "site": "fingertip"},
        "sim": {"backend": "mjx"},
        "demo": {"kind": "minimum_jerk"},
        "task": {"joints": ["joint0", "joint1"], "start": [0.0, 0.5], "goal": [1.5, 1.5],
                 "via": {"point": [0.3, 2.2], "time": 1.0}},
    }
    cfg = config_lib.load_config(_write(tmp_path, raw), QUICK)
    spec = robot_lib.spec(cfg.robot)
    # joint0 is unlimited in the file (unbounded range), joint1 keeps its [-3, 3]; the target's
    # slides stay passive; the fingertip is a body, so a site is added at its origin.
    assert spec.ranges == ((-np.inf, np.inf), (-3.0, 3.0)) and spec.joints == ("joint0", "joint1")
    assert spec.site == robot_lib.ADDED_SITE and spec.site_body == "fingertip"
    assert robot_lib.build(cfg).opt.integrator == mujoco.mjtIntegrator.mjINT_RK4  # as it comes
    _ten_fold(runner.run(cfg))
    assert reacher.read_bytes() == before


# --- the planar arm: addresses, held and passive joints ---------------------------------------


def test_planar_rollout_matches_mujoco_c_with_held_passive_and_free_parts(tmp_path):
    """MJX and MuJoCo C agree on the planar arm whose free ball comes first (qpos addresses 7..),
    with the wrist held at task.hold by PD and the pendulum (the site bob_tip) swinging freely."""
    cfg = config_lib.load_config(_write(tmp_path, _with(PLANAR, "sim", backend="mjx")))
    spec, mj = robot_lib.spec(cfg.robot), robot_lib.build(cfg)
    assert spec.joints == ("shoulder", "elbow", "wrist") and spec.qpos_index == (7, 8, 9)
    assert mj.nu == 3 and mj.nq == 15  # free 7 + 3 PD + swing 1 + ball 4
    kp, kd = robot_lib.pd_gains(spec, cfg.sim.kp, cfg.sim.kd, robot_lib.start_pose(cfg))
    n = 12
    s = np.arange(1, n + 1)[:, None] / n
    q_ref = np.array([-1.0, 1.5, 0.5]) + s * np.array([2.0, -1.0, 0.0])
    qd_ref = np.broadcast_to(np.array([2.0, -1.0, 0.0]) / (n * cfg.dmp.dt), q_ref.shape)
    q0 = np.array([-1.0, 1.5, 0.5])
    rollout = jax.jit(sim_mjx.rollout, static_argnums=(6, 7, 8, 9, 10), compiler_options=sim_mjx.compiler_options())
    motion = rollout(sim_mjx.make_model(mj), q0, q_ref, qd_ref, kp, kd, 4, True, spec.qpos_index,
                     spec.dof_index, spec.site)
    damping = mj.dof_damping[list(spec.dof_index)]
    assert damping.tolist() == [0.05, 0.05, 0.05]  # fed forward along the reference
    controls = oracle.pd_controls(q0, q_ref, qd_ref, kp, kd, 4, damping)
    qpos0 = mj.qpos0.copy()
    qpos0[list(spec.qpos_index)] = q0
    qpos, qvel, site = c_rollout(mj, qpos0, controls, spec.site)
    np.testing.assert_allclose(motion.q, qpos[:, 7:10], atol=1e-4)
    np.testing.assert_allclose(motion.qd, qvel[:, 6:9], atol=1e-3)
    np.testing.assert_allclose(motion.site, site, atol=1e-4)
    assert np.abs(qpos[:, 10]).max() > 0.01  # the passive pendulum swung
    assert qpos[-1, 2] < qpos0[2] - 0.1  # the free ball fell
    assert np.abs(motion.q[:, 2] - 0.5).max() < 0.05  # the wrist is held at task.hold


DAMPED = """<mujoco><option timestep="0.002"/>
  <worldbody><body><joint name="wrist" axis="0 0 1" damping="10" armature="0.003"/>
    <geom type="capsule" size="0.02" fromto="0 0 0 0.1 0 0" mass="0.1"/><site name="ee"/></body></worldbody>
  <actuator><motor joint="wrist" ctrlrange="-1 1" gear="12"/></actuator></mujoco>"""


def test_a_joint_damped_far_more_than_its_gains_tracks_its_reference(tmp_path):
    """The file's joint damping is fed forward along the reference (force = kp e + kd e' + b qd_ref):
    a light wrist with damping 10 N m s/rad (a Franka's) and default gains (kp ~ 3, so b / kp ~ 3 s)
    follows a 1 rad minimum-jerk movement over 2 s within 0.01 rad; without the term it lags by over
    0.3 rad."""
    (tmp_path / "damped.xml").write_text(DAMPED)
    cfg = config_lib.load_config(_write(tmp_path, {
        "robot": {"model": "damped.xml"}, "sim": {"backend": "mjx"}, "demo": {"kind": "minimum_jerk"},
        "task": {"joints": ["wrist"], "start": [0.0], "goal": [1.0], "via": {"point": [0.5]}}}))
    spec, mj = robot_lib.spec(cfg.robot), robot_lib.build(cfg)
    kp, kd = robot_lib.pd_gains(spec, None, None, robot_lib.start_pose(cfg))
    damping = np.asarray(sim_mjx.joint_damping(mj, spec.dof_index))
    assert damping.tolist() == [10.0] and kp[0] < 10 and kd[0] < 1
    n, dt, substeps = 40, 0.05, 25
    phase = np.arange(1, n + 1)[:, None] / n  # a minimum-jerk movement of 1 rad, from rest to rest
    q_ref = 10 * phase**3 - 15 * phase**4 + 6 * phase**5
    qd_ref = (30 * phase**2 - 60 * phase**3 + 30 * phase**4) / (n * dt)
    errors = {}
    for fed, b in (("forward", damping), ("none", 0.0)):
        controls = np.asarray(sim_mjx.controls(np.zeros(1), q_ref, qd_ref, kp, kd, substeps, damping=b))
        np.testing.assert_allclose(controls, oracle.pd_controls(np.zeros(1), q_ref, qd_ref, kp, kd, substeps,
                                                                 np.atleast_1d(b)), rtol=1e-5, atol=1e-6)
        qpos, _, _ = c_rollout(mj, mj.qpos0.copy(), controls)
        errors[fed] = np.abs(qpos[:, 0] - q_ref[:, 0]).max()
    assert errors["forward"] < 0.01 < 0.3 < errors["none"], errors  # measured: 0.001 and 0.77 rad


def test_planar_arm_learns_through_mjx_in_the_cli_and_writes_a_rerunnable_config(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sets = [a for text in QUICK for a in ("--set", text)]
    path = _write(tmp_path, _with(PLANAR, "sim", backend="mjx"))
    code, _, err = call(capsys, ["run", str(path), "--out", "out", *sets])
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["final_cost"] < summary["initial_cost"] / 10, summary
    saved = yaml.safe_load((tmp_path / "out" / "config.yaml").read_text())
    assert saved["robot"]["model"] == "robot/planar2.xml"  # copied in, relative: the folder can be moved
    assert (tmp_path / "out" / "plots").is_dir()
    rerun = config_lib.load_config(tmp_path / "out" / "config.yaml")
    original = config_lib.load_config(tmp_path / "task.yaml", QUICK)
    assert rerun.robot.model == str(tmp_path / "out" / "robot" / "planar2.xml")
    assert dataclasses.replace(rerun, robot=original.robot) == original


# --- one place for PD gains; limits and contacts ------------------------------------------------


def test_gains_are_resolved_in_one_place_for_the_model_and_the_traced_params(tmp_path):
    cfg = config_lib.load_config(_write(tmp_path, PLANAR), ("sim.kp=[50, 40, 30]", "sim.kd=2"))
    mj = robot_lib.build(cfg)
    hyper = problem_lib.hyper_from_config(cfg)
    np.testing.assert_array_equal(-mj.actuator_biasprm[:, 1], [50, 40, 30])
    np.testing.assert_array_equal(-mj.actuator_biasprm[:, 2], [2, 2, 2])
    np.testing.assert_allclose(hyper.sim.kp, [50, 40, 30])
    np.testing.assert_allclose(hyper.sim.kd, [2, 2, 2])
    np.testing.assert_allclose(hyper.sim.hold, [0, 0, 0.5])


def test_default_gains_are_those_of_the_mass_matrix_at_the_start_pose(tmp_path):
    """robot.pd_gains' defaults are actuation.default_gains of the whole mass matrix at the task's
    start (task.start and task.hold), and the run's traced gains are those (see test_own_robot)."""
    cfg = config_lib.load_config(_write(tmp_path, PLANAR))
    spec, pose = robot_lib.spec(cfg.robot), robot_lib.start_pose(cfg)
    np.testing.assert_allclose(pose, [-1.0, 1.5, 0.5])
    model = robot_lib.compiled_file(spec.xml)
    inertia = actuation.mass_matrix(model, robot_lib.qpos(spec, model, pose))
    expected = actuation.default_gains(inertia, spec.dof_index, np.asarray(spec.force_limit))
    np.testing.assert_allclose(robot_lib.pd_gains(spec, pose=pose), expected)
    hyper = problem_lib.hyper_from_config(cfg)
    np.testing.assert_allclose(hyper.sim.kp, expected[0], rtol=1e-6)
    np.testing.assert_allclose(hyper.sim.kd, expected[1], rtol=1e-6)


@pytest.mark.parametrize("setting", ["model", "off"])
def test_limits_and_contacts_are_kept_or_turned_off(setting):
    cfg = config_lib.load_config(ARM7, (f"sim.limits={setting}", f"sim.contacts={setting}"))
    mj = robot_lib.build(cfg)
    data = mujoco.MjData(mj)
    data.qpos[:] = [0, 1.2, 0, -0.3, 0, 1.5, 0]  # the forearm on the table
    mujoco.mj_forward(mj, data)
    touching = data.ncon > 0
    limits_on = not mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_LIMIT
    assert touching == limits_on == (setting == "model")


# --- demonstrations recorded on a robot ------------------------------------------------------


def _demo(folder: Path, header: list[str], t: np.ndarray, columns: dict[str, np.ndarray]) -> str:
    rows = np.stack([t] + [columns[h] for h in header[1:]], axis=1)
    path = folder / "demo.csv"
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return path.name


def test_a_long_demo_with_named_columns_maps_by_name_and_is_time_scaled(tmp_path):
    t = np.arange(0, 4.0, 0.001)  # 1 kHz for 4 s: twice the movement's T = 2 s
    u = t / t[-1]
    columns = {"elbow": 1.5 - u, "torque": np.sin(t), "shoulder": -1.0 + 2 * u}
    raw = _with(PLANAR, "demo", kind="file", file=_demo(tmp_path, ["time", "elbow", "torque", "shoulder"], t, columns))
    raw = _with(raw, "task", start=[], goal=[])
    cfg = config_lib.load_config(_write(tmp_path, raw))
    assert cfg.task.start == pytest.approx((-1.0, 1.5)) and cfg.task.goal == pytest.approx((1.0, 0.5))
    problem = problem_lib.prepare(cfg)
    assert problem.demo_time_scale == pytest.approx(2.0 / t[-1])
    grid = np.linspace(0, 1, cfg.dmp.n_steps + 1)
    np.testing.assert_allclose(problem.demo, np.stack([-1 + 2 * grid, 1.5 - grid], axis=1), atol=1e-3)


# --- bad input: exit 2, one line, nothing written -----------------------------------------------

BAD = {
    "missing_file": ({"robot": "nowhere.xml"}, "robot: expected one of ['nao', 'scara'] or an MJCF file"),
    "not_mjcf": ({"robot": "task.yaml"}, "not a valid MJCF model"),
    "unknown_joint": ({"robot": {"model": "planar2.xml", "joints": ["knee"], "site": "tip"}},
                      "robot.joints: expected joints of"),
    "ball_joint_learned": ({"robot": {"model": "planar2.xml", "joints": ["shoulder", "bob_ball"], "site": "tip"}},
                           "'bob_ball' is a ball joint; only hinge and slide joints can be driven and learned"),
    "free_joint_learned": ({"robot": {"model": "planar2.xml", "joints": ["ball_free"], "site": "tip"}},
                           "'ball_free' is a free joint"),
    "unknown_site": ({"robot": {"model": "planar2.xml", "site": "nose"}}, "robot.site: expected a site"),
    "no_default_site": ({"robot": {"model": "planar2.xml"}, "task": {**PLANAR["task"], "via": {"point": [0.3, 0.1, 0.1],
                                                                                           "space": "task"}}},
                        "robot.site: expected the end-effector site or body of planar2.xml for a task-space via-point"),
    "unknown_robot_key": ({"robot": {"model": "planar2.xml", "colour": "red"}}, "robot.colour: unknown key"),
    "option_of_shipped": ({"robot": {"model": "nao", "site": "ee"}}, "robot.site: only for a robot given as an MJCF"),
    "kp_count": ({"robot": {"model": "planar2.xml", "site": "tip", "joints": ["shoulder", "elbow"], "kp": [1, 2]}},
                 "robot.kp: expected one gain or 3"),
    "kp_negative": ({"robot": {"model": "planar2.xml", "site": "tip", "kp": -5}},
                    "robot.kp: expected a finite number in [0, 1e+09]"),
    "range_beyond_limit": ({"robot": {"model": "planar2.xml", "site": "tip", "joints": ["shoulder", "elbow"],
                                      "ranges": [[-3, 1], [-1, 1], [-1, 1]]}}, "robot.ranges: expected shoulder"),
    "passive_joint_learned": ({"task": {**PLANAR["task"], "joints": ["shoulder", "swing"]}}, "task.joints"),
    "start_outside_range": ({"task": {**PLANAR["task"], "start": [-3.0, 1.5]}},
                            "task.start: expected shoulder within its range [-2.5, 2.5]"),
    "hold_count": ({"task": {**PLANAR["task"], "hold": [0, 0]}}, "task.hold: expected 3 values"),
    "limits_value": ({"sim": {"limits": "soft"}}, "sim.limits: expected one of ['model', 'off']"),
    "mjx_cannot_collide": ({"robot": {"model": str(MODELS / "cylinder_table.xml"), "actuate": ["pitch"]},
                            "sim": {"backend": "mjx"},
                            "task": {"joints": ["pitch"], "start": [0.0], "goal": [0.5],
                                     "via": {"point": [0.2], "time": 1.0}}},
                           "MJX cannot collide geom 'rod' (cylinder, body 'arm') with geom 'table' "
                           "(box, body 'world')"),
    "demo_header_misses_a_joint": ({"demo": {"kind": "file", "file": "part.csv"}}, "but not ['elbow'] of task.joints"),
}


@pytest.mark.parametrize("change, message", BAD.values(), ids=BAD.keys())
def test_bad_robot_input_is_refused(tmp_path, capsys, monkeypatch, change, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "part.csv").write_text("t,shoulder,x\n" + "\n".join(f"{i * 0.1:.1f},0.1,0.2" for i in range(21)))
    path = _write(tmp_path, {**PLANAR, **change})
    refused(capsys, ["run", str(path)], message, root=tmp_path)


def test_an_unsupported_pair_is_accepted_with_contacts_off(tmp_path):
    raw = {"robot": {"model": str(MODELS / "cylinder_table.xml"), "actuate": ["pitch"]},
           "sim": {"backend": "mjx", "contacts": "off"},
           "demo": {"kind": "minimum_jerk"}, "task": {"joints": ["pitch"], "start": [0.0], "goal": [0.5],
                                                       "via": {"point": [0.2], "time": 1.0}}}
    problem = problem_lib.prepare(config_lib.load_config(_write(tmp_path, raw)))
    assert problem.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
