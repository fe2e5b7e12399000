"""A task: what the movement should achieve, and how one policy is scored (:func:`evaluate`).

``types.TaskSpec`` holds the values that fix shapes or code paths of a roll-out (hashable, part of
a static jit argument); ``types.TaskParams`` the traced numbers of the task (start, targets, cost
weights).
:func:`evaluate` is written for ONE roll-out and knows nothing of the search method: its caller
(the learner) ``vmap``s it over roll-outs and hands it the method's control cost.
"""

from typing import Any

import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax import basis as basis_lib
from twospace_jax import cost as cost_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import sim as sim_lib
from twospace_jax.types import Motion, SimParams, TaskParams, TaskSpec

VIA_SPACES = ("joint", "task")  # via-points are joint values, or positions of the end-effector site


def evaluate(
    spec: TaskSpec,
    params: TaskParams,
    sim_params: SimParams,
    model: Any,
    basis: basis_lib.Basis,
    weights: Float[Array, "dofs weights"],
    control: Float[Array, "steps"],
) -> tuple[Float[Array, "steps components"], dmp_lib.Trajectory, Motion]:
    """Score one roll-out of the DMP weights ``weights`` ([D, M], or [N, D, M] per step): per-step
    cost components (Eq. 9) [N, 5].

    ``model``: the MJX model (None when not needed); ``control``: the per-step control cost the
    search method charges for this roll-out (weighted), the last component.
    """
    trajectory = dmp_lib.rollout(spec.dmp, basis, weights, params.start, params.targets.goal)
    motion = sim_lib.simulate(spec.sim, sim_params, model, trajectory, params.start, spec.task_space)
    components = cost_lib.step_costs(
        motion, trajectory.forcing, params.targets, params.cost_weights, spec.task_space, control, spec.horizon
    )
    # A diverged simulation is a failed roll-out: an infinite cost, never a NaN that spreads.
    components = jnp.where(jnp.isfinite(components), components, jnp.inf)
    return components, trajectory, motion
