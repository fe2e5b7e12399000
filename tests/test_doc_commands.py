"""Every command the README and docs/*.md show is run (issue 33): a renamed command, key or flag
breaks this test, not a user.

What runs: every fenced shell block of README.md and docs/*.md with a line that calls ``tsjax``,
``python benchmarks/...``, ``python tools/...`` or ``python -m pytest``, the README's table of
commands, and the README's Python API block. They run in the order of the docs (README first, then
docs/*.md by name), each doc's in one folder holding a copy of ``configs/``, as typed from the
project root, so that a command reads the folders the commands before it wrote (run, then resume,
then eval).

How they are reduced (docs/development.md#tests-and-tools says the same): a command runs as the doc
writes it, with only these substitutions (a block's own edit must find its text in the block):

* ``tsjax run`` and ``tsjax sweep``: ``--set pi2.n_updates=U`` appended, two updates a phase of the
  config (U = 2 x ``twospace.n_phases``);
* ``--seeds N`` with N > 2 becomes ``--seeds 2``; ``--randomize N`` becomes ``--randomize 4``;
* a block's own edits in ``EDITS`` (the address of a coordinator, an install the suite has made);
* ``BEFORE``: the commands that make a folder a block reads and no doc command writes (the prose
  says how it was made); ``AFTER``: what a block must have written where its own exit code says
  nothing (background jobs).

A transcript (``$ command`` followed by what it prints) is run and its output compared line by line
(where the doc writes ``...``: its words in their order, others between them). A block that cannot
run here is marked in the doc by an HTML comment on the line before it, ``<!-- not run: REASON -->``;
``<!-- partly run: REASON -->`` marks a block some lines of which run (``EDITS`` removes the others).
``MARKED`` lists every mark: a mark added or removed without it fails, so no block is left out unseen.
"""

import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest
from conftest import CONFIGS, ROOT
from test_api import TINY

from twospace_jax import config as config_lib

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND = re.compile(r"(^|[\s;&|(])(tsjax|python3? (benchmarks|tools)/\S+\.py|python -m pytest)(\s|$)")
MARK = re.compile(r"<!-- (not run|partly run): (.+?) -->")
TIMEOUT = 600


class Block(NamedTuple):
    """A fenced shell block: its doc, its first line's number there, its text, the mark before it."""

    doc: str
    line: int
    text: str
    mark: tuple[str, str] | None  # (kind, reason)

    @property
    def key(self) -> tuple[str, str]:
        return self.doc, self.text.splitlines()[0]


def shell_blocks() -> list[Block]:
    """Every fenced block (``bash``, ``sh``, ``console`` or no language) with a command line."""
    blocks = []
    for path in DOCS:
        text = path.read_text()
        for match in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M):
            language, body = match.groups()
            if language not in ("", "bash", "sh", "shell", "console") or not COMMAND.search(body):
                continue
            before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
            mark = MARK.fullmatch(before.strip())
            blocks.append(Block(str(path.relative_to(ROOT)), text[: match.start()].count("\n") + 2, body,
                                mark.groups() if mark else None))
    return blocks


# The blocks named below, by their first line.
QUICK_START = ("README.md", "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && "
                            "tsjax run configs/scara.yaml")
GPU_STUDY = ("docs/robustness.md", "for r in scara nao arm7; do PYTHONPATH=. python benchmarks/robustness.py "
                                   "--robots $r --out benchmarks/results/gpu-$r; done")
BY_HAND = ("docs/sweeps-and-clusters.md", "export XLA_FLAGS=--xla_force_host_platform_device_count=2   # CPU only: "
                                          "2 devices per process")
SLURM = ("docs/sweeps-and-clusters.md", "srun --nodes=2 --ntasks-per-node=1 bash -c "
                                        "'JAX_COORDINATOR_ADDRESS=$(scontrol show hostnames \\")
PYTHON_312 = ("docs/development.md", "python3.12 -m venv /tmp/tsjax-312 && . /tmp/tsjax-312/bin/activate && "
                                    "pip install -e \".[test]\" && python -m pytest -q -m smoke")
