"""The 2010 PI² reference's formulation as options (issue 24): each against hand-computed values or
the NumPy yardstick of ``oracle.py`` (the reference's formulas re-written as loops), float64.

Options: ``dmp.integrator: explicit``, ``dmp.phase_steps: euler``, ``sim.backend: point_mass``,
``cost.horizon``, ``pi2.exploration: basis`` with ``pi2.noise_until``, ``pi2.reuse: slots`` and the
``anneal_ahead`` schedule; their defaults leave every shipped run as it was (the golden runs).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from twospace_jax import basis as basis_lib
from twospace_jax import config as config_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import learner, pi2, sim
from twospace_jax import problem as problem_lib
from twospace_jax.errors import ConfigError
from twospace_jax.search import SearchParams

PEERS = Path(__file__).resolve().parents[1] / "configs" / "peers"


def _via(overrides=()):
    return config_lib.load_config(PEERS / "via.yaml", list(overrides))


def _start():
    z = np.load(PEERS / "reference_start.npz")
    return z["weights"], basis_lib.Basis(jnp.asarray(z["centres"]), jnp.asarray(z["widths"]),
                                         jnp.asarray(z["log_priors"]))


def test_explicit_euler_dmp_and_euler_phase_by_hand():
    """One DMP, two steps by hand: y from the old z, the phase by Euler steps."""
    with jax.enable_x64(True):
        cfg = _via()
        spec = problem_lib.spec_from_config(cfg).task.dmp
        s = dmp_lib.phase(spec, dmp_lib.times(spec))
        np.testing.assert_allclose(s[:3], [1.0, 1 - 25 / 3 * 0.01, (1 - 25 / 3 * 0.01) ** 2], rtol=1e-14)
        f = jnp.asarray([[3.0], [-2.0], [0.0]])
        trajectory = dmp_lib.integrate(spec, f, jnp.zeros(1), jnp.ones(1))
        # tau = 1 s; step 0 from rest at 0: v1 = 0.01 (25 (6.25 (1 - 0) - 0) + 3), x1 = 0 (old v).
        v1 = 0.01 * (25 * 6.25 + 3)
        x2 = 0.01 * v1
        v2 = v1 + 0.01 * (25 * (6.25 * (1 - 0.0) - v1) - 2)
        np.testing.assert_allclose(trajectory.x[:2, 0], [0.0, x2], rtol=1e-14)
        np.testing.assert_allclose(trajectory.xd[:2, 0], [v1, v2], rtol=1e-14)
        np.testing.assert_allclose(trajectory.xdd[1, 0], (v2 - v1) / 0.01, rtol=1e-12)


def test_reference_start_equals_numpy_yardstick():
    """The via protocol's start: DMP positions, the point mass and the per-step cost (windows) equal
    the reference's formulas re-implemented in oracle.py, and the cost is within 1 % of 3.39e9."""
    with jax.enable_x64(True):
        cfg = _via()
        spec, hyper = problem_lib.spec_from_config(cfg), problem_lib.hyper_from_config(cfg)
        weights, basis = _start()
        components, trajectory, motion = learner.evaluate_mean(spec, hyper, None, basis, jnp.asarray(weights))
        q, qd, qdd, y, bases = oracle.reference_rollout(weights, np.asarray(basis.centres), np.asarray(basis.widths),
                                                        [0.0, 0.0], [1.0, 1.0], 0.5, 0.01)
        theta = np.broadcast_to(weights, (100,) + weights.shape)
        expected = oracle.reference_cost(q, qd, qdd, bases, theta, weights, [1.0, 1.0], 0.5, 0.01,
                                         via=(0.3, [0.5, 0.2]))
        np.testing.assert_allclose(trajectory.x, y, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(motion.q, q, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(np.sum(components, axis=-1), expected, rtol=1e-6)
        assert abs(float(np.sum(components)) / 3.39e9 - 1) < 0.01


NOT_ONE = lambda k: abs(k - 1) > 0.05  # noqa: E731


@given(kp=st.floats(0.3, 40.0).filter(NOT_ONE), kd=st.floats(0.3, 12.0).filter(NOT_ONE), seed=st.integers(0, 2**31 - 1))
@example(kp=1.0, kd=2.0, seed=0)  # the reference's own gains
def test_point_mass_by_hand(kp, kd, seed):
    """q'' = y''_n + kp (y_{n+1} - q) + kd (y'_n - q'), semi-implicit, from rest; drawn gains (the
    reference's are kp 1, kd 2) and a drawn reference trajectory."""
    rng = np.random.default_rng(seed)
    x, xd, xdd = (rng.uniform(-3.0, 3.0, 2) if seed else v for v in ((0.1, 0.3), (2.0, 1.0), (5.0, -1.0)))
    with jax.enable_x64(True):
        cfg = _via()
        sim_spec = problem_lib.spec_from_config(cfg).task.sim
        params = problem_lib.hyper_from_config(cfg).sim
        params = params._replace(kp=jnp.full_like(params.kp, kp), kd=jnp.full_like(params.kd, kd))
        column = lambda v: jnp.asarray(np.stack([np.asarray(v, float), np.zeros(2)], axis=1))  # noqa: E731
        traj = dmp_lib.Trajectory(x=column(x), xd=column(xd), xdd=column(xdd), forcing=jnp.zeros((2, 2)))
        motion = sim.simulate(sim_spec, params, None, traj, jnp.zeros(2), False)
        qdd0 = xdd[0] + kp * (x[0] - 0) + kd * (0.0 - 0)
        qd1, q1 = 0.01 * qdd0, 0.01 * 0.01 * qdd0
        qdd1 = xdd[1] + kp * (x[1] - q1) + kd * (xd[0] - qd1)
        np.testing.assert_allclose(motion.qdd[:, 0], [qdd0, qdd1], rtol=1e-12)
        np.testing.assert_allclose(motion.q[:, 0], [q1, q1 + 0.01 * (qd1 + 0.01 * qdd1)], rtol=1e-12)


def test_basis_noise_mask_follows_the_reference_loop():
    """ε_t = mask_t ⊙ ε equals the reference's generation loop (noise on the basis most active at
    the previous step's phase, held while it stays so; none after T) fed the same draws."""
    with jax.enable_x64(True):
        cfg = _via()
        spec = problem_lib.spec_from_config(cfg)
        _, basis = _start()
        mask = np.asarray(learner.noise_mask(spec, basis))  # [N, D, K]
        draws = np.random.default_rng(0).normal(size=(2, 10))  # one per basis function and joint
        dmp = spec.task.dmp
        s = np.asarray(dmp_lib.phase(dmp, dmp_lib.times(dmp)))
        psi = np.exp(-0.5 * (s[:, None] - np.asarray(basis.centres[0])) ** 2 / np.asarray(basis.widths[0]) ** 2)
        for j in range(2):  # the reference's loop (runPI2Learning's run_rollouts, bases_noise = 1)
            eps, prev = np.zeros((100, 10)), None
            for n in range(100):
                if n == 0:
                    e = np.zeros(10)
                    e[0] = draws[j, 0]
                else:
                    active = int(np.argmax(psi[n - 1]))
                    if int(np.argmax(np.abs(prev))) != active:
                        e = np.zeros(10)
                        e[active] = draws[j, active]
                    else:
                        e = prev
                prev = e
                eps[n] = e if n < 50 else 0.0
            np.testing.assert_allclose(mask[:, j] * draws[j], eps, rtol=0, atol=0)
        assert mask[50:].sum() == 0 and mask[:50].sum(axis=-1).min() == 1


def test_slot_order_is_the_reference_swaps():
    """for j < K: swap slot j with slot ranked[j]; worked by hand for ranked = [2, 0, 1, 3]."""
    # j=0: [2, 1, 0, 3]; j=1: swap slots 1 and 0 -> [1, 2, 0, 3]. The 2 best are 2 and 0, kept: 1, 2.
    order = pi2._slot_order(jnp.asarray([2, 0, 1, 3]), 2)
    np.testing.assert_array_equal(order, [1, 2, 0, 3])


def test_slots_reuse_rescores_kept_rollouts_with_the_current_mean():
    """First update: slots 0..K-1 kept as they are; the next: kept ones take the first slots with
    their task costs plus the control term of θ - w_new, and only R - K fresh ones count."""
    with jax.enable_x64(True):
        n_steps, n_slots, n_keep = 3, 4, 2
        search = pi2.make(method="pi2", projection=False, covariance="fixed", schedule="constant",
                          n_rollouts=n_slots, n_reuse=n_keep, n_updates=10, n_steps=n_steps, reuse="slots")
        one = jnp.asarray(1.0)
        params = SearchParams(noise=one, noise_min=0 * one, decay=one, temperature=10 * one, step_size=one,
                              n_valid=jnp.asarray(n_slots, jnp.int32), control=2 * one, cov_lower=0 * one,
                              cov_upper=jnp.asarray(jnp.inf))
        mean = jnp.zeros((1, 1))
        state = search.init(mean, params)
        features = jnp.ones((n_steps, 1, 1))
        eps = jnp.asarray([1.0, 2.0, 3.0, 4.0])[:, None, None]
        control = jax.vmap(lambda e: search.control_cost(params, mean, e, features))(eps)  # ½ 2 θ² per step
        task = jnp.asarray([[1.0, 0, 0], [5, 0, 0], [2, 0, 0], [0, 0, 0]])
        state, _ = search.update(state, eps, task + control, features, params)
        np.testing.assert_allclose(state.reuse_params[:, 0, 0], [1.0, 2.0])  # slots 0, 1: no swap yet
        np.testing.assert_allclose(state.reuse_costs, task[:2])  # task costs, control excluded
        new_mean = state.mean
        pool_eps, pool_costs, valid, _ = pi2._slots(
            state, eps, task + control, jnp.ones(n_slots, bool),
            charged=lambda m, e: jax.vmap(lambda x: search.control_cost(params, m, x, features))(e))
        np.testing.assert_allclose(pool_eps[:n_keep, 0, 0], np.array([1.0, 2.0]) - float(new_mean[0, 0]))
        rescored = task[:2, :] + np.array([[1.0], [2.0]]) ** 2  # ½ 2 θ² with θ = w_new + (θ_old - w_new)
        np.testing.assert_allclose(pool_costs[:n_keep], rescored)
        np.testing.assert_allclose(pool_eps[n_keep:, 0, 0], [1.0, 2.0])  # the first R - K fresh ones


def test_anneal_ahead_schedule():
    """σ0 max(0.1, (U - u - 1)/U), its first update already annealed (the reference's (U - 1)/U)."""
    schedule = pi2.noise_schedule("anneal_ahead", 10.0, 0.0, 1.0, 100)
    np.testing.assert_allclose([schedule(u) for u in (0, 1, 98, 99)], [9.9, 9.8, 1.0, 1.0], rtol=1e-6)


@pytest.mark.parametrize("override, message", [
    ("dmp.integrator=rk4", r"^dmp.integrator: expected one of"),
    ("dmp.phase_steps=euler dmp.phase=linear", r"^dmp.phase_steps: expected exact with dmp.phase = linear"),
    ("cost.horizon=2.0", r"^cost.horizon: expected a time in \[dmp.dt"),
    ("pi2.noise_until=0", r"^pi2.noise_until: expected"),
    ("pi2.exploration=basis pi2.covariance=adapt", r"^pi2.exploration: expected constant"),
    ("pi2.reuse=all", r"^pi2.reuse: expected one of"),
    ("sim.backend=point", r"^sim.backend: expected one of"),
])
def test_bad_reference_options_are_one_line_config_errors(override, message):
    with pytest.raises(ConfigError, match=message) as err:
        _via(override.split())
    assert "\n" not in str(err.value)
