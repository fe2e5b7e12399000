"""DMP, basis and imitation: closed forms of the time grid, phase, gate, first steps and fits;
convergence, generalisation and the LWR/iLWR imitation gap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from twospace_jax import basis as basis_lib
from twospace_jax import demonstration as demo_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import imitation

START = jnp.array([0.0705, -0.8054, 1.1137])
GOAL = jnp.array([-0.15, 0.70, 1.46])


CHOSEN_STEPS = (0, 1, 17, 39)  # of a 40-step grid: the first two, one inside, the last
# Drawn step sizes and gains: never 1, never a T = N dt of 1 s (N = 40 steps: dt != 0.025).
DTS = st.floats(0.013, 0.09).filter(lambda dt: abs(40 * dt - 1.0) > 0.05)
GAINS = st.floats(2.0, 9.0)


def _closed_forms(spec, n):
    """t_n = n dt, and the phase and gate there by DESIGN §2's formulas (T = N dt, τ = T)."""
    t, duration = n * spec.dt, spec.n_steps * spec.dt
    s = {"linear": min(t / duration, 1.0), "exponential": np.exp(-spec.alpha_s * t / duration)}[spec.phase]
    h = {"sigmoid": 1.0 / (1.0 + np.exp(spec.alpha_h * (t - duration) / duration)), "phase": s,
         "none": 1.0}[spec.gating]
    return t, s, h


@pytest.mark.parametrize("phase, gating", [("linear", "sigmoid"), ("exponential", "phase"), ("linear", "none")])
@given(dt=DTS, alpha_s=GAINS, alpha_h=st.floats(8.0, 30.0))
@example(dt=0.05, alpha_s=4.0, alpha_h=20.0)  # T = 2 s
def test_time_grid_phase_and_gate_equal_their_closed_forms(phase, gating, dt, alpha_s, alpha_h):
    """With one basis function (γ = 1) the iLWR forcing of weights (A, B) is h(t_n)(g - x0)(A s_n + B):
    (0, 1) reads the gate, (1, 0) the gated phase, at chosen steps n of the grid t_n = n dt
    (drawn dt, α_s and α_h)."""
    spec = dmp_lib.DMPSpec(n_steps=40, dt=dt, n_basis=1, phase=phase, gating=gating, alpha_s=alpha_s,
                           alpha_h=alpha_h)
    basis = basis_lib.init(1, 1)
    start, goal = jnp.array([0.5]), jnp.array([2.5])  # g - x0 = 2
    gate = dmp_lib.forcing(spec, basis, jnp.array([[0.0, 1.0]]), start, goal)[:, 0] / 2.0
    gated_phase = dmp_lib.forcing(spec, basis, jnp.array([[1.0, 0.0]]), start, goal)[:, 0] / 2.0
    for n in CHOSEN_STEPS:
        t, s, h = _closed_forms(spec, n)
        assert float(dmp_lib.times(spec)[n]) == pytest.approx(t, rel=1e-6, abs=1e-9)
        assert float(gate[n]) == pytest.approx(h, rel=1e-5)
        assert float(gated_phase[n]) == pytest.approx(h * s, rel=1e-5, abs=1e-9)


@given(dt=st.floats(0.03, 0.2).filter(lambda dt: abs(20 * dt - 1.0) > 0.1), alpha=st.floats(12.0, 40.0),
       seed=st.integers(0, 2**31 - 1))
