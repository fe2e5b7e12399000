"""Does learning in two spaces help? iLWR-PI² against two-space learning at an equal roll-out budget.

    python benchmarks/two_space.py --seeds 10 --out bench_out [--updates 300] [--phases 3] [--backend kinematic]

Tasks: (a) the paper's NAO via-point task, (b) the same with few basis functions (K = 4), (c) NAO
with two via-points at different times, (d) SCARA with a task-space via-point. Per task and method:
mean/min/max final cost over the seeds (all seeds of a method in one program), how many refits were
kept, and variants of the refit that might matter (elite count, noise reset, GMM data weighting).
Writes two_space.json / two_space.md and two_space_bases.png (the basis before and after each refit).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import runner  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

TASKS = {
    "a: NAO": ("nao.yaml", []),
    "b: NAO, K = 4": ("nao.yaml", ["dmp.n_basis=4"]),
    "c: NAO, two via-points": ("nao.yaml", ["task.via.time=1.5", "task.extra_vias=[{point: [-0.1, 0.5, 1.3], time: 3.75}]"]),
    "d: SCARA, task-space via": ("scara.yaml", []),
}


def methods(updates: int, phases: int) -> dict[str, list[str]]:
    two = [f"twospace.n_phases={phases}"]
    return {
        "iLWR-PI²": [],
        f"two-space ({phases - 1} refits)": two,
        "two-space, 5 elites": two + ["twospace.n_elites=5"],
        "two-space, noise reset": two + ["twospace.reset_noise=true"],
        "two-space, unweighted GMM data": two + ["twospace.weighted=false"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--phases", type=int, default=3)
    parser.add_argument("--backend", default="kinematic")
    parser.add_argument("--tasks", default=",".join(k[0] for k in TASKS), help="letters of the tasks to run")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args(argv)
    rows, bases = [], {}
    for task, (config, task_overrides) in TASKS.items():
        if task[0] not in args.tasks.split(","):
            continue
        for method, overrides in methods(args.updates, args.phases).items():
            cfg = config_lib.load_config(CONFIGS / config, [f"sim.backend={args.backend}", f"pi2.n_updates={args.updates}",
                                                            *task_overrides, *overrides])
            t0 = time.perf_counter()
            result = runner.run(cfg, seeds=args.seeds)
            finals = np.array([s["final_cost"] for s in result.summary["seeds"]]) if args.seeds > 1 \
                else np.array([result.summary["final_cost"]])
            kept = result.bases["refit_accepted"]
            rows.append({
                "task": task, "method": method, "seeds": args.seeds, "roll-outs": result.summary["n_rollouts_total"],
                "mean": finals.mean(), "min": finals.min(), "max": finals.max(),
                "initial": result.summary["initial_cost"],
                "refits kept": f"{int(kept.sum())}/{kept.size}" if kept.size else "-",
                "force share": np.mean([s["cost_components"]["force"] / s["final_cost"]
                                        for s in result.summary.get("seeds", [result.summary])]),
                "wall_s": time.perf_counter() - t0,
            })
            print(rows[-1], flush=True)
            if method.startswith("two-space (") :
                bases[task] = result.bases
    _plot_bases(bases, Path(args.out) / "two_space_bases.png")
    meta = {"budget": f"{args.updates} updates x 10 roll-outs per run", "backend": args.backend,
            "two-space": f"{args.phases} phases of {args.updates // args.phases} updates"}
    for path in write_report(args.out, "two_space", rows, meta):
        print(f"wrote {path}")
    return 0


def _plot_bases(bases: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import jax.numpy as jnp

    from twospace_jax import basis as basis_lib

    s = jnp.linspace(0, 1, 200)
    n_phases = max((len([k for k in b if k.endswith("_centres") and k.startswith("phase")]) for b in bases.values()), default=0)
    if not bases:
        return
    fig, axes = plt.subplots(len(bases), n_phases, figsize=(4 * n_phases, 2.6 * len(bases)), squeeze=False)
    for row, (task, b) in enumerate(bases.items()):
        for p in range(n_phases):
            basis = basis_lib.Basis(*(jnp.asarray(b[f"phase{p}_{f}"][0]) for f in ("centres", "widths", "log_priors")))
            gamma = np.asarray(basis_lib.activations(basis, s))[:, 0]  # first joint, seed 0
            ax = axes[row, p]
            ax.plot(s, gamma)
            kept = "initial" if p == 0 else ("kept" if b["refit_accepted"][0, p - 1] else "rejected")
            ax.set_title(f"{task} — phase {p + 1} ({kept})", fontsize=9)
            ax.set_xlabel("phase s")
            ax.set_ylim(0, 1.05)
    fig.suptitle("basis functions of the first joint, seed 0, at the start of each phase")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    sys.exit(main())
