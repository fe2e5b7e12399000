"""Ctrl-C, SIGTERM and a full disk: a stopped run saves its last completed call and prints the exact
command that resumes it to the uninterrupted result; a run stopped before any call completed says
so; chunked (--max-batch) runs checkpoint and resume; a failing final checkpoint loses no results."""

import errno
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import orbax.checkpoint as ocp
import pytest
from badinput import call, refused
from conftest import CONFIGS

from twospace_jax import checkpoint, cli, rundir

SCARA = str(CONFIGS / "scara.yaml")  # the Quick-start run, as shipped
NAO = str(CONFIGS / "nao.yaml")
TINY = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--quiet"]
CHUNKED = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=400", "--seeds", "3", "--max-batch", "1",
           "--quiet"]


def _tsjax(*args, env=None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), **(env or {})}
    return subprocess.Popen([sys.executable, "-m", "twospace_jax.cli", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _steps(run: Path) -> list[int]:
    """The completed checkpoints (orbax names a step's folder only once it is complete)."""
    folder = run / "checkpoints"
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else []


def _stop_when(proc: subprocess.Popen, ready, sig, timeout: float = 600.0) -> tuple[int, str]:
    """Send ``sig`` as soon as ``ready()``; (exit code, stderr)."""
    deadline = time.time() + timeout
    while not ready() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err


def _resume_from(err: str) -> list[str]:
    """The resume command of the stop line, as argv for cli.main (without the leading 'tsjax')."""
    line = err.strip().splitlines()[-1]
    assert "; resume with: tsjax run --resume " in line, line
    command = shlex.split(line.split("; resume with: ", 1)[1])
    assert command[:3] == ["tsjax", "run", "--resume"] and len(command) == 4, command
    return command[1:]


def _assert_same_run(a: Path, b: Path) -> None:
    """Bit-identical learning: final weights and basis, and every update's cost (not wall times)."""
    pa, pb = np.load(a / "policy.npz"), np.load(b / "policy.npz")
    assert sorted(pa.files) == sorted(pb.files)
    for name in pa.files:
        np.testing.assert_array_equal(pa[name], pb[name], err_msg=name)
    rows = [[json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()] for run in (a, b)]
    assert [[r.get("seed"), r["update"], r["cost"], r["best_cost"], r["sigma"]] for r in rows[0]] == \
           [[r.get("seed"), r["update"], r["cost"], r["best_cost"], r["sigma"]] for r in rows[1]]
    costs = [json.loads((run / "summary.json").read_text())["final_cost"] for run in (a, b)]
    assert costs[0] == costs[1]


@pytest.fixture(scope="module")
def scara_uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("scara") / "run"
    proc = _tsjax("run", SCARA, "--out", out, "--quiet")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    return out


def test_sigint_saves_and_prints_the_resume_command(tmp_path, scara_uninterrupted, capsys, monkeypatch):
    """Slow: the Quick start's own SCARA run (MJX), as shipped, in a process of its own, stopped and
    resumed to the uninterrupted result (which the fixture runs too)."""
    monkeypatch.chdir(tmp_path)
    proc = _tsjax("run", SCARA, "--quiet")  # the default --out, as in the Quick start
    runs = tmp_path / "runs"
    first = lambda: runs.is_dir() and any(_steps(r) for r in runs.iterdir())  # noqa: E731
    code, err = _stop_when(proc, first, signal.SIGINT)
    assert code == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    (out,) = runs.iterdir()
    done = max(_steps(out))
    # Two phases, one compiled call each: checkpointed after the first; the signal stops it after the one in flight.
    assert err.strip() == f"tsjax: interrupted after call {done}/2; resume with: tsjax run --resume {out.relative_to(tmp_path)}"
    assert done <= 2 and not (out / "summary.json").exists()
    code, _, err = call(capsys, _resume_from(err))
    assert code == 0, err
    _assert_same_run(out, scara_uninterrupted)


def test_sigint_during_compilation_leaves_nothing_to_resume(tmp_path, capsys):
    """Slow: an empty compilation cache on purpose, so that the signal comes while XLA compiles."""
    out = tmp_path / "run"
    cache = tmp_path / "cache"  # empty: the program really compiles (seconds), no cache hit
    proc = _tsjax("run", NAO, *TINY[:-1], "--set", "twospace.n_phases=2", "--set", "twospace.n_elites=5",
                  "--out", out, env={"TSJAX_CACHE_DIR": str(cache)})
    seen = []
    while not (seen and seen[-1].startswith("compiling ")) and proc.poll() is None:
        seen.append(proc.stderr.readline())
    proc.send_signal(signal.SIGINT)
    sent = time.perf_counter()
    notice = proc.stderr.readline()  # at once: the compile is abandoned (issue 22), the process ends
    assert time.perf_counter() - sent < 5 and notice.startswith("stopping now: the compile is left unfinished "
                                                                "(tsjax exits at once); nothing to resume yet")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, "".join(seen) + err
    assert "Traceback" not in err and "[" not in err, err  # no call ran
    again = f"tsjax run {out / 'config.yaml'} --out {out} --overwrite"
    assert err.strip().splitlines()[-1] == (f"tsjax: interrupted before its first compiled call completed: "
                                            f"nothing to resume in {out}; start again with: {again}")
    assert _steps(out) == [] and (out / "config.yaml").is_file()
    for resume in (["run", "--resume", out], ["resume", out]):  # the command a user tries: it names the one that works
        refused(capsys, resume, f"--resume {out}: holds no complete checkpoint, nothing to resume; start again "
                f"with: {again}", root=tmp_path)
    code, _, err = call(capsys, shlex.split(again)[1:] + TINY[-1:])
    assert code == 0, err
    assert json.loads((out / "summary.json").read_text())["n_updates"] == 4 and _steps(out)


def test_a_second_sigint_while_compiling_stops_at_once_and_says_nothing_was_saved(tmp_path):
    """Slow: as the test above, a real compile in a process of its own (stopped at once, though).
    The first signal already abandons the compile; a second one on its heels changes nothing of that:
    exit 130, no traceback, and the line says nothing was saved."""
    out = tmp_path / "run"
    proc = _tsjax("run", NAO, *TINY[:-1], "--set", "twospace.n_phases=2", "--set", "twospace.n_elites=5",
                  "--out", out, env={"TSJAX_CACHE_DIR": str(tmp_path / "cache")})
    while not proc.stderr.readline().startswith("compiling ") and proc.poll() is None:
        pass
    # Both while it compiles (on each other's heels): the handlers are surely still installed, so the
    # test does not race the process's own exit (a signal after the stop line is printed is another matter).
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    assert proc.stderr.readline().startswith("stopping now: ")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and ("nothing was saved" in err or "nothing to resume" in err), err


@pytest.fixture(scope="module")
def chunked_uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("chunked") / "run"
    assert cli.main(["run", NAO, *CHUNKED, "--out", str(out)]) == 0
    return out


def test_sigterm_in_a_chunked_run_resumes_across_chunks(tmp_path, chunked_uninterrupted, capsys):
    """--max-batch 1 over 3 seeds: 3 chunks of 20 calls (of 20 updates); each chunk's end is checkpointed. Stopped
    in the second chunk, the resumed run equals the uninterrupted one."""
    out = tmp_path / "run"
    proc = _tsjax("run", NAO, *CHUNKED, "--out", out)
    code, err = _stop_when(proc, lambda: any(s >= 20 for s in _steps(out)), signal.SIGTERM)
    assert code == 130, err
    done = max(_steps(out))
    assert 20 <= done < 60 and f"interrupted after call {done}/60" in err, (done, err)
    code, _, err = call(capsys, _resume_from(err))
    assert code == 0, err
    _assert_same_run(out, chunked_uninterrupted)


def _mount_tmpfs(folder: Path) -> bool:
    """Mount a 16 MB tmpfs on ``folder`` if this machine lets us (root); did it?"""
    return os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(folder)], capture_output=True).returncode == 0


