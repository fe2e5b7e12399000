"""Your own robot as its file has it (issue 22): its physics step, actuation and force limits,
default gains and the stability check, contacts, the picture, and the messages.

gymnasium's models are used as the installed package ships them; tests/models/limits.xml and
selfcollide.xml are small models of our own. One MJX program is compiled here (a short run of
gymnasium's inverted double pendulum, module-scoped); everything else is host code.
"""

import importlib.util
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml
from badinput import call, refused

from twospace_jax import actuation
from twospace_jax import config as config_lib
from twospace_jax import contacts as contacts_lib
from twospace_jax import playback
from twospace_jax import problem as problem_lib
from twospace_jax import render
from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError
from twospace_jax.sim import mjx as sim_mjx

MODELS = Path(__file__).parent / "models"
NAO = Path(__file__).parents[1] / "configs" / "nao.yaml"


def _gym(name: str) -> Path:
    spec = importlib.util.find_spec("gymnasium")
    assert spec is not None, "gymnasium is in the test extra (pyproject.toml)"
    return Path(spec.submodule_search_locations[0]) / "envs" / "mujoco" / "assets" / f"{name}.xml"


def _config(folder: Path, model, task: dict, robot: dict | None = None, **sections) -> Path:
    """A config of only the model, the task and ``sections`` (MJX, a minimum-jerk demonstration)."""
    raw = {"robot": {"model": str(model), **(robot or {})}, "sim": {"backend": "mjx"},
           "demo": {"kind": "minimum_jerk"}, "task": task, **sections}
    path = folder / "task.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


PENDULUM_TASK = {"joints": ["slider"], "start": [0.0], "goal": [0.5], "via": {"point": [-0.3], "time": 1.0}}
LIMITS_TASK = {"joints": ["cart", "arm"], "start": [0.0, 0.0], "goal": [0.3, 0.5], "via": {"point": [-0.2, 0.8]}}


# --- 1. physics step ---------------------------------------------------------------------------


def test_the_physics_step_is_the_files_own_unless_sim_n_substeps_is_given(tmp_path):
    path = _config(tmp_path, _gym("pusher"), {"joints": ["r_shoulder_pan_joint"], "start": [0.0], "goal": [0.5],
                                             "via": {"point": [0.2]}})
    cfg = config_lib.load_config(path)
    assert cfg.sim.n_substeps is None and robot_lib.n_substeps(cfg) == 5  # 0.05 s / the file's 0.01 s
    assert robot_lib.build(cfg).opt.timestep == pytest.approx(0.01)
    info = robot_lib.describe(cfg)
    assert info["n_substeps_from"] == "the file's option/timestep" and info["physics_step_s"] == pytest.approx(0.01)
    explicit = config_lib.load_config(path, ["sim.n_substeps=2"])
    assert robot_lib.n_substeps(explicit) == 2 and robot_lib.build(explicit).opt.timestep == pytest.approx(0.025)
    # A DMP step the file's step does not divide: ceil, so the physics step is at most the file's.
    odd = config_lib.load_config(_config(tmp_path, MODELS / "limits.xml", LIMITS_TASK), ["dmp.dt=0.05"])
    assert robot_lib.n_substeps(odd) == 3 and robot_lib.build(odd).opt.timestep == pytest.approx(0.05 / 3)
    assert robot_lib.n_substeps(config_lib.load_config(NAO)) == 1  # a shipped robot keeps its default


# --- 2. actuation as in the file -------------------------------------------------------------------


def test_only_the_files_actuated_joints_get_pd_the_rest_stay_passive(tmp_path):
    cfg = config_lib.load_config(_config(tmp_path, _gym("inverted_double_pendulum"), PENDULUM_TASK))
    spec, model = robot_lib.spec(cfg.robot), robot_lib.build(cfg)
    assert spec.joints == ("slider",) and model.nu == 1 and model.actuator_trnid[0, 0] == model.joint("slider").id
    assert robot_lib.describe(cfg)["joints"] == {"slider": "learned", "hinge": "passive", "hinge2": "passive"}
    held = config_lib.load_config(_config(tmp_path, MODELS / "limits.xml", {**LIMITS_TASK, "joints": ["cart"],
                                                                          "start": [0.0], "goal": [0.3],
                                                                          "via": {"point": [-0.2]}}))
    assert robot_lib.describe(held)["joints"] == {"cart": "learned", "arm": "held", "pole": "passive"}


