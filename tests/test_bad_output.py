"""Output folders: ``--overwrite`` replaces only a folder tsjax made (never the current folder, its
parents, the home folder or a filesystem root); runs started at once never share a folder.

Every refusal exits 2 with one line naming the folder and leaves the disk exactly as it was."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from badinput import call, refused
from conftest import CONFIGS

from twospace_jax import cli, rundir

NAO = str(CONFIGS / "nao.yaml")
FAST = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--quiet"]
RUN = ["run", NAO, *FAST]
SWEEP = ["sweep", NAO, "--grid", "pi2.noise=10,20", *FAST]


def _user_folder(path: Path) -> Path:
    """A folder of the user's own: files and a subfolder, no marker."""
    (path / "notes").mkdir(parents=True)
    (path / "thesis.tex").write_text("precious")
    (path / "notes" / "todo.txt").write_text("also precious")
    return path


def _tsjax_folder(path: Path) -> Path:
    """A folder as tsjax leaves it: the marker and a result file."""
    path.mkdir(parents=True)
    (path / rundir.MARKER).write_text("made by tsjax\n")
    (path / "summary.json").write_text("{}\n")
    return path


# Each scenario builds its case under tmp_path (the cwd) and returns (argv tail, what the one line says).
def _cwd(tmp, _monkeypatch):
    _user_folder(tmp)
    return [".", "--overwrite"], "--out .: is the current folder"


def _cwd_made_by_tsjax(tmp, _monkeypatch):
    (tmp / rundir.MARKER).write_text("made by tsjax\n")
    return [".", "--overwrite"], "--out .: is the current folder"


def _cwd_by_another_name(tmp, _monkeypatch):
    _user_folder(tmp)
    return ["notes/..", "--overwrite"], "--out notes/..: is the current folder"


def _parent(tmp, monkeypatch):
    deep = tmp / "project" / "src"
    deep.mkdir(parents=True)
    (tmp / "project" / "main.py").write_text("print('hi')\n")
    monkeypatch.chdir(deep)
    return ["..", "--overwrite"], "--out ..: is the current folder or one of its parents"


def _grandparent_absolute(tmp, monkeypatch):
    deep = tmp / "a" / "b"
    deep.mkdir(parents=True)
    (tmp / "a" / rundir.MARKER).write_text("made by tsjax\n")
    monkeypatch.chdir(deep)
    return [str(tmp / "a"), "--overwrite"], f"--out {tmp / 'a'}: is the current folder or one of its parents"


def _home(tmp, monkeypatch):
    home = _user_folder(tmp / "home")
    (home / rundir.MARKER).write_text("made by tsjax\n")  # even a marked home folder
    monkeypatch.setenv("HOME", str(home))
    return [str(home), "--overwrite"], f"--out {home}: is the home folder"


def _above_home(tmp, monkeypatch):
    home = _user_folder(tmp / "users" / "me")
    monkeypatch.setenv("HOME", str(home))
    return [str(tmp / "users"), "--overwrite"], f"--out {tmp / 'users'}: is the home folder or one of its parents"


def _root(tmp, _monkeypatch):
    return ["/", "--overwrite"], "--out /: is the current folder or one of its parents"


def _mount_point(tmp, _monkeypatch):
    return ["/dev/shm", "--overwrite"], "--out /dev/shm: is a filesystem root"


def _user_files(tmp, _monkeypatch):
    _user_folder(tmp / "results")
    return ["results", "--overwrite"], "--out results: has no .tsjax marker, so tsjax did not make it"


def _marker_is_a_folder(tmp, _monkeypatch):
    _user_folder(tmp / "results")
    (tmp / "results" / rundir.MARKER).mkdir()
    return ["results", "--overwrite"], "--out results: has no .tsjax marker"


def _a_file(tmp, _monkeypatch):
    (tmp / "data.csv").write_text("1,2,3\n")
    return ["data.csv", "--overwrite"], "--out data.csv: exists and is not a directory"


def _a_file_without_overwrite(tmp, _monkeypatch):
    (tmp / "data.csv").write_text("1,2,3\n")
    return ["data.csv"], "--out data.csv: exists and is not a directory"


def _below_a_file(tmp, _monkeypatch):
    (tmp / "data.csv").write_text("1,2,3\n")
    return ["data.csv/run"], f"--out data.csv/run: {tmp.resolve() / 'data.csv'} is not writable (Not a directory)"


def _symlink_to_tsjax_folder(tmp, _monkeypatch):
    _tsjax_folder(tmp / "real")
    (tmp / "link").symlink_to(tmp / "real")
    return ["link", "--overwrite"], "--out link: is a symbolic link"


def _symlink_to_user_folder(tmp, _monkeypatch):
    _user_folder(tmp / "real")
    (tmp / "link").symlink_to(tmp / "real")
    return ["link", "--overwrite"], "--out link: is a symbolic link"


def _symlink_to_cwd(tmp, _monkeypatch):
    (tmp / "here").symlink_to(tmp)
    return ["here", "--overwrite"], "--out here: is a symbolic link"


def _broken_symlink(tmp, _monkeypatch):
    (tmp / "gone").symlink_to(tmp / "nowhere")
    return ["gone"], "--out gone: is a broken symbolic link"


def _not_empty_without_overwrite(tmp, _monkeypatch):
    _user_folder(tmp / "results")
    return ["results"], "--out results: directory exists and is not empty (tsjax did not make it"


