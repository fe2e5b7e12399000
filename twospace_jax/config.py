"""Configs are data: YAML -> frozen dataclasses, validated at construction.

Unknown keys, wrong types and impossible values raise :class:`ConfigError` with the dotted key
and what was expected. ``--set a.b=value`` overrides are parsed as YAML scalars and applied to
the raw mapping before validation, so an override is checked exactly like a file value.
"""

import dataclasses
import hashlib
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from twospace_jax import demonstration
from twospace_jax import dmp as dmp_lib
from twospace_jax import exploration
from twospace_jax import methods
from twospace_jax import pi2 as pi2_lib
from twospace_jax import robot as robot_lib
from twospace_jax import sim as sim_lib
from twospace_jax import task as task_lib
from twospace_jax import types as types_lib
from twospace_jax.errors import ConfigError


def _fail(key: str, expected: str, got: Any) -> None:
    raise ConfigError(f"{key}: expected {expected}, got {got!r}")


@dataclass(frozen=True)
class Range:
    """The values of a numeric key that can work: finite, within [low, high] (an end is excluded
    where ``open`` says so), and an integer where ``integer``."""

    low: float
    high: float
    open: str = ""  # "low", "high" or "both": which ends are excluded
    integer: bool = False

    def text(self) -> str:
        left = "(" if self.open in ("low", "both") else "["
        right = ")" if self.open in ("high", "both") else "]"
        number = (lambda v: f"{v:,}".replace(",", "_")) if self.integer else (lambda v: f"{v:g}")
        return f"{left}{number(self.low)}, {number(self.high)}{right}"

    def contains(self, value) -> bool:
        if not math.isfinite(value):
            return False
        above = value > self.low if self.open in ("low", "both") else value >= self.low
        below = value < self.high if self.open in ("high", "both") else value <= self.high
        return above and below

    def check(self, key: str, value) -> None:
        """ConfigError naming the key and the range unless ``value`` lies in it."""
        if not self.contains(value):
            what = "an integer" if self.integer else "a finite number"
            _fail(key, f"{what} in {self.text()}", value)


EULER_LIMIT = 4 * (math.sqrt(2) - 1)  # of alpha_x / (dmp.n_steps x dmp.n_substeps), see DMPConfig

# Every numeric key and the values that can work (docs/configuration.md "Ranges" lists this table). Shapes are
# bounded so a typo cannot ask for a program of terabytes; the memory estimate checks the rest.
RANGES: dict[str, Range] = {
    "seed": Range(0, types_lib.SEED_LIMIT - 1, integer=True),
    "sim.n_substeps": Range(1, 1000, integer=True),
    "sim.solver_iterations": Range(1, 1000, integer=True),
    "sim.kp": Range(0, 1e9),
    "sim.kd": Range(0, 1e9),
    "robot.kp": Range(0, 1e9),
    "robot.kd": Range(0, 1e9),
    "robot.ranges": Range(-1e9, 1e9),  # joint limits [rad or m], within the model's own
    "dmp.n_basis": Range(1, 1000, integer=True),
    "dmp.n_steps": Range(2, 1_000_000, integer=True),
    "dmp.dt": Range(1e-4, 1),
    "dmp.alpha_x": Range(0, 1000, open="low"),
    "dmp.alpha_s": Range(0, 100, open="low"),
    "dmp.alpha_h": Range(0, 1000),
    "dmp.width_scale": Range(0, 100, open="low"),
    "dmp.n_substeps": Range(1, 1000, integer=True),
    "dmp.ridge": Range(0, 1e6),
    "cost.acc": Range(0, 1e12),
    "cost.force": Range(0, 1e12),
    "cost.via": Range(0, 1e12),
    "cost.terminal": Range(0, 1e12),
    "cost.control": Range(0, 1e12),
    "pi2.n_rollouts": Range(2, 1_000_000, integer=True),
    "pi2.n_updates": Range(1, 10_000_000, integer=True),
    "pi2.noise": Range(0, 1e6),
    "pi2.noise_min": Range(0, 1e6),
    "pi2.decay": Range(0, 1, open="low"),
    "pi2.temperature": Range(0, 1000, open="low"),
    "pi2.n_reuse": Range(0, 1_000_000, integer=True),
    "cost.horizon": Range(0, 1e6, open="low"),
    "pi2.noise_until": Range(0, 1e6, open="low"),
    "pi2.step_size": Range(0, 10, open="low"),
    "pi2.covariance_min": Range(0, 1e6),
    "pi2.covariance_max": Range(0, 1e6, open="low"),
    "twospace.n_phases": Range(1, 10_000, integer=True),
    "twospace.n_updates": Range(1, 10_000_000, integer=True),
    "twospace.n_elites": Range(1, 1_000_000, integer=True),
    "twospace.em_iters": Range(1, 10_000, integer=True),
    "twospace.width_min": Range(0, 1, open="low"),
    "twospace.tolerance": Range(0, 100),
    "randomize.per_update": Range(1, 10_000, integer=True),
    "randomize.quantile": Range(0, 1),
}


