"""Every script of ``benchmarks/`` and ``tools/`` runs in the suite (issue 33): its quick path, the
real code path at tiny sizes (real imports, real runs, its real report written into a temporary
folder), and every script answers ``--help`` as help and refuses an unknown flag the argparse way.

``QUICK`` is the table of quick invocations; a script added to either folder without an entry
fails :func:`test_every_script_has_a_quick_path`. The arguments only shrink sizes (updates,
seeds, models, batch sizes) or pick a subset of a script's cases; where a script compiles MJX
programs in fresh processes by design (its measurement is the cold compile) the entry says so, and
the slow test says why it is slow.
"""

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest
from conftest import ROOT

from twospace_jax import commands


class Quick(NamedTuple):
    """A script's quick invocation: its arguments (run in an empty folder), the files it must
    write there, and why it takes over a few seconds (None: it does not)."""

    args: tuple[str, ...]
    writes: tuple[str, ...]
    slow: str | None = None
    prints: str = ""  # a text its output must hold


QUICK = {
    "benchmarks/compile_time.py": Quick(
        ("--robot", "peers/via1d", "--out", "out"), ("out/compile_time.json", "out/compile_time.md"),
        "two fresh processes, the persistent cache off by design (the 1-D point mass in MJX: the smallest)"),
    "benchmarks/contact_pairs.py": Quick(
        ("--quick", "--out", "out"), ("out/contact_pairs.json",),
        "five MJX programs (a chain, a primitive, a primitive-mesh and a mesh-mesh pair), compiled cold by design"),
    "benchmarks/engines.py": Quick(("--quick", "--out", "out"), ("out/engines.json", "out/engines.md"),
                                   prints="tsjax mujoco, -O0"),
    "benchmarks/exploration.py": Quick(
        ("--seeds", "1", "--updates", "8", "--out", "out"),
        ("out/exploration_refit.json", "out/exploration_nao.json", "out/exploration_arm7.json"),
        "12 runs, two of them arm7 in MJX (8 updates: the refit table's 4 phases of 2)"),
    "benchmarks/lwr_vs_ilwr.py": Quick(("--quick", "--out", "out"),
                                       ("out/lwr_vs_ilwr.json", "out/learning_curves.png", "out/via_point.png")),
    "benchmarks/optimizers.py": Quick(
        ("--tasks", "nao", "--methods", "PI² (per step),Adam", "--updates", "2", "--seeds", "1", "--tune-seeds", "1",
         "--out", "out"), ("out/optimizers.json", "out/optimizers_curves.png", "out/optimizers_curves.npz")),
    "benchmarks/peers.py": Quick(
        ("--seeds", "1", "--updates", "2", "--sigma0", "20", "--only", "(2010 protocol)", "--only", "fixed-σ PI², ",
         "--only", "PI²-CMA, σ0", "--out", "out"), ("out/peers.json", "out/peers.png", "out/peers_sigma0.png"),
        "four programs: the two 2010 protocols, fixed-σ PI² and PI²-CMA on the 1-D task"),
    "benchmarks/report.py": Quick(("out",), ("out/demo.json", "out/demo.md")),
    "benchmarks/robustness.py": Quick(
        ("--robots", "nao", "--models", "4", "--updates", "2", "--rollouts", "3", "--k", "2", "--no-ablation",
         "--out", "out"), ("out/robustness.json", "out/robustness.png", "out/robustness_via_errors.npz"),
        "two MJX runs of NAO (nominal, randomised) and two robust evals"),
    "benchmarks/speed.py": Quick(("--updates", "2", "--repeats", "1", "--out", "out"), ("out/speed.json",),
                                 "six programs compiled with the persistent cache off by design"),
    "benchmarks/startup.py": Quick(
        ("--config", "configs/peers/via1d.yaml", "--substeps", "1", "--out", "out"), ("out/startup.json",),
        "four tsjax processes in fresh HOMEs by design (cold and warm, plain and profiled)"),
    "benchmarks/study_scaling.py": Quick(("--quick", "--backend", "kinematic", "--out", "out"),
                                         ("out/study_scaling.json",)),
    "benchmarks/substeps.py": Quick(
        ("--robots", "peers/via1d", "--substeps", "1", "--updates", "2", "--timed-updates", "2", "--repeats", "1",
         "--out", "out"), ("out/substeps.json",),
        "three MJX programs (the 1-D point mass: the smallest), the persistent cache off by design"),
    "benchmarks/table1_time.py": Quick(
        ("--seeds", "1", "--updates", "6", "--no-baseline", "--backend", "kinematic", "--out", "out"),
        ("out/table1_time.json",), "two lwr_vs_ilwr.py processes in a fresh HOME by design"),
    "benchmarks/throughput.py": Quick(
        ("--batches", "10", "--steps", "5", "--substeps", "1", "--repeats", "1", "--out", "out"),
        ("out/throughput_nao.json",), "two MJX programs of NAO"),
    "benchmarks/two_space.py": Quick(("--seeds", "1", "--updates", "6", "--phases", "3", "--tasks", "a",
                                      "--out", "out"), ("out/two_space.json", "out/two_space_bases.png"),
                                     "five programs of NAO, one a method (two-space variants)"),
    "benchmarks/user_robot.py": Quick(("--only", "reacher", "--updates", "2", "--out", "out"),
                                      ("out/user_robot.json",), "gymnasium's reacher in MJX, in a fresh process"),
    "tools/golden.py": Quick(("check", str(ROOT / "benchmarks" / "golden"), "--only", "nao_ilwr"), (),
                             prints="nao_ilwr: identical"),
    "tools/make_demos.py": Quick(("--out", "out"), ("out/nao_demo.csv", "out/scara_demo.csv")),
    "tools/make_figure.py": Quick(("--updates", "6", "--out", "out/two_spaces.png"), ("out/two_spaces.png",)),
    "tools/mutants.py": Quick(("--only", "pi2-temperature-sign", "--no-baseline"), (), prints="1 caught"),
    "tools/reference_start.py": Quick(("start.npz",), ("start.npz",)),
}
SCRIPTS = sorted(str(p.relative_to(ROOT)) for folder in ("benchmarks", "tools") for p in (ROOT / folder).glob("*.py"))

