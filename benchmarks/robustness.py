"""Does robust learning beat nominal learning on randomised models? (issue 26)

For each robot (configs/scara.yaml, configs/nao.yaml, configs/arm7.yaml), learns nominally (R x K
roll-outs per update, the file's model) and robustly (R roll-outs, each on K drawn models: the same
number of simulations per update; by default an update's roll-outs share their K models), for each K
of ``--k``, then replays every learned policy on the same ``--models`` drawn models (``tsjax eval
--randomize``, the same seed and ranges) and writes ``OUT/robustness.{json,md}``: the share within
tolerance (``TOLERANCES``), the p50 / p95 via error, and the learning's simulations per second
(compile time apart), which shows how the cost grows with K; and ``OUT/robustness.png``, the via
error's distribution over the models, nominal against robust (the errors in
``OUT/robustness_via_errors.npz``). ``--ablation`` adds, at the largest K, a robust run whose
roll-outs draw their own models (``randomize.draw: rollout``).

    PYTHONPATH=. python benchmarks/robustness.py                     # full size: 1,000 models, 100 updates
    PYTHONPATH=. python benchmarks/robustness.py --models 20 --updates 4 --rollouts 3 --k 2 \
        --set twospace.n_phases=1                                     # a small CPU run
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The model errors every robot is learned and evaluated under: scale factors of the file's values,
# a control delay of 0-20 ms (0-2 physics steps of 10 ms) and noise on the state the PD law sees.
RANGES = ["randomize.mass.uniform=[0.7,1.3]", "randomize.armature.uniform=[0.5,1.5]",
          "randomize.damping.uniform=[0.5,2]", "randomize.kp.log_uniform=[0.5,2]",
          "randomize.kd.log_uniform=[0.5,2]", "randomize.delay.uniform=[0,2]",
          "randomize.position_noise.uniform=[0,0.002]", "randomize.velocity_noise.uniform=[0,0.02]"]
# Every run of a robot, nominal or robust: a 10 ms physics step, so that the delay has its
# resolution (SCARA and NAO ship one 50 ms step per DMP step; arm7 steps 10 ms already).
ROBOTS = {"scara": ["sim.n_substeps=5"], "nao": ["sim.n_substeps=5"], "arm7": []}
# The via error counted as within tolerance: 1 cm (SCARA's task-space via-point), 0.01 rad (NAO's
# three joints), 0.05 rad (arm7's seven joints, whose PD tracking error the gain factors scale).
TOLERANCES = {"scara": 0.01, "nao": 0.01, "arm7": 0.05}


def _sets(values):
    return [a for v in values for a in ("--set", v)]


def learn(config: Path, out: Path, sets: list[str]) -> dict | None:
    """The run's summary, or None where it failed (every roll-out diverged: reported as such)."""
    if cli.main(["run", str(config), *_sets(sets), "--out", str(out), "--quiet"]) != 0:
        return None
    return json.loads((out / "summary.json").read_text())


def evaluate(run: Path, out: Path, models: int, tolerance: float, ranges: list[str]) -> dict:
    assert cli.main(["eval", str(run), "--randomize", str(models), "--tolerance", str(tolerance),
                     *_sets(ranges), "--out", str(out), "--quiet"]) == 0, out
    return json.loads((out / "summary.json").read_text())["robustness"]


def runs(args) -> list[tuple[str, int, list[str]]]:
    """(learning, K, overrides) of every learning run of one robot."""
    out = []
    for k in args.k:
        robust = [f"pi2.n_rollouts={args.rollouts}", f"randomize.per_update={k}"] + (
            [f"randomize.quantile={args.quantile}"] if args.quantile is not None else [])
        out += [("nominal", k, [f"pi2.n_rollouts={args.rollouts * k}"]), ("robust", k, robust)]
    if args.ablation:
        k = max(args.k)
        out.append(("robust, own models per roll-out", k, [f"pi2.n_rollouts={args.rollouts}",
                                                          f"randomize.per_update={k}", "randomize.draw=rollout"]))
    return out


