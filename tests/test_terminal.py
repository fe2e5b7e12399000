"""What the terminal shows: the progress line (redrawn and cleared on a terminal, plain lines in a
log), elapsed time and time left, a message before every slow step after 100 %, ``--version``, a
bare ``tsjax``; and one line, never a traceback, for a corrupt run file, a full disk while writing
plots or a GIF, and an invalid MUJOCO_GL (a real ``import mujoco`` in a subprocess)."""

import errno
import fcntl
import io
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import termios
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import yaml
from badinput import call, refused, snapshot
from matplotlib.figure import Figure

import twospace_jax
from twospace_jax import cli
from twospace_jax import config as config_lib
from twospace_jax import layout, progress, render, runner
from twospace_jax import summary as summary_lib
from twospace_jax.errors import EXIT_FAILED

NAO = Path(__file__).parents[1] / "configs" / "nao.yaml"
TINY = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--set", "pi2.n_rollouts=4",
        "--set", "twospace.n_phases=2", "--set", "twospace.em_iters=2", "--set", "twospace.n_elites=5"]
AFTER_100 = ["saving the checkpoint ...", "writing plots ..."]


class FakeTTY(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def screen(text: str) -> list[str]:
    """The lines a terminal shows after ``text``: '\\r' goes back to the line's start, ESC[K clears
    to its end, a character overwrites the one under the cursor. Any other control is an error."""
    lines, line, col = [], [], 0
    for part in re.split(r"(\x1b\[K|\r|\n)", text):
        if part == "\x1b[K":
            del line[col:]
        elif part == "\r":
            col = 0
        elif part == "\n":
            lines, line, col = lines + ["".join(line)], [], 0
        else:
            assert not re.search(r"[\x00-\x1f\x7f]", part), repr(part)
            line[col:col + len(part)] = part
            col += len(part)
    return lines + (["".join(line)] if line else [])


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("checkpoints", "plots"))
    return dst


@pytest.fixture(scope="module")
def tty_run(tmp_path_factory) -> tuple[Path, str]:
    """A two-phase run of the NAO task whose progress went to a terminal: (run dir, what it got)."""
    out = tmp_path_factory.mktemp("terminal") / "run"
    tty = FakeTTY()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sys, "stderr", tty)
        mp.setenv("COLUMNS", "200")
        assert cli.main(["run", str(NAO), *TINY, "--out", str(out)]) == 0
    return out, tty.getvalue()


# Progress ---------------------------------------------------------------------------------------


