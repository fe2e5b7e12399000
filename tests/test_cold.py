"""A cold start (issue 13): a run compiles one program, which scores its policies too, and host
code around it runs as few device operations as it can (a cold run compiles each one), with the
numbers of the op-by-op code."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import nao_config

from twospace_jax import batch, imitation, learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs, runner

TINY = ("pi2.n_updates=4", "pi2.n_rollouts=4")


class Compiled:
    """The names of the programs XLA compiled inside the ``with`` block, JAX's persistent cache off
    so that every program is really compiled."""

    def __enter__(self):
        self.seen = []
        self.cache = jax.config.jax_enable_compilation_cache
        jax.config.update("jax_enable_compilation_cache", False)
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def _listen(self, event, _duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            self.seen.append(str(kwargs.get("fun_name")))

    def __exit__(self, *_exc):
        jax.monitoring.unregister_event_duration_listener(self._listen)
        jax.config.update("jax_enable_compilation_cache", self.cache)

    def names(self) -> list[str]:
        return list(self.seen)


@pytest.fixture(scope="module")
def problem():
    return problem_lib.prepare(nao_config(*TINY))


def _assert_same_tree(a, b) -> None:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b) and len(la) == len(lb)
    for x, y in zip(la, lb):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("method, overrides", [
    ("pi2", ()), ("pibb", ()), ("adam", ()), ("two-space", ("twospace.n_phases=2", "twospace.n_elites=4"))])
def test_a_run_compiles_one_program_that_scores_its_imitated_and_final_policies(method, overrides):
    """No second program scores a run's policies: its first call's noise-free roll-out is the
    imitated policy's, its last call's extra round the final one's, and both are what
    learner.evaluate_mean makes of those policies (float64, to rounding)."""
    with jax.enable_x64(True):
        p = problem_lib.prepare(nao_config(*TINY, *overrides, f"pi2.method={'pi2' if method == 'two-space' else method}"))
        with Compiled() as compiled:
            result = runner.run(p.config, problem=p, seeds=2)
        score = jax.jit(jax.vmap(learner.evaluate_mean, in_axes=(None, None, None, 0, 0)), static_argnums=0)
        final = result.state
        components, trajectory, motion = score(p.spec, p.hyper, None, final.basis, final.pi2.mean)
        imitated, _, imitated_motion = score(p.spec, p.hyper, None, jax.tree.map(lambda x: x[None], p.basis),
                                             p.weights[None])
        components, imitated, q, x, imitated_q = map(np.asarray, (components, imitated, motion.q, trajectory.x,
                                                                  imitated_motion.q))
    assert [n for n in compiled.names() if n in ("jit(one)", "jit(evaluate_mean)")] == ["jit(one)"]
    assert result.trajectories["final"].dtype == np.float64
    totals = components.sum(axis=(1, 2))
    np.testing.assert_allclose([s["final_cost"] for s in result.summary["seeds"]], totals, rtol=1e-12)
    np.testing.assert_allclose(result.summary["initial_cost"], float(np.sum(imitated)), rtol=1e-12)
    np.testing.assert_allclose(result.trajectories["final"][:, 1:], q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.trajectories["final_reference"][:, 1:], x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.trajectories["initial"][1:], imitated_q[0], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("method", ["pi2", "pibb", "cma_es", "adam"])
def test_the_initial_state_equals_the_op_by_op_one(method):
    p = problem_lib.prepare(nao_config(*TINY, f"pi2.method={method}"))
    keys = batch.seed_keys(0, 2)
    with jax.disable_jit():
        op_by_op = jax.vmap(lambda k: learner.init(k, p.spec, p.hyper, p.basis, p.weights))(keys)
    _assert_same_tree(programs.initial_state(p, keys), op_by_op)


def test_the_initial_state_is_one_program(problem):
    """Not one compiled program per operation (~20 for PI²)."""
    keys = batch.seed_keys(5, 3)
    with Compiled() as compiled:
        programs.initial_state(problem, keys)
    assert compiled.names() == ["jit(initial_states)"]


def test_a_one_chunk_merge_is_the_chunk_state_with_no_device_operation(problem):
    """A batch in one chunk (padded to the device count) takes the chunk's state whole, on the
    host: what the in-place update of every leaf gave, with nothing compiled."""
    state = programs.initial_state(problem, batch.seed_keys(0, 3))
    part = jax.tree.map(lambda x: x[::-1], state)  # another state of the same batch
    with Compiled() as compiled:
        merged = runner._merge(state, part, range(0, 3))
    assert compiled.names() == []
    _assert_same_tree(merged, jax.tree.map(lambda whole, x: whole.at[0:3].set(x), state, part))


def test_the_imitation_is_one_program_with_the_op_by_op_numbers():
    """problem.prepare imitates with ONE program (programs.imitator), not ~60 device operations;
    its weights and error are the op-by-op ones to rounding (XLA fuses multiply-adds)."""
    with jax.enable_x64(True):
        with Compiled() as compiled:
            p = problem_lib.prepare(nao_config(*TINY, "dmp.n_basis=7"))  # a shape no other test compiles
        with jax.disable_jit():
            weights, rmse = imitation.imitate(p.spec.task.dmp, p.basis, jnp.asarray(p.demo), p.config.dmp.ridge)
    assert "jit(imitate)" in compiled.names() and "jit(gradient)" not in compiled.names()  # target_forcing's
    np.testing.assert_allclose(np.asarray(p.weights), np.asarray(weights), rtol=1e-10,
                               atol=1e-10 * float(np.abs(np.asarray(weights)).max()))
    np.testing.assert_allclose(p.lfd_rmse, float(rmse), rtol=1e-10)