def test_a_task_joint_the_file_does_not_actuate_is_refused_unless_robot_actuate_asks(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    task = {"joints": ["slider", "hinge"], "start": [0.0, 0.0], "goal": [0.5, 0.1], "via": {"point": [-0.3, 0.0]}}
    path = _config(tmp_path, _gym("inverted_double_pendulum"), task)
    refused(capsys, ["run", path], "task.joints: 'hinge' is not driven by an actuator of inverted_double_pendulum.xml "
                                   "(it stays passive); list it in robot.actuate to learn it", root=tmp_path)
    cfg = config_lib.load_config(_config(tmp_path, _gym("inverted_double_pendulum"), task, {"actuate": ["hinge"]}))
    assert robot_lib.spec(cfg.robot).joints == ("slider", "hinge") and robot_lib.build(cfg).nu == 2
    assert robot_lib.describe(cfg)["joints"]["hinge2"] == "passive"


# --- 3. force limits -------------------------------------------------------------------------------


def test_the_files_force_limits_are_kept_and_clipped_as_mujoco_clips_them(tmp_path):
    cfg = config_lib.load_config(_config(tmp_path, MODELS / "limits.xml", LIMITS_TASK), ["sim.kp=1e5", "sim.kd=0"])
    spec, model = robot_lib.spec(cfg.robot), robot_lib.build(cfg)
    assert spec.force_range == ((-30.0, 30.0), (-5.0, 5.0))  # min(ctrlrange, forcerange) x gear; the motor's
    assert spec.force_limit == ((-30.0, 30.0), (-2.0, 2.0))  # the hinge's own actuatorfrcrange is tighter
    np.testing.assert_array_equal(model.actuator_forcelimited, [1, 1])
    np.testing.assert_array_equal(model.actuator_forcerange, [[-30, 30], [-5, 5]])
    data = mujoco.MjData(model)
    data.ctrl[:] = 1e5 * np.array([1.0, -1.0])  # a 1 m / 1 rad error at kp 1e5: far beyond the limits
    mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qfrc_actuator[[0, 1]], [30.0, -2.0])
    pendulum = robot_lib.spec(config_lib.load_config(_config(tmp_path, _gym("inverted_double_pendulum"),
                                                             PENDULUM_TASK)).robot)
    assert pendulum.force_limit == ((-500.0, 500.0),)  # ctrlrange +-1 x gear 500


def test_actuators_report_peak_limit_and_saturation_and_warn():
    spec = robot_lib.spec({"model": str(MODELS / "limits.xml")})
    force = np.array([[10.0, 2.0], [-30.0, 1.0], [5.0, -2.0], [29.0, 0.5]])
    report = playback.actuators(spec, force)
    assert report["cart"] == {"peak_force": 30.0, "limit": 30.0, "saturated_fraction": 0.25, "unit": "N"}
    assert report["arm"]["saturated_fraction"] == 0.5 and report["arm"]["unit"] == "N m"
    lines = playback.warnings({"actuators": report})
    assert lines[0] == "joint 'cart' is at its force limit 30 N in 25.0 % of the final policy's physics steps"


# --- 4. gains and stability -------------------------------------------------------------------------


def test_default_gains_respect_the_limits_and_the_coupled_inertia():
    spec = robot_lib.spec({"model": str(_gym("swimmer"))})
    model = robot_lib.compiled_file(spec.xml)
    kp, kd = robot_lib.pd_gains(spec)
    assert np.all(kp <= 150 / actuation.ERROR_AT_LIMIT + 1e-9)  # +-150 N m motors
    inertia = actuation.mass_matrix(model, model.qpos0)
    dofs = list(spec.dof_index)
    k, d = np.zeros_like(inertia), np.zeros_like(inertia)
    k[dofs, dofs], d[dofs, dofs] = kp, kd
    fastest = np.max(np.real(np.linalg.eigvals(np.linalg.solve(inertia, k))))
    assert fastest <= actuation.BANDWIDTH**2 * (1 + 1e-9)  # the coupled system, not the diagonal
    assert np.max(np.real(np.linalg.eigvals(np.linalg.solve(inertia, d)))) <= 2 * np.sqrt(fastest) * (1 + 1e-9)
    # the diagonal alone would make the fastest coupled mode far faster
    k_diag = np.zeros_like(inertia)
    k_diag[dofs, dofs] = actuation.BANDWIDTH**2 * inertia[dofs, dofs]
    assert np.max(np.real(np.linalg.eigvals(np.linalg.solve(inertia, k_diag)))) > 4 * actuation.BANDWIDTH**2


