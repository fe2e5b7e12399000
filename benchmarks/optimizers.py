"""Against the field: PI² and its variants, two-space learning, evosax strategies and Adam through
the simulator, on the same DMP weights, roll-out budget and episodic cost.

    python benchmarks/optimizers.py --out benchmarks/results [--tasks nao,scara,nao_two_via] [--updates 100]
    python benchmarks/optimizers.py --tasks nao_mjx --updates 20 --out bench_out   # the MJX task

Per task and method, ONE batched program runs every setting of the method's main parameter
(noise σ0, or Adam's learning rate) x ``--tune-seeds + --seeds`` seeds. The first ``--tune-seeds``
seeds choose the setting (lowest mean final cost); only the other ``--seeds`` seeds of that setting
are reported: final cost mean/min/max, roll-outs until the seed-mean cost of the mean policy first
reaches 2x the task's best final cost (best over methods), and the program's wall time (compile
included; ``compile_s`` apart). Roll-outs are counted as ``n_rollouts_total`` counts them: R per
sampling update, and one per gradient evaluation for Adam, which therefore gets ``--updates`` x R
steps: the same budget.
Writes optimizers.json / optimizers.md, optimizers_curves.png (cost against roll-outs) and the
curves themselves (optimizers_curves.npz).

On a CPU run it with ``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false``: without it, the CMA-ES
program of a 52-run batch hung on a 2-core machine (every XLA thread waiting, none running).
"""

import argparse
import os
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import methods, runner, summary  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TWO_VIA = ["task.via.time=1.5", "task.extra_vias=[{point: [-0.1, 0.5, 1.3], time: 3.75}]"]
TASKS = {
    "nao": ("nao.yaml", ["sim.backend=kinematic"]),
    "nao_mjx": ("nao.yaml", ["sim.backend=mjx"]),
    "scara": ("scara.yaml", ["sim.backend=kinematic"]),  # task-space via-point: the site by forward kinematics
    "nao_two_via": ("nao.yaml", ["sim.backend=kinematic", *TWO_VIA]),
}
NOISE = ("pi2.noise", (10.0, 20.0, 40.0, 80.0))
METHODS = {  # name: (overrides, (swept key, values))
    "PI² (per step)": ([], NOISE),
    "PI^BB": (["pi2.method=pibb"], NOISE),
    "PI²-CMA": (["pi2.covariance=adapt"], NOISE),
    "two-space iLWR-PI² (3 refits)": (["twospace.n_phases=4"], NOISE),
    "CMA-ES": (["pi2.method=cma_es"], NOISE),
    "sep-CMA-ES": (["pi2.method=sep_cma_es"], NOISE),
    "SNES": (["pi2.method=snes"], NOISE),
    "Adam": (["pi2.method=adam"], ("pi2.step_size", (0.3, 1.0, 3.0, 10.0))),
}


def configs(task: str, method: str, updates: int, seed: int) -> list[config_lib.Config]:
    """One config per setting of the method's swept parameter; Adam's n_updates is the budget in roll-outs."""
    file, task_overrides = TASKS[task]
    overrides, (key, values) = METHODS[method]
    base = config_lib.load_config(CONFIGS / file, [*task_overrides, *overrides])
    n_updates = updates * base.pi2.n_rollouts if base.pi2.method == "adam" else updates
    common = [*task_overrides, *overrides, f"pi2.n_updates={n_updates}", f"seed={seed}"]
    return [config_lib.load_config(CONFIGS / file, [*common, f"{key}={v}"]) for v in values]


