"""One of each (issue 23): what several places need is computed or read in one place."""

import numpy as np
import pytest
from conftest import CONFIGS

from twospace_jax import api, cli, cluster, config, demonstration, layout
from twospace_jax import problem as problem_lib
from twospace_jax.errors import ConfigError


def test_a_demonstration_file_is_read_once_for_the_config_and_its_problem(tmp_path, monkeypatch):
    """The config reads it for task.start / task.goal (left out here), prepare for the imitation:
    one read of the file."""
    raw = config.read_yaml(CONFIGS / "nao.yaml")
    del raw["task"]["start"], raw["task"]["goal"]
    raw["demo"]["file"] = str(demonstration.PACKAGE_DATA / "nao_demo.csv")
    reads = []
    original = demonstration._read_csv
    monkeypatch.setattr(demonstration, "_read_csv", lambda path: reads.append(path) or original(path))
    demonstration._table.cache_clear()
    cfg = config.load_config(tmp_path / "config.yaml", ["sim.backend=kinematic"], raw=raw)
    problem = problem_lib.prepare(cfg)
    assert len(reads) == 1, reads
    np.testing.assert_allclose(cfg.task.start, problem.demo[0])  # both from that one read


def test_a_changed_demonstration_file_is_read_again(tmp_path):
    path = tmp_path / "demo.csv"
    path.write_text("t,a\n0,0\n1,1\n2,2\n")
    first = demonstration.load(path, 1, 2)[1]
    path.write_text("t,a\n0,0\n1,5\n2,9\n3,9\n")
    second = demonstration.load(path, 1, 2)[1]
    assert first[:, 0].tolist() == [0, 1, 2] and second[:, 0].tolist() == [0, 5, 9, 9]


@pytest.mark.parametrize("value", [0, -1, 1.5, True, "2"])
def test_every_count_is_checked_by_one_function(value, capsys):
    """--seeds of `tsjax run`, the API's seeds and a sweep's --seeds: the same check, the same words."""
    with pytest.raises(ConfigError, match=rf"^seeds: expected a positive integer, got {value!r}$"):
        api.run(config.load_config(CONFIGS / "nao.yaml"), seeds=value)
    if isinstance(value, int) and not isinstance(value, bool):
        assert cli.main(["run", str(CONFIGS / "nao.yaml"), "--seeds", str(value)]) == 2
        assert f"--seeds: expected a positive integer, got {value}" in capsys.readouterr().err


def test_one_fingerprint_for_checkpoints_and_the_processes_of_a_job(monkeypatch):
    """The checkpoint's fingerprint and the digest every process of a job agrees on are one hash
    (config.fingerprint) of the resolved configs and their batching."""
    cfg = config.load_config(CONFIGS / "nao.yaml", ["sim.backend=kinematic"])
    agreed = []
    monkeypatch.setattr(cluster, "agree", agreed.append)
    cluster.agree_configs([cfg], 2, None)
    assert agreed == [config.fingerprint([cfg], seeds=2, max_batch=None)]
    other = config.load_config(CONFIGS / "nao.yaml", ["sim.backend=kinematic", "pi2.noise=7"])
    assert config.fingerprint([other], seeds=2) != config.fingerprint([cfg], seeds=2)
    assert layout.plan(cfg) == layout.plan(config.load_config(CONFIGS / "nao.yaml"))
