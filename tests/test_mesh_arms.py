"""Mesh arms in MJX (issue 37): the robot's fixed base is the robot's, a pair's price is known
before compiling, and mesh hulls are capped for MJX while the play-back checks the full meshes.

tests/models/mounted.xml is a small model of our own; gymnasium's pusher is used as the installed
package ships it. dm_control's Kinova Jaco, gymnasium-robotics' Franka kitchen and robosuite's
UR5e are optional test dependencies (``pip install dm_control gymnasium-robotics``; robosuite
with ``--no-deps``, only its model files are read): each of their tests runs where the package's
files are installed and is skipped otherwise. Host code only: nothing is compiled for MJX here.
"""

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml
from scipy.spatial import ConvexHull

from twospace_jax import config as config_lib
from twospace_jax import contacts as contacts_lib
from twospace_jax import playback
from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError
from twospace_jax.sim import mjx as sim_mjx

MODELS = Path(__file__).parent / "models"


def _asset(package: str, *parts: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is None:
        pytest.skip(f"{package} is an optional test dependency (pip install {package})")
    return Path(spec.submodule_search_locations[0]).joinpath(*parts)


def _robot(path: Path, joints=(), actuate=()) -> tuple[robot_lib.RobotSpec, list[str]]:
    spec = robot_lib.spec({"model": str(path), "joints": list(joints), "actuate": list(actuate)})
    s = mujoco.MjSpec.from_file(spec.xml)
    contacts_lib.name_bodies(s)
    return spec, [b.name for b in contacts_lib.robot_bodies(s, spec.joints)]


def _pairs(model) -> set[tuple[str, str]]:
    return {tuple(sorted((model.geom(a).name, model.geom(b).name)))
            for a, b, _ in sim_mjx.collision_driver.geom_pairs(model)}


def _config(folder: Path, model, task: dict, robot: dict | None = None, *overrides: str):
    raw = {"robot": {"model": str(model), **(robot or {})}, "sim": {"backend": "mjx"},
           "demo": {"kind": "minimum_jerk"}, "task": task}
    path = folder / "task.yaml"
    path.write_text(yaml.safe_dump(raw))
    return config_lib.load_config(path, list(overrides))


# --- 1. the robot is its kinematic tree, its fixed base included ---------------------------------


def test_the_fixed_base_is_the_robots_and_a_table_beside_it_the_environments():
    spec, robot = _robot(MODELS / "mounted.xml")
    # the pedestal (the world's child on the path to j1, no joint), the base on it and its welded cover
    assert robot == ["pedestal", "base", "cover", "upper", "fore"]
    pairs = {mode: _pairs(robot_lib.mj_model(spec, timestep=0.01, contacts=mode)) for mode in robot_lib.CONTACT_MODES}
    assert ("base", "fore") in pairs["model"] and ("fore", "pedestal") in pairs["model"]  # the file collides them
    for mode in ("robot", "task"):  # self-collisions: the forearm folding back over its own base
        assert not any({"base", "pedestal"} & set(p) and {"upper", "fore"} & set(p) for p in pairs[mode]), mode
        assert ("fore", "table") in pairs[mode]  # the table beside the arm stays the environment
        assert {("base", "cube"), ("cube", "pedestal"), ("cube", "fore")} <= pairs[mode]  # a pushed cube's, all
    assert pairs["off"] == set()


def test_an_arm_whose_first_link_turns_in_the_world_has_no_base_and_keeps_its_pairs(tmp_path):
    joints = ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint",
              "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint"]
    pusher = _asset("gymnasium", "envs", "mujoco", "assets", "pusher.xml")
    spec, robot = _robot(pusher)
    model = mujoco.MjModel.from_xml_path(str(pusher))
    moved = [model.body(b).name for b in range(1, model.nbody) if model.body_weldid[b] != 0
             and model.body(model.body_weldid[b]).name not in ("object", "goal")]
    assert robot == moved and "object" not in robot  # the PD joints' bodies alone, as before
    cfg = _config(tmp_path, pusher, {"joints": joints, "start": [0.0, 0.0, 0.0, -0.5, 0.0, -0.5, 0.0],
                                     "goal": [0.8, 0.6, 0.5, -1.2, 0.5, -0.3, 0.5],
                                     "via": {"point": [0.2, 0.9, -0.3, -1.6, -0.4, -0.8, 0.2]}})
    # the kept pairs of docs/own-robot.md's measurement: the arm over the table, the object on it
    assert sim_mjx.contact_pairs(robot_lib.build(cfg)) == {"total": 7, "capsule-plane": 3, "capsule-cylinder": 3,
                                                          "cylinder-plane": 1}


