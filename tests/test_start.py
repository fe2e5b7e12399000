"""Start points (``init: imitate | zeros | FILE``, issue 24) and the PI²-CMA covariance options'
config checks: every bad value is one ConfigError naming its key; zeros need no demonstration;
a file's weights (and basis) are the run's start, from a run folder, an export or an .npz."""

import json

import numpy as np
import pytest
import yaml
from badinput import refused
from conftest import CONFIGS

from twospace_jax import cli
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax.errors import ConfigError

# The NAO task with no demonstration: start and goal are given, T = 5 s on a coarse grid.
NO_DEMO = {"robot": "nao", "init": "zeros", "sim": {"backend": "kinematic"},
           "dmp": {"n_steps": 20, "dt": 0.25, "n_basis": 4},
           "task": {"joints": ["RShoulderRoll", "RElbowRoll"], "start": [0.0, 1.0], "goal": [-0.2, 1.4],
                    "via": {"point": [0.1, 1.2]}}}
TINY = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=2", "--set", "pi2.n_rollouts=3",
        "--set", "dmp.n_steps=20", "--set", "dmp.dt=0.25", "--quiet"]


def _config(*overrides, base_dir="."):
    return config_lib.from_dict(config_lib.apply_overrides(NO_DEMO, overrides), base_dir=base_dir)


@pytest.mark.parametrize("override, message", [
    ("init=nowhere.npz", "init: expected imitate, zeros, or an existing run folder"),
    ("task.start=[]", "task.start: expected one value per joint of task.joints with init = zeros"),
    ("task.goal=[]", "task.goal: expected one value per joint of task.joints with init = zeros"),
    ("pi2.covariance=grow", "pi2.covariance: expected one of ['fixed', 'decay', 'adapt']"),
    ("pi2.covariance_max=0.5", "pi2.covariance_max: expected more than pi2.covariance_min = 1"),
    ("pi2.covariance_max=0", "pi2.covariance_max: expected a finite number in (0, 1e+06]"),
    ("pi2.covariance_min=-1", "pi2.covariance_min: expected a finite number in [0, 1e+06]"),
    ("pi2.covariance_weights=end", "pi2.covariance_weights: expected one of ['averaged', 'start']"),
    ("pi2.covariance=decay", "pi2.schedule: expected exponential with pi2.covariance = decay"),
], ids=["no-file", "no-start", "no-goal", "covariance", "max-below-min", "max-zero", "min-negative",
        "weights", "decay-schedule"])
def test_bad_values_are_one_line_naming_the_key(override, message):
    extra = {"pi2.covariance=decay": ("pi2.schedule=linear",), "pi2.covariance_max=0.5": ("pi2.covariance_min=1",)}
    overrides = (override, *extra.get(override, ()))
    with pytest.raises(ConfigError) as err:
        _config(*overrides)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_without_imitation_no_demonstration_fills_start_and_goal():
    raw = config_lib.apply_overrides(config_lib.read_yaml(CONFIGS / "nao.yaml"), ["init=zeros", "task.start=[]"])
    with pytest.raises(ConfigError, match="^task.start: expected one value per joint"):
        config_lib.from_dict(raw, base_dir=str(CONFIGS))


def test_decay_is_the_exponential_schedule_and_bounds_are_traced():
    spec = problem_lib.spec_from_config(_config("pi2.covariance=decay"))
    assert (spec.search.covariance, spec.search.schedule) == ("fixed", "exponential")
    hyper = problem_lib.hyper_from_config(_config("pi2.covariance=adapt", "pi2.covariance_min=0.1"))
    assert float(hyper.search.cov_lower) == pytest.approx(0.1) and float(hyper.search.cov_upper) == 2.0
    unbounded = problem_lib.hyper_from_config(_config("pi2.covariance=adapt", "pi2.covariance_max=.inf"))
    assert np.isinf(float(unbounded.search.cov_upper))


def test_zeros_need_no_demonstration():
    """demo.kind defaults to file, with no file: imitation would refuse it, zeros do not read it."""
    problem = problem_lib.prepare(_config())
    assert problem.config.demo.file is None
    np.testing.assert_array_equal(problem.weights, np.zeros((2, 8)))  # iLWR: 2K weights
    assert np.isnan(problem.lfd_rmse) and np.all(np.isnan(problem.demo))


def test_an_npz_of_weights_is_the_start_with_or_without_a_basis(tmp_path):
    weights = np.arange(16.0).reshape(2, 8)
    np.savez(tmp_path / "w.npz", weights=weights)
    problem = problem_lib.prepare(_config("init=w.npz", base_dir=str(tmp_path)))
    np.testing.assert_array_equal(problem.weights, weights)
    default_centres = np.asarray(problem.basis.centres)
    centres = np.tile([0.1, 0.2, 0.6, 0.9], (2, 1))
    np.savez(tmp_path / "wb.npz", weights=weights[None], centres=centres, widths=np.full((2, 4), 0.3),
             log_priors=np.zeros((2, 4)))
    problem = problem_lib.prepare(_config(f"init={tmp_path / 'wb.npz'}"))  # absolute; [S, D, M]: seed 0
    np.testing.assert_allclose(problem.basis.centres, centres, rtol=1e-6)
    assert not np.array_equal(default_centres, centres)


