"""Static robot descriptions and their MuJoCo models.

A :class:`RobotSpec` is plain hashable data (names, joint ranges, default PD gains, qpos/qvel
addresses) so it can be a static argument or a config value; :func:`mj_model` turns it into a
``mujoco.MjModel`` with the gains and time step a run asks for. The shipped MJCF files live in
``twospace_jax/robots``; where each number in them comes from is written in the files.

The shipped models have no contacts and no joint-limit constraints (so MJX never runs its
constraint solver); :attr:`RobotSpec.ranges` are the joint ranges that references are clipped to
instead. Every joint has one PD actuator, in joint order, with

    force = kp * (q_ref - q) + kd * (qd_ref - qd)

implemented as a ``general`` actuator with gain 1, bias ``(0, -kp, -kd)`` and control
``kp * q_ref + kd * qd_ref`` (see :func:`twospace_jax.sim.mjx.rollout`).

A user's MJCF file (:func:`from_file`) is used as it comes: its own actuators are replaced by such
PD actuators (built with ``mujoco.MjSpec``, the file is never edited) on the joints they drove
(plus ``robot.actuate``), keeping their force limits; every other joint stays passive (simulated,
not held), the physics step is the file's own ``option/timestep`` unless ``sim.n_substeps`` is
given (:func:`n_substeps`), and its joint limits and contacts are kept unless
``sim.limits`` / ``sim.contacts`` say ``off``. Its joints are found by address (``jnt_qposadr``,
``jnt_dofadr``), not by the shipped models' "joint i == qpos i == actuator i".
"""

from __future__ import annotations

import functools
import math
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from twospace_jax import actuation
from twospace_jax import contacts as contacts_lib
from twospace_jax.errors import ConfigError

ROBOTS_DIR = pathlib.Path(__file__).parent / "robots"

Gain = float | tuple[float, ...]


@dataclass(frozen=True)
class RobotSpec:
    """A robot arm: its MJCF file, PD-driven joints, joint ranges and default PD gains.

    ``kp``/``kd`` are a float (same gain for every joint) or one value per joint; units are
    N m/rad and N m s/rad for hinges, N/m and N s/m for slides. The fields after ``kd`` describe
    a user's model (:func:`from_file`); their defaults are those of the shipped models, whose
    joint i is qpos i, qvel i and actuator i and whose qpos0 is 0.
    """

    name: str
    xml: str  # a file name in ROBOTS_DIR, or an absolute path
    joints: tuple[str, ...]  # the PD-driven joints (shipped: chain order)
    ranges: tuple[tuple[float, float], ...]
    site: str = "ee"
    kp: Gain | None = 5.0  # None: a user's robot's default gains, see actuation.default_gains
    kd: Gain | None = 0.3
    user: bool = False  # a user's MJCF: actuators replaced through mujoco.MjSpec
    qpos_index: tuple[int, ...] = ()  # jnt_qposadr of each joint (empty: joint i is qpos i)
    dof_index: tuple[int, ...] = ()  # jnt_dofadr of each joint (empty: joint i is qvel i)
    qpos0: tuple[float, ...] = ()  # the model's qpos0 at the joints (empty: zeros)
    site_body: str = ""  # a body named as robot.site: a site is added at its origin
    timestep: float = 0.0  # the file's option/timestep [s] (0: a shipped robot, see n_substeps)
    # (lo, hi) force of each joint's PD actuator: the file's actuators' limits (+-inf: none).
    force_range: tuple[tuple[float, float], ...] = ()
    force_limit: tuple[tuple[float, float], ...] = ()  # what reaches the joint (actuatorfrcrange too)
    passive: tuple[tuple[str, str], ...] = ()  # (name, type) of every other joint: simulated, not driven
    kinds: tuple[str, ...] = ()  # hinge | slide of each joint

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def path(self) -> pathlib.Path:
        return ROBOTS_DIR / self.xml

    def lower(self) -> np.ndarray:
        """[J] lower joint limits."""
        return np.array([r[0] for r in self.ranges])

    def upper(self) -> np.ndarray:
        """[J] upper joint limits."""
        return np.array([r[1] for r in self.ranges])

    def units(self) -> tuple[str, ...]:
        """Per joint: ``m`` for a slide, ``rad`` for a hinge."""
        return tuple("m" if k == "slide" else "rad" for k in self.kinds)


