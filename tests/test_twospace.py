"""Learning in two spaces: the refit keeps the policy, a bad refit is refused, one program per run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import nao_config

from twospace_jax import batch
from twospace_jax import dmp as dmp_lib
from twospace_jax import learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs, runner, twospace


@pytest.fixture(scope="module")
def problem():
    return problem_lib.prepare(nao_config("pi2.n_updates=40", "twospace.n_phases=2", "twospace.n_elites=8"))


@pytest.fixture(scope="module")
def trained(problem):
    """State after 20 PI² updates (elites collected), unbatched."""
    state = learner.init(jax.random.key(0), problem.spec, problem.hyper, problem.basis, problem.weights)
    run = jax.jit(lambda s: learner.run_updates(problem.spec, 20, problem.hyper, None, s))
    state, _ = run(state)
    return state


@pytest.fixture(scope="module")
def refit(problem):
    return jax.jit(lambda spec_state, enabled=True: twospace.refit(
        problem.spec, problem.refit, problem.hyper, None, spec_state, enabled))


def test_elite_buffer_holds_the_best_rollouts(trained):
    costs = np.asarray(trained.elites.costs)
    assert np.all(np.isfinite(costs)) and np.all(np.diff(costs) >= 0)
    assert costs[0] == pytest.approx(float(trained.best_cost), rel=1e-6)


def test_accepted_refit_keeps_the_forcing_profile_and_cost(problem, trained, refit):
    new, info = refit(trained)
    assert bool(info.accepted)
    d = problem.spec.task.dmp
    before = jnp.einsum("ndm,dm->nd", dmp_lib.features(d, trained.basis), trained.best_weights)
    after = jnp.einsum("ndm,dm->nd", dmp_lib.features(d, new.basis), new.pi2.mean)
    scale = float(jnp.max(jnp.abs(before)))
    assert float(jnp.max(jnp.abs(after - before))) < 0.01 * scale  # within 1 % of the profile
    assert float(info.cost_after) <= (1 + float(problem.hyper.refit.tolerance)) * float(info.cost_before)
    assert not np.allclose(new.basis.centres, trained.basis.centres)  # the basis did move
    assert np.all(np.diff(np.asarray(new.basis.centres), axis=-1) >= 0)  # sorted by centre
    assert np.all(np.isinf(new.elites.costs))  # elites are collected anew


def test_refit_that_raises_the_cost_is_rejected(problem, trained, refit):
    refit_params = problem.hyper.refit
    strict = problem.hyper._replace(refit=refit_params._replace(
        tolerance=jnp.asarray(-0.999, refit_params.tolerance.dtype)))
    new, info = jax.jit(lambda s: twospace.refit(problem.spec, problem.refit, strict, None, s))(trained)
    assert not bool(info.accepted)
    np.testing.assert_array_equal(new.basis.centres, trained.basis.centres)
    np.testing.assert_array_equal(new.pi2.mean, trained.pi2.mean)
    disabled, info = refit(trained, False)
    assert not bool(info.accepted)
    np.testing.assert_array_equal(disabled.pi2.mean, trained.pi2.mean)


def test_trajectory_mode_and_gmr_weights_give_finite_policies(problem, trained):
    for changes in ({"mode": "trajectory"}, {"weight_source": "gmr"}):
        spec = problem.refit.__class__(**{**problem.refit.__dict__, **changes})
        basis, weights, _ = jax.jit(lambda s: twospace.propose(jax.random.key(1), problem.spec, spec,
                                                               problem.hyper, None, s))(trained)
        assert np.all(np.isfinite(weights)) and np.all(np.isfinite(basis.widths))
        assert np.all(np.asarray(basis.widths) >= spec.width_min - 1e-7)


def test_function_projection_is_exact_when_the_basis_is_unchanged(problem, trained):
    d = problem.spec.task.dmp
    feats = dmp_lib.features(d, trained.basis)
    w = twospace.project_profile(feats, trained.pi2.mean, feats, 1e-9)
    same = jnp.einsum("ndm,dm->nd", feats, w)
    target = jnp.einsum("ndm,dm->nd", feats, trained.pi2.mean)
    np.testing.assert_allclose(same, target, atol=1e-3 * float(jnp.max(jnp.abs(target))))


def test_a_run_of_several_phases_compiles_one_program_without_host_callbacks(problem):
    spec = problem.spec
    iteration = programs.batched_iteration(spec, problem.refit, 20)
    hyper = batch.stack(problem.hyper, 2)
    state = programs.initial_state(problem, batch.seed_keys(0, 2))
    text = iteration.lower(hyper, None, state, jnp.asarray(True)).as_text()
    assert "callback" not in text.lower() and "host" not in text.lower()
    for phase in range(3):
        state, (metrics, info, _) = iteration(hyper, None, state, jnp.asarray(phase == 2))
    assert iteration._cache_size() == 1
    assert metrics.cost.shape == (2, 20) and info.accepted.shape == (2,)


def test_one_phase_equals_plain_pi2():
    """A one-phase run through the runner is the plain PI² scan of the learner: no refit, no basis move."""
    one = runner.run(nao_config("pi2.n_updates=20", "twospace.n_elites=5"))  # elites unused in one phase
    problem = problem_lib.prepare(one.config)
    key = batch.seed_keys(one.config.seed, 1)[0]
    state = learner.init(key, problem.spec, problem.hyper, problem.basis, problem.weights)
    plain, log = jax.jit(lambda s: learner.run_updates(problem.spec, 20, problem.hyper, None, s))(state)
    np.testing.assert_allclose(one.policy["weights"][0], plain.pi2.mean, rtol=1e-5, atol=1e-6 * np.abs(plain.pi2.mean).max())
    np.testing.assert_allclose(one.metrics["cost"][0], log.cost, rtol=1e-5)  # float32: two programs' rounding
    np.testing.assert_array_equal(one.policy["centres"][0], problem.basis.centres)
    assert not one.metrics["refit_accepted"].any() and one.summary["method"] == "iLWR-PI²"


def test_two_space_run_reports_phases_and_bases(problem):
    result = runner.run(problem.config, problem=problem)
    s = result.summary
    assert s["n_phases"] == 2 and len(s["phase_costs"]) == 2
    assert s["method"] == "iLWR-PI² + 1 refits"
    assert result.bases["final_centres"].shape == (1, 3, 10)
    assert set(np.unique(result.metrics["phase"])) == {0, 1}


@pytest.mark.parametrize("method", ["pi2", "adam"])
def test_a_two_space_program_holds_one_simulation_like_plain_pi2(monkeypatch, method):
    """The refit's candidate is scored by the phase's batched roll-out: lowering the two-space MJX
    program traces MuJoCo's physics step as often as lowering the plain PI² program (once: one
    simulation subgraph), where scoring the candidate apart made it twice."""
    from twospace_jax.sim import mjx as mjx_sim

    traced = []
    step = mjx_sim.mjx.step
    monkeypatch.setattr(mjx_sim.mjx, "step", lambda *a, **k: traced.append(1) or step(*a, **k))

    def physics_steps(*overrides):
        cfg = nao_config("sim.backend=mjx", "dmp.n_steps=20", "dmp.dt=0.25", "pi2.n_updates=4", "pi2.n_rollouts=2",
                         f"pi2.method={method}", *overrides)
        problem = problem_lib.prepare(cfg)
        state = programs.initial_state(problem, batch.seed_keys(0, 1))
        traced.clear()
        programs.batched_iteration(problem.spec, problem.refit, 2).lower(
            batch.stack(problem.hyper, 1), problem.model, state, jnp.asarray(True))
        return len(traced)

    assert physics_steps() == 1
    assert physics_steps("twospace.n_phases=2", "twospace.n_elites=4") == 1