def test_terminal_redraw_clears_a_longer_line(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    tty = FakeTTY()
    say = progress.printer(False, tty)
    say(progress.Bar(["σ 0.00631", "update 2/4", "phase 1/2", "refit kept 1/1", "[##########..........]"]))
    say(progress.Bar(["σ 0.005", "update 4/4", "phase 2/2", "[####################]"]))
    assert screen(tty.getvalue()) == ["σ 0.005  update 4/4  phase 2/2  [####################]"]
    say("scoring ...")
    assert screen(tty.getvalue()) == ["σ 0.005  update 4/4  phase 2/2  [####################]", "scoring ..."]


@pytest.mark.parametrize("width", [30, 60, 80, 90])
def test_terminal_bar_keeps_the_figures_at_any_width(monkeypatch, width):
    """Whole parts that fit, most important first, one column short of the width (no wrap); from
    60 columns on, cost, best and σ are always there (issue 25: an 80-column terminal lost them),
    labelled for several runs with their widest σ."""
    monkeypatch.setenv("COLUMNS", str(width))
    tty = FakeTTY()
    bar = progress.Bar(["mean policy 1.624e+09", "min best 1.023e+09", "mean σ 0.00631", "update 100/100",
                        "phase 3/3", "refit kept 10/10", "1:02:05 elapsed, ~1:02:05 left", "[" + "#" * 20 + "]"])
    progress.printer(False, tty)(bar)
    (shown,) = screen(tty.getvalue())
    assert len(shown) < width and bar.startswith(shown)
    if width >= 60:
        assert shown.startswith("mean policy 1.624e+09  min best 1.023e+09  mean σ 0.00631")
    if width >= 80:
        assert shown.startswith("mean policy 1.624e+09  min best 1.023e+09  mean σ 0.00631  update 100/100")
    if width >= 90:
        assert shown.startswith("mean policy 1.624e+09  min best 1.023e+09  mean σ 0.00631  update 100/100  phase 3/3")


def test_log_gets_plain_lines():
    log = io.StringIO()
    say = progress.printer(False, log)
    for msg in ("compiling ...", progress.Bar(["cost 1", "refit kept 1/1"]), progress.Bar(["cost 2"]), "done"):
        say(msg)
    assert log.getvalue() == "compiling ...\ncost 1  refit kept 1/1\ncost 2\ndone\n"


def test_an_error_after_an_open_bar_starts_its_own_line(monkeypatch):
    tty = FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    progress.printer(False)(progress.Bar(["update 3/10", "[###.......]"]))
    assert cli._error("interrupted", 130) == 130
    assert screen(tty.getvalue()) == ["update 3/10  [###.......]", "tsjax: interrupted"]


def test_run_on_a_terminal(tty_run):
    """The bar is redrawn in place, cleared each time; its last state stays; then every slow step
    after 100 % announces itself before the plots are listed."""
    _, text = tty_run
    shown = screen(text)
    bars = [line for line in shown if line.startswith("policy ")]
    assert len(bars) == 1, shown  # one line, redrawn
    assert "phase 2/2" in bars[0] and "update 4/4" in bars[0] and "refit kept" not in bars[0]
    assert re.search(r"^policy \S+  best \S+  σ \S+  update 4/4  phase 2/2  \d+:\d\d elapsed  \[#{20}\]$", bars[0]), bars[0]
    drawn = re.findall(r"\r\x1b\[K(policy [^\r\n]*)", text)
    assert len(drawn) == 2 and re.search(r"refit kept 1/1  \d+:\d\d elapsed, ~\d+:\d\d left", drawn[0])  # phase 1 of 2
    assert any(line.startswith("compiling the learning program (2 of the 4 updates a call, then the basis refit; "
                                   "4 roll-outs x 1 run(s); kinematic on ") for line in shown), shown
    after = shown[shown.index(bars[0]) + 1:]
    assert after[:2] == AFTER_100
    assert after[2] == "plots: learning_curve.png, joints.png, basis.png"


def test_the_refit_line_says_what_each_refit_gained():
    refits = [{"before": 2.0e5, "after": 1.9e5, "accepted": True}, {"before": 1.5e5, "after": 1.6e5, "accepted": False}]
    assert summary_lib.refit_line({"refits": refits}) == ("basis refits (best cost before -> after): 1: 2e+05 -> "
                                                         "1.9e+05 (-5 %, kept); 2: 1.5e+05 -> 1.6e+05 (+7 %, rejected)")
    several = {"seeds": [{"refits": refits[:1]}, {"refits": []}]}
    assert summary_lib.refit_line(several).startswith("basis refits of seed 0 (best cost before -> after): 1: ")
    assert summary_lib.refit_line({"refits": []}) is None  # plain PI²: no line


def test_time_left_counts_earlier_chunks_and_a_resumed_start():
    schedule = layout.Plan(4, 2, (False,) * 4, (0,) * 4)
    metrics = {"wall_time": np.full((4, 8), 12.0), "cost": np.zeros((4, 8))}
    # Second chunk (runs 2, 3) of 4 runs after its 2nd call: 8 + 4 of 16 run-calls in 12 s -> 4 s left.
    assert progress._timing(schedule, 1, metrics, np.array([2, 3]), 0) == "0:12 elapsed, ~0:04 left"
    # Resumed after call 2 of 4: this process ran one call (5 s), one is left.
    metrics = {"wall_time": np.full((1, 8), 5.0), "cost": np.zeros((1, 8))}
    assert progress._timing(schedule, 2, metrics, np.array([0]), 2) == "0:05 elapsed, ~0:05 left"
    assert progress._timing(schedule, 3, metrics, np.array([0]), 2) == "0:05 elapsed"
    assert progress._clock(3725.4) == "1:02:05"


def _full_disk(monkeypatch, fail_at: int = 1):
    """Figure.savefig writes a few bytes and then fails as on a full disk, from its ``fail_at``-th call."""
    calls = []
    save = Figure.savefig

    def savefig(fig, fname, *args, **kwargs):
        calls.append(fname)
        if len(calls) < fail_at:
            return save(fig, fname, *args, **kwargs)
        Path(fname).write_bytes(b"\x89PNG\r\n")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Figure, "savefig", savefig)
    return calls