@pytest.mark.parametrize("integrator", ["Euler", "implicitfast", "RK4"])
def test_the_stability_prediction_matches_mujoco_c(tmp_path, integrator, monkeypatch):
    """The cart and arm of limits.xml linearised at their start: MuJoCo C stays bounded 10 % below
    the predicted bound of the gains and blows up 10 % above it. Without its force limits (a
    saturating force bounds a divergence) and its passive pole: the check linearises at the start
    pose, and a light passive link that swings far from it can go unstable at gains the start pose
    allows (then a failed run names the joint that diverged first, see playback)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warnings (the divergence) to MUJOCO_LOG.TXT here
    xml = (MODELS / "limits.xml").read_text().replace('integrator="implicitfast"', f'integrator="{integrator}"')
    for limit in ('actuatorfrcrange="-2 2" ', 'ctrlrange="-15 15" forcerange="-20 20"', 'ctrlrange="-5 5"'):
        xml = xml.replace(limit, "")
    xml = re.sub(r'<body name="pole".*?</body>', "", xml, flags=re.S)
    path = tmp_path / "limits.xml"
    path.write_text(xml)
    spec = robot_lib.spec({"model": str(path)})
    gains = np.array([1e5, 20.0]), np.array([5.0, 0.5])  # the cart at about 200 rad/s, a 0.02 s step: unstable
    model = robot_lib.mj_model(spec, kp=gains[0], kd=gains[1], timestep=0.02)
    linear = actuation.Linearised(model, model.qpos0, spec.dof_index, *gains)
    bound = linear.stable_scale(0.02)
    assert 0 < bound < 0.5 and not linear.stable(0.02)
    for scale, stable in ((0.9 * bound, True), (1.1 * bound, False)):
        kp, kd = gains[0] * scale, gains[1] * np.sqrt(scale)
        m = robot_lib.mj_model(spec, kp=kp, kd=kd, timestep=0.02)
        data = mujoco.MjData(m)
        data.qpos[:] = [0.05, 0.05]
        for _ in range(500):
            mujoco.mj_step(m, data)
        bad = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
        diverged = any(data.warning[w].number for w in bad)  # MuJoCo then resets the state
        bounded = not diverged and np.all(np.isfinite(data.qpos)) and np.abs(data.qvel).max() < 100
        assert bounded == stable, (integrator, scale, bound, data.qpos)


def test_the_stability_check_looks_at_every_pose_of_the_task(tmp_path):
    task = {"joints": ["shoulder", "elbow"], "start": [0.0, 2.8], "goal": [0.5, 2.8], "via": {"point": [0.2, 0.0]}}
    path = _config(tmp_path, MODELS / "fold.xml", task, sim={"backend": "mjx", "n_substeps": 6, "kp": [2000, 300],
                                                             "kd": [5, 5]})
    cfg = config_lib.load_config(path)
    model = robot_lib.build(cfg)

    def grows(pose) -> bool:  # MuJoCo C, held by PD at the pose from a small push
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = pose, 0.01
        data.ctrl[:] = robot_lib.pd_control(-model.actuator_biasprm[:, 1], -model.actuator_biasprm[:, 2],
                                            np.asarray(pose), 0.0)
        for _ in range(300):
            mujoco.mj_step(model, data)
        bad = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
        return any(data.warning[w].number for w in bad) or np.abs(data.qvel).max() > 1.0  # MuJoCo resets a blow-up

    poses = robot_lib.task_poses(cfg)
    assert not grows(poses["start"]) and grows(poses["via"])  # stable folded, not stretched
    with pytest.raises(ConfigError, match=r"at the via pose, joint 'elbow' .* grows x39\.2\d per step"):
        robot_lib.check_stable(cfg, model)


def test_an_unstable_physics_step_is_refused_before_compiling_with_the_numbers(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    task = {"joints": ["motor1_rot", "motor2_rot"], "start": [0.0, 0.0], "goal": [0.5, -0.5],
            "via": {"point": [-0.3, 0.3]}}
    path = _config(tmp_path, _gym("swimmer"), task, sim={"backend": "mjx", "n_substeps": 1, "kp": 1500, "kd": 700})
    expected = ("sim: the PD loop diverges at the physics step 0.05 s (dmp.dt 0.05 s / 1 substeps; the file's "
                "option/timestep is 0.01 s): at the start pose, joint 'motor")
    line = refused(capsys, ["run", path], expected, root=tmp_path)
    substeps = int(line.split("sim.n_substeps >= ")[1].split(",")[0])
    cfg = config_lib.load_config(path, [f"sim.n_substeps={substeps}"])
    robot_lib.check_stable(cfg, robot_lib.build(cfg))  # the advice is stable
    short = config_lib.load_config(path, [f"sim.n_substeps={substeps - 1}"])
    with pytest.raises(ConfigError):
        robot_lib.check_stable(short, robot_lib.build(short))  # and the fewest that is


# --- 5. contacts --------------------------------------------------------------------------------


def test_contacts_robot_keeps_all_but_the_robots_self_collisions():
    spec = robot_lib.spec({"model": str(MODELS / "selfcollide.xml")})
    counts = {mode: sim_mjx.contact_pairs(robot_lib.mj_model(spec, timestep=0.01, contacts=mode))
              for mode in robot_lib.CONTACT_MODES}
    assert counts["model"]["capsule-capsule"] == 1  # link 1 against link 3 (MuJoCo drops adjacent ones)
    assert "capsule-capsule" not in counts["robot"] and counts["robot"]["box-plane"] == 1  # the box on the floor
    assert counts["robot"]["total"] == counts["model"]["total"] - 1 and counts["off"]["total"] == 0
    assert "capsule-capsule" not in counts["task"] and counts["task"]["box-plane"] == 1


REACHABLE_TASK = {"joints": ["j1", "j2"], "start": [0.0, 0.0], "goal": [0.5, 0.0], "via": {"point": [0.3, 0.2]}}


def _pairs(model) -> set[tuple[str, str]]:
    return {tuple(sorted((model.geom(a).name, model.geom(b).name)))
            for a, b, _ in sim_mjx.collision_driver.geom_pairs(model)}


def test_contacts_default_to_those_the_task_can_make(tmp_path):
    path = _config(tmp_path, MODELS / "reachable.xml", REACHABLE_TASK)
    cfg = config_lib.load_config(path)
    assert cfg.sim.contacts == "task"
    (lo, hi) = robot_lib.envelope(cfg)  # the task's points, widened by span / 4 + 0.25 rad
    assert np.allclose(lo, [-0.375, -0.3]) and np.allclose(hi, [0.875, 0.5])
    task = _pairs(robot_lib.build(cfg))
    everything = _pairs(robot_lib.build(config_lib.load_config(path, ["sim.contacts=robot"])))
    assert ("fore", "near_box") in task  # the forearm passes the near box
    assert ("ball", "floor") in task  # the environment's own contact at rest
    assert not any("far_box" in p for p in task) and any("far_box" in p for p in everything)  # out of reach
    assert not any("fore_mesh" in p for p in task) and ("far_box", "fore_mesh") in everything  # primitives preferred
    assert ("ball", "upper") not in task and ("ball", "upper") in everything  # the ball is out of reach
    assert task < everything
    assert not any("cup" in p or "cup_foot" in p for p in task)  # MJX has no cylinder-box: the cup collides no more
    assert ("base", "upper") in _pairs(robot_lib.build(config_lib.load_config(path, ["sim.contacts=model"])))
    assert ("base", "upper") not in everything  # the first link and the base it turns in
    choice = robot_lib.contact_choice(cfg)
    model = robot_lib.build(cfg)
    bodies = {tuple(sorted(model.geom_bodyid[[a, b]])) for a, b, _ in sim_mjx.collision_driver.geom_pairs(model)}
    assert choice["kept_body_pairs"] == len(bodies) and choice["meshes_not_colliding"] == 1
    assert choice["not_collidable_in_mjx"] == ["'cup' (its box-cylinder pair 'table'-'cup')"]


def test_a_movement_into_dropped_contacts_is_found(tmp_path):
    path = _config(tmp_path, MODELS / "reachable.xml", REACHABLE_TASK)
    cfg = config_lib.load_config(path)
    simulated = robot_lib.build(cfg)
    everything = robot_lib.build(config_lib.load_config(path, ["sim.contacts=robot"]))
    behind = simulated.qpos0.copy()
    behind[simulated.joint("j1").qposadr[0]] = np.pi  # the arm swung round into the far box
    assert contacts_lib.touched(everything, simulated, simulated.qpos0[None]) == []
    assert contacts_lib.touched(everything, simulated, np.stack([simulated.qpos0, behind])) == ["world–fore"]
    lines = playback.warnings({"seeds": [{"contacts_touched": []}, {"contacts_touched": ["world–fore"]}]})
    assert lines == ["the final movement touches 1 body pair(s) that MJX did not simulate touching (world–fore: "
                     "dropped by sim.contacts: task, or beyond the hulls sim.mesh_hull capped); set sim.contacts: "
                     "robot (and sim.mesh_hull: 0) to simulate them"]


def test_too_many_contact_pairs_are_refused_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spheres = "".join(f'<geom type="sphere" size="0.01" pos="{0.02 * i} 0 0"/>' for i in range(20))
    boxes = "".join(f'<geom type="box" size="0.01 0.01 0.01" pos="{0.1 * i} 1 0"/>' for i in range(15))
    (tmp_path / "many.xml").write_text(
        f'<mujoco><worldbody>{boxes}<body name="b"><joint name="j"/>{spheres}</body></worldbody>'
        '<actuator><motor joint="j"/></actuator></mujoco>')
    path = _config(tmp_path, tmp_path / "many.xml", {"joints": ["j"], "start": [0.0], "goal": [0.5],
                                                     "via": {"point": [0.2]}})
    cfg = config_lib.load_config(path)  # the task cannot reach the boxes: sim.contacts: task drops them
    assert sim_mjx.contact_pairs(robot_lib.build(cfg))["total"] == 0
    refused(capsys, ["run", path, "--set", "sim.contacts=robot"],
            "sim.contacts: MJX would check 300 geom pairs at every physics step "
                                   f"(box-sphere 300), more than the {sim_mjx.MAX_CONTACT_PAIRS}", root=tmp_path)


def test_sigterm_during_compilation_ends_the_process_within_seconds(tmp_path):
    path = _config(tmp_path, MODELS / "limits.xml", LIMITS_TASK)
    env = {"PYTHONPATH": ":".join(sys.path), "TSJAX_CACHE_DIR": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin"}
    argv = [sys.executable, "-m", "twospace_jax.cli", "run", str(path), "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    while not (seen and seen[-1].startswith("compiling ")) and proc.poll() is None:
        seen.append(proc.stderr.readline())
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert time.perf_counter() - t0 < 5, err
    assert proc.returncode == 130 and "interrupted before its first compiled call completed" in err, err


# --- 6. the picture and 3. the summary, from one short MJX run -----------------------------------------


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pendulum")
    path = _config(folder, _gym("inverted_double_pendulum"), PENDULUM_TASK,
                   dmp={"n_steps": 30, "dt": 0.05}, pi2={"n_updates": 3, "n_rollouts": 4})
    from twospace_jax import cli

    assert cli.main(["run", str(path), "--out", str(folder / "run"), "--quiet"]) == 0
    return folder / "run"


def test_a_run_stores_what_it_simulated(pendulum_run):
    import json

    summary = json.loads((pendulum_run / "summary.json").read_text())
    assert summary["robot"]["physics_step_s"] == pytest.approx(0.01) and summary["robot"]["n_substeps"] == 5
    assert summary["robot"]["joints"] == {"slider": "learned", "hinge": "passive", "hinge2": "passive"}
    assert summary["robot"]["contact_pairs"] == {"total": 0}
    assert summary["robot"]["contacts"]["mode"] == "task" and summary["contacts_touched"] == []
    slider = summary["actuators"]["slider"]
    assert slider["limit"] == 500.0 and 0 < slider["peak_force"] <= 500.0 + 1e-6 and slider["unit"] == "N"
    qpos = np.load(pendulum_run / "trajectories.npz")["final_qpos"][0]
    assert qpos.shape == (31, 3) and np.abs(qpos[:, 1]).max() > 0.1  # the passive poles swung (not held)


def test_render_draws_the_joints_as_simulated_and_frames_without_planes(pendulum_run):
    mv = render.movement(pendulum_run)
    assert mv.qpos is not None and mv.qpos.shape == (31, 3)
    data = mujoco.MjData(mv.model)
    render._pose(data, mv, 1.0, mv.q[20])
    np.testing.assert_allclose(data.qpos[1:], mv.qpos[20, 1:])  # the poles as simulated, not qpos0
    mujoco.mj_kinematics(mv.model, data)
    boxes = render._geom_boxes(mv.model, data)
    assert np.abs(boxes).max() < 10  # the floor plane (40 m, nominally infinite) is not framed
    assert render._one_colour(np.zeros((40, 40, 3), np.uint8))
    assert not render._one_colour(np.arange(40 * 40 * 3, dtype=np.uint8).reshape(40, 40, 3))


def test_render_refuses_frames_that_are_all_one_colour(pendulum_run, capsys, monkeypatch):
    monkeypatch.setattr(render, "frames", lambda *a, **k: (_ for _ in ()).throw(render.RenderError("one colour")))
    code, _, err = call(capsys, ["render", pendulum_run, "--out", pendulum_run / "x.gif"])
    assert code == 3 and "one colour" in err and not (pendulum_run / "x.gif").exists()


# --- 7. messages and units --------------------------------------------------------------------------


def test_set_null_restores_a_keys_default(tmp_path):
    path = _config(tmp_path, MODELS / "limits.xml", LIMITS_TASK, sim={"backend": "mjx", "n_substeps": 7})
    assert config_lib.load_config(path).sim.n_substeps == 7
    assert config_lib.load_config(path, ["sim.n_substeps=null"]).sim.n_substeps is None
    default = config_lib.load_config(path).pi2.noise  # the file sets none: its resolved default
    assert config_lib.load_config(path, ["pi2.noise=0.3"]).pi2.noise == 0.3
    assert config_lib.load_config(path, ["pi2.noise=null"]).pi2.noise == default


def test_a_free_joint_in_the_task_says_free_joint_and_a_slide_is_in_metres(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    task = {"joints": ["ball_free"], "start": [0.0], "goal": [0.5], "via": {"point": [0.2]}}
    refused(capsys, ["run", _config(tmp_path, MODELS / "planar2.xml", task)], "'ball_free' is a free joint",
            root=tmp_path)
    assert robot_lib.spec({"model": str(MODELS / "limits.xml")}).units() == ("m", "rad")


def test_a_joint_space_task_needs_no_site(tmp_path):
    task = {"joints": ["motor1_rot"], "start": [0.0], "goal": [0.5], "via": {"point": [0.2]}}
    cfg = config_lib.load_config(_config(tmp_path, _gym("swimmer"), task))  # swimmer.xml has no site
    assert robot_lib.spec(cfg.robot).site == ""
    with pytest.raises(ConfigError, match="robot.site: expected the end-effector site or body of swimmer.xml"):
        config_lib.load_config(_config(tmp_path, _gym("swimmer"), {**task, "via": {"point": [0, 0, 0],
                                                                                  "space": "task"}}))


def test_a_copied_run_folder_keeps_its_robot(pendulum_run, tmp_path, capsys):
    import shutil

    saved = yaml.safe_load((pendulum_run / "config.yaml").read_text())
    assert saved["robot"] == "robot/inverted_double_pendulum.xml"  # the copy, relative to the folder
    copied = tmp_path / "elsewhere"
    shutil.copytree(pendulum_run, copied)
    shutil.rmtree(pendulum_run / "robot")  # the original folder's copy is gone: only the moved one is left
    try:
        assert render.movement(copied).model.nq == 3
        code, out, err = call(capsys, ["export", copied])
        assert code == 0 and (copied / "export.json").is_file(), err
        cfg = config_lib.load_config(copied / "config.yaml")
        assert cfg.robot.model == str(copied / "robot" / "inverted_double_pendulum.xml")
        code, out, err = call(capsys, ["resume", copied])  # finished: said so, nothing changed
        assert code == 0 and "already finished" in out + err, err
        code, out, err = call(capsys, ["eval", copied, "--set", "task.goal=[0.4]", "--out", tmp_path / "replay"])
        assert code == 0 and (tmp_path / "replay" / "summary.json").is_file(), err
    finally:
        shutil.copytree(copied / "robot", pendulum_run / "robot")


def test_an_unreachable_task_space_via_point_is_refused_and_a_marginal_one_warned(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    task = {"joints": ["joint0", "joint1"], "start": [0.0, 0.5], "goal": [1.5, 1.5],
            "via": {"point": [0.5, 0.0, 0.01], "space": "task"}}
    path = _config(tmp_path, _gym("reacher"), task, {"site": "fingertip"})
    refused(capsys, ["run", path], "task.via.point: [0.5, 0.0, 0.01] is 0.482 m from the nearest point the site "
                                   "'tsjax_ee' reaches (at most 0.21 m from joint0's axis", root=tmp_path)
    from twospace_jax import reach

    assert reach.check(config_lib.load_config(path, ["task.via.point=[0.0, 0.12, 0.01]"])) is None
    marginal = reach.check(config_lib.load_config(path, ["task.via.point=[0.0, 0.212, 0.01]"]))
    assert marginal.endswith(": marginal") and "0.002 m" in marginal


def test_a_diverging_playback_names_the_joint_in_the_failure_line(tmp_path, monkeypatch):
    """The final policy played back in MuJoCo C: an unlimited, far too stiff PD on the light pole
    (robot.actuate) blows up, MuJoCo names the joint, and a run whose roll-outs all failed says so."""
    from twospace_jax import summary

    monkeypatch.chdir(tmp_path)  # MuJoCo logs the divergence to MUJOCO_LOG.TXT here
    task = {"joints": ["pole"], "start": [0.0], "goal": [0.5], "via": {"point": [0.2], "time": 1.0}}
    path = _config(tmp_path, MODELS / "limits.xml", task, {"actuate": ["pole"]},
                   sim={"backend": "kinematic", "n_substeps": 1, "kp": [10, 10, 1e6], "kd": 0},
                   dmp={"n_steps": 20, "dt": 0.1})
    problem = problem_lib.prepare(config_lib.load_config(path))
    played = playback.play(problem, np.asarray(problem.weights), problem.basis)
    assert played.diverged is not None and played.diverged.joint == "pole", played.diverged
    assert played.force.shape == (played.diverged.step, 3) and np.isnan(played.qpos[-1]).all()
    line = summary.status_line(problem.config, {"status": "all_failed", "diverged": played.diverged._asdict(),
                                                "robot": {"physics_step_s": 0.1}})
    assert f"played back in MuJoCo C, joint 'pole' diverged first, at t = {played.diverged.time:.4g} s" in line


def test_an_overwrite_from_the_folders_own_config_plays_back_after_the_folder_is_replaced(pendulum_run, tmp_path,
                                                                                       capsys):
    """``tsjax run RUN/config.yaml --out RUN --overwrite``: the config and the robot it names are in the
    folder being replaced; the new run is staged beside it, replaces it at its first checkpoint, and
    plays its final policy back in MuJoCo C after that, from the new folder's copy of the robot."""
    import json
    import shutil

    run = tmp_path / "run"
    shutil.copytree(pendulum_run, run)
    code, _, err = call(capsys, ["run", run / "config.yaml", "--out", run, "--overwrite", "--quiet"])
    assert code == 0, err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["robot"]["joints"] == {"slider": "learned", "hinge": "passive", "hinge2": "passive"}
    assert "actuators" in summary and (run / "robot" / "inverted_double_pendulum.xml").is_file()
    assert not [p.name for p in tmp_path.iterdir() if p.name != "run"]  # no staged folder left beside it