ROBOTS: dict[str, RobotSpec] = {
    # NAO H25 V3.3/V4 right arm; ranges from Aldebaran's "Joints V4.0" page, mirrored for the right
    # arm (the paper's start/goal/via-point fit these and not the V3.2 / V5 RShoulderRoll range).
    # One gain for all joints works because the reflected rotor inertia (armature 2e-3 kg m^2)
    # dominates: natural frequency sqrt(kp/I) ~ 20-50 rad/s, damping ratio ~0.7-1.5.
    "nao": RobotSpec(
        name="nao",
        xml="nao.xml",
        joints=("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw"),
        ranges=(
            (-2.0857, 2.0857),
            (-1.3265, 0.3142),
            (-2.0857, 2.0857),
            (0.0349, 1.5446),
            (-1.8238, 1.8238),
        ),
        kp=5.0,
        kd=0.3,
        kinds=("hinge",) * 5,
    ),
    # SCARA: gains chosen per joint for ~30 rad/s closed-loop bandwidth, critically damped, given
    # each joint's largest effective inertia (arm stretched): 1.37 kg m^2, 0.23 kg m^2, 2.0 kg,
    # 0.0103 kg m^2  ->  kp = I w^2, kd = 2 I w.
    "scara": RobotSpec(
        name="scara",
        xml="scara.xml",
        joints=("j1", "j2", "j3", "j4"),
        ranges=((-2.5, 2.5), (-2.5, 2.5), (0.0, 0.2), (-np.pi, np.pi)),
        kp=(1200.0, 200.0, 1800.0, 9.0),
        kd=(80.0, 14.0, 120.0, 0.6),
        kinds=("hinge", "hinge", "slide", "hinge"),
    ),
}


LIMIT_MODES = ("model", "off")  # sim.limits: as the model has them, or turned off
# sim.contacts: those the task can make (default, see twospace_jax.contacts), all of the model's pairs
# but the robot's self-collisions (its kinematic tree, base included), all of them, or none. The shipped
# models have no contacts: every mode is the same for them.
CONTACT_MODES = ("task", "robot", "model", "off")
# sim.mesh_hull: the most vertices of a mesh's convex hull that MJX collides (MuJoCo's maxhullvert;
# 0: the file's own hulls). MJX's mesh-mesh cost grows about as the hull's vertices to the power 2.4
# (every edge against every edge; benchmarks/contact_pairs.py): 187 µs a pair, physics step and
# roll-out at 16 vertices, 1.1 ms at 32; a 16-vertex hull keeps about 80 % of a link's hull volume
# (docs/own-robot.md, "What a pair costs").
MESH_HULL = 16
# Keys of a config's robot mapping besides ``model`` (see :func:`from_file`).
OPTIONS = ("joints", "site", "kp", "kd", "ranges", "actuate")
ADDED_SITE = "tsjax_ee"  # the site added at a body named as robot.site
SITE_SENSOR = "tsjax_site"  # build(site_sensor=True): the site's framepos sensor
_LEARNABLE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
JOINT_TYPES = {i: mujoco.mjtJoint(i).name[len("mjJNT_"):].lower() for i in range(4)}  # free, ball, slide, hinge


def spec(value, base_dir: str = ".") -> RobotSpec:
    """The robot a config's ``robot`` value describes: a shipped robot's name, an MJCF file
    (relative to ``base_dir``), or a mapping (or ``config.RobotConfig``) of ``model`` and the
    :data:`OPTIONS` of :func:`from_file`. ConfigError naming the key otherwise."""
    if isinstance(value, str):
        value = {"model": value}
    elif not isinstance(value, Mapping):
        value = {key: getattr(value, key, None) for key in ("model",) + OPTIONS}
    unknown = sorted(set(value) - {"model", *OPTIONS})
    if unknown:
        raise ConfigError(f"robot.{unknown[0]}: unknown key; expected one of {sorted(('model',) + OPTIONS)}")
    model = value.get("model")
    options = {k: value[k] for k in OPTIONS if value.get(k) not in (None, (), [])}
    if model in ROBOTS:
        if options:
            raise ConfigError(f"robot.{next(iter(options))}: only for a robot given as an MJCF file, "
                              f"not the shipped {model!r}")
        return ROBOTS[model]
    if not isinstance(model, str) or not model:
        raise ConfigError(f"robot: expected one of {sorted(ROBOTS)} or an MJCF file, got {model!r}")
    return from_file(model, base_dir, **options)


def from_file(file: str, base_dir: str = ".", joints: Sequence[str] = (), site: str | None = None,
              kp: Gain | Sequence[float] | None = None, kd: Gain | Sequence[float] | None = None,
              ranges: Sequence[Sequence[float]] = (), actuate: Sequence[str] = ()) -> RobotSpec:
    """A user's MJCF robot (``file`` relative to ``base_dir``); ConfigError naming the key or file.

    The PD-driven joints are those the file's own actuators drive plus ``actuate`` (joints the
    file leaves passive that the config asks to drive); every other joint stays passive.
    ``joints``: which of them come first (the order of per-joint values); the rest follow in model
    order. ``site``: the end-effector site, or a body (a site is added at its origin); default
    ``ee`` or the only site. ``kp``/``kd``: one gain or one per joint (default:
    :func:`twospace_jax.actuation.default_gains` at the task's start pose, see :func:`pd_gains`).
    ``ranges``: one [lo, hi] per joint; default the model's ``jnt_range`` where limited, else
    unbounded. The PD actuators keep the force limits of the file's actuators.
    """
    path = pathlib.Path(file)
    if not path.is_absolute():
        path = pathlib.Path(base_dir) / path
    if not path.is_file():
        raise ConfigError(f"robot: expected one of {sorted(ROBOTS)} or an MJCF file, got {file!r} (no such file)")
    tuples = lambda v: None if v is None else tuple(float(x) for x in np.atleast_1d(v))  # noqa: E731
    return _from_file(str(path.resolve()), path.stat().st_mtime_ns, tuple(joints), site, tuples(kp), tuples(kd),
                      tuple(tuple(float(x) for x in r) for r in ranges), tuple(actuate))