def run_method(task: str, method: str, args) -> dict:
    """All settings x seeds of one method in one program; the chosen setting's reported seeds."""
    cfgs = configs(task, method, args.updates, args.seed)
    model = problem_lib.make_model(cfgs[0], problem_lib.spec_from_config(cfgs[0]))  # one for every setting
    problems = [problem_lib.prepare(c, model=model) for c in cfgs]
    t0 = time.perf_counter()
    results = runner.run_many(problems, seeds=args.tune_seeds + args.seeds)
    wall = time.perf_counter() - t0
    finals = np.array([[s["final_cost"] for s in r.summary["seeds"]] for r in results])  # [settings, seeds]
    tune, report = finals[:, : args.tune_seeds], finals[:, args.tune_seeds:]
    best = int(np.argmin(np.where(np.isfinite(tune), tune, np.inf).mean(axis=1)))
    key, values = METHODS[method][1]
    chosen = results[best]
    per_update = methods.rollouts_per_update(problems[best].spec.search)
    curve = np.asarray(chosen.metrics["cost"])[args.tune_seeds:]  # [seeds, updates], the mean policy's
    return {
        "task": task, "method": method, "setting": f"{key}={values[best]}",
        "tuning means": ", ".join(f"{v:g}: {m:.3g}" for v, m in zip(values, tune.mean(axis=1))),
        "seeds": args.seeds, "roll-outs": chosen.summary["n_rollouts_total"],
        "final mean": float(report[best].mean()), "final min": float(report[best].min()),
        "final max": float(report[best].max()), "n_failed": int(np.asarray(chosen.metrics["n_failed"]).sum()),
        "compile_s": chosen.summary["compile_time_s"], "wall_s": wall,
        "_rollouts": (np.arange(curve.shape[1]) + 1) * per_update, "_curve": curve.mean(axis=0),
    }


def rollouts_to_reach(rows: list[dict]) -> None:
    """Per task: roll-outs until a method's seed-mean cost first reaches 2x the best final mean."""
    for task in {r["task"] for r in rows}:
        mine = [r for r in rows if r["task"] == task]
        target = 2 * min(r["final mean"] for r in mine)
        for r in mine:
            reached = np.flatnonzero(r["_curve"] <= target)
            r["roll-outs to 2x best"] = int(r["_rollouts"][reached[0]]) if reached.size else None


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for r in (r for r in rows if r["task"] == task):
            ax.plot(r["_rollouts"], r["_curve"], label=f"{r['method']} ({r['setting'].split('.', 1)[-1]})")
        ax.set(title=task, xlabel="roll-outs consumed (Adam: gradient evaluations)", ylabel="cost of the mean policy",
               yscale="log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="nao,scara,nao_two_via", help=f"comma-separated, of {', '.join(TASKS)}")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated method names")
    parser.add_argument("--updates", type=int, default=100, help="updates of R = 10 roll-outs per run")
    parser.add_argument("--seeds", type=int, default=10, help="reported seeds")
    parser.add_argument("--tune-seeds", type=int, default=3, help="seeds that choose the setting (not reported)")
    parser.add_argument("--seed", type=int, default=0, help="the first seed")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args(argv)
    print(f"device {summary.device_name()}; versions {summary.versions()}", flush=True)
    rows = []
    for task in args.tasks.split(","):
        for method in args.methods.split(","):
            rows.append(run_method(task, method, args))
            print({k: v for k, v in rows[-1].items() if not k.startswith("_")}, flush=True)
            write(rows, args)  # after every method: a cut-off run leaves the methods it finished
    return 0


def write(rows: list[dict], args) -> None:
    """The report and the plot of the rows so far."""
    rollouts_to_reach(rows)
    plot(rows, Path(args.out) / "optimizers_curves.png")
    np.savez(Path(args.out) / "optimizers_curves.npz", **{  # the plotted curves, to plot them again
        f"{r['task']}/{r['method']}/{name}": r[f"_{name}"] for r in rows for name in ("rollouts", "curve")})
    meta = {"budget": f"{args.updates} updates x 10 roll-outs per run (Adam: as many gradient evaluations)",
            "seeds": f"{args.tune_seeds} tuning seeds from {args.seed}, then {args.seeds} reported",
            "wall_s": "the whole batched program (every setting x every seed), compile included",
            "evosax": metadata.version("evosax"), "xla_flags": os.environ.get("XLA_FLAGS", "")}
    table = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    for path in write_report(args.out, "optimizers", table, meta):
        print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
