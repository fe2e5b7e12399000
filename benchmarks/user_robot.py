"""Your own robot: the 7-DoF arm of configs/arm7.yaml learns its via-point through MJX, and what
joint limits and contacts cost against ``off``.

    python benchmarks/user_robot.py --out benchmarks/results [--updates 100]

Each row is one whole run as ``tsjax run`` does it (prepare, compile, 100 PI² updates of 10
roll-outs, scoring), timed from the config to the summary: ``wall_s`` includes compilation (goal:
< 3 min on a 2-core CPU). ``compile_s`` and ``run_s`` are the run's own split. Rows: limits and
contacts as the model has them, each turned off alone, and both off. The persistent compilation
cache is off, so every row compiles its program.
"""

import argparse
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import runner  # noqa: E402

ARM7 = Path(__file__).resolve().parents[1] / "configs" / "arm7.yaml"
SETTINGS = (("model", "model"), ("off", "model"), ("model", "off"), ("off", "off"))  # (limits, contacts)


def measure(limits: str, contacts: str, updates: int) -> dict:
    """One run of the arm7 task with ``sim.limits`` / ``sim.contacts`` set: times and costs."""
    t0 = time.perf_counter()
    cfg = config_lib.load_config(ARM7, [f"sim.limits={limits}", f"sim.contacts={contacts}",
                                        f"pi2.n_updates={updates}"])
    summary = runner.run(cfg).summary
    wall = time.perf_counter() - t0
    return {
        "limits": limits,
        "contacts": contacts,
        "wall_s": wall,
        "compile_s": summary["compile_time_s"],
        "run_s": summary["run_time_s"],
        "ms_per_update": 1e3 * summary["run_time_s"] / updates,
        "initial_cost": summary["initial_cost"],
        "final_cost": summary["final_cost"],
        "cost_drop": summary["initial_cost"] / summary["final_cost"],
        "status": summary["status"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--updates", type=int, default=100)
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    rows = []
    for limits, contacts in SETTINGS:
        rows.append(measure(limits, contacts, args.updates))
        print(rows[-1], flush=True)
    meta = {
        "task": "configs/arm7.yaml: 7-DoF arm (configs/arm7.xml, joint limits, capsule links over a box "
                "table), joint-space via-point of all 7 joints, MJX, 50 DMP steps x 4 physics steps, "
                f"{args.updates} updates x 10 roll-outs",
        "goal": "learns (cost drop >= 10x) in < 3 min including compilation on a 2-core CPU",
        "note": "machine shared with other jobs while measured: times are upper bounds",
    }
    for path in write_report(args.out, "user_robot", rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
