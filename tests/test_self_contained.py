"""A run folder holds every file its config names (issue 33): the robot, the demonstration and
``init``'s file are copied in and named relative to it, the run holds that config in memory (it
never reads back the config.yaml it wrote), and the folder, moved elsewhere with its sources
gone, still resumes, evals and exports."""

import json
import shutil

import numpy as np
import pytest
import yaml
from conftest import CONFIGS

from twospace_jax import cli, demonstration, rundir

PEERS = CONFIGS / "peers"
TINY = ["--set", "pi2.n_updates=4", "--quiet"]


def _steps(run_dir):
    return sorted(int(p.name) for p in (run_dir / rundir.CHECKPOINTS).iterdir() if p.name.isdigit())


@pytest.fixture(scope="module")
def moved(tmp_path_factory):
    """via.yaml (init: reference_start.npz, robot: point_mass.xml, both beside it) copied to a
    folder of its own, run from a third folder, its sources then deleted and the run folder
    moved: (the moved run folder, the original start file's bytes, the work folder)."""
    base = tmp_path_factory.mktemp("selfcontained")
    source, work = base / "source", base / "work"
    shutil.copytree(PEERS, source)
    work.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)  # neither the project root nor the config's folder
        assert cli.main(["run", str(source / "via.yaml"), *TINY, "--out", "run"]) == 0
    start = (source / "reference_start.npz").read_bytes()
    shutil.rmtree(source)
    shutil.move(work / "run", base / "elsewhere")
    return base / "elsewhere", start, work


def test_the_folder_names_its_own_copies(moved):
    run, start, _ = moved
    raw = yaml.safe_load((run / rundir.CONFIG).read_text())
    assert raw["init"] == "start/reference_start.npz" and raw["robot"] == "robot/point_mass.xml"
    assert (run / raw["init"]).read_bytes() == start  # the same weights, byte for byte


def test_a_moved_folder_evals_and_exports(moved, capsys):
    run, _, work = moved
    capsys.readouterr()
    assert cli.main(["eval", str(run), "--set", "task.goal=[0.9,1.1]", "--out", str(work / "eval"), "--quiet"]) == 0
    assert cli.main(["export", str(run), "--out", str(work / "policy.json")]) == 0
    exported = json.loads((work / "policy.json").read_text())
    np.testing.assert_allclose(exported["weights"], np.load(run / rundir.POLICY)["weights"][0])
    assert json.loads((work / "eval" / rundir.SUMMARY).read_text())["status"] == "ok"


def test_a_moved_folder_resumes_to_the_uninterrupted_result(moved, tmp_path, capsys):
    run, _, _ = moved
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    for step in _steps(copy)[1:]:  # as if stopped after its first compiled call
        shutil.rmtree(copy / rundir.CHECKPOINTS / str(step))
    for name in (rundir.POLICY, rundir.SUMMARY, rundir.TRAJECTORIES):
        (copy / name).unlink()
    capsys.readouterr()
    assert cli.main(["resume", str(copy)]) == 0
    said = capsys.readouterr()
    assert "resumed after call 1/" in said.out + said.err
    np.testing.assert_array_equal(np.load(copy / rundir.POLICY)["weights"], np.load(run / rundir.POLICY)["weights"])


def test_a_users_demonstration_is_copied_in(tmp_path):
    """A demonstration beside the config is copied; one shipped in the package is named, not copied."""
    shutil.copyfile(demonstration.PACKAGE_DATA / "nao_demo.csv", tmp_path / "mine.csv")
    config = tmp_path / "nao.yaml"
    shutil.copyfile(CONFIGS / "nao.yaml", config)
    sets = ["--set", "sim.backend=kinematic", "--set", "pi2.n_rollouts=4"]
    assert cli.main(["run", str(config), *sets, "--set", "demo.file=mine.csv", *TINY, "--out", str(tmp_path / "a")]) == 0
    assert cli.main(["run", str(config), *sets, *TINY, "--out", str(tmp_path / "b")]) == 0
    mine, shipped = (yaml.safe_load((tmp_path / n / rundir.CONFIG).read_text())["demo"]["file"] for n in "ab")
    assert mine == "demo/mine.csv" and (tmp_path / "a" / mine).read_bytes() == (tmp_path / "mine.csv").read_bytes()
    assert shipped == "nao_demo.csv" and not (tmp_path / "b" / "demo").exists()
    (tmp_path / "mine.csv").unlink()
    shutil.move(tmp_path / "a", tmp_path / "moved")
    assert cli.main(["eval", str(tmp_path / "moved"), "--out", str(tmp_path / "eval"), "--quiet"]) == 0
