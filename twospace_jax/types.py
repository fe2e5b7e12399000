"""The records a compiled program is made of: static specs (hashable, jit static arguments) and
traced parameters (arrays, batched over the runs of a sweep), decided by type (STYLE 2).

A leaf: it imports nothing of the package but the search interface's records (:mod:`.search`,
itself a leaf), so every module can use them and none has to import the code that builds them
from a config (:mod:`.problem`). The maths modules read them; they never see a ``Config``.

* the movement: :class:`DMPSpec` (and :func:`n_weights`);
* the simulator: :class:`SimSpec` (static), :class:`SimParams` (PD gains), :class:`Motion` (what
  a roll-out records for the cost), randomised models' :class:`Ranges` and :class:`Dynamics`;
* the task: :class:`TaskSpec`, :class:`TaskParams` with its :class:`Targets` and
  :class:`CostWeights` (Eq. 9);
* a whole problem: :class:`Spec` (the program's static argument) and :class:`Hyper` (its traced
  numbers), with the basis refit's :class:`RefitSpec` and :class:`RefitParams`.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from twospace_jax.search import SearchParams, SearchSpec

FORCINGS = ("lwr", "ilwr")  # w_i s per basis function, or the slope and offset A_i s + B_i
MODES = ("function", "trajectory")  # what the basis refit projects, see RefitSpec.mode
WEIGHT_SOURCES = ("refit", "gmr")  # where the refit's new weights come from, see RefitSpec.weight_source
SEED_LIMIT = 2**31  # seeds are int32 (jax.random.key); seed + N - 1 of --seeds N must stay below


def n_weights(forcing: str, n_basis: int) -> int:
    """M, the number of weights per joint: K for LWR, 2K for iLWR."""
    if forcing not in FORCINGS:
        raise ValueError(f"forcing must be one of {FORCINGS}, got {forcing!r}")
    return n_basis if forcing == "lwr" else 2 * n_basis


def float_dtype():
    """JAX's default float: float32, or float64 when x64 is enabled."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


# --------------------------------------------------------------------------------------------
# The movement.


@dataclasses.dataclass(frozen=True)
class DMPSpec:
    """Static description of the primitive: everything that fixes shapes or code paths."""

    n_steps: int = 100
    dt: float = 0.05
    forcing: str = "ilwr"
    n_basis: int = 10
    alpha_x: float = 25.0
    phase: str = "linear"
    alpha_s: float = 4.0
    gating: str = "sigmoid"
    alpha_h: float = 20.0
    width_scale: float = 1.0
    n_substeps: int = 1
    # dmp.scaling floored: per joint, the floor of |g - x0| in the forcing's amplitude (dmp.amplitude);
    # () = span, the paper's (g - x0, 1 where g = x0).
    amplitude_floor: tuple[float, ...] = ()
    # dmp.integrator: semi_implicit (x from the new v, default) | explicit (x from the old v: the 2010
    # reference's dcp.m); dmp.phase_steps: exact (s = exp(-alpha_s t/tau)) | euler (its Euler steps).
    integrator: str = "semi_implicit"
    phase_steps: str = "exact"

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt

    @property
    def n_weights(self) -> int:
        return n_weights(self.forcing, self.n_basis)


# --------------------------------------------------------------------------------------------
# The simulator.


class Motion(NamedTuple):
    """Joint states of the learned joints at t_1..t_N and the end-effector site position."""

    q: Float[Array, "steps dofs"]
    qd: Float[Array, "steps dofs"]
    qdd: Float[Array, "steps dofs"]
    site: Float[Array, "steps 3"]


@dataclasses.dataclass(frozen=True)
class SimSpec:
    """Static simulation settings (hashable: part of a jit static argument)."""

    backend: str = "kinematic"  # a name of sim.BACKENDS
    joint_index: tuple[int, ...] = ()  # learned joints inside the robot's joint vector
    ranges: tuple[tuple[float, float], ...] = ()  # of the learned joints (references are clipped)
    n_joints: int = 0  # all PD-driven joints of the robot
    n_substeps: int = 1  # physics steps per DMP step
    # Where the robot's joints live in the model (empty: joint i is qpos i and qvel i, as in the
    # shipped robots) and the end-effector site.
    qpos_index: tuple[int, ...] = ()
    dof_index: tuple[int, ...] = ()
    site: str = "ee"
    dt: float = 0.0  # the DMP step (point_mass integrates at it; 0: not needed)
    # randomize.per_update: every roll-out is scored on this many drawn models (0: the nominal
    # model alone, no randomisation traced at all).
    per_update: int = 0
    # The quantities of RANDOMIZED a drawn model varies (empty: none does, the nominal program
    # whatever K), whether an update's roll-outs share their K models ("update") or each draws
    # its own ("rollout"), and the largest control delay a model may draw (physics steps: the
    # length of the delay line).
    randomized: tuple[str, ...] = ()
    draw: str = "update"
    delay_max: int = 0


# The randomised quantities (config ``randomize.<name>``). The first eight are scale factors of
# the file's value drawn per element: a body's mass (and its inertia with it), a dof's damping,
# friction loss and armature, a geom's friction (all three coefficients), an actuator's kp, kd and
# force limits. The last three are drawn per model, in their own units: the control delay (whole
# physics steps) and the standard deviations of the noise on the position and velocity the PD law
# sees (rad or m, rad/s or m/s).
FACTORS = ("mass", "damping", "frictionloss", "armature", "friction", "kp", "kd", "force")
ABSOLUTE = ("delay", "position_noise", "velocity_noise")
RANDOMIZED = FACTORS + ABSOLUTE
DRAWS = ("update", "rollout")  # randomize.draw, see SimSpec.draw


