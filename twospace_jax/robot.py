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
PD actuators (built with ``mujoco.MjSpec``, the file is never edited) on the robot's joints,
passive joints and free bodies stay simulated, and its joint limits and contacts are kept unless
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
    kp: Gain = 5.0
    kd: Gain = 0.3
    user: bool = False  # a user's MJCF: actuators replaced through mujoco.MjSpec
    qpos_index: tuple[int, ...] = ()  # jnt_qposadr of each joint (empty: joint i is qpos i)
    dof_index: tuple[int, ...] = ()  # jnt_dofadr of each joint (empty: joint i is qvel i)
    qpos0: tuple[float, ...] = ()  # the model's qpos0 at the joints (empty: zeros)
    site_body: str = ""  # a body named as robot.site: a site is added at its origin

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
    ),
}


CONSTRAINT_MODES = ("model", "off")  # sim.limits, sim.contacts: as the model has them, or turned off
# Keys of a config's robot mapping besides ``model`` (see :func:`from_file`).
OPTIONS = ("joints", "site", "kp", "kd", "ranges")
# Default PD gains of a user's joints: critically damped at this closed-loop bandwidth [rad/s]
# given the joint's inertia at qpos0 (kp = I w^2, kd = 2 I w), as the SCARA's were chosen.
DEFAULT_BANDWIDTH = 30.0
ADDED_SITE = "tsjax_ee"  # the site added at a body named as robot.site
_LEARNABLE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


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
              ranges: Sequence[Sequence[float]] = ()) -> RobotSpec:
    """A user's MJCF robot (``file`` relative to ``base_dir``); ConfigError naming the key or file.

    ``joints``: the joints a task may learn (default: every hinge and slide joint); the joints the
    model's own actuators drive are added after them (held by PD when not learned). ``site``: the
    end-effector site, or a body (a site is added at its origin); default ``ee`` or the only site.
    ``kp``/``kd``: one gain or one per joint (default: :data:`DEFAULT_BANDWIDTH`). ``ranges``: one
    [lo, hi] per joint; default the model's ``jnt_range`` where limited, else unbounded.
    """
    path = pathlib.Path(file)
    if not path.is_absolute():
        path = pathlib.Path(base_dir) / path
    if not path.is_file():
        raise ConfigError(f"robot: expected one of {sorted(ROBOTS)} or an MJCF file, got {file!r} (no such file)")
    tuples = lambda v: None if v is None else tuple(float(x) for x in np.atleast_1d(v))  # noqa: E731
    return _from_file(str(path.resolve()), path.stat().st_mtime_ns, tuple(joints), site, tuples(kp), tuples(kd),
                      tuple(tuple(float(x) for x in r) for r in ranges))


@functools.lru_cache(maxsize=16)
def _from_file(path: str, mtime_ns: int, joints, site, kp, kd, ranges) -> RobotSpec:
    """from_file's work, cached: configs are validated often (every ``dataclasses.replace``)."""
    del mtime_ns  # part of the cache key only: an edited file is read again
    model = _compile_file(path)
    ids = _pd_joints(model, joints, path)
    site_name, site_body = _site(model, site, path)
    inertia = _joint_inertia(model, ids)
    kp = kp if kp is not None else tuple(float(i * DEFAULT_BANDWIDTH**2) for i in inertia)
    kd = kd if kd is not None else tuple(float(2 * i * DEFAULT_BANDWIDTH) for i in inertia)
    names = tuple(model.joint(i).name for i in ids)
    for key, value in (("robot.kp", kp), ("robot.kd", kd)):
        if len(value) not in (1, len(ids)):
            raise ConfigError(f"{key}: expected one gain or {len(ids)} (one per joint {list(names)}), "
                              f"got {list(value)}")
    return RobotSpec(
        name=pathlib.Path(path).stem, xml=path, joints=names, ranges=_ranges(model, ids, ranges, names),
        site=site_name, kp=kp[0] if len(kp) == 1 else kp, kd=kd[0] if len(kd) == 1 else kd, user=True,
        qpos_index=tuple(int(model.jnt_qposadr[i]) for i in ids),
        dof_index=tuple(int(model.jnt_dofadr[i]) for i in ids),
        qpos0=tuple(float(model.qpos0[model.jnt_qposadr[i]]) for i in ids), site_body=site_body,
    )


