"""DMP, basis and imitation: convergence, generalisation and the LWR/iLWR imitation gap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from twospace_jax import basis as basis_lib
from twospace_jax import demonstration as demo_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import imitation

START = jnp.array([0.0705, -0.8054, 1.1137])
GOAL = jnp.array([-0.15, 0.70, 1.46])


@pytest.fixture(scope="module")
def nao_demo():
    t, x = demo_lib.load(demo_lib.PACKAGE_DATA / "nao_demo.csv", 3, 20)
    return demo_lib.on_grid(t, x, 5.0, 100)


@pytest.mark.parametrize("phase", ["linear", "exponential"])
@pytest.mark.parametrize("gating", ["sigmoid", "phase", "none"])
def test_zero_weights_converge_to_goal(phase, gating):
    spec = dmp_lib.DMPSpec(phase=phase, gating=gating)
    basis = basis_lib.init(3, spec.n_basis)
    traj = dmp_lib.rollout(spec, basis, jnp.zeros((3, spec.n_weights)), START, GOAL)
    np.testing.assert_allclose(traj.x[-1], GOAL, atol=1e-3)
    np.testing.assert_allclose(traj.xd[-1], 0.0, atol=5e-3)
    assert np.all(np.abs(np.diff(np.asarray(traj.x), axis=0)) < 0.1)  # smooth, no jump


def test_activations_are_normalised_and_lwr_features_vanish_at_phase_zero():
    basis = basis_lib.init(2, 6, width_scale=0.3)
    s = jnp.linspace(0, 1, 11)
    gamma = basis_lib.activations(basis, s)
    np.testing.assert_allclose(gamma.sum(-1), 1.0, rtol=1e-6)
    lwr = basis_lib.features(basis, s, "lwr")
    ilwr = basis_lib.features(basis, s, "ilwr")
    assert lwr.shape == (11, 2, 6) and ilwr.shape == (11, 2, 12)
    np.testing.assert_array_equal(lwr[0], 0.0)
    np.testing.assert_allclose(ilwr[:, :, 6:], gamma)
    # Very narrow widths stay finite thanks to the log-space softmax.
    narrow = basis._replace(widths=jnp.full_like(basis.widths, 1e-4))
    assert np.all(np.isfinite(basis_lib.activations(narrow, s)))


def test_ilwr_imitates_better_than_lwr(nao_demo):
    rmse = {}
    for forcing in ("lwr", "ilwr"):
        spec = dmp_lib.DMPSpec(forcing=forcing, n_basis=10)
        basis = basis_lib.init(3, 10)
        _, rmse[forcing] = imitation.imitate(spec, basis, jnp.asarray(nao_demo))
    assert rmse["ilwr"] < 0.02  # rad
    assert rmse["ilwr"] < 0.5 * rmse["lwr"]


def test_imitation_reproduces_the_demonstration_it_was_fit_to(nao_demo):
    spec = dmp_lib.DMPSpec(n_basis=20, width_scale=0.5)
    weights, rmse = imitation.imitate(spec, basis_lib.init(3, 20, 0.5), jnp.asarray(nao_demo))
    assert rmse < 0.005
    assert weights.shape == (3, 40)


def test_goal_change_reproduces_a_scaled_movement(nao_demo):
    spec = dmp_lib.DMPSpec()
    basis = basis_lib.init(3, spec.n_basis)
    weights, _ = imitation.imitate(spec, basis, jnp.asarray(nao_demo))
    new_goal = START + 1.7 * (GOAL - START)
    a = dmp_lib.rollout(spec, basis, weights, START, GOAL)
    b = dmp_lib.rollout(spec, basis, weights, START, new_goal)
    # Eq. 4's (g - x0) factor: the whole movement scales with the goal offset.
    np.testing.assert_allclose(b.x - START, 1.7 * (a.x - START), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(b.x[-1], new_goal, atol=1e-2)


def test_equal_start_and_goal_keeps_the_forcing_term():
    spec = dmp_lib.DMPSpec()
    basis = basis_lib.init(1, spec.n_basis)
    weights = jnp.ones((1, spec.n_weights))
    traj = dmp_lib.rollout(spec, basis, weights, jnp.zeros(1), jnp.zeros(1))
    assert float(jnp.max(jnp.abs(traj.x))) > 1e-3  # (g - x0) replaced by 1, not 0


def test_substeps_converge_to_the_same_movement(nao_demo):
    basis = basis_lib.init(3, 10)
    weights, _ = imitation.imitate(dmp_lib.DMPSpec(), basis, jnp.asarray(nao_demo))
    x = {n: dmp_lib.rollout(dmp_lib.DMPSpec(n_substeps=n), basis, weights, START, GOAL).x for n in (1, 4, 16)}
    coarse, medium = (float(jnp.max(jnp.abs(x[n] - x[16]))) for n in (1, 4))
    assert medium < 0.3 * coarse  # Euler's first-order convergence
    assert medium < 0.01


def test_rollout_vmaps_over_weights():
    spec = dmp_lib.DMPSpec(n_steps=20)
    basis = basis_lib.init(3, spec.n_basis)
    w = jax.random.normal(jax.random.key(0), (4, 3, spec.n_weights))
    batched = jax.vmap(dmp_lib.rollout, in_axes=(None, None, 0, None, None))(spec, basis, w, START, GOAL)
    single = dmp_lib.rollout(spec, basis, w[2], START, GOAL)
    np.testing.assert_allclose(batched.x[2], single.x, rtol=1e-6)