@functools.lru_cache(maxsize=16)
def _from_file(path: str, mtime_ns: int, joints, site, kp, kd, ranges, actuate) -> RobotSpec:
    """from_file's work, cached: configs are validated often (every ``dataclasses.replace``)."""
    model = compiled_file(path, mtime_ns)
    ids = _pd_joints(model, joints, actuate, path)
    site_name, site_body = _site(model, site, path)
    names = tuple(model.joint(i).name for i in ids)
    for key, value in (("robot.kp", kp), ("robot.kd", kd)):
        if value is not None and len(value) not in (1, len(ids)):
            raise ConfigError(f"{key}: expected one gain or {len(ids)} (one per joint {list(names)}), "
                              f"got {list(value)}")
    single = lambda v: v if v is None or len(v) != 1 else v[0]  # noqa: E731
    pairs = lambda a: tuple((float(lo), float(hi)) for lo, hi in a)  # noqa: E731
    passive = tuple((model.joint(j).name or f"#{j}", JOINT_TYPES[int(model.jnt_type[j])])
                    for j in range(model.njnt) if j not in ids)
    return RobotSpec(
        name=pathlib.Path(path).stem, xml=path, joints=names, ranges=_ranges(model, ids, ranges, names),
        site=site_name, kp=single(kp), kd=single(kd), user=True,
        qpos_index=tuple(int(model.jnt_qposadr[i]) for i in ids),
        dof_index=tuple(int(model.jnt_dofadr[i]) for i in ids),
        qpos0=tuple(float(model.qpos0[model.jnt_qposadr[i]]) for i in ids), site_body=site_body,
        timestep=float(model.opt.timestep), force_range=pairs(actuation.actuator_limits(model, ids)),
        force_limit=pairs(actuation.force_limits(model, ids)), passive=passive,
        kinds=tuple(JOINT_TYPES[int(model.jnt_type[i])] for i in ids),
    )