JACO = [f"joint_{i}" for i in range(1, 7)]
JACO_TASK = {"joints": JACO, "start": [0.0, 3.14, 3.14, 0.0, 0.0, 0.0], "goal": [0.8, 2.6, 3.6, 0.5, 0.5, 0.5],
             "via": {"point": [0.4, 2.2, 4.0, -0.5, 1.0, 0.3]}}


def test_dm_controls_jaco_keeps_no_pair_with_its_own_mesh_base(tmp_path):
    jaco = _asset("dm_control", "third_party", "kinova", "jaco_arm.xml")
    _, robot = _robot(jaco, actuate=JACO)
    assert robot[0] == "b_base" and len(robot) == 7
    cfg = _config(tmp_path, jaco, JACO_TASK, {"actuate": JACO})
    assert sim_mjx.contact_pairs(robot_lib.build(cfg)) == {"total": 0}  # was ring_2 - base (cylinder-mesh)


UR5E = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
UR5E_TASK = {"joints": UR5E, "start": [0.0, -1.57, 1.57, -1.57, -1.57, 0.0], "goal": [0.8, -1.2, 1.2, -1.2, -1.2, 0.5],
             "via": {"point": [0.4, -1.9, 1.9, -1.0, -1.9, 0.3]}}


def test_robosuites_ur5e_keeps_no_mesh_pair_with_its_own_base(tmp_path):
    ur5e = _asset("robosuite", "models", "assets", "robots", "ur5e", "robot.xml")
    _, robot = _robot(ur5e)
    assert robot[:3] == ["base", "fixed_base_link", "shoulder_link"]
    cfg = _config(tmp_path, ur5e, UR5E_TASK)
    model = robot_lib.build(cfg)
    assert sim_mjx.contact_pairs(model) == {"total": 0}  # was base_col - upperarm_col, mesh-mesh (212 x 998)
    full = robot_lib.mj_model(robot_lib.spec(cfg.robot), timestep=0.002, contacts="model")
    assert ("base_col", "upperarm_col") in _pairs(full)  # the file does collide them


def test_the_kitchen_frankas_pedestal_and_link0_are_the_robots_the_kitchen_is_not(tmp_path):
    kitchen = _asset("gymnasium_robotics", "envs", "assets", "kitchen_franka", "kitchen_assets",
                     "kitchen_env_model.xml")
    _, robot = _robot(kitchen)
    assert robot[1:3] == ["panda0_link0", "panda0_link1"] and robot[0].startswith("tsjax_body")  # the unnamed stand
    assert not {"desk", "counters1", "kettle", "microwave"} & set(robot)


# --- 2. a pair's price by its kind --------------------------------------------------------------


def test_a_pair_is_priced_by_its_kind_and_a_mesh_by_its_hull():
    spec = robot_lib.spec({"model": str(MODELS / "mounted.xml")})
    model = robot_lib.mj_model(spec, timestep=0.01, contacts="model")
    price = {(model.geom(a).name, model.geom(b).name): sim_mjx.pair_us(model, a, b)
             for a, b, _ in sim_mjx.collision_driver.geom_pairs(model)}
    assert price[("floor", "cube")] == sim_mjx.PAIR_US["box-plane"]
    assert price[("base", "fore")] == pytest.approx(sim_mjx.MESH_PAIR_US["mesh-mesh"][8])  # two 8-vertex hulls
    assert price[("pedestal", "fore")] < price[("base", "fore")]  # a primitive is cheaper than a mesh
    total = sim_mjx.pair_price(model)
    assert total["pairs_us"] == pytest.approx(sum(price.values()))
    assert total["step_us"] == pytest.approx(sim_mjx.step_us(model)) and model.nv == 8
    assert sim_mjx.STEP_US[6] < total["step_us"] < sim_mjx.STEP_US[12]
    assert "'base'-'fore' (mesh-mesh, hulls 8 x 8)" in " ".join(total["dearest"])


