"""evosax strategies in the Search shape: each lowers the cost, its state is plain arrays, failed
roll-outs and refits behave, PI²-only keys are refused, and a stopped run resumes bit-identically."""

import os
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from badinput import call, refused
from conftest import CONFIGS, nao_config
from test_interrupt import _assert_same_run, _resume_from

from twospace_jax import learner
from twospace_jax import problem as problem_lib
from twospace_jax import progress, strategies

COMMON = ("pi2.n_updates=8", "pi2.n_rollouts=8", "pi2.noise=10")


@pytest.fixture(scope="module")
def problems():
    return {m: problem_lib.prepare(nao_config(f"pi2.method={m}", *COMMON)) for m in strategies.METHODS}


@pytest.mark.parametrize("method", strategies.METHODS)
def test_each_strategy_lowers_the_cost(problems, method):
    p = problems[method]
    state = learner.init(jax.random.key(0), p.spec, p.hyper, p.basis, p.weights)
    out, log = jax.jit(lambda s: learner.run_updates(p.spec, 8, p.hyper, None, s))(state)
    assert float(log.cost[-1]) < float(log.cost[0]) / 2 and float(out.best_cost) < float(log.cost[0]) / 2
    np.testing.assert_allclose(log.sigma[0], 10.0, rtol=1e-6)  # σ: the strategy's std, σ0 at the start
    assert np.all(np.asarray(log.n_failed) == 0) and not np.array_equal(out.pi2.mean, p.weights)


@pytest.mark.parametrize("method", strategies.METHODS)
def test_the_state_is_strongly_typed_arrays_and_ask_changes_it_whatever_the_key(problems, method):
    """Checkpoints and scan carries need plain arrays; the update re-derives ask's state change
    with another key than the sample's, which is right only if that change ignores the key."""
    p = problems[method]
    search = learner.search_method(p.spec)
    state = search.init(p.weights, p.hyper.search)
    for leaf in jax.tree.leaves(state):
        assert isinstance(leaf, jax.Array) and not leaf.weak_type
    algo = strategies.algorithm(method, 8, p.weights.shape, p.weights.dtype.name)
    es = strategies.strategy_params(algo, p.hyper.search)
    pop_a, a = algo.ask(jax.random.key(1), state.inner, es)
    pop_b, b = algo.ask(jax.random.key(2), state.inner, es)
    assert not np.array_equal(pop_a, pop_b)
    jax.tree.map(np.testing.assert_array_equal, a, b)


def _sampled(p, seed: int):
    """A CMA-ES search of problem ``p``: (search, initial state, one population's eps, a per-step
    cost that prefers small eps)."""
    search = learner.search_method(p.spec)
    state = search.init(p.weights, p.hyper.search)
    eps = search.sample(jax.random.key(seed), state, p.hyper.search)
    costs = jnp.sum(eps**2, axis=(1, 2))[:, None] * jnp.ones((1, p.spec.task.dmp.n_steps))
    return search, state, eps, costs


def test_failed_rollouts_rank_last_and_all_failed_keeps_the_state(problems):
    p = problems["cma_es"]
    search, state, eps, costs = _sampled(p, 3)
    some, info = search.update(state, eps, costs.at[:3].set(jnp.inf), None, p.hyper.search)
    assert int(info.n_failed) == 3 and not np.array_equal(some.mean, state.mean)
    kept, info = search.update(state, eps, jnp.full_like(costs, jnp.inf), None, p.hyper.search)
    assert int(info.n_failed) == 8
    jax.tree.map(np.testing.assert_array_equal, kept, state)


def test_a_refit_recentres_the_strategy_and_a_reset_restarts_it(problems):
    p = problems["cma_es"]
    search, state, eps, costs = _sampled(p, 4)
    trained, _ = search.update(state, eps, costs, None, p.hyper.search)
    new_mean = p.weights + 1.0
    kept = search.moved(trained, new_mean, p.hyper.search, False)
    np.testing.assert_array_equal(kept.mean, new_mean)
    np.testing.assert_array_equal(kept.inner.mean, new_mean.reshape(-1))
    np.testing.assert_array_equal(kept.inner.C, trained.inner.C)  # the adapted covariance stays
    reset = search.moved(trained, new_mean, p.hyper.search, True)
    jax.tree.map(np.testing.assert_array_equal, reset, search.init(new_mean, p.hyper.search))


@pytest.mark.parametrize("key, value, message", [
    ("pi2.n_reuse", "2", "pi2.n_reuse: expected 0 with pi2.method = cma_es, got 2"),
    ("pi2.covariance", "adapt", "pi2.covariance: expected fixed with pi2.method = cma_es, got 'adapt'"),
], ids=["reuse", "covariance"])
def test_pi2_only_keys_are_refused_with_a_strategy(tmp_path, capsys, key, value, message):
    refused(capsys, ["run", str(CONFIGS / "nao.yaml"), "--set", "pi2.method=cma_es", "--set", f"{key}={value}",
                     "--out", str(tmp_path / "run")], message, root=tmp_path)


RESUMED = ["--set", "sim.backend=kinematic", "--set", "pi2.method=cma_es", "--set", "pi2.n_updates=12",
           "--set", "twospace.n_phases=3", "--set", "twospace.n_elites=5", "--set", "twospace.em_iters=5",
           "--seeds", "2", "--quiet"]


def test_a_stopped_strategy_run_resumes_bit_identically(tmp_path, capsys, monkeypatch):
    """Two seeds (a batch) and two basis refits; stopped after its first call (a SIGINT to this
    process, caught by the runner between calls), then resumed."""
    full, stopped = tmp_path / "full", tmp_path / "stopped"
    assert call(capsys, ["run", str(CONFIGS / "nao.yaml"), *RESUMED, "--out", str(full)])[0] == 0
    line = progress.progress_line

    def interrupt_after_the_first_call(*args, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        return line(*args, **kw)

    monkeypatch.setattr(progress, "progress_line", interrupt_after_the_first_call)
    code, _, err = call(capsys, ["run", str(CONFIGS / "nao.yaml"), *RESUMED, "--out", str(stopped)])
    assert code == 130, err
    monkeypatch.setattr(progress, "progress_line", line)
    code, _, err = call(capsys, _resume_from(err))
    assert code == 0, err
    _assert_same_run(stopped, full)
