"""Simulators: what the robot actually did when asked to follow a DMP reference.

Every backend turns a reference (the DMP's joint trajectory) into a :class:`Motion`, the arrays the
task cost needs and nothing more. ``kinematic`` returns the reference itself; ``mjx`` tracks it with
position/PD actuators in MuJoCo MJX.
"""

from typing import NamedTuple

from jaxtyping import Array, Float


class Motion(NamedTuple):
    """Joint states of the learned joints at t_1..t_N and the end-effector site position."""

    q: Float[Array, "steps dofs"]
    qd: Float[Array, "steps dofs"]
    qdd: Float[Array, "steps dofs"]
    site: Float[Array, "steps 3"]
