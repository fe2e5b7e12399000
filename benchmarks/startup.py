"""Start-up and compile time of ``tsjax run configs/scara.yaml`` as a process (issue 13): where the
wall time of a cold run (fresh HOME, empty compilation cache) and of a warm one (the same cache,
filled by the cold run) goes.

    python benchmarks/startup.py --out benchmarks/results [--substeps 5,2,1] [--config configs/scara.yaml]

Per ``sim.n_substeps`` value, each pair in a fresh HOME and cache folder (``TSJAX_CACHE_DIR``):

* ``plain`` rows: ``wall_s`` of ``python -m twospace_jax.cli run CONFIG --quiet`` as a real
  subprocess, first with the empty cache (``cold``), then again with the cache it filled (``warm``);
* ``profiled`` rows: the same command under ``python -X importtime``, with ``JAX_LOG_COMPILES=1``
  and every stderr line time-stamped (:func:`child`), broken down into ``imports_s`` (the self time
  of every imported module; per package in the JSON's ``profiles``), the stages between the
  command's own progress lines (config, demo, imitation and ``mjx.put_model`` before the first
  line; compile; run and writing the results; checkpoint; plots; exit), and per compiled
  program the seconds of tracing, lowering to MLIR and XLA compilation, or whether the persistent
  cache served it (the two largest programs named, the eager operations of host code summed).

The profiled runs are slower than the plain ones (``-X importtime`` and the logging cost a little);
their stages say where the time goes, the plain runs say how long it takes. Writes
``startup.json`` and ``startup.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Progress lines of `tsjax run` (cli.py, runner.py) -> the stage that ends when it is printed.
STAGES = (("tsjax run:", "start_to_first_line_s"), ("compiling", "setup_s"), ("compiled in", "compile_s"),
          ("saving the checkpoint", "run_and_write_s"), ("writing plots", "checkpoint_s"),
          ("plots:", "plots_s"))
# jax_log_compiles lines (jax 0.10) -> (the program's name as jit(NAME), seconds), per kind of work.
COMPILE_EVENTS = {"trace_s": r"Finished tracing (\S+) for jit in ([\d.]+) sec",
                  "lower_s": r"Finished jaxpr to MLIR module conversion jit\((\S+)\) in ([\d.]+) sec",
                  "xla_s": r"Finished XLA compilation of jit\((\S+)\) in ([\d.]+) sec"}


# The profiled process ---------------------------------------------------------------------------


class _Stamped:
    """A text stream that prefixes every line written to it with the seconds since ``t0``."""

    def __init__(self, stream, t0: float):
        self.stream, self.t0, self.fresh = stream, t0, True

    def write(self, text: str) -> int:
        for part in text.splitlines(keepends=True):
            if self.fresh:
                self.stream.write(f"@{time.perf_counter() - self.t0:.4f} ")
            self.stream.write(part)
            self.fresh = part.endswith("\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return False


def child(argv: list[str]) -> None:
    """Run ``tsjax ARGV`` in this process as the command does (``cli.entry``), with every stderr
    line time-stamped (the profiled run)."""
    t0 = time.perf_counter()
    sys.stderr = _Stamped(sys.stderr, t0)
    sys.argv = [sys.argv[0], *argv]
    from twospace_jax import cli

    cli.entry()


# Reading a profiled run -------------------------------------------------------------------------


def import_seconds(lines: list[str]) -> dict[str, float]:
    """``-X importtime`` lines -> self seconds per top-level package, largest first."""
    per = defaultdict(float)
    for line in lines:
        match = re.match(r"import time:\s+(\d+) \|\s+\d+ \|\s*(\S+)", line)
        if match:
            per[match.group(2).split(".")[0]] += int(match.group(1)) * 1e-6
    return dict(sorted(per.items(), key=lambda kv: -kv[1]))


def stages(stamped: list[tuple[float, str]], wall: float) -> dict[str, float]:
    """Seconds between the progress lines (STAGES), and from the last line to the process's end."""
    out, last, names = {}, 0.0, list(STAGES)
    for t, text in stamped:
        if names and text.startswith(names[0][0]):
            out[names.pop(0)[1]] = round(t - last, 3)
            last = t
    out["exit_s"] = round(wall - last, 3)
    return out


def compiles(stamped: list[tuple[float, str]]) -> list[dict]:
    """Every program JAX traced, lowered, compiled or took from the persistent cache."""
    programs: dict[str, dict] = {}
    for _, text in stamped:
        for key, pattern in COMPILE_EVENTS.items():
            match = re.search(pattern, text)
            if match:
                row = programs.setdefault(match.group(1), {"program": match.group(1)})
                row[key] = round(row.get(key, 0.0) + float(match.group(2)), 3)
                row[f"n_{key[:-2]}"] = row.get(f"n_{key[:-2]}", 0) + 1
        if hit := re.search(r"Persistent compilation cache hit for 'jit_(\S+)'", text):
            row = programs.setdefault(hit.group(1), {"program": hit.group(1)})
            row["cache_hits"] = row.get("cache_hits", 0) + 1
    return sorted(programs.values(), key=lambda r: -(r.get("xla_s", 0) + r.get("lower_s", 0) + r.get("trace_s", 0)))