SCARA_EVALS = ("docs/robustness.md", "tsjax eval runs/scara-robust --randomize 1000 --tolerance 0.01")

# Every mark in the docs: the block -> its kind (the reason is the doc's).
MARKED = {QUICK_START: "partly run", GPU_STUDY: "not run", SLURM: "not run", PYTHON_312: "not run"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# A block's own edits: (text in the doc's block, what runs instead).
EDITS = {
    QUICK_START: (
        ("python3 -m venv .venv && . .venv/bin/activate && pip install -e . && ", ""),  # installed: this venv
        ('python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && python -m pytest -q',
         ""),  # the suite itself
    ),
    BY_HAND: (("127.0.0.1:12345", "127.0.0.1:{port}"),),  # a free port: other tests start jobs too
}
# What a block must have written, where its exit code says nothing (``wait`` on background jobs).
AFTER = {BY_HAND: ("runs/noise/sweep.json",)}
# Folders a block reads that no doc command writes: made first, as its prose says they were.
BEFORE = {
    SCARA_EVALS: (
        "tsjax run configs/scara.yaml --set randomize.mass.uniform=[0.8,1.2] --set randomize.per_update=2 "
        "--out runs/scara-robust --quiet",
        "tsjax run configs/scara.yaml --out runs/scara-nominal --quiet",  # the quick start's program
    ),
}


def reduced(command: str, project: Path) -> str:
    """The module docstring's generic substitutions on one shell command (a logical line)."""
    command = re.sub(r"--seeds (\d+)", lambda m: f"--seeds {min(int(m.group(1)), 2)}", command)
    command = re.sub(r"--randomize \d+", "--randomize 4", command)
    found = re.search(r"\btsjax (run|sweep) (\S+\.yaml)", command)
    if found:
        phases = config_lib.load_config(project / found.group(2)).twospace.n_phases
        tiny = f" --set pi2.n_updates={2 * phases}"
        end = re.search(r"\s*(&|'|;|$)\s*$", command)  # before a trailing & or the end of a quoted command
        command = command[: end.start()] + tiny + command[end.start():]
    return command


def runnable(block: Block, project: Path) -> str:
    """The block's text as it runs: its edits, then the generic substitutions per logical line."""
    text = block.text
    for old, new in EDITS.get(block.key, ()):
        assert old in text, f"{block.doc}:{block.line}: the edit's text {old!r} is no longer in the block"
        text = text.replace(old, new.format(port=_free_port()))
    lines = text.replace("\\\n", "\x00").splitlines()  # continuation lines joined, restored after
    return "\n".join(reduced(line, project).replace("\x00", "\\\n") for line in lines if line.strip()) + "\n"


def environment() -> dict:
    """This interpreter's bin first on PATH: ``tsjax`` and ``python`` are the installed ones."""
    env = {**os.environ, "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]])}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    return env


def sh(script: str, project: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=project, env=environment(),
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"exit {done.returncode}:\n{script}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


def shows(doc: str, printed: str) -> bool:
    """Whether a printed line is the doc's: the same, or where the doc elides (``...``) its words
    in the same order, others between them (``['covariance', 'decay', ...]`` of a longer list)."""
    if "..." not in doc:
        return doc == printed
    words, said = re.findall(r"[\w.:]+", doc.replace("...", " ")), iter(re.findall(r"[\w.:]+", printed))
    return all(word in said for word in words)  # a subsequence: ``in`` consumes the iterator


def transcript(block: Block, project: Path) -> None:
    """``$ command`` lines run; the lines after each, up to the next, are what it must print."""
    steps = []
    for line in block.text.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], []))
        else:
            steps[-1][1].append(line)
    for command, expected in steps:
        done = subprocess.run(["bash", "-c", reduced(command, project)], cwd=project, env=environment(),
                              capture_output=True, text=True, timeout=TIMEOUT)
        printed = (done.stdout + done.stderr).strip().splitlines()
        assert len(printed) == len(expected), (command, printed)
        for want, got in zip(expected, printed):
            assert shows(want, got), f"{block.doc}:{block.line}: {command}\n doc: {want}\n got: {got}"
        refused = any(line.startswith("tsjax: error:") for line in expected)
        assert done.returncode == (2 if refused else 0), (command, done.returncode)