def _check_ranges(section: str, values) -> None:
    """Check every field of a config section that has a range (lists element by element)."""
    for f in dataclasses.fields(values):
        key = f"{section}.{f.name}"
        value = getattr(values, f.name)
        if key not in RANGES or value is None:
            continue
        for v in _flat(value):
            RANGES[key].check(key, v)


def _flat(value) -> list:
    """The numbers of a value, a list or a list of lists (robot.ranges)."""
    return [x for v in value for x in _flat(v)] if isinstance(value, tuple) else [value]


@dataclass(frozen=True)
class SimConfig:
    backend: str = "kinematic"  # kinematic | mjx
    n_substeps: int | None = None  # physics steps per DMP step (mjx); None: the robot's, see robot.n_substeps
    kp: tuple[float, ...] | None = None  # PD gains: one value, one per robot joint, or None (the robot's)
    kd: tuple[float, ...] | None = None
    solver_iterations: int = 1
    limits: str = "model"  # model (keep the model's joint limits) | off
    contacts: str = "task"  # task (those the task can make) | robot (no self-collisions) | model (all) | off

    def validate(self) -> None:
        _choice("sim.backend", self.backend, tuple(sim_lib.BACKENDS))
        _choice("sim.limits", self.limits, robot_lib.LIMIT_MODES)
        _choice("sim.contacts", self.contacts, robot_lib.CONTACT_MODES)
        _check_ranges("sim", self)


@dataclass(frozen=True)
class RobotConfig:
    """``robot``: a shipped robot's name or an MJCF file (relative to the config file), given as
    that string or as ``model`` with the options of an MJCF robot (see ``robot.from_file``)."""

    model: str = "nao"
    joints: tuple[str, ...] = ()  # driven joints to list first (per-joint values follow this order); () = model order
    site: str | None = None  # end-effector site, or a body; None = the site 'ee' or the only site
    kp: tuple[float, ...] | None = None  # default PD gains: one value or one per joint; None = actuation's
    kd: tuple[float, ...] | None = None
    ranges: tuple[tuple[float, ...], ...] = ()  # [lo, hi] per joint; () = the model's limits
    actuate: tuple[str, ...] = ()  # joints the file leaves passive that get a PD actuator all the same

    def __str__(self) -> str:
        return self.model if self.model in robot_lib.ROBOTS else Path(self.model).name

    def raw(self):
        """The value to write back: the model alone when no option is set."""
        options = {k: getattr(self, k) for k in robot_lib.OPTIONS if getattr(self, k) not in (None, ())}
        return {"model": self.model, **options} if options else self.model


@dataclass(frozen=True)
class DMPConfig:
    forcing: str = "ilwr"  # lwr | ilwr
    n_basis: int = 10
    n_steps: int = 100
    dt: float = 0.05
    alpha_x: float = 25.0
    phase: str = "linear"  # linear | exponential
    alpha_s: float = 4.0
    gating: str = "sigmoid"  # sigmoid | phase | none
    alpha_h: float = 20.0
    width_scale: float = 1.0
    n_substeps: int = 1  # Euler sub-steps per DMP step
    ridge: float = 1e-6
    scaling: str = "span"  # span (g - x0, 1 where g = x0: the paper's) | floored (|g - x0| >= 0.1 x range)
    integrator: str = "semi_implicit"  # semi_implicit | explicit (x from the old v: the 2010 reference)
    phase_steps: str = "exact"  # exact | euler (the exponential phase by Euler steps: the 2010 reference)

    def validate(self) -> None:
        _choice("dmp.forcing", self.forcing, types_lib.FORCINGS)
        _choice("dmp.phase", self.phase, dmp_lib.PHASES)
        _choice("dmp.gating", self.gating, dmp_lib.GATINGS)
        _choice("dmp.scaling", self.scaling, dmp_lib.SCALINGS)
        _choice("dmp.integrator", self.integrator, dmp_lib.INTEGRATORS)
        _choice("dmp.phase_steps", self.phase_steps, dmp_lib.PHASE_STEPS)
        if self.phase_steps == "euler" and self.phase != "exponential":
            _fail("dmp.phase_steps", "exact with dmp.phase = linear (Euler steps are of the exponential phase)",
                  self.phase_steps)
        _check_ranges("dmp", self)
        if self.n_basis > self.n_steps:  # more basis functions than samples of the movement
            _fail("dmp.n_basis", f"at most dmp.n_steps = {self.n_steps} basis functions", self.n_basis)
        # Semi-implicit Euler of the critically damped spring (beta_x = alpha_x / 4) is stable iff
        # u = alpha_x h / tau < 4 (sqrt(2) - 1), h = dt / n_substeps, tau = n_steps dt (Jury's test).
        stable = EULER_LIMIT * self.n_steps * self.n_substeps
        if self.alpha_x >= stable:
            _fail("dmp.alpha_x", f"less than {EULER_LIMIT:.4g} x dmp.n_steps x dmp.n_substeps = {stable:.4g} "
                  "(the Euler steps diverge beyond; raise dmp.n_substeps)", self.alpha_x)

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt


@dataclass(frozen=True)
class DemoConfig:
    kind: str = "file"  # file | minimum_jerk
    file: str | None = None  # CSV/NPY: time column + one column per joint

    def validate(self) -> None:
        _choice("demo.kind", self.kind, demonstration.KINDS)
        if self.kind == "file" and not self.file:
            _fail("demo.file", "a CSV or NPY file when demo.kind is 'file'", self.file)


@dataclass(frozen=True)
class ViaConfig:
    """A via-point: where (``point``, in ``space``) and when (``time``); task.via and every entry of
    task.extra_vias (whose space is task.via's: their mappings have no ``space`` key)."""

    point: tuple[float, ...] = ()  # joint values (space: joint) or an xyz site position (space: task)
    time: float = 2.5  # seconds, in (0, T]
    space: str = "joint"  # joint | task


# A field's metadata key: the names its records take from elsewhere, never from their own keys.
SHARED = "shared"


@dataclass(frozen=True)
class TaskConfig:
    joints: tuple[str, ...] = ()  # the learned joints, in the order of start/goal/via
    start: tuple[float, ...] = ()  # () = the demonstration's first sample (demo.kind file)
    goal: tuple[float, ...] = ()  # () = its last sample
    via: ViaConfig = field(default_factory=ViaConfig)
    # More via-points, each {point, time}: their space is task.via.space (set by __post_init__).
    extra_vias: tuple[ViaConfig, ...] = field(default=(), metadata={SHARED: ("space",)})

    hold: tuple[float, ...] = ()  # one value per robot joint: where the unlearned ones are held; () = qpos0

    def __post_init__(self):
        extras = tuple(dataclasses.replace(v, space=self.via.space) for v in self.extra_vias)
        object.__setattr__(self, "extra_vias", extras)

    @property
    def vias(self) -> tuple:
        return (self.via,) + self.extra_vias


@dataclass(frozen=True)
class CostConfig:
    """Weights of the paper's Eq. 9; the printed acceleration weight is illegible, 1e3 is ours."""

    acc: float = 1e3
    force: float = 1.0
    via: float = 1e10
    terminal: float = 1e3
    control: float = 0.0
    # seconds, or None: acc, force and control charged up to it, the terminal term at every step after
    # (the 2010 reference's windows); None: the whole movement and the terminal term once (Eq. 9).
    horizon: float | None = None

    def validate(self) -> None:
        _check_ranges("cost", self)


@dataclass(frozen=True)
class PI2Config:
    method: str = "pi2"  # pi2 (per time step) | pibb (episodic) | cma_es | sep_cma_es | snes (evosax) | adam
    n_rollouts: int = 10
    n_updates: int = 100
    noise_units: str | None = None  # weights | trajectory; None: trajectory for an MJCF robot, else weights
    noise: float | None = None  # initial exploration std σ0; None: 20 (weights) or the task's (trajectory)
    noise_min: float = 0.0
    schedule: str = "exponential"  # constant | exponential | linear | anneal
    decay: float = 0.98
    temperature: float = 10.0  # h of the softmax over normalised costs
    projection: bool = True
    n_reuse: int = 0
    covariance: str = "fixed"  # fixed (schedule) | decay (Stulp & Sigaud: exponential schedule) | adapt (PI2-CMA)
    covariance_min: float = 0.0  # PI2-CMA's lower bound on its std, x noise (sigma_min floors it too)
    # its upper bound, x noise: 2 (Σ <= 4 σ0², chosen on the 1-D via task, docs/reference-runs.md);
    # None or .inf (a --set's null restores the default): unbounded (published; it runs away from σ0 = 200 there)
    covariance_max: float | None = 2.0
    covariance_weights: str = "averaged"  # PI2-CMA's roll-out weights: averaged (published) | start
    step_size: float = 1.0
    # The 2010 reference's (docs/reference-runs.md): constant (ε on every weight, held) | basis (only the
    # most active basis function's weight, held while it stays the most active); the time after which
    # no noise is added (None: never); how re-used roll-outs join: extra (besides n_rollouts fresh) | slots.
    exploration: str = "constant"
    noise_until: float | None = None
    reuse: str = "extra"

    def validate(self) -> None:
        _choice("pi2.method", self.method, methods.names())
        _choice("pi2.noise_units", self.noise_units, exploration.UNITS)
        _choice("pi2.schedule", self.schedule, pi2_lib.SCHEDULES)
        _choice("pi2.covariance", self.covariance, pi2_lib.COVARIANCE_UPDATES)
        _choice("pi2.covariance_weights", self.covariance_weights, pi2_lib.COVARIANCE_WEIGHTS)
        unbounded = self.covariance_max is not None and self.covariance_max == math.inf  # .inf: as null
        _check_ranges("pi2", dataclasses.replace(self, covariance_max=None) if unbounded else self)
        _choice("pi2.exploration", self.exploration, pi2_lib.EXPLORATIONS)
        _choice("pi2.reuse", self.reuse, pi2_lib.REUSES)
        if (self.exploration != "constant" or self.noise_until is not None) and (
                self.method != "pi2" or self.covariance == "adapt"):
            _fail("pi2.exploration", "constant (and pi2.noise_until null) unless pi2.method = pi2 with a fixed "
                  "covariance", self.exploration)
        if self.covariance == "decay" and self.schedule != "exponential":
            _fail("pi2.schedule", "exponential with pi2.covariance = decay (Σ <- pi2.decay² Σ)", self.schedule)
        if self.covariance_max is not None and self.covariance_max <= self.covariance_min:
            _fail("pi2.covariance_max", f"more than pi2.covariance_min = {self.covariance_min:g} (or null: unbounded)",
                  self.covariance_max)
        if self.n_reuse >= self.n_rollouts:
            _fail("pi2.n_reuse", f"an integer in [0, pi2.n_rollouts = {self.n_rollouts})", self.n_reuse)
        # Re-use and covariance adaptation are PI²'s; an evosax strategy adapts its own, Adam samples none.
        if not methods.get(self.method).pi2_family and self.n_reuse:
            _fail("pi2.n_reuse", f"0 with pi2.method = {self.method}", self.n_reuse)
        if not methods.get(self.method).pi2_family and self.covariance != "fixed":
            _fail("pi2.covariance", f"fixed with pi2.method = {self.method}", self.covariance)


