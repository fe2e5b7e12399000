"""The Python API: the example of docs/api.md, run literally (with a tiny kinematic run in its
``overrides`` line), and what its objects hold; errors are ConfigError, never an exit."""

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import twospace_jax as tsj
from conftest import CONFIGS, ROOT
from twospace_jax import cli, plots

TINY = {"sim.backend": "kinematic", "pi2.n_updates": 4, "pi2.n_rollouts": 4, "dmp.n_steps": 20, "dmp.dt": 0.25,
        "pi2.noise": 10, "sim.n_substeps": 5}  # 5: the shipped 50 ms physics step on this coarse 250 ms grid


def api_example() -> str:
    """docs/api.md's Python API block with its ``overrides = ...`` line replaced by TINY."""
    text = (ROOT / "docs" / "api.md").read_text()
    section = text.split("\n## Python API\n", 1)[1]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    lines = block.splitlines()
    at = [i for i, line in enumerate(lines) if line.startswith("overrides = ")]
    assert len(at) == 1, "the docs/api.md example sets overrides in one line"
    lines[at[0]] = f"overrides = {TINY!r}"
    return "\n".join(lines)


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """(folder it ran in, its namespace, its output) of the docs/api.md example."""
    folder = tmp_path_factory.mktemp("api")
    shutil.copytree(CONFIGS, folder / "configs")
    namespace = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)
        exec(compile(api_example(), "docs/api.md", "exec"), namespace)  # noqa: S102 - our own docs
    return folder, namespace


def test_example_writes_only_the_saved_run(example):
    folder, ns = example
    assert sorted(p.name for p in folder.iterdir()) == ["configs", "runs"]
    assert [p.name for p in (folder / "runs").iterdir()] == ["nao-api"]
    assert ns["run_dir"] == Path("runs/nao-api")  # save returns the folder it made


def test_result_holds_the_run(example):
    _, ns = example
    result = ns["result"]
    assert result.summary["status"] == "ok" and result.summary["n_seeds"] == 3
    assert result.metrics["cost"].shape == (3, 4)
    assert result.trajectories["final"].shape == (3, 21, 3)
    assert result.config.pi2.noise == 10 and result.config.sim.backend == "kinematic"
    for seed in range(3):  # the policy object replays exactly what the run scored
        np.testing.assert_allclose(result.policy.rollout(seed=seed).q, result.trajectories["final_reference"][seed],
                                   atol=1e-6)


def test_saved_run_is_a_run_directory_the_cli_reads(example, capsys):
    folder, ns = example
    run = plots.load(folder / "runs" / "nao-api")
    assert run.summary["final_cost"] == pytest.approx(ns["result"].summary["final_cost"])
    assert {p.name for p in (run.path / "plots").iterdir()} >= {"learning_curve.png", "joints.png"}
    np.testing.assert_array_equal(ns["policy"].weights, ns["result"].policy.weights)
    out = folder / "exported.json"
    assert cli.main(["export", str(run.path), "--out", str(out)]) == 0
    assert out.is_file()
    out.unlink()


def test_sweep_of_a_config(example):
    _, ns = example
    study = ns["study"]
    assert [s.label() for s in study.settings] == ["pi2.noise=5", "pi2.noise=10", "pi2.noise=20"]
    assert [r.config.pi2.noise for r in study.results] == [5, 10, 20]
    assert all(r.config.pi2.n_updates == 4 for r in study.results)  # the Config's own values, not the file's
    means = [row["final_cost_mean"] for row in study.rows]
    assert study.best == int(np.argmin(means)) and all(r["n_seeds"] == 2 for r in study.rows)


