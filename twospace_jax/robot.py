"""Static robot descriptions and their MuJoCo models.

A :class:`RobotSpec` is plain hashable data (names, joint ranges, default PD gains) so it can be a
static argument or a config value; :func:`mj_model` turns it into a ``mujoco.MjModel`` with the
gains and time step a run asks for. The MJCF files live in ``twospace_jax/robots``; where each
number in them comes from is written in the files.

The models have no contacts and no joint-limit constraints (so MJX never runs its constraint
solver); :attr:`RobotSpec.ranges` are the joint ranges that references are clipped to instead.
Every joint has one PD actuator, in joint order, with

    force = kp * (q_ref - q) + kd * (qd_ref - qd)

implemented as a ``general`` actuator with gain 1, bias ``(0, -kp, -kd)`` and control
``kp * q_ref + kd * qd_ref`` (see :func:`twospace_jax.sim.mjx.rollout`).
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

ROBOTS_DIR = pathlib.Path(__file__).parent / "robots"

Gain = float | tuple[float, ...]


@dataclass(frozen=True)
class RobotSpec:
    """A robot arm: its MJCF file, joints in chain order, joint ranges and default PD gains.

    ``kp``/``kd`` are a float (same gain for every joint) or one value per joint; units are
    N m/rad and N m s/rad for hinges, N/m and N s/m for slides.
    """

    name: str
    xml: str
    joints: tuple[str, ...]
    ranges: tuple[tuple[float, float], ...]
    site: str = "ee"
    kp: Gain = 5.0
    kd: Gain = 0.3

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


def spec(name: str) -> RobotSpec:
    """The :class:`RobotSpec` called ``name``; ValueError naming the valid robots otherwise."""
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown robot {name!r}; valid robots: {sorted(ROBOTS)}") from None


def joint_indices(spec: RobotSpec, names: Sequence[str]) -> tuple[int, ...]:
    """Positions of ``names`` in ``spec.joints`` (= qpos/qvel/actuator indices of the model)."""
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


def gains(spec: RobotSpec, value: Gain | Sequence[float] | np.ndarray, what: str) -> np.ndarray:
    """A gain as a [J] float array: a scalar is broadcast, a sequence must have one per joint."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(spec.n_joints, float(arr))
    if arr.shape != (spec.n_joints,):
        raise ValueError(
            f"{what} must be a number or {spec.n_joints} numbers (one per joint of "
            f"{spec.name!r}: {list(spec.joints)}), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{what} must be finite and >= 0, got {arr.tolist()}")
    return arr


def mj_model(
    spec: RobotSpec,
    *,
    kp: Gain | Sequence[float] | None = None,
    kd: Gain | Sequence[float] | None = None,
    timestep: float,
    solver_iterations: int = 1,
) -> mujoco.MjModel:
    """Compile ``spec``'s MJCF with PD gains (default: the spec's) and physics ``timestep`` [s].

    ``solver_iterations`` sets ``opt.iterations`` and ``opt.ls_iterations``; the shipped models
    have no constraints, so it only matters for models that add some.
    """
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be a positive number of seconds, got {timestep!r}")
    if int(solver_iterations) < 1:
        raise ValueError(f"solver_iterations must be >= 1, got {solver_iterations!r}")
    model = mujoco.MjModel.from_xml_path(str(spec.path))
    names = tuple(model.joint(i).name for i in range(model.njnt))
    actuated = tuple(model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu))
    if names != spec.joints or actuated != spec.joints:
        # Guards the invariant rollout() relies on: joint i == qpos i == actuator i.
        raise ValueError(f"{spec.path.name}: joints {names} / actuators {actuated} != {spec.joints}")
    kp_arr = gains(spec, spec.kp if kp is None else kp, "kp")
    kd_arr = gains(spec, spec.kd if kd is None else kd, "kd")
    model.opt.timestep = float(timestep)
    model.opt.iterations = int(solver_iterations)
    model.opt.ls_iterations = int(solver_iterations)
    model.actuator_gainprm[:, :] = 0.0
    model.actuator_gainprm[:, 0] = 1.0
    model.actuator_biasprm[:, :] = 0.0
    model.actuator_biasprm[:, 1] = -kp_arr
    model.actuator_biasprm[:, 2] = -kd_arr
    return model


def pd_control(kp, kd, q_ref, qd_ref):
    """Actuator control that makes the gain-1, bias (0, -kp, -kd) actuators a PD law.

    Works on NumPy or JAX arrays; kp/kd broadcast against the trailing joint axis.
    """
    return kp * q_ref + kd * qd_ref