@dataclass(frozen=True)
class TwoSpaceConfig:
    """Alternation of weight space (PI²) and basis space (mixture refit), DESIGN §2."""

    n_phases: int = 1  # 1: plain PI², no refit
    n_updates: int | None = None  # PI² updates per phase; None: pi2.n_updates / n_phases
    n_elites: int = 20
    em_iters: int = 20
    mode: str = "function"  # function | trajectory
    weights: str = "refit"  # refit | gmr
    weighted: bool = True  # weight elite points by their PI² probability
    width_min: float = 0.01
    tolerance: float = 0.01
    reset_noise: bool = False
    refit: bool = True  # off: the same phases, but no refit is ever accepted (traced: sweepable)

    def validate(self, pi2: "PI2Config") -> None:
        _choice("twospace.mode", self.mode, types_lib.MODES)
        _choice("twospace.weights", self.weights, types_lib.WEIGHT_SOURCES)
        _check_ranges("twospace", self)
        if self.n_updates is None and pi2.n_updates % self.n_phases:
            _fail("twospace.n_phases", f"a divisor of pi2.n_updates = {pi2.n_updates} (or set twospace.n_updates)",
                  self.n_phases)
        # The elite buffer sees (R + 1) roll-outs per update of a phase; more slots stay empty.
        capacity = self.updates_per_phase(pi2) * (pi2.n_rollouts + 1)
        if self.n_phases > 1 and self.n_elites > capacity:
            _fail("twospace.n_elites", f"at most {capacity} (the roll-outs of one phase: updates per phase x "
                  f"(pi2.n_rollouts + 1))", self.n_elites)

    def updates_per_phase(self, pi2: "PI2Config") -> int:
        return self.n_updates if self.n_updates is not None else pi2.n_updates // self.n_phases


@dataclass(frozen=True)
class DistributionConfig:
    """One randomised quantity: ``uniform: [lo, hi]`` or ``log_uniform: [lo, hi]`` (exactly one of
    them) of a scale factor of the file's value, or of the delay (whole physics steps, uniform
    only) or a noise's standard deviation."""

    uniform: tuple[float, ...] | None = None
    log_uniform: tuple[float, ...] | None = None

    def validate(self, key: str) -> None:
        name = key.rpartition(".")[2]
        given = [d for d in ("uniform", "log_uniform") if getattr(self, d) is not None]
        if len(given) != 1 or (name == "delay" and given != ["uniform"]):
            expected = ("uniform: [lo, hi] (whole physics steps)" if name == "delay" else
                        f"exactly one of uniform: [lo, hi] or log_uniform: [lo, hi] ({_UNITS.get(name, 'scale factors')})")
            _fail(key, expected, {d: list(getattr(self, d)) for d in given} or None)
        value = getattr(self, given[0])
        zero_ok = given[0] == "uniform" and name in ZERO_OK
        top = DELAY_MAX if name == "delay" else FACTOR_MAX
        if len(value) != 2 or not all(math.isfinite(v) for v in value) or not value[0] <= value[1] \
                or (value[0] < 0 if zero_ok else value[0] <= 0) or value[1] > top \
                or (name == "delay" and not all(float(v).is_integer() for v in value)):
            low = "0 <= lo" if zero_ok else "0 < lo"
            what = "whole numbers" if name == "delay" else ""
            _fail(f"{key}.{given[0]}", f"[lo, hi] with {low} <= hi <= {top:g} ({what or _UNITS.get(name, 'scale factors')})",
                  list(value))

    @property
    def bounds(self) -> tuple[float, float, bool]:
        """(low, high, log-uniform?)"""
        if self.uniform is not None:
            return self.uniform[0], self.uniform[1], False
        return self.log_uniform[0], self.log_uniform[1], True


FACTOR_MAX = 1e3  # the largest scale factor (or noise) a range may reach
DELAY_MAX = 1000  # the longest control delay (physics steps)
# Quantities a 0 still makes a model of: a factor 0 of damping, friction loss, armature, friction;
# no delay; no noise.
ZERO_OK = ("damping", "frictionloss", "armature", "friction") + types_lib.ABSOLUTE
_UNITS = {"position_noise": "std in rad or m", "velocity_noise": "std in rad/s or m/s"}