def readme_commands() -> list[str]:
    """The README's table of commands: every example, in its order."""
    text = (ROOT / "README.md").read_text()
    table = text.split("\n## Commands\n", 1)[1].split("\n\n| example |", 1)[1].split("\n\n", 1)[0]
    return re.findall(r"^\| `(tsjax [^`]+)` \|", table, re.M)


@pytest.fixture(scope="module")
def projects(tmp_path_factory):
    """doc -> the folder its commands run in: a copy of configs/, as at the project root."""
    made = {}

    def folder(doc: str) -> Path:
        if doc not in made:
            made[doc] = tmp_path_factory.mktemp(Path(doc).stem)
            shutil.copytree(CONFIGS, made[doc] / "configs")
        return made[doc]

    return folder


def test_every_mark_is_listed():
    """The marks in the docs are MARKED's (with a reason each), and every edit or setup names a
    block that is still there."""
    blocks = shell_blocks()
    assert {b.key: b.mark[0] for b in blocks if b.mark} == MARKED
    assert all(b.mark[1].strip() for b in blocks if b.mark)
    keys = {b.key for b in blocks}
    named = set(EDITS) | set(BEFORE) | set(AFTER)
    assert named <= keys, named - keys


def test_the_readme_commands_table_runs_in_order(projects):
    """Slow: the README's eight example commands as typed (run, resume, sweep, plot, render, eval,
    export, info) on NAO in MJX: a run's and a sweep's programs compiled, the replay's too.

    render needs an offscreen OpenGL: where there is none it must say so in one line (exit 2)."""
    project = projects("README.md")
    commands = readme_commands()
    assert [c.split()[1] for c in commands] == ["run", "resume", "sweep", "plot", "render", "eval", "export", "info"]
    for command in commands:
        if command.split()[1] == "render":
            done = subprocess.run(["bash", "-c", reduced(command, project)], cwd=project, env=environment(),
                                  capture_output=True, text=True, timeout=TIMEOUT)
            assert done.returncode == 0 or (done.returncode == 2 and "OpenGL" in done.stderr), done.stderr[-2000:]
            continue
        sh(reduced(command, project), project)
    assert (project / "runs" / "nao" / "summary.json").is_file()
    assert (project / "runs" / "noise" / "sweep.json").is_file()
    assert (project / "runs" / "nao" / "export.csv").is_file()


@pytest.mark.parametrize("block", [b for b in shell_blocks() if not b.mark or b.mark[0] != "not run"],
                         ids=lambda b: f"{b.doc}:{b.line}")
def test_a_documented_block_runs(block, projects):
    """Slow: the blocks of robustness.md run NAO and SCARA in MJX with randomised models and their
    robust evals; the others are a run, a transcript or a two-process job."""
    project = projects(block.doc)
    if block.text.startswith("$ "):
        transcript(block, project)
        return
    for command in BEFORE.get(block.key, ()):
        sh(reduced(command, project), project)
    sh(runnable(block, project), project)
    for name in AFTER.get(block.key, ()):
        assert (project / name).is_file(), f"{block.doc}:{block.line} did not write {name}"


def test_the_readme_python_block_runs_as_written(projects):
    """The README's Python API example, its ``overrides`` line replaced by test_api's TINY (as
    docs/api.md's example is in tests/test_api.py)."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```python\n(import twospace_jax as tsj\n.*?)```", text, re.S).group(1)
    lines = block.splitlines()
    at = [i for i, line in enumerate(lines) if line.startswith("overrides = ")]
    assert len(at) == 1, "the README's example sets overrides in one line"
    lines[at[0]] = f"overrides = {TINY!r}"
    namespace, project = {}, projects("README.md")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(project)
        exec(compile("\n".join(lines), "README.md", "exec"), namespace)  # noqa: S102 - our own docs
    assert (project / "runs" / "nao-api" / "policy.npz").is_file()
    assert namespace["motion"].q.shape[-1] == 3
