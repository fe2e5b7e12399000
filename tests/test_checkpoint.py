"""Checkpoints and resume: a killed run resumes to exactly the uninterrupted result; bad
checkpoints are refused with a clear message; a damaged newest checkpoint falls back."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIGS

from twospace_jax import cli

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