@dataclass(frozen=True)
class RandomizeConfig:
    """``randomize``: the models every roll-out is scored on (sim.backend mjx), drawn from the
    run's key; a quantity left out keeps the file's value. See docs/robustness.md."""

    mass: DistributionConfig | None = None  # body masses, and their inertias with them
    damping: DistributionConfig | None = None  # joint (dof) damping
    frictionloss: DistributionConfig | None = None  # joint (dof) friction loss
    armature: DistributionConfig | None = None  # joint (dof) armature
    friction: DistributionConfig | None = None  # geom friction (all three coefficients)
    kp: DistributionConfig | None = None  # PD gains
    kd: DistributionConfig | None = None
    force: DistributionConfig | None = None  # actuator force limits (where force-limited)
    delay: DistributionConfig | None = None  # physics steps the command reaches the actuators late
    position_noise: DistributionConfig | None = None  # std of the noise on q the PD law sees
    velocity_noise: DistributionConfig | None = None  # std of the noise on qd the PD law sees
    per_update: int = 1  # K models per roll-out and update; the roll-out's score is over them
    quantile: float | None = None  # None: the mean of the K costs; q: their q-quantile (risk-averse)
    draw: str = "update"  # update: an update's roll-outs share their K models; rollout: each its own

    def validate(self) -> None:
        for name in types_lib.RANDOMIZED:
            if getattr(self, name) is not None:
                getattr(self, name).validate(f"randomize.{name}")
        _check_ranges("randomize", self)
        if self.draw not in types_lib.DRAWS:
            _fail("randomize.draw", f"one of {list(types_lib.DRAWS)}", self.draw)

    def bounds(self) -> list[tuple[float, float, bool]]:
        """(low, high, log?) of every quantity of ``types.RANDOMIZED`` (left out: the file's value,
        ``types.nominal_value``)."""
        return [(types_lib.nominal_value(n),) * 2 + (False,) if getattr(self, n) is None else getattr(self, n).bounds
                for n in types_lib.RANDOMIZED]

    def randomized(self) -> tuple[str, ...]:
        """The quantities a drawn model varies: those whose range is not the file's value alone
        (a zero-width range at factor 1, delay 0 or noise 0 varies nothing)."""
        return tuple(n for n, (lo, hi, _) in zip(types_lib.RANDOMIZED, self.bounds())
                     if not lo == hi == types_lib.nominal_value(n))


INITS = ("imitate", "zeros")  # start points besides a file (start.py)


