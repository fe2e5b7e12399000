"""The MJX backend inside the learner: tracking the imitated DMP, learning, and diverging roll-outs."""

import json

import jax
import numpy as np
import pytest
from conftest import CONFIGS

from twospace_jax import cli
from twospace_jax import config as config_lib
from twospace_jax import errors, learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs, runner


def _mjx_config(*overrides):
    return config_lib.load_config(CONFIGS / "nao.yaml", ("sim.backend=mjx",) + overrides)


@pytest.fixture(scope="module")
def mjx_problem():
    return problem_lib.prepare(_mjx_config("pi2.n_updates=20"))


def test_simulated_joints_track_the_imitated_reference(mjx_problem):
    p = mjx_problem
    evaluate = jax.jit(learner.evaluate_mean, static_argnums=0, compiler_options=programs.compiler_options())
    _, reference, motion = evaluate(p.spec, p.hyper, p.model, p.basis, p.weights)
    error = np.max(np.abs(np.asarray(motion.q) - np.asarray(reference.x)))
    assert error < 0.01  # rad: PD tracking with gravity compensation and a first-order hold


def test_pi2_with_mjx_lowers_the_nao_cost_tenfold(mjx_problem):
    result = runner.run(mjx_problem.config, problem=mjx_problem)
    assert result.summary["final_cost"] < result.summary["initial_cost"] / 10
    assert np.all(result.metrics["n_failed"] == 0)


def test_diverging_simulation_is_counted_and_the_run_fails(tmp_path, capsys):
    out = tmp_path / "run"
    # A stiff PD loop at a coarse physics step: every roll-out explodes.
    code = cli.main(["run", str(CONFIGS / "nao.yaml"), "--set", "sim.backend=mjx", "--set", "sim.n_substeps=1",
                     "--set", "sim.kp=1.0e+7", "--set", "pi2.n_updates=3", "--out", str(out), "--quiet"])
    assert code == errors.EXIT_FAILED  # the results are written, the exit code says they failed
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "every roll-out of the last update failed in 1/1 seed(s)" in err[0], err
    assert "sim.kp" in err[0] and "sim.n_substeps" in err[0]
    assert json.loads((out / "summary.json").read_text())["status"] == "all_failed"
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert all(line["n_failed"] == 10 for line in lines)
    assert all(line["cost"] is None for line in lines)  # the mean diverges too: no finite cost
    weights = np.load(out / "policy.npz")["weights"]
    assert np.all(np.isfinite(weights))
    imitated = problem_lib.prepare(_mjx_config()).weights
    np.testing.assert_array_equal(weights[0], imitated)  # every update skipped: the mean never moved


def test_a_sweep_whose_every_setting_fails_exits_failed(tmp_path, capsys):
    out = tmp_path / "sweep"
    # The same diverging program as above (one setting: the compilation cache serves it).
    code = cli.main(["sweep", str(CONFIGS / "nao.yaml"), "--grid", "sim.kp=1.0e+7", "--set", "sim.backend=mjx",
                     "--set", "sim.n_substeps=1", "--set", "pi2.n_updates=3", "--out", str(out), "--quiet"])
    assert code == errors.EXIT_FAILED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1/1 setting(s) failed or diverged" in err[0] and "sim.kp=1.0e+7" in err[0], err
    assert json.loads((out / "settings" / "000" / "summary.json").read_text())["status"] == "all_failed"
