"""A cold start (issue 13): the scorer is compiled in a thread of its own while the batch's program
compiles, and host code between the programs runs as few device operations as it can (a cold run
compiles each one), with the numbers of the op-by-op code."""

import threading

import jax
import numpy as np
import pytest
from conftest import nao_config

from twospace_jax import batch, learner, runner, summary

TINY = ("pi2.n_updates=4", "pi2.n_rollouts=4")


class Compiled:
    """The programs XLA compiled inside the ``with`` block: (name, thread name) each, JAX's
    persistent cache off so that every program is really compiled."""

    def __enter__(self):
        self.seen = []
        self.cache = jax.config.jax_enable_compilation_cache
        jax.config.update("jax_enable_compilation_cache", False)
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def _listen(self, event, _duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            self.seen.append((str(kwargs.get("fun_name")), threading.current_thread().name))

    def __exit__(self, *_exc):
        jax.monitoring.unregister_event_duration_listener(self._listen)
        jax.config.update("jax_enable_compilation_cache", self.cache)

    def names(self) -> list[str]:
        return [name for name, _ in self.seen]


@pytest.fixture(scope="module")
def problem():
    return runner.prepare(nao_config(*TINY))


def _assert_same_tree(a, b) -> None:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b) and len(la) == len(lb)
    for x, y in zip(la, lb):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_scorer_compiles_in_its_own_thread_and_scores_as_before(problem):
    """XLA compiles the batch's program in the calling thread and the scorer in another one; the
    final cost is the scorer's (learner.evaluate_mean) of the final policy, exactly."""
    with Compiled() as compiled:
        result = runner.run(problem.config, problem=problem)
    threads = dict(compiled.seen)
    main = threading.current_thread().name
    assert threads["jit(one)"] == main and threads["jit(evaluate_mean)"] != main
    score = jax.jit(learner.evaluate_mean, static_argnums=0)
    components, _, _ = score(problem.spec, problem.hyper, None, problem.basis, result.state.pi2.mean[0])
    assert result.summary["final_cost"] == float(np.asarray(summary.cost_lib.totals(components)).sum())


def test_the_calling_threads_jax_settings_hold_for_both_programs():
    """``jax.enable_x64`` holds for the calling thread only: the programs are traced there, so a
    float64 run scores in float64 (traced in the compiling threads, float32 would meet float64)."""
    with jax.enable_x64(True):
        p = runner.prepare(nao_config(*TINY))
        result = runner.run(p.config, problem=p)
    assert result.trajectories["final"].dtype == np.float64 and result.metrics["cost"].dtype == np.float64


def test_a_scorer_that_cannot_be_made_fails_the_run_with_its_error(problem, monkeypatch):
    def broken(*_args):
        raise RuntimeError("no scorer here")

    monkeypatch.setattr(summary, "scoring_args", broken)
    with pytest.raises(RuntimeError, match="no scorer here"):
        runner.run(problem.config, problem=problem)


def test_without_jaxs_settings_holders_the_scorer_compiles_in_the_calling_thread(problem, monkeypatch):
    """JAX's holders of its settings are private: where a JAX has none, the scorer is made in the
    calling thread (no settings to carry over), and scores as in its own thread."""
    expected = runner.run(problem.config, problem=problem).summary["final_cost"]
    monkeypatch.setattr(runner, "_setting_holders", lambda: None)
    with Compiled() as compiled:
        result = runner.run(problem.config, problem=problem)
    assert set(dict(compiled.seen).values()) == {threading.current_thread().name}
    assert result.summary["final_cost"] == expected


@pytest.mark.parametrize("method", ["pi2", "pibb", "cma_es", "adam"])
def test_the_initial_state_equals_the_op_by_op_one(method):
    p = runner.prepare(nao_config(*TINY, f"pi2.method={method}"))
    keys = runner.seed_keys(0, 2)
    with jax.disable_jit():
        op_by_op = jax.vmap(lambda k: learner.init(k, p.spec, p.hyper, p.basis, p.weights))(keys)
    _assert_same_tree(runner.initial_state(p, keys), op_by_op)


def test_the_initial_state_is_one_program(problem):
    """Not one compiled program per operation (~20 for PI²)."""
    keys = runner.seed_keys(5, 3)
    with Compiled() as compiled:
        runner.initial_state(problem, keys)
    assert compiled.names() == ["jit(initial_states)"]


def test_a_one_chunk_merge_is_the_chunk_state_with_no_device_operation(problem):
    """A batch in one chunk (padded to the device count) takes the chunk's state whole, on the
    host: what the in-place update of every leaf gave, with nothing compiled."""
    state = runner.initial_state(problem, runner.seed_keys(0, 3))
    part = jax.tree.map(lambda x: x[::-1], state)  # another state of the same batch
    with Compiled() as compiled:
        merged = runner._merge(state, part, range(0, 3))
    assert compiled.names() == []
    _assert_same_tree(merged, jax.tree.map(lambda whole, x: whole.at[0:3].set(x), state, part))
