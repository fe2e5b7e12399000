"""The task cost of the paper's Eq. 9, per time step and per component.

    q_t = 1/2 sum_j (w_acc x_j''(t)^2 + w_force a_f,j(t)^2)                 every step
        + w_via   sum_j (x_j(m) - x_v,j)^2   or   w_via ||p(m) - p_v||^2      at a via step m
        + w_term  sum_j (x_j'(N)^2 + (x_j(N) - g_j)^2)                       at the last step
        + w_control 1/2 theta_t^T theta_t                                    (control cost)

With a ``horizon`` H (``cost.horizon``, in steps; the 2010 PI² reference's windows) the
acceleration, force and control terms are charged at steps 0..H-1 only and the terminal term at
every step from H on, w_term sum_j (x_j'(t)^2 + (x_j(t) - g_j)^2).

Components are kept apart (``COMPONENTS`` order) so every one can be logged; PI² uses their sum.
The control cost (its weight, and which parameters theta_t a step is charged for: PI²'s w + M_t eps)
belongs to the search method (``pi2.control_term``), which hands :func:`step_costs` the finished column.
"""

import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax.types import CostWeights, Motion, Targets

COMPONENTS = ("acc", "force", "via", "terminal", "control")


def step_costs(
    motion: Motion,
    forcing: Float[Array, "steps dofs"],
    targets: Targets,
    cost_weights: CostWeights,
    task_space: bool,
    control: Float[Array, "steps"],
    horizon: int | None = None,
) -> Float[Array, "steps components"]:
    """Per-step cost components [N, 5] (Eq. 9) in the order of ``COMPONENTS``.

    ``control`` is the per-step control cost, weighted (see ``pi2.control_term``); ``horizon``
    (steps, static): the windows of the module docstring (None: Eq. 9's).
    """
    w = cost_weights
    acc = 0.5 * w.acc * jnp.sum(motion.qdd**2, axis=-1)
    force = 0.5 * w.force * jnp.sum(forcing**2, axis=-1)
    position = motion.site if task_space else motion.q  # [N, P]
    miss = jnp.sum((position[None] - targets.via_points[:, None]) ** 2, axis=-1)  # [V, N]
    via = w.via * jnp.sum(targets.via_steps * miss, axis=0)
    if horizon is None:
        last = w.terminal * (jnp.sum(motion.qd[-1] ** 2) + jnp.sum((motion.q[-1] - targets.goal) ** 2))
        terminal = jnp.zeros_like(acc).at[-1].set(last)
    else:
        inside = jnp.arange(acc.shape[0]) < horizon
        after = w.terminal * (jnp.sum(motion.qd**2, axis=-1) + jnp.sum((motion.q - targets.goal) ** 2, axis=-1))
        terminal = jnp.where(inside, 0.0, after)
        acc, force, control = (jnp.where(inside, c, 0.0) for c in (acc, force, control))
    return jnp.stack([acc, force, via, terminal, control], axis=-1)


def totals(components: Float[Array, "... steps components"]) -> Float[Array, "... components"]:
    """Each component summed over the movement."""
    return jnp.sum(components, axis=-2)
