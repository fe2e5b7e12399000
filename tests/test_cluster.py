"""A sweep across two processes on localhost (2 fake CPU devices each, 4 in all) gives the
single-process result; only process 0 writes; each way a job fails to start is one line and a
non-zero exit within a timeout, never a hang.

Real processes (``python -m twospace_jax.cli``), float64 (JAX_ENABLE_X64=1) in both the job and the
one-process reference; 3 settings x 1 seed on 4 devices, a batch that does not divide them.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from badinput import refused
from twospace_jax import cluster

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ["sweep", str(ROOT / "configs" / "nao.yaml"), "--grid", "pi2.noise=5,10,20", "--set", "sim.backend=kinematic",
         "--set", "pi2.n_updates=4", "--set", "pi2.n_rollouts=6", "--quiet"]
TIMEOUT = 150  # seconds for a process of the job (they compile on 2 loaded cores)
RUN_FILES = ("policy.npz", "basis.npz", "trajectories.npz")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env(tmp: Path, devices: int, **extra) -> dict:
    """The environment of one process: float64, ``devices`` fake CPU devices, its own HOME and a
    compilation cache outside it, and no job variables but ``extra``."""
    home = tmp / "home"
    home.mkdir(parents=True, exist_ok=True)
    base = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "SLURM_", "TSJAX_"))}
    return {**base, "JAX_ENABLE_X64": "1", "JAX_PLATFORMS": "cpu", "HOME": str(home),
            "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
            "TSJAX_CACHE_DIR": str(tmp.parent / "xla-cache"), **{k: str(v) for k, v in extra.items()}}


def start(cwd: Path, environment: dict, argv: list[str]) -> subprocess.Popen:
    cwd.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "twospace_jax.cli", *argv], cwd=cwd, env=environment,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process: subprocess.Popen, timeout: float = TIMEOUT) -> tuple[int, str]:
    """(exit code, stderr) of a process; a process still running after ``timeout`` s fails the test."""
    try:
        _, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        pytest.fail(f"no exit within {timeout} s (a hang): {process.args}")
    return process.returncode, err


def job(tmp: Path, argvs: list[list[str]], timeout: float = TIMEOUT, **extra) -> list[tuple[int, str]]:
    """Start one process per argv as a job on localhost (process i in tmp/p{i}), wait for all."""
    port = free_port()
    processes = [start(tmp / f"p{i}", env(tmp / f"p{i}", 2, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
                                          JAX_NUM_PROCESSES=len(argvs), JAX_PROCESS_ID=i, **extra), argv)
                 for i, argv in enumerate(argvs)]
    return [finish(p, timeout) for p in processes]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep as a job of 2 processes (each its own --out) and in one process of 4 devices,
    all three at once: (job's folder, process 1's folder, reference folder, exit codes and stderr)."""
    tmp = tmp_path_factory.mktemp("cluster")
    reference = start(tmp / "ref", env(tmp / "ref", 4), SWEEP + ["--out", str(tmp / "ref" / "out")])
    outcome = job(tmp, [SWEEP + ["--out", str(tmp / "shared" / "out")], SWEEP + ["--out", str(tmp / "p1" / "out")]])
    outcome.append(finish(reference))
    return tmp / "shared" / "out", tmp / "p1", tmp / "ref" / "out", outcome


def metrics(folder: Path) -> list[dict]:
    """metrics.jsonl without its wall times (which differ from run to run)."""
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "wall_time"} for row in rows]


def test_sweep_of_two_processes_equals_one_process(swept):
    out, _, reference, outcome = swept
    assert [code for code, _ in outcome] == [0, 0, 0], [err for _, err in outcome]
    settings = sorted(p.name for p in (reference / "settings").iterdir())
    assert settings == ["000", "001", "002"]
    assert sorted(p.name for p in (out / "settings").iterdir()) == settings
    for name in settings:
        ours, theirs = out / "settings" / name, reference / "settings" / name
        for file in RUN_FILES:
            a, b = np.load(ours / file), np.load(theirs / file)
            assert sorted(a) == sorted(b)
            for key in a:
                assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, (name, file, key)
                np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12, err_msg=f"{name}/{file}:{key}")
        assert np.load(ours / "policy.npz")["weights"].dtype == np.float64
        ours_rows, their_rows = metrics(ours), metrics(theirs)
        assert len(ours_rows) == len(their_rows) == 4
        for row, expected in zip(ours_rows, their_rows):
            assert row.keys() == expected.keys()
            np.testing.assert_allclose([row[k] for k in row], [expected[k] for k in row], rtol=0, atol=1e-12)
        summary = json.loads((ours / "summary.json").read_text())
        expected = json.loads((theirs / "summary.json").read_text())
        assert summary["final_cost"] == pytest.approx(expected["final_cost"], rel=1e-12)
        assert summary["device"] == expected["device"] == "cpu:cpu x4"
    # the settings differ (the swept noise reached the runs), so equal results are no accident
    sigmas = [metrics(out / "settings" / name)[0]["sigma"] for name in settings]
    assert sigmas == [5.0, 10.0, 20.0]
    assert (out / "sweep.csv").read_text() == (reference / "sweep.csv").read_text()