# Each script, as ``python SCRIPT FLAG`` would run it, in one process (one start of JAX for all):
# its exit code and what it printed, for FLAG = an unknown flag and --help.
_FLAGS = r"""
import contextlib, io, json, runpy, sys
out = {}
for script in sys.argv[1:]:
    for flag in ("--no-such-flag", "--help"):
        sys.argv = [script, flag]
        stdout, stderr, code = io.StringIO(), io.StringIO(), 0
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                runpy.run_path(script, run_name="__main__")
            except SystemExit as stop:
                code = stop.code
        out[f"{script} {flag}"] = [code, stdout.getvalue(), stderr.getvalue()]
print(json.dumps(out))
"""


def test_every_script_has_a_quick_path():
    assert SCRIPTS == sorted(QUICK), "a script of benchmarks/ or tools/ without its QUICK entry (or a stale entry)"


def test_every_script_refuses_an_unknown_flag_and_answers_help(tmp_path):
    """``--help`` prints the usage and exits 0; an unknown flag exits 2 with the usage, as argparse
    does; neither writes anything (benchmarks/report.py made a folder named ``--help``)."""
    done = subprocess.run([sys.executable, "-c", _FLAGS, *(str(ROOT / s) for s in SCRIPTS)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    answers = json.loads(done.stdout.splitlines()[-1])
    for script in SCRIPTS:
        code, stdout, stderr = answers[f"{ROOT / script} --no-such-flag"]
        assert code == 2 and "usage:" in stderr and "error:" in stderr, (script, code, stderr[-500:])
        code, stdout, _ = answers[f"{ROOT / script} --help"]
        assert code == 0 and stdout.startswith("usage:"), (script, code, stdout[:300])
    assert not any(tmp_path.iterdir()), sorted(p.name for p in tmp_path.iterdir())


def test_every_mutant_still_finds_its_line():
    """``tools/mutants.py --list`` exits 1 where a mutant's original line is gone or ambiguous."""
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "mutants.py"), "--list"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout[-3000:]


def _run_quick(script: str, folder: Path) -> None:
    """The script's quick path in ``folder``, with tsjax's persistent compilation cache (a script that
    measures compilation turns it off itself): a repeated suite reads back what it compiled."""
    quick = QUICK[script]
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(commands._cache_dir()),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    done = subprocess.run([sys.executable, str(ROOT / script), *quick.args], cwd=folder, capture_output=True,
                          text=True, timeout=600, env=env)
    assert done.returncode == 0, f"{script} {' '.join(quick.args)} exited {done.returncode}:\n{done.stderr[-3000:]}"
    for name in quick.writes:
        assert (folder / name).is_file() and (folder / name).stat().st_size > 0, f"{script} did not write {name}"
    assert not (ROOT / "out").exists(), f"{script} wrote its relative --out into the project root"
    assert quick.prints in done.stdout + done.stderr, f"{script}: {quick.prints!r} not in its output"
    for name in quick.writes:
        if name.endswith(".json"):  # a report of benchmarks/report.py: its rows and where they were measured
            report = json.loads((folder / name).read_text())
            assert report["rows"] and report["environment"]["versions"]["jax"], name


@pytest.mark.parametrize("script", [s for s in sorted(QUICK) if QUICK[s].slow is None])
def test_quick_path(script, tmp_path):
    _run_quick(script, tmp_path)


@pytest.mark.parametrize("script", [s for s in sorted(QUICK) if QUICK[s].slow is not None])
def test_quick_path_that_compiles_more(script, tmp_path):
    """Slow: these scripts measure compilation itself (fresh processes, the persistent cache off) or
    simulate in MJX; the reason of each is its QUICK entry's ``slow``."""
    _run_quick(script, tmp_path)