@dataclass(frozen=True)
class Config:
    seed: int = 0
    init: str = "imitate"  # imitate (the demonstration) | zeros | FILE: a run folder, export .json or .npz
    robot: RobotConfig = field(default_factory=RobotConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    dmp: DMPConfig = field(default_factory=DMPConfig)
    demo: DemoConfig = field(default_factory=DemoConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    pi2: PI2Config = field(default_factory=PI2Config)
    twospace: TwoSpaceConfig = field(default_factory=TwoSpaceConfig)
    randomize: RandomizeConfig | None = None  # None: the file's model alone (docs/robustness.md)
    base_dir: str = field(default=".", compare=False, repr=False)  # where relative files resolve

    def __post_init__(self):
        if isinstance(self.robot, str):  # Config(robot="scara") from Python
            object.__setattr__(self, "robot", RobotConfig(model=self.robot))
        RANGES["seed"].check("seed", self.seed)
        _check_ranges("robot", self.robot)
        self.sim.validate()
        self.dmp.validate()
        if self.init == "imitate":
            self.demo.validate()
        else:
            _validate_start(self)
        self.cost.validate()
        object.__setattr__(self, "pi2", _with_default_noise(self))
        self.pi2.validate()
        self.twospace.validate(self.pi2)
        if self.randomize is not None:
            self.randomize.validate()
            if not sim_lib.get(self.sim.backend).mjx_model:
                _fail("randomize", f"no randomize section with sim.backend = {self.sim.backend} (it has no dynamics "
                      "to randomise; use sim.backend: mjx)", "a section")
            if methods.get(self.pi2.method).gradient:
                _fail("randomize", f"no randomize section with pi2.method = {self.pi2.method} (its gradient is "
                      "of the nominal model's cost)", "a section")
        _validate_task(self)
        _validate_reference(self)

    @property
    def init_path(self) -> Path | None:
        """The file or folder ``init`` names (relative to the config's folder), None for a mode."""
        if self.init in INITS:
            return None
        path = Path(self.init).expanduser()
        return path if path.is_absolute() else Path(self.base_dir) / path

    @property
    def n_updates(self) -> int:
        """PI² updates of the whole run: phases x updates per phase."""
        return self.twospace.n_phases * self.twospace.updates_per_phase(self.pi2)


WEIGHT_NOISE = 20.0  # pi2.noise's default in weight units (the paper's configs)
TRAJECTORY_NOISE = 0.05  # ... in trajectory units: this share of the smallest learned joint's range
UNBOUNDED_NOISE = 0.1  # rad (m): ... where every learned joint is unbounded


def _validate_reference(cfg: "Config") -> None:
    """The 2010 reference's options (docs/reference-runs.md) that need other sections."""
    if cfg.cost.horizon is not None and not cfg.dmp.dt <= cfg.cost.horizon <= cfg.dmp.duration:
        _fail("cost.horizon", f"a time in [dmp.dt, dmp.n_steps x dmp.dt = {cfg.dmp.duration:g}] s (or null)",
              cfg.cost.horizon)
    if cfg.pi2.noise_until is not None and not cfg.dmp.dt <= cfg.pi2.noise_until <= cfg.dmp.duration:
        _fail("pi2.noise_until", f"a time in [dmp.dt, dmp.n_steps x dmp.dt = {cfg.dmp.duration:g}] s (or null)",
              cfg.pi2.noise_until)


def _with_default_noise(cfg: "Config") -> PI2Config:
    """pi2 with its unit and σ0 resolved where left out: ``trajectory`` for a user's MJCF robot
    (``robot`` a file) and ``weights`` for a shipped one; σ0 20 in weight units, in trajectory
    units :data:`TRAJECTORY_NOISE` x the smallest range of the learned joints (see
    :func:`default_noise`). The resolved values are what ``config.yaml`` records."""
    p = cfg.pi2
    units = p.noise_units or ("weights" if cfg.robot.model in robot_lib.ROBOTS else "trajectory")
    noise = p.noise if p.noise is not None else default_noise(cfg, units)
    return dataclasses.replace(p, noise_units=units, noise=noise)


def default_noise(cfg: "Config", units: str) -> float:
    """σ0 where ``pi2.noise`` is left out: :data:`WEIGHT_NOISE` in weight units; in trajectory units
    :data:`TRAJECTORY_NOISE` x the narrowest finite range of ``task.joints`` (rad, m for a slide
    joint), :data:`UNBOUNDED_NOISE` if none is finite."""
    if units == "weights":
        return WEIGHT_NOISE
    spec = robot_lib.spec(cfg.robot, cfg.base_dir)
    ranges = dict(zip(spec.joints, spec.ranges))
    widths = [hi - lo for lo, hi in (ranges[j] for j in cfg.task.joints if j in ranges) if math.isfinite(hi - lo)]
    return round(TRAJECTORY_NOISE * min(widths), 6) if widths else UNBOUNDED_NOISE


def _validate_start(cfg: Config) -> None:
    """A start point other than imitation: an existing file, and the start and goal given (no
    demonstration supplies them)."""
    path = cfg.init_path
    if path is not None and not path.exists():
        _fail("init", "imitate, zeros, or an existing run folder, .json export or .npz of weights", cfg.init)
    for key in ("start", "goal"):
        if not getattr(cfg.task, key):
            _fail(f"task.{key}", f"one value per joint of task.joints with init = {cfg.init} "
                  "(no demonstration gives it)", getattr(cfg.task, key))


def _validate_task(cfg: Config) -> None:
    spec = robot_lib.spec(cfg.robot, cfg.base_dir)
    for name in ("kp", "kd"):
        value = getattr(cfg.sim, name)
        if value is not None and len(value) not in (1, len(spec.joints)):
            _fail(f"sim.{name}", f"one gain or {len(spec.joints)} (one per joint of {cfg.robot})", list(value))
    task = cfg.task
    if not task.joints:
        _fail("task.joints", f"a non-empty list of joints of {cfg.robot} {list(spec.joints)}", task.joints)
    passive = dict(spec.passive)
    for name in task.joints:
        if passive.get(name) in ("ball", "free"):
            _fail("task.joints", f"hinge or slide joints; {name!r} is a {passive[name]} joint", list(task.joints))
        if name in passive:
            raise ConfigError(f"task.joints: {name!r} is not driven by an actuator of {cfg.robot} (it stays passive); "
                              f"list it in robot.actuate to learn it")
    unknown = [j for j in task.joints if j not in spec.joints]
    if unknown or len(set(task.joints)) != len(task.joints):
        _fail("task.joints", f"distinct joints of {cfg.robot} {list(spec.joints)}", list(task.joints))
    ranges = {name: r for name, r in zip(spec.joints, spec.ranges)}
    for key in ("start", "goal"):
        _joint_values(f"task.{key}", getattr(task, key), task.joints, ranges)
    if task.hold:
        _joint_values("task.hold", task.hold, spec.joints, ranges, "robot joint")
    _choice("task.via.space", task.via.space, task_lib.VIA_SPACES)
    if task.via.space == "task" and not spec.site:
        sites = [m.site(i).name for m in [robot_lib.compiled_file(spec.xml)] for i in range(m.nsite)]
        _fail("robot.site", f"the end-effector site or body of {cfg.robot} for a task-space via-point "
              f"(it has no site 'ee' and {len(sites)} sites {sites})", None)
    for i, via in enumerate(task.vias):
        key = "task.via" if i == 0 else f"task.extra_vias[{i - 1}]"
        if via.space == "joint":
            _joint_values(f"{key}.point", via.point, task.joints, ranges)
        elif len(via.point) != 3 or not all(math.isfinite(v) for v in via.point):
            _fail(f"{key}.point", "3 finite coordinates (x, y, z) in metres for a task-space via-point", via.point)
        if not 0 < via.time <= cfg.dmp.duration:
            _fail(f"{key}.time", f"a time in (0, T = {cfg.dmp.duration:g}] s", via.time)


def _joint_values(key, values, joints, ranges, which="joint of task.joints") -> None:
    if len(values) != len(joints):
        _fail(key, f"{len(joints)} values, one per {which} {list(joints)}", list(values))
    for name, value in zip(joints, values):
        lo, hi = ranges[name]
        if not (math.isfinite(value) and lo <= value <= hi):
            _fail(key, f"{name} within its range [{lo:g}, {hi:g}]", value)


def _choice(key, value, choices) -> None:
    if value not in choices:
        _fail(key, f"one of {list(choices)}", value)


# --------------------------------------------------------------------------------------------
# Mapping -> dataclass conversion with type checks.


def from_dict(raw: dict, base_dir: str = ".") -> Config:
    """Build a validated :class:`Config` from a plain mapping (e.g. parsed YAML)."""
    values = _build(Config, raw, "")
    return Config(**_with_demo_ends(values, base_dir), base_dir=base_dir)


def _with_demo_ends(values: dict, base_dir: str) -> dict:
    """``values`` with task.start / task.goal, where left out, set to the first / last sample of
    the demonstration file (ConfigError naming the file if it cannot be read)."""
    task, demo, dmp = (values.get(k, cls()) for k, cls in (("task", TaskConfig), ("demo", DemoConfig),
                                                             ("dmp", DMPConfig)))
    if (task.start and task.goal) or not task.joints or demo.kind != "file" or not demo.file:
        return values
    if values.get("init", "imitate") != "imitate":  # no demonstration is read: start and goal are required
        return values
    _, x = demonstration.load(demonstration.resolve(demo.file, base_dir), len(task.joints), 2 * dmp.n_basis, task.joints)
    ends = {"start": task.start or tuple(map(float, x[0])), "goal": task.goal or tuple(map(float, x[-1]))}
    return {**values, "task": dataclasses.replace(task, **ends)}


def _keys(cls, shared: tuple[str, ...] = ()) -> dict[str, dataclasses.Field]:
    """The fields of a config record that its mapping spells out (not base_dir, not ``shared``)."""
    return {f.name: f for f in dataclasses.fields(cls) if f.name != "base_dir" and f.name not in shared}


def _build(cls, raw, prefix: str, shared: tuple[str, ...] = ()) -> dict:
    """Keyword arguments of ``cls`` from the mapping ``raw`` (its keys under ``prefix``), type-checked."""
    if not isinstance(raw, dict):
        _fail(prefix.rstrip(".") or "config", "a mapping of keys", raw)
    fields = _keys(cls, shared)
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        key = f"{prefix}{unknown[0]}"
        raise ConfigError(f"{key}: unknown key; expected one of {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    out = {}
    for name, value in raw.items():
        out[name] = _coerce(hints[name], value, f"{prefix}{name}", fields[name].metadata.get(SHARED, ()))
    return out


def _coerce(tp, value, key: str, shared: tuple[str, ...] = ()):
    """``value`` checked against the type ``tp`` (records built, numbers widened); ``shared``: see SHARED."""
    if tp is RobotConfig and isinstance(value, str):
        value = {"model": value}  # robot: nao, or robot: arm.xml
    if dataclasses.is_dataclass(tp):
        return tp(**_build(tp, value if value is not None else {}, f"{key}.", shared))
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(inner, value, key, shared)
    if origin is tuple:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)):
            _fail(key, f"a list of {args[0].__name__}", value)
        if dataclasses.is_dataclass(args[0]):
            return tuple(_coerce(args[0], v, f"{key}[{i}]", shared) for i, v in enumerate(value))
        return tuple(_coerce(args[0], v, key) for v in value)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(key, "true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(key, "an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(key, "a number", value)
        return float(value)
    if tp is str:
        if value is False and key in ("sim.limits", "sim.contacts"):
            return "off"  # YAML reads a bare `off` as false
        if not isinstance(value, str):
            _fail(key, "a string", value)
        return value
    raise TypeError(f"unsupported config type {tp} for {key}")


def to_dict(cfg: Config) -> dict:
    """The resolved config as a plain mapping (what ``config.yaml`` of a run holds)."""

    def plain(value, shared=()):
        if dataclasses.is_dataclass(value):
            return {name: plain(getattr(value, name), f.metadata.get(SHARED, ()))
                    for name, f in _keys(type(value), shared).items()}
        if isinstance(value, tuple):
            return [plain(v, shared) for v in value]
        return value

    out = {**plain(cfg), "robot": cfg.robot.raw()}
    if cfg.randomize is None:  # the nominal config reads (and fingerprints) as it did before randomize
        del out["randomize"]
    else:  # a quantity left out is left out (not null)
        out["randomize"] = {k: v for k, v in out["randomize"].items() if v is not None}
        for name in types_lib.RANDOMIZED:
            if name in out["randomize"]:
                out["randomize"][name] = {k: v for k, v in out["randomize"][name].items() if v is not None}
    return out


# --------------------------------------------------------------------------------------------
# YAML: one loader for files, --set and --grid.


class Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 numbers and no silent duplicate keys.

    YAML 1.1 reads ``1e10``, ``-1e3`` and ``1e-8`` (no dot, or no sign in the exponent) as strings;
    here they are floats, like ``1.0e+10``. A key given twice in one mapping is an error naming the
    key and its line (PyYAML would keep the second). ``on``/``yes`` stay booleans, as before.
    """

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, str) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice (lines {seen[key]} and {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


_FLOAT_1_2 = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$"
                        r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$")
Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789."))
# Integers keep their own tag: the int resolver is tried first only if it is first in the list.
for _first, _resolvers in Loader.yaml_implicit_resolvers.items():
    _resolvers.sort(key=lambda r: r[0] != "tag:yaml.org,2002:int")


def parse_value(text: str):
    """A ``--set`` or ``--grid`` value: one YAML scalar or list, read like a file's values."""
    return yaml.load(text, Loader=Loader)


# --------------------------------------------------------------------------------------------
# Files and overrides.


def split_assignment(text: str, flag: str, form: str, example: str) -> tuple[str, str]:
    """``a.b=...`` -> ("a.b", the text after '='); ConfigError naming ``flag`` if malformed."""
    if "=" not in text:
        raise ConfigError(f"{flag} {text!r}: expected {form}, e.g. {example}")
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"{flag} {text!r}: expected a dotted key before '=', e.g. {example}")
    return key, raw


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b=value`` -> (["a", "b"], value), the value parsed as a YAML scalar or list."""
    key, raw_value = split_assignment(text, "--set", "KEY=VALUE", "pi2.noise=0.2")
    try:
        value = parse_value(raw_value) if raw_value.strip() else None
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {key}: value {raw_value!r} is not valid YAML ({err.problem})") from None
    return key.split("."), value


def apply_overrides(raw: dict, overrides: Sequence[str]) -> dict:
    """Return a copy of ``raw`` with every dotted override set (missing sections are created)."""
    raw = _deep_copy(raw)
    for text in overrides:
        path, value = parse_override(text)
        node = raw
        for i, part in enumerate(path[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {'.'.join(path)}: {'.'.join(path[: i + 1])} is not a section")
            node = child
        if value is None:  # key=null (or key=): the key's default
            node.pop(path[-1], None)
        else:
            node[path[-1]] = value
    return raw


def _deep_copy(raw):
    if isinstance(raw, dict):
        return {k: _deep_copy(v) for k, v in raw.items()}
    if isinstance(raw, list):
        return [_deep_copy(v) for v in raw]
    return raw


def read_yaml(path: str | Path) -> dict:
    """Parse a YAML config file into a mapping; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        raw = yaml.load(path.read_text(), Loader=Loader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {getattr(err, 'problem', err)}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of config sections at the top level")
    return raw


class SweepFile(ConfigError):
    """A sweep's config.yaml (a top-level ``sweep`` section) given where a run's config belongs;
    ``sweepdir.run_hint`` says what to run instead."""

    def __init__(self, path):
        self.path = Path(path)
        super().__init__(f"{path}: the config of a sweep (it has a 'sweep:' section); run it with tsjax sweep {path}")


def load_config(path: str | Path, overrides: Sequence[str] = (), raw: dict | None = None) -> Config:
    """Read, override and validate a config. Relative data files resolve against its folder.

    ``raw``: the file's mapping when the caller read it already (a sweep, without its section).
    A sweep's config.yaml (a top-level ``sweep`` section) is refused (:class:`SweepFile`)."""
    if raw is None:
        raw = read_yaml(path)
        if "sweep" in raw:
            raise SweepFile(path)
    raw = apply_overrides(raw, overrides)
    base_dir = Path(path).resolve().parent
    cfg = from_dict(raw, base_dir=str(base_dir))
    demo_file, robot_file = cfg.demo.file, cfg.robot.model
    # Keep the resolved config of a run usable from anywhere (resume, re-run).
    if demo_file and not Path(demo_file).is_absolute() and (base_dir / demo_file).exists():
        cfg = dataclasses.replace(cfg, demo=dataclasses.replace(cfg.demo, file=str(base_dir / demo_file)))
    if robot_file not in robot_lib.ROBOTS and not Path(robot_file).is_absolute():
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, model=str(base_dir / robot_file)))
    if cfg.init_path is not None and not Path(cfg.init).expanduser().is_absolute():
        cfg = dataclasses.replace(cfg, init=str(cfg.init_path))
    return cfg


def fingerprint(cfgs: Sequence[Config], **batching) -> str:
    """A hash of resolved configs and how they are batched (``seeds=``, ``max_batch=``, ...): a
    checkpoint only resumes the run it came from, and every process of a job must agree on it."""
    data = {"configs": [to_dict(c) for c in cfgs], **batching}
    return hashlib.sha256(yaml.safe_dump(data, sort_keys=True).encode()).hexdigest()[:16]


def check_count(name: str, value) -> None:
    """The one check of a count (``--seeds``, ``--max-batch``, the API's ``seeds``, a sweep's
    ``sweep.seeds``): a positive integer, else ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name}: expected a positive integer, got {value!r}")
