"""Checkpoints and resume: a killed run resumes to exactly the uninterrupted result; bad
checkpoints are refused with a clear message; a damaged newest checkpoint falls back; a save into a
new folder reads back; a failed save names its cause."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest
import yaml
from conftest import CONFIGS

from twospace_jax import checkpoint, cli

SETTINGS = ["sim.backend=kinematic", "pi2.n_updates=200", "twospace.n_phases=5", "twospace.n_elites=5",
            "twospace.em_iters=5"]
SETS = [x for s in SETTINGS for x in ("--set", s)]


def _tsjax(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "twospace_jax.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _steps(run_dir: Path) -> list[int]:
    ckpt = run_dir / "checkpoints"
    return sorted(int(p.name) for p in ckpt.iterdir() if p.name.isdigit()) if ckpt.exists() else []


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    proc = _tsjax("run", str(CONFIGS / "nao.yaml"), *SETS, "--out", str(out), "--quiet")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    return out


@pytest.mark.smoke
def test_killed_run_resumes_to_the_same_weights(tmp_path, uninterrupted):
    out = tmp_path / "run"
    proc = _tsjax("run", str(CONFIGS / "nao.yaml"), *SETS, "--out", str(out), "--quiet")
    deadline = time.time() + 600
    while not _steps(out) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    steps = _steps(out)
    assert steps and max(steps) < 5, f"the kill came too late: {steps}"
    assert not (out / "summary.json").exists()
    code = cli.main(["run", "--resume", str(out), "--quiet"])
    assert code == 0
    resumed = np.load(out / "policy.npz")
    full = np.load(uninterrupted / "policy.npz")
    np.testing.assert_array_equal(resumed["weights"], full["weights"])
    np.testing.assert_array_equal(resumed["centres"], full["centres"])
    a = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    b = [json.loads(x) for x in (uninterrupted / "metrics.jsonl").read_text().splitlines()]
    assert [x["cost"] for x in a] == [x["cost"] for x in b]
    # The imitated policy's roll-out, made by the first call, came back from the checkpoint.
    summaries = [json.loads((run / "summary.json").read_text()) for run in (out, uninterrupted)]
    for key in ("initial_cost", "final_cost"):
        assert summaries[0][key] == summaries[1][key], key
    for key in ("initial", "final_site"):
        np.testing.assert_array_equal(np.load(out / "trajectories.npz")[key], np.load(uninterrupted / "trajectories.npz")[key])


def test_damaged_newest_checkpoint_falls_back_to_the_previous(tmp_path, uninterrupted):
    out = tmp_path / "run"
    shutil.copytree(uninterrupted, out)
    for name in ("summary.json", "policy.npz"):
        (out / name).unlink()
    newest = max(_steps(out))
    for f in (out / "checkpoints" / str(newest)).rglob("*"):
        if f.is_file():
            f.write_bytes(b"\0garbage")
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(out / "policy.npz")["weights"],
                                  np.load(uninterrupted / "policy.npz")["weights"])


def test_resume_refuses_what_it_cannot_use(tmp_path, uninterrupted, capsys):
    not_a_run = tmp_path / "empty"
    not_a_run.mkdir()
    assert cli.main(["run", "--resume", str(not_a_run)]) == 2
    assert "not a run directory" in capsys.readouterr().err

    no_ckpt = tmp_path / "no_ckpt"
    shutil.copytree(uninterrupted, no_ckpt)
    shutil.rmtree(no_ckpt / "checkpoints")
    assert cli.main(["run", "--resume", str(no_ckpt)]) == 0  # finished: nothing to do (issue 25)
    said = capsys.readouterr()
    assert "already finished" in said.out + said.err and "--overwrite" not in said.out + said.err

    other = tmp_path / "other"
    shutil.copytree(uninterrupted, other)
    raw = yaml.safe_load((other / "config.yaml").read_text())
    raw["pi2"]["noise"] = 33.0
    (other / "config.yaml").write_text(yaml.safe_dump(raw))
    before = (other / "summary.json").read_text()
    (other / "policy.npz").unlink()  # unfinished: a finished run is 'already finished' whatever its config
    assert cli.main(["run", "--resume", str(other)]) == 2
    assert "another config" in capsys.readouterr().err
    assert (other / "summary.json").read_text() == before  # nothing was overwritten

    assert cli.main(["run", str(CONFIGS / "nao.yaml"), "--resume", str(other)]) == 2
    assert "takes no CONFIG" in capsys.readouterr().err


class _State(NamedTuple):
    """The shape of a run state that :mod:`checkpoint` needs: a typed key and arrays."""
    key: jax.Array
    mean: jax.Array


def _state(seed: int) -> _State:
    return _State(key=jax.random.key(seed), mean=jax.random.normal(jax.random.key(seed + 1), (2, 3)))


@pytest.mark.smoke
def test_a_save_into_a_new_folder_reads_back(tmp_path):
    """The checkpoint folder need not exist (issue 38: orbax 0.11-0.12.12 refused to make it)."""
    folder = tmp_path / "run" / "checkpoints"
    state, metrics = _state(5), {"cost": np.array([3.25, 1.75, 0.5])}
    checkpoint.save(folder, 3, state, metrics, {"fingerprint": "abc", "chunks": [1]})
    restored, history, meta = checkpoint.restore(folder, _state(9), {"cost": np.zeros(3)}, "abc")
    np.testing.assert_array_equal(jax.random.key_data(restored.key), jax.random.key_data(state.key))
    np.testing.assert_array_equal(restored.mean, state.mean)
    np.testing.assert_array_equal(history["cost"], metrics["cost"])
    assert meta["step"] == 3 and checkpoint.resume_step(folder) == 3


@pytest.mark.smoke
@pytest.mark.parametrize("raised, named", [
    (NotImplementedError("Option `create=True` with `active_processes` set is not supported.\n"
                         "Please create the root directory yourself."),
     "NotImplementedError: Option `create=True` with `active_processes` set is not supported."),
    (KeyError(), "KeyError"),
], ids=["NotImplementedError", "KeyError without a message"])
def test_a_failed_save_names_the_innermost_cause(tmp_path, monkeypatch, raised, named):
    """No OS error in the chain: the innermost error's type and first line, not 'unknown error'."""

    def refuse(*args, **kwargs):
        try:
            raise raised
        except type(raised) as err:
            raise RuntimeError("orbax: the save failed") from err  # orbax wraps errors in its own

    monkeypatch.setattr(ocp.CheckpointManager, "save", refuse)
    folder = tmp_path / "checkpoints"
    with pytest.raises(checkpoint.SaveError) as caught:
        checkpoint.save(folder, 7, _state(5), {"cost": np.array([2.5])}, {"fingerprint": "abc"})
    assert str(caught.value) == f"{folder}: checkpoint 7 not saved ({named})"
    assert not any(folder.iterdir())  # nothing half-written is left
