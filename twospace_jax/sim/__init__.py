"""Simulators: what the robot actually did when asked to follow a DMP reference.

Every backend turns the DMP's joint trajectory into a ``types.Motion``, the arrays the task cost
needs and nothing more: ``kinematic`` (:mod:`.kinematic`) returns the reference itself; ``mjx``
(:mod:`.mjx`) tracks it with the robot's PD actuators in MuJoCo MJX. :data:`BACKENDS` is the one
place that names them and answers every question about a backend (does it need an MJX model,
what does a failed roll-out suggest); ``point_mass`` (:mod:`.point_mass`) is the 2010 PI²
reference's unit mass that integrates the DMP's acceleration plus PD. A new backend is one module and one line here (or
:func:`register`). :func:`simulate` picks one by the static ``types.SimSpec``; the traced
``types.SimParams`` (PD gains) never recompile.
"""

from typing import Any, Callable, NamedTuple

from jaxtyping import Array, Float

from twospace_jax.sim import kinematic, mjx, point_mass
from twospace_jax.types import Motion, SimParams, SimSpec


class Backend(NamedTuple):
    """A simulator backend: its roll-out, and what the rest of the package needs to know of it."""

    follow: Callable[..., Motion]  # (spec, params, model, trajectory, start [D], sites) -> Motion
    mjx_model: bool  # every roll-out needs the MJX model (else only a task-space via-point does)
    fix: str  # the config change a failed (non-finite) roll-out suggests


BACKENDS: dict[str, Backend] = {
    "kinematic": Backend(kinematic.follow, mjx_model=False, fix="lower pi2.noise"),
    "mjx": Backend(mjx.track, mjx_model=True, fix="raise sim.n_substeps or lower sim.kp"),
    "point_mass": Backend(point_mass.follow, mjx_model=False, fix="lower pi2.noise or sim.kp"),
}


def register(name: str, backend: Backend) -> None:
    """Add a backend under ``name`` (configs may then name it in ``sim.backend``)."""
    BACKENDS[name] = backend


def get(name: str) -> Backend:
    """The backend ``name``; ValueError for a name no module implements."""
    if name not in BACKENDS:
        raise ValueError(f"unknown sim.backend {name!r}; expected one of {tuple(BACKENDS)}")
    return BACKENDS[name]


def needs_model(backend: str, task_space: bool) -> bool:
    """Whether a problem needs the robot's MJX model: its backend simulates with it, or a
    task-space via-point needs the end-effector site (forward kinematics)."""
    return get(backend).mjx_model or task_space


def simulate(
    spec: SimSpec, params: SimParams, model: Any, trajectory, start: Float[Array, "dofs"], sites: bool
) -> Motion:
    """What the robot did when asked to follow ``trajectory`` (a ``dmp.Trajectory``) from ``start``.

    ``model`` is the MJX model (None when not needed); ``sites``: whether the end-effector site
    must be computed (task-space via-points; a backend may always record it).
    """
    return get(spec.backend).follow(spec, params, model, trajectory, start, sites)