def fill_disk(disk: Path, mounted: bool, patch=setattr) -> None:
    """Make the disk of ``disk`` full: a filler file up to ENOSPC on a mounted tmpfs; else make
    orbax's saves and tsjax's result writes fail with ENOSPC (``patch``: setattr or monkeypatch's)."""
    if not mounted:
        def no_space(path=disk, *_args, **_kw):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        patch(ocp.CheckpointManager, "save", no_space)
        patch(rundir, "_atomic", no_space)
        return
    with open(Path(disk) / "filler", "wb", buffering=0) as f:  # unbuffered: closing it has nothing left to write
        try:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
        except OSError as err:
            assert err.errno == errno.ENOSPC


@pytest.fixture
def full_disk(tmp_path, monkeypatch):
    """(folder, fill, mounted): a folder on a 16 MB tmpfs (where it can be mounted), and a function
    that makes its disk full (:func:`fill_disk`)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = _mount_tmpfs(disk)
    yield disk, lambda: fill_disk(disk, mounted, monkeypatch.setattr), mounted
    if mounted:
        subprocess.run(["umount", "-l", str(disk)], check=True)


def _fill_after(monkeypatch, module, name: str, fill) -> None:
    """Make the disk full right after ``module.name`` returns."""
    original = getattr(module, name)

    def then_fill(*args, **kw):
        result = original(*args, **kw)
        fill()
        return result

    monkeypatch.setattr(module, name, then_fill)


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
@pytest.mark.parametrize("when", ["final", "first", "results"])
def test_a_full_disk(when, full_disk, capsys, monkeypatch):
    """``final``: the disk fills after the results were written; they survive, and the one line
    says the final checkpoint failed. ``first``: it fills before the first checkpoint; the run
    stops. ``results``: it fills after the first checkpoint; no result file is half-written and
    the line says how to resume. Orbax's thread tracebacks and closed event loops never show
    (they would fail the test)."""
    disk, fill, _ = full_disk
    out = disk / "run"
    hooks = {"final": (rundir, "finish"), "first": (rundir, "create"), "results": (checkpoint, "save")}
    _fill_after(monkeypatch, *hooks[when], fill)
    code, _, err = call(capsys, ["run", NAO, *TINY, "--out", out])
    lines = err.strip().splitlines()
    assert code == 3 and len(lines) == 1 and "Traceback" not in err, err
    assert "No space left on device" in lines[0]
    if when == "results":
        assert lines[0].endswith(f"; once there is room: tsjax run --resume {out}")
        assert _steps(out) == [1] and sorted(p.name for p in out.iterdir()) == [".tsjax", "checkpoints", "config.yaml"]
        return
    step = 4 if when == "final" else 1
    assert lines[0].startswith(f"tsjax: error: {out / 'checkpoints'}: checkpoint {step} not saved (")
    if when == "final":
        assert lines[0].endswith("; the results are written")
        summary = json.loads((out / "summary.json").read_text())
        assert summary["n_updates"] == 4 and np.isfinite(summary["final_cost"])
        assert len((out / "metrics.jsonl").read_text().splitlines()) == 4
        assert np.isfinite(np.load(out / "policy.npz")["weights"]).all()
        assert _steps(out) == [1]  # the earlier checkpoint is intact
    else:
        assert not (out / "summary.json").exists() and _steps(out) == []


# The disk fills just before the run's first checkpoint, in a process of its own: orbax's worker
# and tensorstore threads report the failure late, after the save raised, on the real stderr.
_FULL_BEFORE_FIRST_SAVE = """
import sys
from pathlib import Path
import test_interrupt
from twospace_jax import cli, rundir
create = rundir.create
rundir.create = lambda *a, **k: (create(*a, **k), test_interrupt.fill_disk(Path(sys.argv[1]), sys.argv[2] == "1"))[0]
sys.exit(cli.main(sys.argv[3:]))
"""


def test_a_full_disk_prints_one_line_and_no_orbax_traceback(full_disk):
    disk, _, mounted = full_disk
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run([sys.executable, "-c", _FULL_BEFORE_FIRST_SAVE, str(disk), str(int(mounted)),
                           "run", NAO, *TINY, "--out", str(disk / "run")],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 3, done.stderr
    assert done.stderr == (f"tsjax: error: {disk / 'run' / 'checkpoints'}: checkpoint 1 not saved "
                           "(disk full: No space left on device)\n")


def test_a_disk_full_before_the_lock_names_the_lock_file_and_leaves_none(full_disk, capsys, monkeypatch):
    """The disk is full before the run starts: the lock file can be made (an empty file takes no
    block) but not written. The one line names it, and it is gone."""
    disk, fill, mounted = full_disk
    if mounted:
        fill()
    else:  # the kernel's ENOSPC on a write names no file
        def no_space(*_args):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        monkeypatch.setattr(os, "pwrite", no_space)
    out = disk / "run"
    lock_file = disk / ".run.lock"
    code, _, err = call(capsys, ["run", NAO, *TINY, "--out", out])
    assert code == 3 and err == f"tsjax: error: {lock_file}: not written (disk full: No space left on device)\n", err
    assert not lock_file.exists() and not out.exists()


# tsjax eval stopped by a signal: one line, exit 130, no eval folder (as a run stops).

_SIGNAL_IN_EVAL = """
import os, sys
from twospace_jax import cli, rundir
from twospace_jax import summary as summary_lib
sig, when = int(sys.argv[1]), sys.argv[2]
if when == "writing":  # once the eval folder holds its first file
    atomic = rundir._atomic
    rundir._atomic = lambda path, write: (atomic(path, write), path.name == "metrics.jsonl" and os.kill(os.getpid(), sig))