def test_rollout_at_a_new_start_and_goal(example):
    _, ns = example
    motion, policy = ns["motion"], ns["policy"]
    assert motion.time.shape == (21,) and motion.q.shape == motion.qd.shape == motion.qdd.shape == (21, 3)
    np.testing.assert_allclose(motion.q[0], [0.0, -0.6, 1.2], atol=1e-6)
    np.testing.assert_allclose(motion.qd[0], 0.0)
    assert np.linalg.norm(motion.q[-1] - [-0.1, 0.6, 1.4]) < np.linalg.norm(motion.q[-1] - policy.goal)
    np.testing.assert_allclose(np.diff(motion.q, axis=0) / 0.25, motion.qd[1:], atol=1e-5)  # x += h v
    fine = policy.rollout(start=[0.0, -0.6, 1.2], goal=[-0.1, 0.6, 1.4], rate=40)
    assert fine.time.shape == (201,)
    np.testing.assert_allclose(fine.q[::10], motion.q, atol=0.05)  # the same movement, sampled finer


def test_rollout_simulated_in_mjx_tracks_the_reference(example):
    _, ns = example
    policy, start, goal = ns["policy"], [0.0, -0.6, 1.2], [-0.1, 0.6, 1.4]
    reference = policy.rollout(start, goal, seed=1)
    tracked = policy.rollout(start, goal, seed=1, simulate=True)  # the run was kinematic: NAO's PD in MJX
    assert tracked.q.shape == reference.q.shape
    np.testing.assert_allclose(tracked.q[0], start, atol=1e-6)
    error = np.abs(tracked.q - reference.q).max()
    assert 0 < error < 0.05, error  # PD tracking lags a little, never by much


def test_load_config_mapping_equals_texts():
    path = CONFIGS / "nao.yaml"
    mapping = tsj.load_config(path, {"pi2.noise": 10, "task.goal": [-0.1, 0.6, 1.4], "sim.backend": "kinematic",
                                     "cost.via": 1e9})
    texts = tsj.load_config(path, ["pi2.noise=10", "task.goal=[-0.1, 0.6, 1.4]", "sim.backend=kinematic",
                                   "cost.via=1e9"])
    assert mapping == texts and mapping.task.goal == (-0.1, 0.6, 1.4)


@pytest.mark.parametrize("call, message", [
    (lambda ns: tsj.load_config(CONFIGS / "nao.yaml", {"pi2.nosie": 1}), "pi2.nosie: unknown key"),
    (lambda ns: tsj.load_config(CONFIGS / "nao.yaml", "pi2.noise=1"), "overrides: expected a mapping"),
    (lambda ns: tsj.run(ns["cfg"], seeds=0), "seeds: expected a positive integer, got 0"),
    (lambda ns: tsj.sweep(ns["cfg"], grid={}), "grid: expected a mapping"),
    (lambda ns: tsj.sweep(ns["cfg"], grid={"pi2.noise": 5}), "grid pi2.noise: expected a non-empty list"),
    (lambda ns: tsj.sweep(ns["cfg"], grid={"pi2.noise": [5, 5]}), "grid pi2.noise: a value appears twice"),
    (lambda ns: tsj.sweep(ns["cfg"], grid={"dmp.n_steps": [90, 100]}), "grid dmp.n_steps: fixes shapes"),
    (lambda ns: tsj.sweep(ns["cfg"], grid={"pi2.noise": [-1, 5]}), "pi2.noise: expected a finite number"),
    (lambda ns: tsj.load_policy("no/such/run"), "no/such/run: not a run directory"),
    (lambda ns: ns["policy"].rollout(goal=[0.0, 0.0]), "goal: expected 3 finite joint values"),
    (lambda ns: ns["policy"].rollout(start=[0.0, np.nan, 0.0]), "start: expected 3 finite joint values"),
    (lambda ns: ns["policy"].rollout(seed=3), "seed: expected a seed index in [0, 3), got 3"),
    (lambda ns: ns["policy"].rollout(rate=-1.0), "rate: expected a positive finite number"),
], ids=["override-key", "override-text", "seeds", "empty-grid", "grid-scalar", "grid-twice", "grid-static",
        "grid-range", "policy-missing", "rollout-shape", "rollout-nan", "rollout-seed", "rollout-rate"])
def test_errors_are_config_errors(example, call, message):
    folder, ns = example
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    with pytest.raises(tsj.ConfigError, match=re.escape(message)):
        call(ns)
    assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before  # nothing written