@pytest.mark.parametrize("arrays, message", [
    ({"weights": np.zeros((2, 4))}, "array 'weights' has shape (2, 4), expected (2, 8)"),
    ({"w": np.zeros((2, 8))}, "no array 'weights'"),
    ({"weights": np.zeros((2, 8)), "centres": np.zeros((2, 4))}, "no array 'widths'"),
], ids=["shape", "name", "half-basis"])
def test_a_bad_weights_file_is_refused_naming_it(tmp_path, arrays, message):
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ConfigError, match="bad.npz") as err:
        problem_lib.prepare(_config("init=bad.npz", base_dir=str(tmp_path)))
    assert message in str(err.value)


BASIS = {"centres": np.tile([0.1, 0.2, 0.6, 0.9], (2, 1)), "widths": np.full((2, 4), 0.3),
         "log_priors": np.zeros((2, 4))}


def _with(arrays: dict, name: str, at: tuple, value: float) -> dict:
    arrays = {k: np.array(v, float) for k, v in arrays.items()}
    arrays[name][at] = value
    return arrays


@pytest.mark.parametrize("arrays, message", [
    (_with({"weights": np.ones((2, 8))}, "weights", (1, 3), np.nan),
     "array 'weights' holds nan at [1, 3] (1 such); expected finite numbers"),
    (_with({"weights": np.ones((2, 8)), **BASIS}, "centres", (0, 2), np.inf),
     "array 'centres' holds inf at [0, 2] (1 such); expected finite numbers"),
    (_with({"weights": np.ones((2, 8)), **BASIS}, "widths", (1, 0), 0.0),
     "array 'widths' holds 0.0 at [1, 0] (1 such); expected finite numbers above 0"),
    ({"weights": np.ones((3, 8))}, "array 'weights' has shape (3, 8), expected (2, 8)"),
    ({"weights": np.ones((2, 8)), **{k: np.ones((2, 5)) for k in BASIS}}, "array 'centres' has shape (2, 5), "
     "expected (2, 4)"),
], ids=["nan-weight", "inf-centre", "zero-width", "joints", "basis-size"])
def test_a_start_file_that_cannot_work_is_one_line_naming_it(tmp_path, capsys, arrays, message):
    """The issue's NaN weight printed 'imitation RMSE nan' and failed every roll-out; now it is
    refused before anything is written (exit 2)."""
    np.savez(tmp_path / "start.npz", **arrays)
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump(NO_DEMO | {"init": "start.npz"}))
    line = refused(capsys, ["run", config, "--quiet", "--out", tmp_path / "run"], message, root=tmp_path)
    assert str(tmp_path / "start.npz") in line


def test_an_export_of_other_joints_is_refused_naming_them(tmp_path, capsys):
    doc = {"weights": np.ones((2, 8)).tolist(), "basis": {k: v.tolist() for k, v in BASIS.items()},
           "joints": ["RElbowRoll", "RShoulderRoll"]}
    (tmp_path / "other.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError) as err:
        problem_lib.prepare(_config("init=other.json", base_dir=str(tmp_path)))
    assert str(err.value) == (f"init: {tmp_path / 'other.json'}: learned for the joints ['RElbowRoll', 'RShoulderRoll'], "
                              "expected task.joints ['RShoulderRoll', 'RElbowRoll']")


def test_a_run_folder_and_its_export_start_where_that_run_ended(tmp_path):
    """Run 1 from zeros; run 2 from run 1's folder and from its export: both start at run 1's policy."""
    assert cli.main(["run", str(CONFIGS / "nao.yaml"), *TINY, "--set", "init=zeros", "--out",
                     str(tmp_path / "first")]) == 0
    policy = np.load(tmp_path / "first" / "policy.npz")
    assert cli.main(["export", str(tmp_path / "first"), "--out", str(tmp_path / "first.json")]) == 0
    for init in ("first", "first.json"):
        raw = config_lib.apply_overrides(config_lib.read_yaml(CONFIGS / "nao.yaml"),
                                         [a for a in TINY[1::2] if "=" in a] + [f"init={init}"])
        problem = problem_lib.prepare(config_lib.from_dict(raw, base_dir=str(tmp_path)))
        np.testing.assert_allclose(problem.weights, policy["weights"][0], rtol=1e-6)
        np.testing.assert_allclose(problem.basis.centres, policy["centres"][0], rtol=1e-6)
    doc = json.loads((tmp_path / "first.json").read_text())
    assert np.isfinite(doc["weights"]).all()