def nominal_value(name: str) -> float:
    """A quantity's value in the file's own model: factor 1, no delay, no noise."""
    return 0.0 if name in ABSOLUTE else 1.0


class Ranges(NamedTuple):
    """Traced distributions, one entry per name of :data:`RANDOMIZED` [Q] (a sweep over them never
    recompiles): uniform in [low, high], or log-uniform where ``log`` (the delay: whole steps,
    uniform over low..high); and how a roll-out's K costs make its score (``quantile`` where
    ``use_quantile``, else the mean)."""

    low: Float[Array, "quantities"]
    high: Float[Array, "quantities"]
    log: Bool[Array, "quantities"]
    quantile: Float[Array, ""]
    use_quantile: Bool[Array, ""]


class Dynamics(NamedTuple):
    """One drawn model: the scale factor of every element (1: the file's value), the delay and the
    noise; None for a quantity ``SimSpec.randomized`` leaves at the file's value."""

    mass: Float[Array, "bodies"] | None = None  # body_mass and body_inertia
    damping: Float[Array, "dofs"] | None = None
    frictionloss: Float[Array, "dofs"] | None = None
    armature: Float[Array, "dofs"] | None = None
    friction: Float[Array, "geoms"] | None = None
    kp: Float[Array, "actuators"] | None = None
    kd: Float[Array, "actuators"] | None = None
    force: Float[Array, "actuators"] | None = None  # actuator_forcerange (where the actuator is force-limited)
    delay: Float[Array, "1"] | None = None  # physics steps (a whole number) the command reaches the actuator late
    position_noise: Float[Array, "1"] | None = None  # std of the noise on q the PD law sees
    velocity_noise: Float[Array, "1"] | None = None  # std of the noise on qd the PD law sees
    noise_key: jax.Array | None = None  # draws the noise of every physics step (with either noise)


class SimParams(NamedTuple):
    """Traced simulation numbers (a gain sweep never recompiles)."""

    kp: Float[Array, "joints"]  # PD gains of every robot joint (mjx)
    kd: Float[Array, "joints"]
    hold: Float[Array, "joints"]  # where the joints that are not learned are held (task.hold)
    ranges: Ranges | None = None  # randomize: the distributions the roll-outs' models are drawn from
    dynamics: Dynamics | None = None  # one roll-out's drawn model (set per roll-out by the learner)


# --------------------------------------------------------------------------------------------
# The task.


class CostWeights(NamedTuple):
    """Traced weights of the task terms of Eq. 9 (arrays, so a sweep over them never recompiles).

    The control cost's weight is the search's (``SearchParams.control``).
    """

    acc: Float[Array, ""]
    force: Float[Array, ""]
    via: Float[Array, ""]
    terminal: Float[Array, ""]


class Targets(NamedTuple):
    """Where the movement should go: goal [D], via-points [V, P] and their one-hot steps [V, N].

    P is D for joint-space via-points and 3 for task-space (end-effector site) via-points.
    """

    goal: Float[Array, "dofs"]
    via_points: Float[Array, "vias coords"]
    via_steps: Float[Array, "vias steps"]


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """Static part of a task."""

    dmp: DMPSpec
    n_dofs: int
    task_space: bool = False  # via-points of the end-effector site, not of the joints
    sim: SimSpec = SimSpec()
    # cost.horizon in steps: acceleration, force and control are charged at steps 0..horizon-1 and
    # the terminal term at every later step (the 2010 reference's windows); None: Eq. 9 as it is.
    horizon: int | None = None


class TaskParams(NamedTuple):
    """Traced numbers of a task (batchable over runs)."""

    start: Float[Array, "dofs"]
    targets: Targets
    cost_weights: CostWeights


# --------------------------------------------------------------------------------------------
# A whole problem.


@dataclasses.dataclass(frozen=True)
class RefitSpec:
    """Static settings of the basis refit."""

    n_iter: int = 20  # EM iterations
    mode: str = "function"  # function: project the best forcing profile; trajectory: the paper's LfD
    weight_source: str = "refit"  # new DMP weights; refit: fit to the best policy; gmr: the GMR slopes/offsets
    weighted: bool = True  # weight elite points by their PI² probability
    width_min: float = 0.01  # floor of the new widths (phase units)
    cov_floor: float = 1e-6
    ridge: float = 1e-6
    reset_noise: bool = False


class RefitParams(NamedTuple):
    """Traced numbers of the basis refit."""

    tolerance: Float[Array, ""]  # a refit is kept if its cost <= (1 + tolerance) x the best cost
    enabled: Bool[Array, ""]  # twospace.refit: off, no refit is ever accepted (the same phases run)


@dataclasses.dataclass(frozen=True)
class Spec:
    """Static part of a problem (a jit static argument)."""

    task: TaskSpec
    search: SearchSpec = SearchSpec()
    n_elites: int = 0  # elite buffer of the basis refit (0: no two-space learning)

    def with_rollouts(self, n_rollouts: int) -> "Spec":
        """The same problem with another roll-out count (a sweep pads to its largest)."""
        return dataclasses.replace(self, search=dataclasses.replace(self.search, n_rollouts=n_rollouts))


class Hyper(NamedTuple):
    """Traced numbers of a problem: one run's hyperparameters and task (batchable over runs)."""

    task: TaskParams
    search: SearchParams
    refit: RefitParams
    sim: SimParams