else:  # while it computes, before it has a folder
    trajectories = summary_lib.trajectories
    summary_lib.trajectories = lambda *a: (trajectories(*a), os.kill(os.getpid(), sig))[0]
sys.exit(cli.main(sys.argv[3:]))
"""
EVAL_STOPPED = "tsjax: interrupted: the eval wrote nothing (no folder is left); run it again\n"


@pytest.fixture(scope="module")
def evaluated_run(tmp_path_factory):
    """A finished tiny run, alone in its folder's parent."""
    out = tmp_path_factory.mktemp("eval") / "run"
    assert cli.main(["run", NAO, *TINY, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(("sig", "when"), [(signal.SIGTERM, "computing"), (signal.SIGTERM, "writing"),
                                           (signal.SIGINT, "writing")], ids=["term-computing", "term-writing",
                                                                             "int-writing"])
def test_a_signal_during_eval_is_one_line_and_leaves_no_folder(evaluated_run, sig, when):
    before = sorted(evaluated_run.parent.iterdir())
    run_files = {p: p.read_bytes() for p in evaluated_run.rglob("*") if p.is_file()}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run([sys.executable, "-c", _SIGNAL_IN_EVAL, str(int(sig)), when, "eval", str(evaluated_run),
                           "--set", "task.goal=[-0.1,0.7,1.4]", "--quiet"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 130 and done.stderr == EVAL_STOPPED, (done.returncode, done.stderr)
    assert sorted(evaluated_run.parent.iterdir()) == before  # no eval folder, no lock file
    assert {p: p.read_bytes() for p in evaluated_run.rglob("*") if p.is_file()} == run_files


def test_sigterm_while_eval_compiles_stops_at_once(evaluated_run, tmp_path):
    """Slow: an empty compilation cache, so that the signal comes while XLA compiles the replay:
    the main thread cannot answer there, the watcher does (one line, exit 130)."""
    out = tmp_path / "ev"
    proc = _tsjax("eval", evaluated_run, "--set", "task.goal=[-0.1,0.7,1.4]", "--out", out,
                  env={"TSJAX_CACHE_DIR": str(tmp_path / "cache")})
    while not proc.stderr.readline().startswith("tsjax eval: ") and proc.poll() is None:
        pass
    proc.send_signal(signal.SIGTERM)
    sent = time.perf_counter()
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130 and err == EVAL_STOPPED, (proc.returncode, err)
    assert time.perf_counter() - sent < 5 and not out.exists()