def row(robot, learning, k, args, summary, r) -> dict:
    sims = args.updates * (args.rollouts * k + (1 if learning == "nominal" else k))
    return {"robot": robot, "learning": learning, "K": k, "sims_per_update": args.rollouts * k,
            "tolerance": r["tolerance"],
            "final_cost_own": summary["final_cost"], "cost_p50": r["cost"]["p50"],
            "via_p50": r["via_error"]["p50"], "via_p95": r["via_error"]["p95"],
            "within_tolerance": r["within_tolerance"]["via"], "n_failed": r["n_failed"],
            "most_sensitive": r["most_sensitive"], "compile_s": summary.get("compile_time_s"),
            "run_s": summary.get("run_time_s"),
            "sims_per_s": sims / summary["run_time_s"] if summary.get("run_time_s") else None}


def figure(path: Path, errors: dict, tolerances: dict) -> None:
    """Per robot, the via error's empirical distribution over the drawn models of every run
    (``errors[robot, label]`` [models]), its tolerance dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    robots = list(dict.fromkeys(robot for robot, _ in errors))
    fig = Figure(figsize=(4.2 * len(robots), 4.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(robots)))
    for ax, robot in zip(axes, robots):
        for (name, label), via in errors.items():
            if name == robot:
                x = np.sort(np.where(np.isfinite(via), via, np.inf))
                ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", label=label)
        ax.axvline(tolerances[robot], color="k", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("via error (m)" if robot == "scara" else "via error (rad)")
        ax.set_ylabel("share of models")
        ax.set_title(f"{robot} (tolerance dashed)", fontsize=10)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=3, fontsize=8)
    fig.suptitle("via error on the same randomised models")
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    parser.add_argument("--models", type=int, default=1000, help="drawn models of the evaluation")
    parser.add_argument("--updates", type=int, default=100, help="PI² updates of every run")
    parser.add_argument("--rollouts", type=int, default=10, help="R of the robust runs (nominal: R x K)")
    parser.add_argument("--k", type=int, nargs="+", default=[1, 4], help="models per roll-out of the robust runs")
    parser.add_argument("--quantile", type=float, default=None, help="robust score: this quantile (default: the mean)")
    parser.add_argument("--ablation", action=argparse.BooleanOptionalAction, default=True,
                        help="also a robust run at the largest K whose roll-outs draw their own models")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every run (e.g. twospace.n_phases=1 for a small run)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)
    common = [f"pi2.n_updates={args.updates}", *args.set]
    rows, errors = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for robot in args.robots:
            for i, (learning, k, sets) in enumerate(runs(args)):
                run = tmp / f"{robot}-{i}"
                summary = learn(ROOT / "configs" / f"{robot}.yaml", run,
                                common + ROBOTS[robot] + sets + (RANGES if learning != "nominal" else []))
                if summary is None:
                    rows.append({"robot": robot, "learning": learning, "K": k, "final_cost_own": "failed"})
                    continue
                r = evaluate(run, tmp / f"{robot}-{i}-eval", args.models, TOLERANCES[robot], RANGES)
                rows.append(row(robot, learning, k, args, summary, r))
                sims = f"{args.rollouts * k} roll-outs" if learning == "nominal" else f"{args.rollouts} x {k} models"
                errors[robot, f"{learning}, {sims}"] = np.load(tmp / f"{robot}-{i}-eval" / "robustness.npz")[
                    "via_error"][0]
                print(json.dumps(rows[-1]), flush=True)
    meta = {"robots": args.robots, "models": args.models, "updates": args.updates, "rollouts": args.rollouts,
            "k": args.k, "quantile": args.quantile, "tolerance": TOLERANCES, "set": args.set,
            "ranges": RANGES, "per_robot": {robot: ROBOTS[robot] for robot in args.robots}}
    for path in write_report(args.out, "robustness", rows, meta):
        print(path)
    if not errors:  # every learning run failed: the report says so, there is nothing to draw
        print("robustness: every run failed (see the report's rows)", file=sys.stderr)
        return 1
    figure(Path(args.out) / "robustness.png", errors, TOLERANCES)
    np.savez(Path(args.out) / "robustness_via_errors.npz", **{f"{robot}: {label}": via
                                                             for (robot, label), via in errors.items()})
    print(Path(args.out) / "robustness.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