def _compile_file(path: str) -> mujoco.MjModel:
    """The user's file compiled as it is; ConfigError naming the file if it is not valid MJCF."""
    try:
        return mujoco.MjSpec.from_file(path).compile()
    except (ValueError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not a valid MJCF model ({' '.join(str(err).split())})") from None


def _pd_joints(model: mujoco.MjModel, joints, path: str) -> list[int]:
    """Ids of the PD-driven joints: ``joints`` (default: every hinge and slide), then the other
    hinges and slides the model's own actuators drive, in model order."""
    names = [model.joint(i).name for i in range(model.njnt)]
    kind = {int(mujoco.mjtJoint.mjJNT_BALL): "ball", int(mujoco.mjtJoint.mjJNT_FREE): "free"}
    if not joints:
        joints = [n for i, n in enumerate(names) if int(model.jnt_type[i]) in _LEARNABLE]
        if "" in joints:
            raise ConfigError(f"robot.joints: {path} has an unnamed hinge or slide joint; list the joints to use")
    if isinstance(joints, str) or len(set(joints)) != len(joints):
        raise ConfigError(f"robot.joints: expected distinct joint names of {path}, got {joints!r}")
    for name in joints:
        if name not in names:
            raise ConfigError(f"robot.joints: expected joints of {path} {names}, got {name!r}")
        if int(model.jnt_type[names.index(name)]) not in _LEARNABLE:
            raise ConfigError(f"robot.joints: {name!r} is a {kind[int(model.jnt_type[names.index(name)])]} joint; "
                              "only hinge and slide joints can be learned")
    ids = [names.index(n) for n in joints]
    driven = {int(model.actuator_trnid[a, 0]) for a in range(model.nu)
              if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    return ids + sorted(j for j in driven - set(ids) if int(model.jnt_type[j]) in _LEARNABLE)


def _site(model: mujoco.MjModel, site: str | None, path: str) -> tuple[str, str]:
    """(site name, body to add it to or ''): robot.site as a site, else a body; default ``ee``
    or the model's only site."""
    sites = [model.site(i).name for i in range(model.nsite)]
    bodies = [model.body(i).name for i in range(1, model.nbody)]
    if site is None:
        if "ee" not in sites and len(sites) != 1:
            raise ConfigError(f"robot.site: expected the end-effector site or body of {path} "
                              f"(it has no site 'ee' and {len(sites)} sites {sites})")
        return ("ee" if "ee" in sites else sites[0]), ""
    if site in sites:
        return site, ""
    if site in bodies:
        return ADDED_SITE, site
    raise ConfigError(f"robot.site: expected a site {sites} or a body {bodies} of {path}, got {site!r}")


def _joint_inertia(model: mujoco.MjModel, ids: list[int]) -> np.ndarray:
    """[J] diagonal of the joint-space inertia (armature included) at qpos0."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    dofs = model.jnt_dofadr[ids]
    return full[dofs, dofs].astype(float)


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


def pd_gains(spec: RobotSpec, kp=None, kd=None) -> tuple[np.ndarray, np.ndarray]:
    """The one place PD gains are resolved: ([J] kp, [J] kd) from the given gains (``sim.kp`` /
    ``sim.kd``: None, one value or one per joint), else the robot's defaults."""
    return (gains(spec, spec.kp if kp is None else kp, "sim.kp"),
            gains(spec, spec.kd if kd is None else kd, "sim.kd"))


def build(cfg) -> mujoco.MjModel:
    """The MuJoCo model a :class:`~twospace_jax.config.Config` asks for: its robot with the PD gains
    of :func:`pd_gains`, physics step ``dmp.dt / sim.n_substeps``, ``sim.solver_iterations``,
    ``sim.limits`` and ``sim.contacts``."""
    robot = spec(cfg.robot, cfg.base_dir)
    kp, kd = pd_gains(robot, cfg.sim.kp, cfg.sim.kd)
    return mj_model(robot, kp=kp, kd=kd, timestep=cfg.dmp.dt / cfg.sim.n_substeps,
                    solver_iterations=cfg.sim.solver_iterations, limits=cfg.sim.limits, contacts=cfg.sim.contacts)


def mj_model(
    spec: RobotSpec,
    *,
    kp: Gain | Sequence[float] | None = None,
    kd: Gain | Sequence[float] | None = None,
    timestep: float,
    solver_iterations: int = 1,
    limits: str = "model",
    contacts: str = "model",
) -> mujoco.MjModel:
    """Compile ``spec``'s MJCF with PD gains (default: the spec's) and physics ``timestep`` [s].

    ``solver_iterations`` sets ``opt.iterations`` and ``opt.ls_iterations``; the shipped models
    have no constraints, so it only matters for models that add some. ``limits`` / ``contacts``:
    ``model`` keeps the model's joint limits / contacts, ``off`` disables them.
    """
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be a positive number of seconds, got {timestep!r}")
    if int(solver_iterations) < 1:
        raise ValueError(f"solver_iterations must be >= 1, got {solver_iterations!r}")
    model = _user_model(spec, contacts) if spec.user else _shipped_model(spec)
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


def _shipped_model(spec: RobotSpec) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(str(spec.path))
    names = tuple(model.joint(i).name for i in range(model.njnt))
    actuated = tuple(model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu))
    if names != spec.joints or actuated != spec.joints:
        # Guards the invariant rollout() relies on: joint i == qpos i == actuator i.
        raise ValueError(f"{spec.path.name}: joints {names} / actuators {actuated} != {spec.joints}")
    return model


def _user_model(spec: RobotSpec, contacts: str) -> mujoco.MjModel:
    """The user's MJCF with its actuators replaced by one PD actuator per joint of ``spec.joints``
    (actuator i drives joint i of the spec), the end-effector site added where robot.site named a
    body, and with ``contacts: off`` no geom that collides (MJX then checks no geom pair)."""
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
    if spec.site_body:
        s.body(spec.site_body).add_site(name=spec.site)
    for name in spec.joints:
        s.add_actuator(name=f"tsjax_pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                       gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                       dyntype=mujoco.mjtDyn.mjDYN_NONE, ctrllimited=0, forcelimited=0, actlimited=0,
                       gear=[1, 0, 0, 0, 0, 0])  # not the file's default class's gear
    try:
        return s.compile()
    except ValueError as err:
        raise ConfigError(f"{spec.path}: cannot replace its actuators by PD actuators "
                          f"({' '.join(str(err).split())})") from None


def pd_control(kp, kd, q_ref, qd_ref):
    """Actuator control that makes the gain-1, bias (0, -kp, -kd) actuators a PD law.

    Works on NumPy or JAX arrays; kp/kd broadcast against the trailing joint axis.
    """
    return kp * q_ref + kd * qd_ref