def test_a_mesh_pair_is_priced_at_the_geometric_mean_of_its_hulls(tmp_path):
    small, large = (" ".join(f"{x:.5f}" for x in _sphere(n).ravel()) for n in (8, 32))
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><asset><mesh name="small" vertex="{small}"/><mesh name="large" vertex="{large}"/></asset>'
        '<worldbody><geom type="mesh" mesh="small"/><body><freejoint/><geom type="mesh" mesh="large"/></body>'
        '</worldbody></mujoco>')
    assert [sim_mjx.hull_vertices(model, g) for g in (0, 1)] == [8, 32]
    assert sim_mjx.pair_us(model, 0, 1) == pytest.approx(sim_mjx.MESH_PAIR_US["mesh-mesh"][16])  # sqrt(8 x 32)


def test_a_mesh_pair_grows_with_its_hulls():
    table = sim_mjx.MESH_PAIR_US["mesh-mesh"]
    sizes = sorted(table)
    assert all(table[a] < table[b] for a, b in zip(sizes, sizes[1:]))  # as measured
    mid = (sizes[0] * sizes[1]) ** 0.5
    assert table[sizes[0]] < sim_mjx._interpolated(table, mid) < table[sizes[1]]
    beyond = sim_mjx._interpolated(table, 4 * sizes[-1])  # extrapolated along the last segment
    assert beyond > table[sizes[-1]] * (table[sizes[-1]] / table[sizes[-2]])


def test_pairs_dearer_than_the_bound_are_said_before_compiling_with_the_way_out(tmp_path):
    ur5e = _asset("robosuite", "models", "assets", "robots", "ur5e", "robot.xml")
    spec = robot_lib.spec({"model": str(ur5e)})
    model = robot_lib.mj_model(spec, timestep=0.002, contacts="model")  # every self-collision of the file
    note = sim_mjx.cost_note(model)
    assert note.startswith(f"sim.contacts: the {sim_mjx.contact_pairs(model)['total']} geom pair(s) MJX checks cost")
    assert "(mesh-mesh, hulls " in note and "sim.mesh_hull" in note and "sim.contacts: task or off" in note
    assert sim_mjx.pair_price(model)["ratio"] > sim_mjx.COST_BOUND
    capped = robot_lib.mj_model(spec, timestep=0.002, contacts="model", mesh_hull=8)
    assert sim_mjx.pair_price(capped)["pairs_us"] < sim_mjx.pair_price(model)["pairs_us"] / 100
    cfg = _config(tmp_path, ur5e, UR5E_TASK)
    assert sim_mjx.cost_note(robot_lib.build(cfg)) is None  # on defaults: no pair


# --- 3. hulls capped for MJX, the play-back on the full meshes ----------------------------------


