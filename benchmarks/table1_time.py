"""Wall time of the Table-1 MJX study as a process (issue 13's goal): cold, warm, and the old way.

    python benchmarks/table1_time.py --out benchmarks/results [--seeds 10] [--updates 99] [--no-baseline]
                                     [--backend mjx]

Each row runs ``python benchmarks/lwr_vs_ilwr.py --backend mjx --methods lwr,ilwr,twospace --noises 20``
(3 methods x ``--seeds`` seeds, ``--updates`` updates of the config's roll-outs) as a real subprocess,
in a fresh HOME, and times it from start to exit (Python start, imports, tracing, compilation,
learning, scoring and writing included):

* ``cold``: one program for all methods, with an empty compilation cache (a fresh ``TSJAX_CACHE_DIR``);
* ``warm``: the same command again, with the cache the cold run filled;
* ``per-method, no cache`` (the baseline, unless ``--no-baseline``): one program per method, their
  compilations in threads, no persistent cache (``--per-method --no-cache``), as before the masks.

Besides ``wall_s`` a row has the study's own compile and run seconds (its JSON's timing, the longest
program's for the per-method row) and the mean final cost per method, so that the rows can be seen to
run the same study. Writes ``table1_time.json`` and ``table1_time.md``; each study's own report stays
in ``--out``/table1_time/<row>/.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402
from startup import fresh_env, timed  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STUDY = ["--methods", "lwr,ilwr,twospace", "--noises", "20"]  # and --backend (mjx: the table's)
ROWS = (  # (row, its folder under --out/table1_time, extra flags); the baseline last
    ("cold", "cold", []),
    ("warm", "warm", []),
    ("per-method, no cache", "per-method", ["--per-method", "--no-cache"]),
)


def timed_study(args, out: Path, extra: list[str], env: dict[str, str]) -> dict:
    """One ``lwr_vs_ilwr.py`` process: its wall time, and its report's timing and final costs."""
    command = [sys.executable, str(ROOT / "benchmarks" / "lwr_vs_ilwr.py"), "--backend", args.backend, *STUDY,
               "--seeds", str(args.seeds), "--updates", str(args.updates), "--out", str(out), *extra]
    wall, _ = timed(command, env)
    report = json.loads((out / "lwr_vs_ilwr.json").read_text())
    timing = report["timing"]
    return {
        "wall_s": wall,
        "programs": report["meta"]["programs"],
        "compile_s": max(t["compile_s"] for t in timing),
        "run_s": max(t["run_s"] for t in timing),
        **{f"final_{r['method']}": r["mean_final_cost"] for r in report["rows"]},
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--updates", type=int, default=99, help="a multiple of 3 (the two-space method's phases)")
    parser.add_argument("--no-baseline", action="store_true", help="only the cold and warm rows")
    parser.add_argument("--backend", choices=("mjx", "kinematic"), default="mjx", help="the study's (the table's: mjx)")
    args = parser.parse_args(argv)
    if args.updates % 3:
        parser.error(f"--updates: expected a multiple of 3 (the two-space method has 3 phases), got {args.updates}")
    out = Path(args.out).resolve()  # the studies run from the project root (startup.timed)
    meta = {"study": f"lwr_vs_ilwr.py --backend {args.backend} {' '.join(STUDY)} --seeds {args.seeds} "
                     f"--updates {args.updates}",
            "wall_s": "the process, start to exit, in a fresh HOME"}
    rows = []
    with tempfile.TemporaryDirectory() as home:
        env = fresh_env(Path(home))  # one cache for every row: the warm row reads what the cold one wrote
        for name, folder, extra in ROWS[:2] if args.no_baseline else ROWS:
            rows.append({"row": name, **timed_study(args, out / "table1_time" / folder, extra, env)})
            print(rows[-1], flush=True)
            paths = write_report(out, "table1_time", rows, meta)  # after every row: a cut-off run keeps them
    print(f"wrote {', '.join(map(str, paths))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
