"""One writer per folder, an --overwrite that loses nothing, a finished run that --resume leaves
alone, and a full disk named as such (issue 25, items 6-10).

Every case is a tiny kinematic NAO run in this process (one compile, then warm), except the lock's
release on a killed process, which needs a process to kill."""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from badinput import call, refused, snapshot
from conftest import CONFIGS

from twospace_jax import checkpoint, cli, lock, rundir, runner
from twospace_jax.errors import ConfigError, os_hint, os_reason

NAO = str(CONFIGS / "nao.yaml")
FAST = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--quiet"]
RUN = ["run", NAO, *FAST]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run (seed 0) and a finished tiny sweep."""
    root = tmp_path_factory.mktemp("finished")
    assert cli.main([*RUN, "--out", str(root / "run")]) == 0
    assert cli.main(["sweep", NAO, "--grid", "pi2.noise=10,20", *FAST, "--out", str(root / "sweep")]) == 0
    return root


def _copy(finished: Path, name: str, into: Path) -> Path:
    return Path(shutil.copytree(finished / name, into / name, symlinks=True))


# 7: one writer per folder ------------------------------------------------------------------------


def test_a_folder_being_written_refuses_a_second_writer(finished, tmp_path, capsys):
    """N11: an --overwrite (or a resume) of a folder another command is writing: one line, exit 2, and
    the folder as it was (seed 0's config and results, not a mix)."""
    run = _copy(finished, "run", tmp_path)
    with lock.hold(run):
        refused(capsys, [*RUN, "--set", "seed=7", "--out", run, "--overwrite"],
                f"{run.absolute()}: another tsjax command (pid {os.getpid()}) is writing it", root=tmp_path)
        refused(capsys, ["sweep", NAO, "--grid", "pi2.noise=1,2", *FAST, "--out", run, "--overwrite"],
                "is writing it", root=tmp_path)
    assert not lock.path_of(run).exists()  # released and removed on leaving
    assert yaml.safe_load((run / "config.yaml").read_text())["seed"] == 0


def test_the_lock_is_released_when_its_process_is_killed(tmp_path):
    folder = tmp_path / "run"
    held = ("import os, sys, time; from twospace_jax import lock; held = lock.hold(sys.argv[1]); held.__enter__(); "
            "print('held', flush=True); time.sleep(600)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", held, str(folder)], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    with pytest.raises(ConfigError, match="is writing it"), lock.hold(folder):
        pass
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    with lock.hold(folder):  # the kernel released it; the stale file is taken over
        assert lock.path_of(folder).read_text().strip() == str(os.getpid())
    assert not lock.path_of(folder).exists()


# 8: --overwrite builds beside the old run --------------------------------------------------------


def _stop_while_compiling(monkeypatch):
    """SIGINT to this process in the middle of the compile (the program is compiled after it)."""
    compile_ = runner._compile

    def stopped(*args):
        os.kill(os.getpid(), signal.SIGINT)
        return compile_(*args)

    monkeypatch.setattr(runner, "_compile", stopped)


def test_ctrl_c_while_an_overwrite_compiles_keeps_the_old_run(finished, tmp_path, monkeypatch, capsys):
    run = _copy(finished, "run", tmp_path)
    before = snapshot(tmp_path)
    _stop_while_compiling(monkeypatch)
    code, _, err = call(capsys, [*RUN, "--set", "seed=7", "--out", run, "--overwrite"])
    assert code == 130, err
    assert err.strip().splitlines()[-1] == (f"tsjax: interrupted before its first checkpoint: nothing saved; "
                                            f"{run} is unchanged (the old one is kept)")
    assert snapshot(tmp_path) == before  # nothing beside it either


def test_ctrl_c_while_a_sweep_overwrite_compiles_keeps_the_old_sweep(finished, tmp_path, monkeypatch, capsys):
    sweep = _copy(finished, "sweep", tmp_path)
    before = snapshot(tmp_path)
    _stop_while_compiling(monkeypatch)
    code, _, err = call(capsys, ["sweep", NAO, "--grid", "pi2.noise=3,4", *FAST, "--out", sweep, "--overwrite"])
    assert code == 130 and err.strip().endswith(f"nothing saved; {sweep} is unchanged (the old one is kept)"), err
    assert snapshot(tmp_path) == before


def test_an_overwrite_replaces_the_old_run_at_its_first_checkpoint(finished, tmp_path, monkeypatch, capsys):
    run = _copy(finished, "run", tmp_path)
    seen = []
    save = checkpoint.save

    def watched(directory, step, *args):
        seen.append((step, yaml.safe_load((run / "config.yaml").read_text())["seed"], Path(directory).parent.name))
        return save(directory, step, *args)

    monkeypatch.setattr(checkpoint, "save", watched)
    code, _, err = call(capsys, [*RUN, "--set", "seed=7", "--out", run, "--overwrite"])
    assert code == 0, err
    assert seen[0] == (1, 0, rundir.staging(run).name)  # the old run is there until the first save
    assert seen[1][1:] == (7, "run")  # then the new one is
    assert json.loads((run / "summary.json").read_text())["seed"] == 7
    assert sorted(os.listdir(tmp_path)) == ["run"]


# 9: --resume of a finished run or sweep ---------------------------------------------------------


@pytest.mark.parametrize("checkpoints", ["kept", "deleted", "emptied"])
@pytest.mark.parametrize("command", [["run", "--resume"], ["resume"]], ids=["run-resume", "resume"])
def test_resume_of_a_finished_run_changes_nothing(command, checkpoints, finished, tmp_path, capsys):
    run = _copy(finished, "run", tmp_path)
    if checkpoints != "kept":
        shutil.rmtree(run / "checkpoints")
    if checkpoints == "emptied":
        (run / "checkpoints").mkdir()
    before = snapshot(tmp_path)
    code, out, err = call(capsys, [*command, run])
    assert code == 0 and err == "", err
    assert out.startswith(f"tsjax run --resume {run}: already finished (final cost ") and "--overwrite" not in out
    assert snapshot(tmp_path) == before


def test_sweep_resume_of_a_finished_sweep_changes_nothing(finished, tmp_path, capsys):
    sweep = _copy(finished, "sweep", tmp_path)
    before = snapshot(tmp_path)
    code, out, err = call(capsys, ["sweep", "--resume", sweep])
    assert code == 0 and err == "" and "already finished" in out, err
    assert snapshot(tmp_path) == before


def test_resume_takes_no_config(finished, capsys):
    refused(capsys, ["resume", finished / "run", "--set", "pi2.noise=3"], "unrecognized arguments",
            root=finished)


# 10: a full disk, a read-only file system --------------------------------------------------------


def _no_space(path, *_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


@pytest.mark.parametrize("command", [RUN, ["sweep", NAO, "--grid", "pi2.noise=10,20", *FAST]], ids=["run", "sweep"])
def test_a_full_disk_at_the_marker_is_one_line_and_leaves_nothing(command, tmp_path, monkeypatch, capsys):
    """F06/F07: the disk is full when the .tsjax marker is written."""
    monkeypatch.setattr("builtins.open", _full_for_marker(open))
    refused(capsys, [*command, "--out", tmp_path / "out"], f"{tmp_path / 'out' / rundir.MARKER}: not written "
            "(disk full: No space left on device)", root=tmp_path, code=3)


def _full_for_marker(real_open):
    def opened(path, mode="r", *args, **kwargs):
        if Path(str(path)).name == rundir.MARKER and "x" in mode:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real_open(path, mode, *args, **kwargs)
    return opened


def test_a_failed_save_leaves_no_orbax_temporary_folder(tmp_path, monkeypatch, capsys):
    """Orbax's write fails (a full disk) after it made its temporary folder: that folder goes."""
    def half(self, step, *args, **kwargs):
        (Path(self.directory) / f"{step}.orbax-checkpoint-tmp-123").mkdir(parents=True)
        _no_space(self.directory)

    monkeypatch.setattr(checkpoint.ocp.CheckpointManager, "save", half)
    code, _, err = call(capsys, [*RUN, "--out", tmp_path / "run"])
    assert code == 3 and "checkpoint 1 not saved (disk full: No space left on device)" in err, err
    assert not list((tmp_path / "run").rglob("*.orbax-checkpoint-tmp*"))


def test_the_hint_on_a_read_only_file_system_is_not_to_wait_for_room():
    rofs = OSError(errno.EROFS, os.strerror(errno.EROFS), "/mnt/x")
    assert os_reason(rofs) == "read-only file system" and "room" not in os_hint(rofs, "tsjax run --resume x")
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/mnt/x")
    assert os_hint(full, "tsjax run --resume x") == "; once there is room: tsjax run --resume x"