@functools.lru_cache(maxsize=16)
def compiled_file(path: str, mtime_ns: int = 0) -> mujoco.MjModel:
    """The user's file compiled as it is (cached by path and modification time: do not edit the
    result); ConfigError naming the file if it is not valid MJCF."""
    del mtime_ns  # part of the cache key only: an edited file is read again
    try:
        return mujoco.MjSpec.from_file(path).compile()
    except (ValueError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not a valid MJCF model ({' '.join(str(err).split())})") from None


def _pd_joints(model: mujoco.MjModel, joints, actuate, path: str) -> list[int]:
    """Ids of the PD-driven joints: the hinges and slides the file's actuators drive and those of
    ``actuate``; ``joints`` (each one of them) first, then the others in model order."""
    names = [model.joint(i).name for i in range(model.njnt)]
    for key, given in (("robot.joints", joints), ("robot.actuate", actuate)):
        if isinstance(given, str) or len(set(given)) != len(given):
            raise ConfigError(f"{key}: expected distinct joint names of {path}, got {given!r}")
        for name in given:
            if name not in names:
                raise ConfigError(f"{key}: expected joints of {path} {names}, got {name!r}")
            kind = int(model.jnt_type[names.index(name)])
            if kind not in _LEARNABLE:
                raise ConfigError(f"{key}: {name!r} is a {JOINT_TYPES[kind]} joint; only hinge and slide "
                                  "joints can be driven and learned")
    driven = set(actuation.driven_joints(model)) | {names.index(n) for n in actuate}
    for name in joints:
        if names.index(name) not in driven:
            raise ConfigError(f"robot.joints: {name!r} is not driven by an actuator of {path} (it stays passive); "
                              f"list it in robot.actuate to drive it by PD")
    ids = [names.index(n) for n in joints]
    ids += sorted(driven - set(ids))
    if any(not names[i] for i in ids):
        raise ConfigError(f"robot: {path} drives an unnamed joint; give it a name")
    return ids


def _site(model: mujoco.MjModel, site: str | None, path: str) -> tuple[str, str]:
    """(site name or '' for none, body to add it to or ''): robot.site as a site, else a body;
    default ``ee`` or the model's only site, else none."""
    sites = [model.site(i).name for i in range(model.nsite)]
    bodies = [model.body(i).name for i in range(1, model.nbody)]
    if site is None:  # none: a joint-space task needs no site (config refuses a task-space one)
        return ("ee" if "ee" in sites else sites[0] if len(sites) == 1 else ""), ""
    if site in sites:
        return site, ""
    if site in bodies:
        return ADDED_SITE, site
    raise ConfigError(f"robot.site: expected a site {sites} or a body {bodies} of {path}, got {site!r}")


def _ranges(model: mujoco.MjModel, ids: list[int], given, names) -> tuple[tuple[float, float], ...]:
    """Per joint: the given [lo, hi] (inside the model's limits), else the model's limits, else
    unbounded."""
    own = [tuple(map(float, model.jnt_range[i])) if model.jnt_limited[i] else (-math.inf, math.inf) for i in ids]
    if not given:
        return tuple(own)
    if len(given) != len(ids):
        raise ConfigError(f"robot.ranges: expected {len(ids)} [lo, hi] pairs (one per joint {list(names)}), "
                          f"got {len(given)}")
    for name, r, (lo, hi) in zip(names, given, own):
        if len(r) != 2 or not (lo <= r[0] < r[1] <= hi):
            raise ConfigError(f"robot.ranges: expected {name} as [lo, hi] with lo < hi within the model's "
                              f"limits [{lo:g}, {hi:g}], got {list(r)}")
    return tuple(given)


def joint_indices(spec: RobotSpec, names: Sequence[str]) -> tuple[int, ...]:
    """Positions of ``names`` in ``spec.joints`` (= actuator indices of the model; qpos/qvel indices
    too for the shipped robots, see :attr:`RobotSpec.qpos_index`)."""
    if isinstance(names, str):
        raise ValueError(f"joint names must be a sequence of names, got the string {names!r}")
    unknown = [n for n in names if n not in spec.joints]
    if unknown:
        raise ValueError(
            f"unknown joint(s) {unknown} for robot {spec.name!r}; valid joints: {list(spec.joints)}"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate joint names in {list(names)} for robot {spec.name!r}")
    return tuple(spec.joints.index(n) for n in names)


def qpos_indices(spec: RobotSpec, names: Sequence[str]) -> tuple[int, ...]:
    """qpos addresses of the joints ``names`` of the robot."""
    idx = joint_indices(spec, names)
    return tuple(spec.qpos_index[i] for i in idx) if spec.qpos_index else idx


def gains(spec: RobotSpec, value: Gain | Sequence[float] | np.ndarray, what: str) -> np.ndarray:
    """A gain as a [J] float array: a scalar or a single value is broadcast, a sequence must have
    one per joint."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or arr.shape == (1,):
        arr = np.full(spec.n_joints, float(arr.reshape(-1)[0]))
    if arr.shape != (spec.n_joints,):
        raise ValueError(
            f"{what} must be a number or {spec.n_joints} numbers (one per joint of "
            f"{spec.name!r}: {list(spec.joints)}), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{what} must be finite and >= 0, got {arr.tolist()}")
    return arr


def pd_gains(spec: RobotSpec, kp=None, kd=None, pose=None) -> tuple[np.ndarray, np.ndarray]:
    """The one place PD gains are resolved: ([J] kp, [J] kd) from the given gains (``sim.kp`` /
    ``sim.kd``: None, one value or one per joint), else the robot's; a user's robot without
    ``robot.kp``/``kd`` gets :func:`twospace_jax.actuation.default_gains` at ``pose`` ([J] joint
    values, the task's start; default the model's qpos0)."""
    if spec.kp is None or spec.kd is None:
        model = compiled_file(spec.xml, pathlib.Path(spec.xml).stat().st_mtime_ns)
        auto = actuation.default_gains(actuation.mass_matrix(model, qpos(spec, model, pose)), spec.dof_index,
                                       np.asarray(spec.force_limit))
    own = [auto[i] if v is None else v for i, v in enumerate((spec.kp, spec.kd))]
    return (gains(spec, own[0] if kp is None else kp, "sim.kp"),
            gains(spec, own[1] if kd is None else kd, "sim.kd"))


def qpos(spec: RobotSpec, model: mujoco.MjModel, pose=None) -> np.ndarray:
    """[nq] the model's qpos0 with the robot's joints at ``pose`` [J] (None: as qpos0 has them)."""
    out = model.qpos0.copy()
    if pose is not None:
        out[list(spec.qpos_index) if spec.qpos_index else slice(None)] = pose
    return out


def start_pose(cfg) -> np.ndarray:
    """[J] the robot's joints at the start of a config's task: ``task.start`` at the learned joints,
    ``task.hold`` (default: the model's qpos0, 0 for the shipped robots) at the others."""
    spec_ = spec(cfg.robot, cfg.base_dir)
    pose = held(spec_, cfg.task.hold)
    pose[list(joint_indices(spec_, cfg.task.joints))] = cfg.task.start
    return pose


def held(spec: RobotSpec, hold=()) -> np.ndarray:
    """[J] where the joints that are not learned are held: ``hold`` (task.hold), else the model's
    qpos0 (0 for the shipped robots)."""
    return np.asarray(hold or spec.qpos0 or np.zeros(spec.n_joints), float)


def n_substeps(cfg) -> int:
    """Physics steps per DMP step: ``sim.n_substeps`` where given; a user's robot: as many as make
    the physics step the file's own ``option/timestep`` (ceil(dmp.dt / timestep)); the shipped
    robots: 1 (measured, ``benchmarks/substeps.py``)."""
    if cfg.sim.n_substeps is not None:
        return cfg.sim.n_substeps
    robot = spec(cfg.robot, cfg.base_dir)
    if not robot.user:
        return 1
    return min(actuation.MAX_SUBSTEPS, max(1, math.ceil(cfg.dmp.dt / robot.timestep - 1e-9)))


def build(cfg, site_sensor: bool = False, mesh_hull: int | None = None) -> mujoco.MjModel:
    """The MuJoCo model a :class:`~twospace_jax.config.Config` asks for: its robot with the PD gains
    of :func:`pd_gains` at the task's start pose, physics step ``dmp.dt /`` :func:`n_substeps`,
    ``sim.solver_iterations``, ``sim.limits``, ``sim.contacts`` and ``sim.mesh_hull`` (``mesh_hull``
    given: that cap instead, 0 the file's own hulls; ``site_sensor``: see :func:`mj_model`)."""
    robot = spec(cfg.robot, cfg.base_dir)
    kp, kd = pd_gains(robot, cfg.sim.kp, cfg.sim.kd, start_pose(cfg))
    return mj_model(robot, kp=kp, kd=kd, timestep=cfg.dmp.dt / n_substeps(cfg),
                    solver_iterations=cfg.sim.solver_iterations, limits=cfg.sim.limits, contacts=cfg.sim.contacts,
                    envelope=envelope(cfg) if cfg.sim.contacts == "task" and robot.user else None,
                    mesh_hull=cfg.sim.mesh_hull if mesh_hull is None else mesh_hull, site_sensor=site_sensor)


def mj_model(
    spec: RobotSpec,
    *,
    kp: Gain | Sequence[float] | None = None,
    kd: Gain | Sequence[float] | None = None,
    timestep: float,
    solver_iterations: int = 1,
    limits: str = "model",
    contacts: str = "task",
    envelope: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    mesh_hull: int = 0,
    site_sensor: bool = False,
) -> mujoco.MjModel:
    """Compile ``spec``'s MJCF with PD gains (default: the spec's) and physics ``timestep`` [s].

    ``solver_iterations`` sets ``opt.iterations`` and ``opt.ls_iterations``; the shipped models
    have no constraints, so it only matters for models that add some. ``limits`` / ``contacts``:
    ``model`` keeps the model's joint limits / contacts, ``off`` disables them; ``contacts:
    robot`` keeps a user's model's contacts but the robot's self-collisions, ``task`` (default)
    only those its driven joints can make within ``envelope`` (([J] lo, [J] hi), see
    :func:`envelope`; None: their ranges), see :mod:`twospace_jax.contacts`. ``mesh_hull`` > 0:
    a user's meshes collide as convex hulls of at most that many vertices (MuJoCo's
    ``maxhullvert``, see :func:`capped_hulls`; 0: the file's own hulls). ``site_sensor``: the model
    gets a ``framepos`` sensor :data:`SITE_SENSOR` of the end-effector site (where the spec has one),
    which MuJoCo C's roll-outs record (``sim.mjc``); it changes no dynamics.
    """
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be a positive number of seconds, got {timestep!r}")
    if int(solver_iterations) < 1:
        raise ValueError(f"solver_iterations must be >= 1, got {solver_iterations!r}")
    model = (_user_model(spec, contacts, envelope, mesh_hull, site_sensor) if spec.user
             else _shipped_model(spec, site_sensor))
    kp_arr, kd_arr = pd_gains(spec, kp, kd)
    model.opt.timestep = float(timestep)
    model.opt.iterations = int(solver_iterations)
    model.opt.ls_iterations = int(solver_iterations)
    if limits == "off":
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    if contacts == "off":
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    model.actuator_gainprm[:, :] = 0.0
    model.actuator_gainprm[:, 0] = 1.0
    model.actuator_biasprm[:, :] = 0.0
    model.actuator_biasprm[:, 1] = -kp_arr
    model.actuator_biasprm[:, 2] = -kd_arr
    return model


def _shipped_model(spec: RobotSpec, site_sensor: bool = False) -> mujoco.MjModel:
    if site_sensor:
        s = mujoco.MjSpec.from_file(str(spec.path))
        _add_site_sensor(s, spec)
        model = s.compile()
    else:
        model = mujoco.MjModel.from_xml_path(str(spec.path))
    names = tuple(model.joint(i).name for i in range(model.njnt))
    actuated = tuple(model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu))
    if names != spec.joints or actuated != spec.joints:
        # Guards the invariant rollout() relies on: joint i == qpos i == actuator i.
        raise ValueError(f"{spec.path.name}: joints {names} / actuators {actuated} != {spec.joints}")
    return model


def _add_site_sensor(s: mujoco.MjSpec, spec: RobotSpec) -> None:
    """The end-effector site's world position as a sensor named :data:`SITE_SENSOR` (none without a site)."""
    if spec.site:
        sensor = s.add_sensor(type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
                              objname=spec.site)
        sensor.name = SITE_SENSOR


def _user_model(spec: RobotSpec, contacts: str, envelope=None, mesh_hull: int = 0,
                site_sensor: bool = False) -> mujoco.MjModel:
    """The user's MJCF with its actuators replaced by one PD actuator per joint of ``spec.joints``
    (actuator i drives joint i of the spec; limited to ``spec.force_range``; a joint's own
    ``actuatorfrcrange`` stays in the model), the end-effector site added where robot.site named a
    body, the contacts of ``contacts`` (:mod:`twospace_jax.contacts`; ``task`` within
    ``envelope``, see :func:`contact_choice`: chosen on the file's full meshes) and its mesh hulls
    capped at ``mesh_hull`` vertices (:func:`capped_hulls`)."""
    s = _edited(spec, contacts)
    capped_hulls(s, mesh_hull)
    if contacts == "task":
        contacts_lib.prefer_primitives(s, spec.joints)
        geoms, pairs, _, _, _ = _task_contacts(spec, envelope)
        for name in geoms:
            s.geom(name).contype, s.geom(name).conaffinity = 0, 0
        for a, b in pairs:
            s.add_exclude(bodyname1=a, bodyname2=b)
    _add_pd_actuators(s, spec)
    if site_sensor:
        _add_site_sensor(s, spec)
    return _compiled(s, spec)


def capped_hulls(s: mujoco.MjSpec, vertices: int) -> int:
    """Cap the convex hull of every mesh that a colliding geom uses at ``vertices`` (> 3; 0 changes
    nothing) through MuJoCo's ``maxhullvert``, where the file's own is larger or unset: MuJoCo and
    MJX collide meshes as their hulls, and MJX's mesh-mesh cost grows faster than the square of the
    hull. The capped hull is spanned by a subset of the mesh's vertices, so it lies inside the
    file's. Only meshes with faces whose inertia is not the hull's (``inertia="convex"``) are
    capped: MuJoCo computes their mass, inertia and frame from the faces, so the dynamics stay the
    file's (a point cloud's faces are its hull). Returns how many meshes were capped."""
    if not vertices:
        return 0
    used = {g.meshname for g in s.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and (g.contype or g.conaffinity)}
    capped = [m for m in s.meshes if m.name in used and not 0 < m.maxhullvert <= vertices
              and (m.file or len(m.userface)) and m.inertia != mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX]
    for mesh in capped:
        mesh.maxhullvert = vertices
    return len(capped)


def hull_line(model: mujoco.MjModel, mesh_hull: int) -> str | None:
    """What a run says of its meshes (None where no mesh collides): the hulls MJX collides, capped
    at ``mesh_hull`` vertices or the file's own, and that the play-back checks the full meshes."""
    meshes = {int(model.geom_dataid[g]) for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
              and (model.geom_contype[g] or model.geom_conaffinity[g])}
    if not meshes:
        return None
    how = (f"at most {mesh_hull} vertices each (sim.mesh_hull; 0 for the file's own)" if mesh_hull
           else "the file's own hulls (sim.mesh_hull: 0)")
    return (f"meshes: {len(meshes)} collide in MJX as convex hulls of {how}; the MuJoCo C play-back after "
            "learning checks the file's full meshes")


def _add_pd_actuators(s: mujoco.MjSpec, spec: RobotSpec) -> None:
    for name, (lo, hi) in zip(spec.joints, spec.force_range):
        limited = math.isfinite(lo) or math.isfinite(hi)  # the file's limit, clipped as MuJoCo clips it
        s.add_actuator(name=f"tsjax_pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                       gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                       dyntype=mujoco.mjtDyn.mjDYN_NONE, ctrllimited=0, forcelimited=int(limited), actlimited=0,
                       forcerange=np.clip([lo, hi], -mujoco.mjMAXVAL, mujoco.mjMAXVAL) if limited else [0, 0],
                       gear=[1, 0, 0, 0, 0, 0])  # not the file's default class's gear


def _edited(spec: RobotSpec, contacts: str) -> mujoco.MjSpec:
    """The user's file as an MjSpec without its actuators, with the site robot.site asks for, no
    colliding geom for ``contacts: off`` and no self-collision of the robot for ``robot``/``task``."""
    s = mujoco.MjSpec.from_file(str(spec.path))
    for actuator in list(s.actuators):
        s.delete(actuator)
    for key in s.keys:
        key.ctrl = np.zeros(len(spec.joints))  # a keyframe's controls were for the removed actuators
    if contacts == "off":
        for geom in s.geoms:
            geom.contype, geom.conaffinity = 0, 0
        for pair in list(s.pairs):
            s.delete(pair)
    if contacts in ("robot", "task"):
        contacts_lib.name_bodies(s)
        contacts_lib.without_self_collisions(s, spec.joints)
    if spec.site_body:
        s.body(spec.site_body).add_site(name=spec.site)
    return s


def _compiled(s: mujoco.MjSpec, spec: RobotSpec) -> mujoco.MjModel:
    try:
        return s.compile()
    except ValueError as err:
        raise ConfigError(f"{spec.path}: cannot replace its actuators by PD actuators "
                          f"({' '.join(str(err).split())})") from None


@functools.lru_cache(maxsize=16)
def _task_contacts(spec: RobotSpec, envelope=None) -> tuple:
    """What ``contacts: task`` changes for the robot's driven joints within ``envelope`` (([J] lo,
    [J] hi); None: their ranges): (geoms that stop colliding, body pairs excluded, robot meshes
    that stop colliding for their body's primitives, body pairs left, environment pairs MJX
    cannot collide), see :func:`twospace_jax.contacts.task_choice`."""
    s = _edited(spec, "task")
    meshes = contacts_lib.prefer_primitives(s, spec.joints)
    _add_pd_actuators(s, spec)
    robot = {b.name for b in contacts_lib.robot_bodies(s, spec.joints)}
    model = _compiled(s, spec)
    if envelope is None:
        ranges = np.array(spec.ranges, float)
        envelope = tuple(map(tuple, np.where(np.isfinite(ranges), ranges, [-math.pi, math.pi]).T))
    lo, hi = model.qpos0.copy(), model.qpos0.copy()
    lo[list(spec.qpos_index)], hi[list(spec.qpos_index)] = envelope
    ids = {model.body(name).id for name in robot}
    geoms, pairs, unsupported = contacts_lib.task_choice(model, ids, lo, hi, np.random.default_rng(0))
    kept = len(contacts_lib.candidate_pairs(model)) - len(pairs)
    return tuple(geoms), tuple(pairs), meshes, kept, tuple(unsupported)


ENVELOPE_PAD = {"hinge": 0.25, "slide": 0.05}  # rad / m beyond a learned joint's task points


def envelope(cfg) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """([J] lo, [J] hi): where the driven joints may go in a config's task, for the contacts the
    task can make (``sim.contacts: task``). A learned joint spans its task's points (start, goal,
    joint-space via-points) widened by a quarter of their span plus :data:`ENVELOPE_PAD`, within its
    range; with a task-space via-point, its whole range (one turn where unbounded). The other
    driven joints stay at ``task.hold``."""
    robot = spec(cfg.robot, cfg.base_dir)
    lo, hi = start_pose(cfg), start_pose(cfg)
    idx = list(joint_indices(robot, cfg.task.joints))
    ranges = np.array([robot.ranges[i] for i in idx], float)
    if any(v.space == "task" for v in cfg.task.vias):  # where the joints pass it is not known
        start = np.asarray(cfg.task.start, float)
        lo[idx] = np.where(np.isfinite(ranges[:, 0]), ranges[:, 0], start - math.pi)
        hi[idx] = np.where(np.isfinite(ranges[:, 1]), ranges[:, 1], start + math.pi)
    else:
        points = np.array([cfg.task.start, cfg.task.goal] + [v.point for v in cfg.task.vias], float)
        pad = (points.max(0) - points.min(0)) / 4 + np.array([ENVELOPE_PAD[robot.kinds[i]] for i in idx])
        lo[idx] = np.maximum(ranges[:, 0], points.min(0) - pad)
        hi[idx] = np.minimum(ranges[:, 1], points.max(0) + pad)
    return tuple(map(float, lo)), tuple(map(float, hi))


def contact_choice(cfg) -> dict:
    """What ``sim.contacts`` kept of a user's model (``summary.json``'s ``robot.contacts``): the mode
    and, for ``task``, the geoms that stopped colliding, the body pairs dropped and kept, and the robot
    meshes that stopped colliding for their body's primitives."""
    out = {"mode": cfg.sim.contacts}
    robot = spec(cfg.robot, cfg.base_dir)
    if cfg.sim.contacts == "task" and robot.user:
        geoms, pairs, meshes, kept, unsupported = _task_contacts(robot, envelope(cfg))
        out.update(geoms_not_colliding=len(geoms), dropped_body_pairs=len(pairs), kept_body_pairs=kept,
                   meshes_not_colliding=meshes, not_collidable_in_mjx=list(unsupported))
    return out


def pd_control(kp, kd, q_ref, qd_ref):
    """Actuator control that makes the gain-1, bias (0, -kp, -kd) actuators a PD law.

    Works on NumPy or JAX arrays; kp/kd broadcast against the trailing joint axis.
    """
    return kp * q_ref + kd * qd_ref


def describe(cfg) -> dict:
    """What a user's robot is simulated as (``summary.json``'s ``robot``, printed as a run starts):
    the physics step and where it comes from, each joint's role (``learned``, ``held`` by PD at
    ``task.hold``, ``passive``: simulated, not driven), and the driven joints' force limits."""
    robot = spec(cfg.robot, cfg.base_dir)
    n = n_substeps(cfg)
    source = ("sim.n_substeps" if cfg.sim.n_substeps is not None
              else "the file's option/timestep" if robot.user else "the robot's default")
    roles = {name: "learned" if name in cfg.task.joints else "held" for name in robot.joints}
    roles.update({name: "passive" for name, _ in robot.passive})
    limits = {name: None if not math.isfinite(max(map(abs, r))) else list(r)
              for name, r in zip(robot.joints, robot.force_limit)}
    return {"physics_step_s": cfg.dmp.dt / n, "n_substeps": n, "n_substeps_from": source,
            "file_timestep_s": robot.timestep or None, "joints": roles, "force_limits": limits}


def describe_lines(info: dict) -> list[str]:
    """:func:`describe` in two lines."""
    own = (f"; the file's option/timestep is {info['file_timestep_s']:g} s"
           if info["file_timestep_s"] and info["n_substeps_from"] == "sim.n_substeps" else "")
    step = (f"physics step {info['physics_step_s']:.4g} s: {info['n_substeps']} per DMP step "
            f"(from {info['n_substeps_from']}{own})")
    groups = {role: [n for n, r in info["joints"].items() if r == role] for role in ("learned", "held", "passive")}
    joints = "joints: " + "; ".join(f"{role} {', '.join(names) or '-'}" for role, names in groups.items())
    return [step, joints]


def task_poses(cfg) -> dict[str, np.ndarray]:
    """The task's poses, [J] each (:func:`start_pose` with the learned joints at the point): start,
    each joint-space via-point (``via``, ``via 2``, ...) and goal."""
    robot = spec(cfg.robot, cfg.base_dir)
    idx = list(joint_indices(robot, cfg.task.joints))
    points = {"start": cfg.task.start}
    vias = [v.point for v in cfg.task.vias if v.space == "joint"]
    points.update({"via" if i == 0 else f"via {i + 1}": p for i, p in enumerate(vias)})
    points["goal"] = cfg.task.goal
    out = {}
    for name, point in points.items():
        pose = start_pose(cfg)
        pose[idx] = point
        out[name] = pose
    return out


def check_stable(cfg, model: mujoco.MjModel) -> None:
    """ConfigError with the numbers when the PD loop of ``model`` (built by :func:`build`) is
    predicted to diverge at its physics step, from the linearised dynamics at each of the task's
    poses (:func:`task_poses`; :class:`twospace_jax.actuation.Linearised`): the pose and the joint
    that grow fastest, its gains, and the ``sim.n_substeps`` or kp factor that would be stable."""
    robot = spec(cfg.robot, cfg.base_dir)
    kp, kd = -model.actuator_biasprm[:, 1], -model.actuator_biasprm[:, 2]
    h = float(model.opt.timestep)
    linears = {name: actuation.Linearised(model, qpos(robot, model, pose), robot.dof_index, kp, kd)
               for name, pose in task_poses(cfg).items()}
    pose, linear = max(linears.items(), key=lambda item: item[1].growth(h)[0])
    growth, dof = linear.growth(h)
    if linear.stable(h):
        return
    joint = model.joint(model.dof_jntid[dof]).name
    n = n_substeps(cfg)
    own = f"; the file's option/timestep is {robot.timestep:g} s" if robot.timestep else ""
    gain = (f" (kp {kp[robot.joints.index(joint)]:.4g}, kd {kd[robot.joints.index(joint)]:.4g})"
            if joint in robot.joints else " (passive)")
    substeps = linear.stable_substeps(cfg.dmp.dt, n)
    fix = f"sim.n_substeps >= {substeps}" if substeps else f"no sim.n_substeps <= {actuation.MAX_SUBSTEPS}"
    raise ConfigError(
        f"sim: the PD loop diverges at the physics step {h:.4g} s (dmp.dt {cfg.dmp.dt:g} s / {n} substeps{own}): "
        f"at the {pose} pose, joint {joint!r}{gain} grows x{growth:.4g} per step; stable with {fix}, or with every kp x "
        f"{linear.stable_scale(h):.3g} and kd x its square root (sim.kp, sim.kd)")
