"""Adam through the simulator: it learns, counts its gradient evaluations, skips a step whose
gradient is not finite, and its MJX gradient is the central finite difference's (float64)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, nao_config

from twospace_jax import cli
from twospace_jax import config as config_lib
from twospace_jax import gradient, learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs

N_UPDATES = 12


@pytest.fixture(scope="module")
def adam_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("adam") / "run"
    sets = ["sim.backend=kinematic", "pi2.method=adam", f"pi2.n_updates={N_UPDATES}", "pi2.step_size=2"]
    assert cli.main(["run", str(CONFIGS / "nao.yaml"), *[x for s in sets for x in ("--set", s)],
                     "--out", str(out), "--quiet"]) == 0
    return out


def test_adam_lowers_the_cost_and_counts_one_rollout_per_gradient(adam_run):
    summary = json.loads((adam_run / "summary.json").read_text())
    lines = [json.loads(x) for x in (adam_run / "metrics.jsonl").read_text().splitlines()]
    assert summary["method"] == "iLWR-Adam"
    assert summary["final_cost"] < summary["initial_cost"] / 2
    costs = [line["cost"] for line in lines]
    assert all(b < a for a, b in zip(costs, costs[1:]))  # noise-free: every step goes downhill here
    assert summary["n_rollouts_total"] == N_UPDATES  # one gradient evaluation per update
    assert all(line["sigma"] == 0.0 and line["n_failed"] == 0 for line in lines)


def test_a_non_finite_gradient_skips_the_step_and_is_counted():
    search = gradient.make(method="adam")
    params = problem_lib.prepare(nao_config("pi2.method=adam", "pi2.n_updates=4")).hyper.search
    mean = jnp.ones((3, 20))
    state = search.init(mean, params)
    costs = jnp.ones((1, 100))
    moved, info = search.update(state, jnp.ones((1, 3, 20)), costs, None, params)
    assert int(info.n_failed) == 0 and int(moved.count) == 1 and not np.array_equal(moved.mean, mean)
    nan_gradient, diverged = (jnp.full((1, 3, 20), jnp.nan), costs), (jnp.ones((1, 3, 20)), costs.at[0, 5].set(jnp.inf))
    for grads, step_costs in (nan_gradient, diverged):
        kept, info = search.update(moved, grads, step_costs, None, params)
        assert int(info.n_failed) == 1
        jax.tree.map(np.testing.assert_array_equal, kept, moved)  # moments, count and mean unchanged


def test_mjx_gradient_matches_central_differences():
    """float64, a 10-step roll-out (2 physics steps each), along random directions of the weights;
    one compiled program (the learner's) gives both the gradient and the cost values."""
    with jax.enable_x64(True):
        cfg = config_lib.load_config(CONFIGS / "nao.yaml", (
            "sim.backend=mjx", "sim.n_substeps=2", "dmp.n_steps=10", "dmp.n_substeps=2", "task.via.time=0.25",
            "demo.kind=minimum_jerk", "pi2.method=adam", "pi2.n_updates=1"))
        p = problem_lib.prepare(cfg)
        assert p.weights.dtype == jnp.float64
        options = programs.compiler_options()
        if jax.default_backend() == "cpu":  # half the compile time; the run is milliseconds either way
            options = {**options, "xla_backend_optimization_level": 0}
        evaluate = jax.jit(learner.cost_gradient, static_argnums=0, compiler_options=options)
        total = lambda w: float(jnp.sum(evaluate(p.spec, p.hyper, p.model, p.basis, w)[0].components))  # noqa: E731
        _, grad = evaluate(p.spec, p.hyper, p.model, p.basis, p.weights)
        h = 1e-4
        for v in jax.random.normal(jax.random.key(0), (3,) + p.weights.shape, jnp.float64):
            v = v / jnp.linalg.norm(v)
            fd = (total(p.weights + h * v) - total(p.weights - h * v)) / (2 * h)
            analytic = float(jnp.sum(grad * v))
            assert abs(fd) > 0 and abs(analytic - fd) <= 1e-4 * abs(fd), (analytic, fd)