def test_only_process_0_writes(swept):
    out, process_1, reference, _ = swept
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in reference.iterdir())
    assert [p.relative_to(process_1) for p in process_1.rglob("*")] == [Path("home")]  # its --out never made


def test_resumed_across_processes_equals_one_process(swept, tmp_path):
    """Process 0 alone saved the checkpoints; each process restores the one after the first call
    (the later one removed) and the job goes on to the one-process result."""
    out, _, reference, _ = swept
    copy = tmp_path / "sweep"
    shutil.copytree(out, copy)
    steps = sorted(int(p.name) for p in (copy / "checkpoints").iterdir() if p.name.isdigit())
    assert steps[0] == 1 and steps[-1] == 4, steps
    for step in steps[1:]:
        shutil.rmtree(copy / "checkpoints" / str(step))
    for policy in copy.glob("settings/*/policy.npz"):
        policy.unlink()
    (copy / "sweep.json").unlink()  # an unfinished sweep has no summary yet
    outcome = job(tmp_path, [["sweep", "--resume", str(copy)]] * 2)
    assert [code for code, _ in outcome] == [0, 0], [err for _, err in outcome]
    assert "resumed after call 1/4" in outcome[0][1] and outcome[1][1] == ""  # process 1 is quiet
    for name in ("000", "001", "002"):
        a, b = np.load(copy / "settings" / name / "policy.npz"), np.load(reference / "settings" / name / "policy.npz")
        for key in b:
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12, err_msg=f"{name}:{key}")
    assert not (tmp_path / "p1" / "sweep").exists()


def line_of(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


UNREACHABLE = {"JAX_NUM_PROCESSES": 2, "JAX_PROCESS_ID": 1, cluster.TIMEOUT: 2}
START_FAILURES = {
    "unreachable-coordinator": (UNREACHABLE, "JAX_COORDINATOR_ADDRESS: no coordinator (process 0) answered at "),
    "missing-process-count": ({"JAX_PROCESS_ID": 0}, "JAX_NUM_PROCESSES: not set; expected an integer >= 1"),
    "missing-process-id": ({"JAX_NUM_PROCESSES": 2}, "JAX_PROCESS_ID: not set; expected an integer 0..1"),
    "process-id-too-large": ({"JAX_NUM_PROCESSES": 2, "JAX_PROCESS_ID": 2}, "JAX_PROCESS_ID: expected an integer 0..1"),
    "malformed-address": ({"JAX_NUM_PROCESSES": 1, "JAX_PROCESS_ID": 0, "JAX_COORDINATOR_ADDRESS": "localhost"},
                          "JAX_COORDINATOR_ADDRESS: expected host:port of process 0, got 'localhost'"),
    "missing-coordinator": ({"JAX_COORDINATOR_ADDRESS": None, "JAX_NUM_PROCESSES": 2, "JAX_PROCESS_ID": 1},
                            "JAX_COORDINATOR_ADDRESS: not set but JAX_NUM_PROCESSES is; expected host:port"),
    "malformed-timeout": ({"JAX_NUM_PROCESSES": 2, "JAX_PROCESS_ID": 1, cluster.TIMEOUT: "soon"},
                          "TSJAX_CLUSTER_TIMEOUT: expected an integer >= 1, got 'soon'"),
}
COMMANDS = {"sweep": SWEEP, "run": ["run", str(ROOT / "configs" / "nao.yaml"), "--set", "sim.backend=kinematic"]}


@pytest.mark.parametrize("argv", COMMANDS.values(), ids=COMMANDS.keys())
@pytest.mark.parametrize("variables, message", START_FAILURES.values(), ids=START_FAILURES.keys())
def test_a_job_that_cannot_start_is_one_line(capsys, monkeypatch, tmp_path, argv, variables, message):
    """In this process: every check comes before JAX's runtime starts (which would abort it)."""
    monkeypatch.chdir(tmp_path)
    for name, value in {"JAX_COORDINATOR_ADDRESS": f"127.0.0.1:{free_port()}", **variables}.items():
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, str(value))
    started = time.monotonic()
    refused(capsys, argv + ["--out", tmp_path / "out"], message, root=tmp_path)
    assert time.monotonic() - started < 30


def test_processes_with_different_configs_refuse_to_run(tmp_path):
    out = tmp_path / "out"
    argvs = [SWEEP + ["--out", str(out)], SWEEP + ["--out", str(out), "--set", "pi2.decay=0.9"]]
    outcome = job(tmp_path, argvs, timeout=90)
    for code, err in outcome:
        assert code == 2
        assert "JAX_PROCESS_ID=1: resolved another config than process 0" in line_of(err)
    assert not out.exists()