@example(dt=0.1, alpha=25.0, seed=0)  # τ = T = 2 s: a lost τ shows
def test_first_steps_are_semi_implicit_euler_from_rest(dt, alpha, seed):
    """Steps 0 and 1 of the transformation system, written out: v_{n+1} = v_n + dt/τ (α (β (g - x_n)
    - v_n) + f_n), x_{n+1} = x_n + dt/τ v_{n+1} (the new velocity), x' = v/τ, x'' = Δv/(τ dt);
    drawn dt (τ = 20 dt, never 1 s), α, start, goal and forcing."""
    rng = np.random.default_rng(seed)
    spec = dmp_lib.DMPSpec(n_steps=20, dt=dt, alpha_x=alpha)
    tau, beta = 20 * dt, alpha / 4.0
    x0, goal = rng.uniform(-1.5, 1.5, 2), rng.uniform(-1.5, 1.5, 2)
    forcing = rng.uniform(-5.0, 5.0, (20, 2))
    traj = jax.tree.map(np.asarray, dmp_lib.integrate(spec, jnp.asarray(forcing), jnp.asarray(x0), jnp.asarray(goal)))
    x, v = x0, np.zeros(2)
    for n in (0, 1):
        v_new = v + dt / tau * (alpha * (beta * (goal - x) - v) + forcing[n])
        x = x + dt / tau * v_new
        np.testing.assert_allclose(traj.x[n], x, rtol=1e-6)
        np.testing.assert_allclose(traj.xd[n], v_new / tau, rtol=1e-6)
        np.testing.assert_allclose(traj.xdd[n], (v_new - v) / (tau * dt), rtol=1e-4, atol=1e-4)
        v = v_new


@pytest.mark.parametrize("forcing", ["lwr", "ilwr"])
@given(seed=st.integers(0, 2**31 - 1))
@example(seed=1)
def test_a_forcing_the_basis_can_represent_is_fit_exactly(forcing, seed):
    """y*(s) = a s (LWR) or a s + b (iLWR) is every local model's own line, so each basis function's
    weighted regression returns exactly (a) or (a, b): a_f = h (g - x0) y* in, those weights out
    (drawn a, b, start and goal, spans from 0.3 to 2.5, never 1)."""
    spec = dmp_lib.DMPSpec(forcing=forcing, n_basis=5)
    n = np.arange(spec.n_steps)
    closed = np.array([_closed_forms(spec, i) for i in n])
    s, h = closed[:, 1], closed[:, 2]
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.0, 1.0, 2)
    goal = start + rng.choice([-1.0, 1.0], 2) * rng.uniform(0.3, 2.5, 2)
    a = rng.uniform(-4.0, 4.0, 2)
    b = rng.uniform(-1.0, 1.0, 2) if forcing == "ilwr" else np.zeros(2)
    target = h[:, None] * (goal - start) * (a * s[:, None] + b)
    with jax.enable_x64(True):
        weights = imitation.fit(spec, basis_lib.init(2, 5), jnp.asarray(target), jnp.asarray(start), jnp.asarray(goal))
    expected = np.repeat(a[:, None], 5, axis=1)
    if forcing == "ilwr":
        expected = np.concatenate([expected, np.repeat(b[:, None], 5, axis=1)], axis=1)
    np.testing.assert_allclose(weights, expected, rtol=0, atol=2e-5)  # the 1e-6 ridge's bias


@given(dt=st.floats(0.02, 0.15).filter(lambda dt: abs(30 * dt - 1.0) > 0.1), seed=st.integers(0, 2**31 - 1))
@example(dt=0.1, seed=0)
def test_target_forcing_of_a_parabola(dt, seed):
    """x_d(t) = x0 + c t² has x_d' = 2 c t and x_d'' = 2 c, and central differences are exact for it
    away from the two ends: a_f*(t) = τ² 2c - α (β (g - x_d) - τ 2c t) with g = x_d(T) (drawn dt:
    τ = 30 dt, never 1 s; drawn c and x0)."""
    spec = dmp_lib.DMPSpec(n_steps=30, dt=dt)
    tau, alpha, beta = 30 * dt, 25.0, 25.0 / 4.0
    t = np.arange(31) * dt
    rng = np.random.default_rng(seed)
    c, x0 = rng.uniform(-1.0, 1.0, 2), rng.uniform(-1.0, 1.0, 2)
    demo = x0 + c * t[:, None] ** 2
    with jax.enable_x64(True):
        a_f = np.asarray(imitation.target_forcing(spec, jnp.asarray(demo)))
    expected = tau**2 * 2 * c - alpha * (beta * (demo[-1] - demo) - tau * 2 * c * t[:, None])
    np.testing.assert_allclose(a_f[2:-1], expected[2:-2], rtol=1e-9)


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
