"""The task cost (Eq. 9) against the NumPy reference, and the control cost each search method charges."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import nao_config
from hypothesis import example, given
from hypothesis import strategies as st

from twospace_jax import cost, pi2
from twospace_jax import problem as problem_lib
from twospace_jax import search
from twospace_jax.types import Motion

N_STEPS, N_DOFS, N_WEIGHTS = 12, 3, 4


def _motion(rng, site=None):
    q, qd, qdd = (rng.normal(size=(N_STEPS, N_DOFS)) for _ in range(3))
    site = rng.normal(size=(N_STEPS, 3)) if site is None else site
    return Motion(q, qd, qdd, site)


def _weights(rng):
    return cost.CostWeights(*(jnp.asarray(v) for v in rng.uniform(0.5, 2.0, size=len(cost.CostWeights._fields))))


def _targets(point, via_step):
    return cost.Targets(goal=jnp.asarray(np.linspace(-1, 1, N_DOFS)), via_points=jnp.asarray(point[None]),
                        via_steps=jnp.asarray(np.eye(N_STEPS)[[via_step]]))


@given(seed=st.integers(0, 2**31 - 1), via_step=st.integers(1, N_STEPS - 2))
@example(seed=0, via_step=5)
def test_joint_space_step_costs_equal_numpy_reference(seed, via_step):
    """Drawn motions, weights (0.5 to 2, never 1), via step and control."""
    with jax.enable_x64(True):
        rng = np.random.default_rng(seed)
        motion, forcing, w = _motion(rng), rng.normal(size=(N_STEPS, N_DOFS)), _weights(rng)
        point = rng.normal(size=N_DOFS)
        control = rng.uniform(size=N_STEPS)
        components = cost.step_costs(motion, jnp.asarray(forcing), _targets(point, via_step), w, False,
                                     jnp.asarray(control))
        traj = {"x": motion.q, "xd": motion.qd, "xdd": motion.qdd, "forcing": forcing}
        expected = reference.step_costs(traj, np.linspace(-1, 1, N_DOFS), point, via_step,
                                           {k: float(v) for k, v in w._asdict().items()})
        assert components.shape == (N_STEPS, len(cost.COMPONENTS))
        np.testing.assert_allclose(np.asarray(components[:, :4].sum(-1)), expected, rtol=1e-12)
        np.testing.assert_array_equal(np.asarray(components[:, cost.COMPONENTS.index("control")]), control)


def test_task_space_via_point_is_measured_at_the_site():
    with jax.enable_x64(True):
        rng = np.random.default_rng(1)
        motion, w = _motion(rng), _weights(rng)
        point, via_step = rng.normal(size=3), 7
        targets = _targets(point, via_step)
        zeros = jnp.zeros(N_STEPS)
        via = cost.COMPONENTS.index("via")
        task = cost.step_costs(motion, jnp.zeros((N_STEPS, N_DOFS)), targets, w, True, zeros)[:, via]
        expected = np.zeros(N_STEPS)
        expected[via_step] = float(w.via) * np.sum((motion.site[via_step] - point) ** 2)
        np.testing.assert_allclose(np.asarray(task), expected, rtol=1e-12)
        moved_joints = motion._replace(q=motion.q + 10.0)  # the joints do not enter a task-space via cost
        again = cost.step_costs(moved_joints, jnp.zeros((N_STEPS, N_DOFS)), targets, w, True, zeros)[:, via]
        np.testing.assert_array_equal(np.asarray(again), np.asarray(task))


@given(dt=st.floats(0.011, 0.07), step=st.integers(1, 99),
       fraction=st.floats(0.05, 0.95).filter(lambda f: abs(f - 0.5) > 0.05))
@example(dt=0.05, step=26, fraction=0.0).via("a time on the grid, 1.3 s")
@example(dt=0.05, step=99, fraction=0.0).via("T itself")
@example(dt=0.03, step=40, fraction=0.7).via("off the grid: round, not truncate")
def test_a_via_time_charges_the_state_at_that_time(dt, step, fraction):
    """State n of a roll-out is the one after step n, at t_{n+1} = (n + 1) dt: a via-point at time t
    is charged at n = round(t / dt) - 1 (100 steps of a drawn dt), and nowhere else; drawn times
    off the grid, at (step + fraction) dt, where truncating and rounding differ."""
    via_time = min((step + fraction) * dt, 100 * dt)
    config = nao_config(f"dmp.dt={dt!r}", f"task.via.time={via_time!r}")
    targets = problem_lib.hyper_from_config(config).task.targets
    expected = np.zeros((1, 100))
    expected[0, int(np.clip(round(via_time / dt) - 1, 0, 99))] = 1.0
    np.testing.assert_array_equal(np.asarray(targets.via_steps), expected)


def _projected(features, mean, eps):
    """θ_t = w + M_t ε per step and joint, with M_t = g g^T / (g^T g + 1e-10) (a NumPy loop)."""
    theta = np.zeros(features.shape)
    for t in range(features.shape[0]):
        for d in range(features.shape[1]):
            g = features[t, d]
            theta[t, d] = mean[d] + np.outer(g, g) @ eps[d] / (g @ g + 1e-10)
    return theta


@pytest.mark.parametrize("method, projection", [("pi2", True), ("pi2", False), ("pibb", True)],
                         ids=["pi2-projected", "pi2-unprojected", "pibb"])
def test_control_cost_charges_the_parameters_the_method_explores(method, projection):
    with jax.enable_x64(True):
        rng = np.random.default_rng(2)
        features = rng.uniform(size=(N_STEPS, N_DOFS, N_WEIGHTS))
        mean, eps = rng.normal(size=(N_DOFS, N_WEIGHTS)), rng.normal(size=(N_DOFS, N_WEIGHTS))
        settings = dataclasses.asdict(search.SearchSpec(method=method, projection=projection))
        method_search = pi2.make(n_steps=N_STEPS, **settings)
        weight = 0.3
        params = pi2.SearchParams(*(jnp.asarray(1.0) for _ in pi2.SearchParams._fields))._replace(
            control=jnp.asarray(weight), switch=None)  # a dedicated program: no switches
        charged = method_search.control_cost(params, jnp.asarray(mean), jnp.asarray(eps), jnp.asarray(features))
        theta = _projected(features, mean, eps) if method == "pi2" and projection else np.broadcast_to(
            mean + eps, features.shape)
        np.testing.assert_allclose(np.asarray(charged), weight * 0.5 * np.sum(theta**2, axis=(1, 2)), rtol=1e-12)