def parse(stderr: str, wall: float) -> dict:
    """A profiled run's stderr -> imports, stages and compiled programs."""
    lines = stderr.splitlines()
    stamped = []
    for line in lines:
        match = re.match(r"@([\d.]+) (.*)", line)
        if match:
            stamped.append((float(match.group(1)), match.group(2)))
    imports = import_seconds(lines)
    return {"imports": {k: round(v, 3) for k, v in imports.items() if v >= 0.02},
            "imports_s": round(sum(imports.values()), 3), "stages": stages(stamped, wall),
            "programs": compiles(stamped)}


# Driving the runs --------------------------------------------------------------------------------


def fresh_env(home: Path) -> dict:
    """A fresh HOME and its own compilation cache; this checkout first on the path."""
    env = {**os.environ, "HOME": str(home), "TSJAX_CACHE_DIR": str(home / "xla-cache"),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    env.pop("JAX_LOG_COMPILES", None)
    return env


def timed(command: list[str], env: dict) -> tuple[float, str]:
    """(wall seconds, stderr) of one subprocess; RuntimeError if it fails."""
    t0 = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {done.returncode}:\n{done.stderr[-3000:]}")
    return wall, done.stderr


def measure(config: str, substeps: int, tmp: Path) -> list[dict]:
    """Cold and warm, plain and profiled, at ``sim.n_substeps=substeps``: one row per run."""
    argv = ["run", config, "--set", f"sim.n_substeps={substeps}", "--overwrite"]
    rows = []
    for kind in ("plain", "profiled"):
        home = tmp / f"home-{substeps}-{kind}"
        home.mkdir()
        env = fresh_env(home)
        for cache in ("cold", "warm"):
            out = ["--out", str(home / f"run-{cache}")]
            if kind == "plain":
                wall, _ = timed([sys.executable, "-m", "twospace_jax.cli", *argv, *out, "--quiet"], env)
                rows.append({"n_substeps": substeps, "cache": cache, "kind": kind, "wall_s": round(wall, 2)})
                continue
            command = [sys.executable, "-X", "importtime", str(Path(__file__).resolve()), "--child", *argv, *out]
            wall, stderr = timed(command, {**env, "JAX_LOG_COMPILES": "1"})
            rows.append({"n_substeps": substeps, "cache": cache, "kind": kind, "wall_s": round(wall, 2),
                         **parse(stderr, wall)})
            print(f"n_substeps {substeps} {cache} {kind}: {wall:.1f} s", flush=True)
    return rows


def _program_text(p: dict) -> str:
    """One program's compile seconds: "name: trace + lower + XLA" (XLA: a cache read on a hit)."""
    text = f"{p['program']}: {p.get('trace_s', 0):.2f} + {p.get('lower_s', 0):.2f} + {p.get('xla_s', 0):.2f}"
    return text + (" (hit)" if p.get("cache_hits") else "")


def table(rows: list[dict]) -> list[dict]:
    """The Markdown table: one line per run; a profiled one with its imports, stages, its two
    largest programs (trace + lower + XLA seconds) and all the others (the eager ops of host code)
    summed."""
    flat = []
    for row in rows:
        line = {k: row[k] for k in ("n_substeps", "cache", "kind", "wall_s")}
        if "stages" in row:
            line["imports_s"] = row["imports_s"]
            line.update(row["stages"])
            programs = row["programs"]
            for i, p in enumerate(programs[:2]):
                line[f"program {i + 1} (trace + lower + XLA s)"] = _program_text(p)
            rest = programs[2:]
            line["other programs"] = (f"{len(rest)}: {sum(p.get(k, 0) for p in rest for k in COMPILE_EVENTS):.2f} s, "
                                      f"{sum(p.get('cache_hits', 0) for p in rest)} hits")
        flat.append(line)
    return flat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--config", default="configs/scara.yaml")
    parser.add_argument("--substeps", default="5,2,1")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from report import write_report

    rows = []
    with tempfile.TemporaryDirectory(prefix="tsjax-startup-") as tmp:
        for substeps in (int(s) for s in args.substeps.split(",")):
            rows += measure(args.config, substeps, Path(tmp))
    meta = {"config": args.config, "command": "python -m twospace_jax.cli run CONFIG --set sim.n_substeps=N --quiet",
            "stages": "first line: imports, config, demo, imitation, mjx.put_model; compile: the batch's program "
                      "(it scores the imitated and final policies too); run_and_write: its calls, the summaries, "
                      "the run directory's files"}
    json_path, md_path = write_report(args.out, "startup", table(rows), meta)
    report = json.loads(json_path.read_text())
    report["profiles"] = [r for r in rows if r["kind"] == "profiled"]  # every program and import, in full
    json_path.write_text(json.dumps(report, indent=2) + "\n")
    print(json_path, md_path, sep="\n")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        child(sys.argv[2:])
    main()