def test_run_whose_plots_fail_keeps_its_results(tmp_path, monkeypatch, capsys):
    """A log (not a terminal) gets plain lines; a full disk at the plots costs none of the results."""
    _full_disk(monkeypatch, fail_at=2)
    out = tmp_path / "run"
    code, stdout, err = call(capsys, ["run", NAO, *TINY, "--out", out])
    lines = err.splitlines()
    assert code == EXIT_FAILED and stdout == ""
    assert "\r" not in err and "\x1b" not in err and "Traceback" not in err
    assert lines[-3:-1] == AFTER_100
    assert lines[-1] == (f"tsjax: error: {out / 'plots'}: cannot write the plots ({os.strerror(errno.ENOSPC)}); "
                         f"the run's results are in {out} (tsjax plot {out} draws them again)")
    for name in ("summary.json", "metrics.jsonl", "trajectories.npz", "basis.npz", "policy.npz"):
        assert (out / name).is_file(), name
    assert not (out / "plots").exists()
    assert np.isfinite(json.loads((out / "summary.json").read_text())["final_cost"])


# Version and usage ------------------------------------------------------------------------------


def test_version(capsys, monkeypatch):
    assert call(capsys, ["--version"]) == (0, f"tsjax {metadata.version('twospace_jax')}\n", "")

    def not_installed(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", not_installed)
    assert call(capsys, ["--version"]) == (0, f"tsjax {twospace_jax.__version__}\n", "")


def test_bare_tsjax_prints_the_usage_with_every_command(capsys):
    code, out, err = call(capsys, [])
    assert code == 2 and out == ""
    assert err.startswith("usage: tsjax")
    for command, help_ in (("run", "learn a movement"), ("sweep", "a grid"), ("plot", "draw a run's plots"),
                           ("render", "animate"), ("info", "devices")):
        assert re.search(rf"^\s+{command}\s+{help_}", err, re.M), command


# MUJOCO_GL --------------------------------------------------------------------------------------


def _tsjax(*argv, **env) -> subprocess.CompletedProcess:
    environment = {**os.environ, **env}
    return subprocess.run([sys.executable, "-m", "twospace_jax.cli", *map(str, argv)], env=environment,
                          capture_output=True, text=True, timeout=300)


def test_invalid_mujoco_gl_breaks_no_command_that_draws_nothing():
    info = _tsjax("info", MUJOCO_GL="bogus")
    assert info.returncode == 0 and info.stderr == ""
    assert re.search(r"^mujoco: \d+\.\d+", info.stdout, re.M)  # mujoco was imported and asked


def test_render_refuses_an_invalid_mujoco_gl_in_one_line(tty_run):
    before = snapshot(tty_run[0])
    refused_ = _tsjax("render", tty_run[0], MUJOCO_GL="bogus")
    assert refused_.returncode == 2 and refused_.stdout == ""
    assert refused_.stderr == ("tsjax: error: MUJOCO_GL=bogus: expected one of egl, osmesa, glfw, glx "
                               "for offscreen rendering (or unset)\n")
    assert snapshot(tty_run[0]) == before


def test_the_command_line_drops_an_invalid_mujoco_gl(tty_run, tmp_path, capsys, monkeypatch):
    run = copy_run(tty_run[0], tmp_path / "run")
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    assert call(capsys, ["plot", run])[0] == 0
    assert "MUJOCO_GL" not in os.environ  # dropped before anything could import mujoco
    assert sorted(p.name for p in (run / "plots").iterdir()) == ["basis.png", "joints.png", "learning_curve.png"]
    monkeypatch.setenv("MUJOCO_GL", " OSMesa ")  # a valid one stays, as mujoco reads it
    cli._check_gl("plot")
    assert os.environ["MUJOCO_GL"] == " OSMesa "


# Bad input: one line, nothing written ------------------------------------------------------------


def _npz(name: str, change):
    """A corruption of one .npz of the run: ``change(arrays)`` edits its arrays before saving."""

    def corrupt(run: Path) -> None:
        arrays = dict(np.load(run / name))
        change(arrays)
        np.savez(run / name, **arrays)

    return corrupt


def _text(name: str, change):
    def corrupt(run: Path) -> None:
        (run / name).write_text(change((run / name).read_text()))

    return corrupt


def _truncate(name: str):
    def corrupt(run: Path) -> None:
        data = (run / name).read_bytes()
        (run / name).write_bytes(data[: len(data) // 2])

    return corrupt


def _metrics_lines(change):
    return _text("metrics.jsonl", lambda t: "\n".join(change(t.splitlines())) + "\n")


def _config(change):
    def edit(text):
        cfg = yaml.safe_load(text)
        change(cfg)
        return yaml.safe_dump(cfg)

    return _text("config.yaml", edit)


def _del(key):
    return lambda d: d.pop(key)


def _set(key, value):
    return lambda d: d.__setitem__(key, value(d) if callable(value) else value)


def _npy_instead(run: Path) -> None:
    with open(run / "trajectories.npz", "wb") as f:
        np.save(f, np.zeros(3))


CORRUPT = {
    "trajectories-truncated": (_truncate("trajectories.npz"), "trajectories.npz: not a readable .npz archive"),
    "trajectories-not-a-zip": (lambda run: (run / "trajectories.npz").write_text("time,q\n0,1\n"),
                               "trajectories.npz: not a readable .npz archive"),
    "trajectories-one-array": (_npy_instead, "trajectories.npz: not a readable .npz archive (a single array"),
    "trajectories-no-final": (_npz("trajectories.npz", _del("final")), "trajectories.npz: no array 'final'"),
    "trajectories-final-2d": (_npz("trajectories.npz", _set("final", lambda a: a["final"][0])),
                              "trajectories.npz: array 'final' has shape"),
    "trajectories-demo-joints": (_npz("trajectories.npz", _set("demo", lambda a: a["demo"][:, :2])),
                                 "trajectories.npz: array 'demo' has shape"),
    "trajectories-time-backwards": (_npz("trajectories.npz", _set("time", lambda a: a["time"][::-1].copy())),
                                    "trajectories.npz: array 'time': expected at least 2 increasing times"),
    "trajectories-goal-text": (_npz("trajectories.npz", _set("goal", lambda a: a["goal"].astype(str))),
                               "trajectories.npz: array 'goal' holds <U"),
    "basis-truncated": (_truncate("basis.npz"), "basis.npz: not a readable .npz archive"),
    "basis-no-phase-1": (_npz("basis.npz", _del("phase1_widths")), "basis.npz: no array 'phase1_widths'"),
    "basis-other-size": (_npz("basis.npz", _set("phase1_centres", lambda a: a["phase1_centres"][..., :3])),
                         "basis.npz: array 'phase1_centres' has shape"),
    "metrics-cut-mid-line": (_text("metrics.jsonl", lambda t: t[: len(t) // 2]), "metrics.jsonl:"),
    "metrics-a-list": (_metrics_lines(lambda ls: ls[:1] + ["[1, 2]"] + ls[2:]),
                       "metrics.jsonl:2: not a metrics line (expected a JSON object"),
    "metrics-cost-text": (_metrics_lines(lambda ls: [ls[0].replace('"cost": ', '"cost": "high", "x": ', 1)] + ls[1:]),
                          "metrics.jsonl:1: not a metrics line"),
    "metrics-update-missing": (_metrics_lines(lambda ls: ls[:1] + ls[2:]),
                               "metrics.jsonl: expected one line per seed and update 0..3, got 3 lines"),
    "metrics-not-utf8": (lambda run: (run / "metrics.jsonl").write_bytes(b"\xff\xfe{\n"), "metrics.jsonl: unreadable"),
    "summary-truncated": (_truncate("summary.json"), "summary.json: not valid JSON"),
    "summary-a-list": (_text("summary.json", lambda t: "[1, 2]"), "summary.json: expected a JSON object, got list"),
    "config-no-joints": (_config(lambda c: c["task"].pop("joints")), "config.yaml: task.joints: expected a list"),
    "config-not-yaml": (_text("config.yaml", lambda t: "task: [1,\n"), "config.yaml: not valid YAML"),
    "config-via-space": (_config(lambda c: c["task"]["via"].__setitem__("space", "moon")), "config.yaml: task.via"),
}


@pytest.mark.parametrize("case", list(CORRUPT), ids=list(CORRUPT))
def test_plot_of_a_corrupt_run_file(tty_run, tmp_path, capsys, case):
    corrupt, message = CORRUPT[case]
    run = copy_run(tty_run[0], tmp_path / "run")
    corrupt(run)
    line = refused(capsys, ["plot", run], message, root=tmp_path)
    assert str(run) in line  # the whole path of the file


@pytest.mark.parametrize("old_plots", [False, True], ids=["no-plots-yet", "old-plots-kept"])
def test_full_disk_while_writing_plots(tty_run, tmp_path, capsys, monkeypatch, old_plots):
    run = copy_run(tty_run[0], tmp_path / "run")
    if old_plots:  # those the run drew
        shutil.copytree(tty_run[0] / "plots", run / "plots")
    calls = _full_disk(monkeypatch, fail_at=3)  # two figures are complete, the third fails
    refused(capsys, ["plot", run], f"{run / 'plots'}: cannot write the plots (No space left on device)",
            root=tmp_path)
    assert len(calls) == 3


def test_full_disk_while_writing_a_gif(tty_run, tmp_path, capsys, monkeypatch):
    from PIL import Image

    def save(img, fp, *args, **kwargs):
        Path(fp).write_bytes(b"GIF89a")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    # The frames are drawn with OpenGL, which this machine may lack; the writing is what is tested.
    monkeypatch.setattr(render, "frames", lambda *a, **k: [np.zeros((16, 16, 3), np.uint8)] * 2)
    monkeypatch.setattr(Image.Image, "save", save)
    out = tmp_path / "arm.gif"
    refused(capsys, ["render", tty_run[0], "--out", out], f"--out {out}: cannot write it (No space left",
            root=tmp_path)


RENDER_CORRUPT = ["trajectories-truncated", "trajectories-no-final", "trajectories-final-2d", "trajectories-one-array"]


@pytest.mark.parametrize("case", RENDER_CORRUPT, ids=RENDER_CORRUPT)
def test_render_of_a_corrupt_trajectories_file(tty_run, tmp_path, capsys, case):
    corrupt, message = CORRUPT[case]
    run = copy_run(tty_run[0], tmp_path / "run")
    corrupt(run)
    assert str(run) in refused(capsys, ["render", run], message, root=tmp_path)


def test_render_with_an_invalid_mujoco_gl_in_process(tty_run, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    refused(capsys, ["render", tty_run[0], "--out", tmp_path / "arm.gif"], "MUJOCO_GL=vulkan: expected one of",
            root=tmp_path)


# An 80-column terminal (a pseudo-terminal of that size, COLUMNS=80): lines broken at words, the
# bar ended before the stop line, progress from inside a two-space phase, the end figures labelled.

PHASES = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=40", "--set", "pi2.n_rollouts=4",
          "--set", "twospace.n_phases=2", "--set", "twospace.em_iters=2", "--set", "twospace.n_elites=5"]


def pty_tsjax(cwd: Path, *argv, columns: int = 80, stop_when=None, in_call_min_steps=None) -> tuple[int, str]:
    """``tsjax *argv`` on a pseudo-terminal ``columns`` wide (stdout and stderr, as a terminal
    shows them): (exit code, what it got); SIGINT once ``stop_when(text so far)``. Given
    ``in_call_min_steps``, the process's ``progress.IN_CALL_MIN_STEPS``."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = {**os.environ, "COLUMNS": str(columns), "PYTHONPATH": os.pathsep.join(sys.path)}
    steps = "" if in_call_min_steps is None else f"progress.IN_CALL_MIN_STEPS = {in_call_min_steps}; "
    command = f"from twospace_jax import cli, progress; {steps}cli.entry()"
    proc = subprocess.Popen([sys.executable, "-c", command, *map(str, argv)], cwd=cwd, env=env,
                            stdin=slave, stdout=slave, stderr=slave)
    os.close(slave)
    got, sent = b"", False
    while True:
        try:
            chunk = os.read(master, 1 << 16)
        except OSError:  # EIO: the process closed its end
            break
        if not chunk:
            break
        got += chunk
        if stop_when is not None and not sent and stop_when(got.decode(errors="replace")):
            proc.send_signal(signal.SIGINT)
            sent = True
    os.close(master)
    return proc.wait(timeout=600), got.decode()


def _message(shown: list[str], first: str) -> str:
    """The message whose first screen line starts with ``first``, its continued lines joined."""
    (at,) = [i for i, line in enumerate(shown) if line.startswith(first)]
    lines = [shown[at]]
    for line in shown[at + 1:]:
        if not line.startswith("  "):
            break
        lines.append(line[2:])
    return " ".join(lines)


@pytest.fixture(scope="module")
def at_80_columns(tmp_path_factory):
    """A two-space run (2 phases of 20 updates) on an 80-column terminal: (run dir, what it got);
    its phases count as long ones (``progress.IN_CALL_MIN_STEPS``: the run stays tiny)."""
    cwd = tmp_path_factory.mktemp("columns")
    code, text = pty_tsjax(cwd, "run", NAO, *PHASES, "--out", "run", in_call_min_steps=0)
    assert code == 0, text
    return cwd / "run", text


def test_an_80_column_terminal_gets_lines_broken_at_words(at_80_columns):
    _, text = at_80_columns
    shown = screen(text.replace("\r\n", "\n"))
    assert all(len(line) < 80 for line in shown), [line for line in shown if len(line) >= 80]
    header = _message(shown, "tsjax run: ")
    assert header.startswith("tsjax run: iLWR-PI² + 1 refits on nao (kinematic), imitation RMSE ")
    assert header.endswith(" rad, exploration σ0 20 in weight units -> run")
    assert _message(shown, "compiling the learning program").startswith(
        "compiling the learning program (20 of the 40 updates a call, then the basis refit; 4 roll-outs x 1 run(s); "
        "kinematic on ")
    assert _message(shown, "progress: ") == ("progress: policy = the mean policy's cost before each update, best = "
                                             "the lowest cost of any roll-out so far")


def test_the_last_line_says_which_figure_summary_json_holds(at_80_columns):
    """Three figures: the last progress line's policy cost (before the last update) and best
    (any roll-out), and the final cost: the final mean policy's, summary.json's final_cost."""
    out, text = at_80_columns
    summary = json.loads((out / "summary.json").read_text())
    last = _message(screen(text.replace("\r\n", "\n")), "iLWR-PI² + 1 refits: final cost")
    assert last.startswith(f"iLWR-PI² + 1 refits: final cost {summary['final_cost']:.4g} (the final mean policy's: "
                           f"summary.json's final_cost; imitated {summary['initial_cost']:.4g}), compile ")
    assert last.endswith(" -> run")


def test_a_two_space_phase_shows_progress_from_inside_its_call(at_80_columns):
    """Each phase is one compiled call; the bar is redrawn every 2 updates from inside it (host
    callbacks), in order, then once after it with the figures."""
    _, text = at_80_columns
    drawn = re.findall(r"\r\x1b\[K([^\r\n]*)", text)
    inside = [int(m.group(1)) for line in drawn if (m := re.match(r"update (\d+)/40  phase 1/2  ", line))]
    assert inside == list(range(2, 20, 2)), drawn
    assert re.match(r"policy \S+  best \S+  σ \S+  update 20/40  phase 1/2", drawn[len(inside)]), drawn


@pytest.mark.parametrize(("config", "sets", "every"), [
    ("scara.yaml", [], 0),  # the Quick-start: 2 phases of 50 updates, 55k simulated steps each (~0.5 s)
    ("nao.yaml", ["pi2.n_updates=2000", "twospace.n_phases=2"], 100),  # the 1000-update phases, ~8 s each
    ("nao.yaml", ["pi2.n_updates=2000"], 0),  # plain PI²: 20 calls of 100 updates, a line after each
], ids=["scara", "long-phases", "plain"])
def test_only_long_calls_report_from_inside(config, sets, every):
    cfg = config_lib.load_config(NAO.parent / config, sets)
    assert progress.in_call_every(cfg, layout.plan(cfg), live=True) == every
    assert progress.in_call_every(cfg, layout.plan(cfg), live=False) == 0


def test_in_call_progress_changes_no_number(monkeypatch):
    """The program that reports from inside its calls computes what the one without does, bit for bit."""
    monkeypatch.setattr(progress, "IN_CALL_MIN_STEPS", 0)  # a tiny run's calls count as long ones
    cfg = config_lib.load_config(NAO, [a for a in TINY if "=" in a])  # the tty_run's: 2 phases of 2 updates
    lines = []
    quiet = runner.run(cfg)
    live = runner.run(cfg, progress=lines.append, live=True)
    assert [line for line in lines if line.startswith("update 1/4  phase 1/2")], lines
    for name, values in quiet.metrics.items():
        if name != "wall_time":  # the clock's
            np.testing.assert_array_equal(live.metrics[name], values, err_msg=name)
    for name, values in quiet.policy.items():
        np.testing.assert_array_equal(live.policy[name], values, err_msg=name)


def test_ctrl_c_on_a_terminal_ends_the_bar_before_its_line(tmp_path):
    code, text = pty_tsjax(tmp_path, "run", NAO, "--set", "sim.backend=kinematic", "--set", "pi2.n_updates=20000",
                           "--set", "pi2.n_rollouts=4", "--out", "run", stop_when=lambda t: "update 1000/20000" in t)
    shown = screen(text.replace("\r\n", "\n"))
    assert code == 130, text
    assert re.match(r"tsjax: interrupted after call \d+/20; resume with: tsjax run --resume run$", shown[-1]), shown
    assert not [line for line in shown if "update " in line and "tsjax:" in line], shown  # the bar was ended first
    assert _message(shown, "stopping after the call in flight").endswith("(Ctrl-C again stops at once)")
