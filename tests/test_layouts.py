"""Batch layouts off the diagonal (issue 34): a sweep whose settings start from different policies,
and start files of several seeds.

A sweep of 2 basis sizes K (so 2 different imitated policies and a masked, padded basis) x 2 noise
levels x 2 seeds: every (setting, seed) row equals its own single run, and the rows differ from
each other, so a row taken from the wrong setting or seed cannot pass. Kinematic NAO, tiny sizes,
float64 (a float32 refit's rounding differs between a padded batch and a single run).
"""

import jax
import numpy as np
import pytest
from conftest import CONFIGS

from twospace_jax import api, runner, summary, sweeps
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib

NAO = str(CONFIGS / "nao.yaml")
FAST = ["sim.backend=kinematic", "pi2.n_updates=4", "pi2.n_rollouts=4", "twospace.n_phases=2",
        "twospace.n_elites=4"]
GRID = ["dmp.n_basis=4,6", "pi2.noise=7,23"]
RTOL = 1e-9  # float64: a refit's float32 rounding would otherwise differ between layouts


@pytest.fixture(scope="module")
def swept():
    with jax.enable_x64(True):
        return sweeps.run(NAO, sweeps.parse_grids(GRID), FAST, seeds=2)


def _finals(result):
    return np.array([s["final_cost"] for s in summary.per_seed(result)])


def test_each_row_of_a_sweep_from_different_policies_is_its_own_single_run(swept):
    """Slow: four single runs of two seeds each beside the sweep (two programs, one per K)."""
    assert [s.values for s in swept.settings] == [{"dmp.n_basis": k, "pi2.noise": n} for k in (4, 6) for n in (7, 23)]
    finals = []
    for setting, got in zip(swept.settings, swept.results):
        overrides = [f"{k}={v}" for k, v in setting.values.items()]
        with jax.enable_x64(True):
            alone = runner.run(config_lib.load_config(NAO, FAST + overrides), seeds=2)
        weights = alone.policy["weights"]
        assert got.policy["weights"].shape == weights.shape  # narrowed back to the setting's own K
        np.testing.assert_allclose(got.policy["weights"], weights, rtol=RTOL, atol=RTOL * np.abs(weights).max())
        np.testing.assert_allclose(got.policy["centres"], alone.policy["centres"], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(_finals(got), _finals(alone), rtol=RTOL)
        np.testing.assert_allclose(got.metrics["cost"], alone.metrics["cost"], rtol=RTOL)
        finals.append(_finals(alone))
    finals = np.array(finals)  # [setting, seed]
    assert np.all(np.abs(finals[:, 0] - finals[:, 1]) > 1e-3 * finals.max())  # the seeds' rows differ
    assert len(np.unique(np.round(finals[:, 0] / finals.max(), 6))) == 4  # and the settings'


TINY = ["sim.backend=kinematic", "pi2.n_updates=2", "pi2.n_rollouts=3", "dmp.n_steps=20", "dmp.dt=0.15",
        "dmp.n_basis=4"]


def _start_config(init, base_dir):
    raw = config_lib.apply_overrides(config_lib.read_yaml(CONFIGS / "nao.yaml"), TINY + [f"init={init}"])
    return config_lib.from_dict(raw, base_dir=str(base_dir))


def test_a_start_file_of_several_seeds_starts_every_seed_at_its_first(tmp_path):
    """A run folder of 2 seeds and an .npz of 3 distinct seeds' weights: the start is seed index 0
    (not another row, not the mean); a 2-seed run from the folder starts at seed 0's final policy,
    whose cost it reports as its initial one (seed 1's differs)."""
    first = api.run(_start_config("zeros", tmp_path), seeds=2)
    first.save(tmp_path / "two", plot=False)
    policy = np.load(tmp_path / "two" / "policy.npz")
    assert not np.allclose(policy["weights"][0], policy["weights"][1])
    rows = np.random.default_rng(3).normal(0.0, 30.0, (3,) + policy["weights"].shape[1:])
    np.savez(tmp_path / "three.npz", weights=rows)
    for init, want in (("two", policy["weights"][0]), ("three.npz", rows[0])):
        problem = problem_lib.prepare(_start_config(init, tmp_path))
        np.testing.assert_allclose(problem.weights, want, rtol=1e-6)
    again = runner.run(_start_config("two", tmp_path), seeds=2)
    finals = [s["final_cost"] for s in summary.per_seed(first.raw)]
    assert abs(finals[0] - finals[1]) > 1e-4 * finals[0]
    assert again.summary["initial_cost"] == pytest.approx(finals[0], rel=1e-5)