def _tsjax_folder_without_overwrite(tmp, _monkeypatch):
    _tsjax_folder(tmp / "runs" / "old")
    return ["runs/old"], "--out runs/old: directory exists and is not empty (pass --overwrite to replace it"


CASES = {
    "cwd": _cwd,
    "cwd-made-by-tsjax": _cwd_made_by_tsjax,
    "cwd-by-another-name": _cwd_by_another_name,
    "parent-of-cwd": _parent,
    "grandparent-absolute": _grandparent_absolute,
    "home": _home,
    "above-home": _above_home,
    "filesystem-root": _root,
    "mount-point": _mount_point,
    "user-files-no-marker": _user_files,
    "marker-is-a-folder": _marker_is_a_folder,
    "a-file": _a_file,
    "a-file-without-overwrite": _a_file_without_overwrite,
    "below-a-file": _below_a_file,
    "symlink-to-tsjax-folder": _symlink_to_tsjax_folder,
    "symlink-to-user-folder": _symlink_to_user_folder,
    "symlink-to-cwd": _symlink_to_cwd,
    "broken-symlink": _broken_symlink,
    "not-empty-without-overwrite": _not_empty_without_overwrite,
    "tsjax-folder-without-overwrite": _tsjax_folder_without_overwrite,
}
SWEEP_CASES = ["cwd", "parent-of-cwd", "home", "user-files-no-marker", "a-file", "symlink-to-user-folder"]


def _build(name, tmp, monkeypatch):
    monkeypatch.chdir(tmp)
    return CASES[name](tmp, monkeypatch)


@pytest.mark.parametrize("name", list(CASES))
def test_run_refuses_the_output_folder(name, tmp_path, monkeypatch, capsys):
    tail, message = _build(name, tmp_path, monkeypatch)
    refused(capsys, [*RUN, "--out", *tail], message, root=tmp_path)


@pytest.mark.parametrize("name", SWEEP_CASES)
def test_sweep_refuses_the_output_folder(name, tmp_path, monkeypatch, capsys):
    tail, message = _build(name, tmp_path, monkeypatch)
    refused(capsys, [*SWEEP, "--out", *tail], message, root=tmp_path)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A tiny run folder that tsjax made (with a checkpoint)."""
    out = tmp_path_factory.mktemp("made") / "run"
    assert cli.main([*RUN, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("flags, message", [
    (["--seeds", "3"], "--seeds 3: {out} was started with --seeds 1"),
    (["--max-batch", "2"], "--max-batch 2: {out} was started with no --max-batch"),
    (["--overwrite"], "--resume RUN_DIR takes no CONFIG, --set, --out or --overwrite"),
], ids=["seeds", "max-batch", "overwrite"])
def test_resume_refuses_to_change_the_run(flags, message, finished, capsys):
    refused(capsys, ["run", "--resume", finished, *flags], message.format(out=finished), root=finished)


def test_overwrite_replaces_a_folder_tsjax_made(finished, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    shutil.copytree(finished, "run", symlinks=True)
    Path("run/stale.png").write_bytes(b"from an older run")
    code, _, err = call(capsys, [*RUN, "--set", "pi2.noise=7", "--out", "run", "--overwrite"])
    assert code == 0, err
    assert not Path("run/stale.png").exists()
    assert yaml.safe_load(Path("run/config.yaml").read_text())["pi2"]["noise"] == 7
    assert json.loads(Path("run/summary.json").read_text())["n_updates"] == 4
    assert Path("run", rundir.MARKER).is_file()
    assert sorted(os.listdir(tmp_path)) == ["run"]  # nothing left aside


def test_an_empty_folder_is_taken_and_marked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    Path("empty").mkdir()
    code, _, err = call(capsys, [*SWEEP, "--out", "empty"])
    assert code == 0, err
    assert Path("empty", rundir.MARKER).is_file() and Path("empty/sweep.json").is_file()


# Imports first (then a ready file), then every process waits for the go file, written at the start of a second, so
# that all four take their default folder name in the same second.
_AT_ONCE = """
import os, sys, time
from twospace_jax import cli, runner, sweeps
open(f"ready-{os.getpid()}", "w").close()
while not os.path.exists("go"):
    time.sleep(0.001)
sys.exit(cli.main(sys.argv[1:]))
"""


def test_runs_started_at_once_get_their_own_folders(tmp_path):
    """Four runs in the same second with the default --out: four complete folders.

    Slow: four processes, each importing JAX and compiling its run, on a CPU of 2 cores."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [subprocess.Popen([sys.executable, "-c", _AT_ONCE, *RUN, "--set", f"seed={i}"],
                              cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True) for i in range(4)]
    while len(list(tmp_path.glob("ready-*"))) < 4 and all(p.poll() is None for p in procs):
        time.sleep(0.01)
    time.sleep(1 - time.time() % 1)
    (tmp_path / "go").touch()
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 4, folders
    assert any(f.name.endswith("-2") for f in folders), folders  # the names did collide
    for f in folders:
        assert (f / rundir.MARKER).is_file()
        seed = yaml.safe_load((f / "config.yaml").read_text())["seed"]
        assert json.loads((f / "summary.json").read_text())["seed"] == seed
    assert {yaml.safe_load((f / "config.yaml").read_text())["seed"] for f in folders} == {0, 1, 2, 3}
