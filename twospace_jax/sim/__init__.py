"""Simulators: what the robot actually did when asked to follow a DMP reference.

Every backend turns the DMP's joint trajectory into a ``types.Motion``, the arrays the task cost
needs and nothing more: ``kinematic`` (:mod:`.kinematic`) returns the reference itself; ``mjx``
(:mod:`.mjx`) tracks it with the robot's PD actuators in MuJoCo MJX, ``mujoco`` (:mod:`.mjc`) with
the same actuators in MuJoCo C, called from inside the same program; ``point_mass``
(:mod:`.point_mass`) is the 2010 PI² reference's unit mass that integrates the DMP's acceleration
plus PD. ``auto`` is MuJoCo C on a CPU-only host and MJX where JAX's default device is an
accelerator (:func:`resolve`). :data:`BACKENDS` is the one place that names them and answers every
question about a backend (:class:`Backend`'s fields): the rest of the package asks those, never a
name, so a new backend is one module and one line here (or :func:`register`). :func:`simulate`
picks one by the static ``types.SimSpec``; the traced ``types.SimParams`` (PD gains) never
recompile.
"""

from typing import Any, Callable, NamedTuple

import jax
from jaxtyping import Array, Float

from twospace_jax.sim import kinematic, mjc, mjx, point_mass
from twospace_jax.types import Motion, SimParams, SimSpec


class Backend(NamedTuple):
    """A simulator backend: its roll-out, and what the rest of the package needs to know of it."""

    follow: Callable[..., Motion]  # (spec, params, model, trajectory, start [D], sites) -> Motion
    fix: str  # the config change a failed (non-finite) roll-out suggests
    # The roll-outs' model from robot.build's MjModel, (mj_model, site, threads) -> model; None: the
    # backend simulates no robot file (a task-space via-point then takes MJX's kinematics).
    model: Callable[[Any, str, int], Any] | None = None
    needs_dt: bool = False  # it integrates at the DMP's own step (SimSpec.dt)
    gradients: bool = True  # JAX can differentiate through it (pi2.method: adam)
    host: bool = False  # it runs on the host through a callback: no jax.export store, a site sensor

    @property
    def physical(self) -> bool:
        """Whether it simulates the robot's file: its actuators, physics step, contacts (and so can
        draw randomised models, check the PD loop's stability, play back)."""
        return self.model is not None


def _mjx_model(mj_model, site: str, threads: int):
    del site, threads  # MJX reads the site from the model; XLA picks its threads
    return mjx.make_model(mj_model)


BACKENDS: dict[str, Backend] = {
    "kinematic": Backend(kinematic.follow, fix="lower pi2.noise"),
    "mjx": Backend(mjx.track, fix="raise sim.n_substeps or lower sim.kp", model=_mjx_model),
    "mujoco": Backend(mjc.track, fix="raise sim.n_substeps or lower sim.kp", model=mjc.make_model, gradients=False,
                      host=True),
    "point_mass": Backend(point_mass.follow, fix="lower pi2.noise or sim.kp", needs_dt=True),
}
AUTO = "auto"  # sim.backend: the fastest physical engine for this host (resolve)
ALIASES = (AUTO,)  # the names sim.backend takes beside BACKENDS'; each resolves to one of them


def register(name: str, backend: Backend) -> None:
    """Add a backend under ``name`` (configs may then name it in ``sim.backend``)."""
    BACKENDS[name] = backend


def resolve(name: str, gradients: bool = False) -> str:
    """The backend ``name`` runs on: itself, or for ``auto`` MuJoCo C (``mujoco``) where JAX's
    default device is the CPU and MJX on an accelerator or where the search needs ``gradients``
    (asking JAX's backend starts it: in a job of several processes, after
    ``jax.distributed.initialize``)."""
    if name != AUTO:
        return name
    return "mjx" if gradients or jax.default_backend() != "cpu" else "mujoco"


def why(name: str, gradients: bool = False) -> str:
    """What the run's header and summary.json say of the choice: ``mujoco`` as asked, or ``mujoco
    (auto: JAX's default device is the CPU)``."""
    if name != AUTO:
        return name
    device = jax.default_backend()
    reason = ("the search needs gradients" if gradients else
              f"JAX's default device is {'the CPU' if device == 'cpu' else 'a ' + device.upper()}")
    return f"{resolve(name, gradients)} (auto: {reason})"


def physical(name: str) -> bool:
    """Whether the backend ``name`` simulates the robot's file (``auto`` does, whichever it picks),
    asked without starting JAX's backends."""
    return name == AUTO or get(name).physical


def differentiable(name: str) -> bool:
    """Whether JAX can differentiate through the backend ``name`` (``auto`` picks one it can for a
    gradient method, see :func:`resolve`), asked without starting JAX's backends."""
    return name == AUTO or get(name).gradients


def choices() -> tuple[str, ...]:
    """Every name ``sim.backend`` takes."""
    return (*BACKENDS, *ALIASES)


def get(name: str) -> Backend:
    """The backend ``name`` (``auto``: the one it resolves to); ValueError for a name no module implements."""
    name = resolve(name) if name == AUTO else name
    if name not in BACKENDS:
        raise ValueError(f"unknown sim.backend {name!r}; expected one of {choices()}")
    return BACKENDS[name]


def needs_model(backend: str, task_space: bool) -> bool:
    """Whether a problem needs the robot's model: its backend simulates with it, or a task-space
    via-point needs the end-effector site (forward kinematics)."""
    return physical(backend) or task_space


def simulate(
    spec: SimSpec, params: SimParams, model: Any, trajectory, start: Float[Array, "dofs"], sites: bool
) -> Motion:
    """What the robot did when asked to follow ``trajectory`` (a ``dmp.Trajectory``) from ``start``.

    ``model`` is the backend's model (None when not needed); ``sites``: whether the end-effector
    site must be computed (task-space via-points; a backend may always record it).
    """
    return get(spec.backend).follow(spec, params, model, trajectory, start, sites)