def test_mesh_hulls_are_capped_for_mjx_and_the_masses_stay(tmp_path):
    jaco = _asset("dm_control", "third_party", "kinova", "jaco_arm.xml")
    spec = robot_lib.spec({"model": str(jaco), "actuate": JACO})
    full = robot_lib.mj_model(spec, timestep=0.002, contacts="model")
    capped = robot_lib.mj_model(spec, timestep=0.002, contacts="model", mesh_hull=robot_lib.MESH_HULL)
    meshes = [g for g in range(full.ngeom) if full.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert min(sim_mjx.hull_vertices(full, g) for g in meshes) > robot_lib.MESH_HULL  # 130 ... 230
    assert all(sim_mjx.hull_vertices(capped, g) == robot_lib.MESH_HULL for g in meshes)
    assert np.array_equal(full.body_mass, capped.body_mass) and np.allclose(full.body_inertia, capped.body_inertia)
    cfg = _config(tmp_path, jaco, JACO_TASK, {"actuate": JACO}, "sim.contacts=model")
    assert cfg.sim.mesh_hull == robot_lib.MESH_HULL  # the default
    line = robot_lib.hull_line(robot_lib.build(cfg), cfg.sim.mesh_hull)
    assert line.startswith(f"meshes: 5 collide in MJX as convex hulls of at most {robot_lib.MESH_HULL} vertices")
    own = _config(tmp_path, jaco, JACO_TASK, {"actuate": JACO}, "sim.contacts=model", "sim.mesh_hull=0")
    assert "the file's own hulls" in robot_lib.hull_line(robot_lib.build(own), 0)
    assert robot_lib.hull_line(robot_lib.build(_config(tmp_path, jaco, JACO_TASK, {"actuate": JACO})), 32) is None
    with pytest.raises(ConfigError, match=r"^sim.mesh_hull: expected 0 \(the file's own hulls\) or at least 4"):
        _config(tmp_path, jaco, JACO_TASK, {"actuate": JACO}, "sim.mesh_hull=3")


def test_a_penetration_beyond_the_capped_hull_is_found_on_the_full_mesh(tmp_path):
    points = _sphere(200)
    faces = " ".join(str(i) for i in ConvexHull(points).simplices.ravel())
    ball = " ".join(f"{x:.5f}" for x in points.ravel())
    (tmp_path / "ball.xml").write_text(
        f'<mujoco><option timestep="0.01"/><asset><mesh name="ball" vertex="{ball}" face="{faces}"/>'
        f'<mesh name="cloud" vertex="{ball}"/></asset><worldbody>'
        '<geom name="wall" type="mesh" mesh="ball" pos="0.5 0 0" contype="2" conaffinity="2"/>'
        '<body name="arm"><joint name="j" type="slide" axis="1 0 0"/>'
        '<geom name="ball" type="mesh" mesh="ball" contype="2" conaffinity="2"/>'
        '<geom name="cloud" type="mesh" mesh="cloud" pos="0 0 -1"/></body></worldbody>'
        '<actuator><motor joint="j"/></actuator></mujoco>')
    cfg = _config(tmp_path, tmp_path / "ball.xml", {"joints": ["j"], "start": [0.0], "goal": [0.2],
                                                    "via": {"point": [0.1]}}, None, "sim.contacts=model",
                  "sim.mesh_hull=4")
    everything, simulated = playback._with_and_without_dropped(cfg)
    ball, cloud = (everything.geom(name).id for name in ("ball", "cloud"))
    assert sim_mjx.hull_vertices(everything, ball) == 200 and sim_mjx.hull_vertices(simulated, ball) == 4
    assert sim_mjx.hull_vertices(simulated, cloud) == 200  # a point cloud's faces are its hull: its mass too
    for key in ("body_mass", "body_inertia", "body_ipos", "geom_pos"):
        assert np.allclose(getattr(everything, key), getattr(simulated, key)), key  # the file's dynamics
    front = _front(everything, ball)
    assert _front(simulated, ball) < front - 0.006  # the 4-vertex hull stays 6 mm behind the ball's front
    touching = simulated.qpos0 + (0.5 - 2 * front + 0.003)  # the full balls 3 mm into each other, the capped not
    assert contacts_lib.touched(everything, simulated, simulated.qpos0[None]) == []
    assert contacts_lib.touched(everything, simulated, touching[None]) == ["world–arm"]


def _front(model, geom: int) -> float:
    """How far the hull of a mesh geom reaches along +x from the geom's frame (unrotated here)."""
    mesh = model.geom_dataid[geom]
    adr, n = model.mesh_graphadr[mesh], model.mesh_graph[model.mesh_graphadr[mesh]]
    ids = model.mesh_graph[adr + 2 + n: adr + 2 + 2 * n]
    return float((model.mesh_vert[model.mesh_vertadr[mesh] + ids][:, 0] + model.geom_pos[geom][0]).max())


def _sphere(n: int) -> np.ndarray:
    """[n, 3] points on a sphere of radius 0.1 m (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z, phi = 1 - 2 * i / n, np.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z ** 2)
    return 0.1 * np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)
