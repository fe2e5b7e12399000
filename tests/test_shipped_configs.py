"""Every shipped config runs as a user runs it (issue 33): the installed ``tsjax`` console script, from
a folder that is not the project root, and its run folder, moved away from the config's folder
(which is then gone), still resumes, evals and exports (``cli.main`` in this process, from that
folder: the console script's code without a JAX start-up per command).

The configs are found by a glob over ``configs/**/*.yaml``: a config added later is run too.

Substitution (the only change to a config as shipped): ``--set pi2.n_updates=2 x twospace.n_phases``,
two updates a phase, the fewest that keep every shipped config valid (a two-space phase must hold
``twospace.n_elites`` roll-outs: 2 x (10 + 1) >= 20). Backend, robot, demonstration, ``init`` file,
roll-outs and sizes stay the file's, so MJX configs compile their MJX programs (cold in a fresh HOME).
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, ROOT

from twospace_jax import cli
from twospace_jax import config as config_lib

SHIPPED = sorted(CONFIGS.rglob("*.yaml"))
TIMEOUT = 600  # seconds a command may take (a cold MJX compile on a loaded 2-core host: ~20-60 s)


def tsjax() -> str:
    """The installed console script: beside this interpreter (its virtual environment), else on PATH."""
    beside = Path(sys.executable).parent / "tsjax"
    found = str(beside) if beside.is_file() else shutil.which("tsjax")
    assert found, "the tsjax console script is not installed (pip install -e .)"
    return found


def run_tsjax(cwd: Path, *argv) -> subprocess.CompletedProcess:
    done = subprocess.run([tsjax(), *map(str, argv)], cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"tsjax {' '.join(map(str, argv))} exited {done.returncode}:\n{done.stderr[-3000:]}"
    return done


def in_folder(folder: Path, *argv) -> None:
    """``tsjax ARGV`` typed in ``folder``, run by this process."""
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)
        assert cli.main(list(map(str, argv))) == 0, argv


def tiny(path: Path) -> list[str]:
    """The substitution of the module docstring: two updates a phase."""
    phases = config_lib.load_config(path).twospace.n_phases
    return ["--set", f"pi2.n_updates={2 * phases}"]


def test_the_glob_finds_every_shipped_config():
    """The glob sees configs in subfolders (the 2010 protocols) and only configs (no sweep file)."""
    names = {str(p.relative_to(CONFIGS)) for p in SHIPPED}
    assert {"nao.yaml", "scara.yaml", "arm7.yaml", "peers/via.yaml", "peers/acc2.yaml", "peers/via1d.yaml"} <= names
    assert all("sweep" not in config_lib.read_yaml(p) for p in SHIPPED)


@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_a_shipped_config_runs_resumes_evals_and_exports_from_anywhere(shipped, tmp_path):
    """Slow: a tsjax process per config, then its resume and eval; the MJX configs (nao, scara,
    arm7) compile their MJX programs, cold in a fresh HOME.

    The config's folder is copied away and deleted once the run is written, so the run folder alone
    must hold every file the config names (robot, demonstration, ``init``). The moved run is cut
    back to its first checkpoint, as a stopped run is, and resumes to the same policy; its eval at
    the run's own task replays the run's final cost; its export writes the policy for a controller.
    """
    source = tmp_path / "source"  # the config's folder, with the files it names beside it
    shutil.copytree(shipped.parent, source, ignore=shutil.ignore_patterns("peers"))
    work = tmp_path / "work"  # where the user types: neither the project root nor the config's folder
    work.mkdir()
    config = source / shipped.name
    run_tsjax(work, "run", config, *tiny(shipped), "--out", "run", "--quiet")
    shutil.rmtree(source)
    moved = tmp_path / "elsewhere" / "run"
    shutil.move(work / "run", moved)
    assert not any(work.iterdir())
    assert not (ROOT / "run").exists()

    # Stopped after its first call: the later checkpoints and the result files are not there yet.
    finished = dict(np.load(moved / "policy.npz"))
    final_cost = json.loads((moved / "summary.json").read_text())["final_cost"]
    steps = sorted(int(p.name) for p in (moved / "checkpoints").iterdir() if p.name.isdigit())
    assert len(steps) >= 2, steps
    for step in steps[1:]:
        shutil.rmtree(moved / "checkpoints" / str(step))
    for name in ("summary.json", "policy.npz"):
        (moved / name).unlink()
    in_folder(work, "resume", moved, "--quiet")
    resumed = np.load(moved / "policy.npz")
    for key in finished:
        np.testing.assert_array_equal(resumed[key], finished[key], err_msg=key)
    assert json.loads((moved / "summary.json").read_text())["final_cost"] == final_cost

    in_folder(work, "eval", moved, "--out", "eval", "--quiet")
    replayed = json.loads((work / "eval" / "summary.json").read_text())["final_cost"]
    assert replayed == pytest.approx(final_cost, rel=1e-5)  # float32 rounding of the same roll-out

    in_folder(work, "export", moved, "--rate", "100", "--format", "csv", "--out", "policy.csv")
    header, *rows = (work / "policy.csv").read_text().splitlines()
    task = config_lib.load_config(shipped).task
    assert header.split(",") == ["time", *(f"{x}:{j}" for x in ("q", "qd", "qdd") for j in task.joints)]
    first = np.array(rows[0].split(","), float)
    np.testing.assert_allclose(first[1 : 1 + len(task.joints)], task.start, atol=1e-6)  # it starts at the start
    assert len(rows) > 1
