"""The paper's Table 1 and Figs. 4 and 6 on the NAO via-point task, plus two baselines.

    python benchmarks/lwr_vs_ilwr.py --seeds 10 --out results/lwr_vs_ilwr [--backend kinematic|mjx]
        [--updates 99] [--noise 20] [--noises 5,10,20,50,100] [--methods lwr,ilwr,...] [--quick]
        [--per-method [--sequential]]

Methods, the same roll-out budget each (R roll-outs x U updates, R and U from the config/flags):

* ``lwr``       LWR-PI² (``dmp.forcing=lwr``), the paper's baseline;
* ``ilwr``      iLWR-PI², the paper's method;
* ``twospace``  iLWR-PI² with two-space refits (``twospace.n_phases=3``, U/3 updates a phase);
* ``pibb``      PI^BB (``pi2.method=pibb``, episodic);
* ``cma``       iLWR-PI² with PI²-CMA covariance adaptation (``pi2.covariance=adapt``; the library
                floors its eigenvalues at (σ0/10)²).

All methods, seeds and noise levels are ONE program (``runner.run_many``, one compilation): the
noise is traced, and the forcing form, algorithm and covariance are masks and switches of one
widened program (``batch.widen``). With ``twospace`` among the methods every method runs its
three phases, the others with ``twospace.refit=off`` (no refit is ever accepted: the same
updates, a statistically equal run). ``--per-method``: the old way, one program per method (their
static specs differ; plain PI² in one phase), in one thread each (``--sequential``: one after
another) so that their compilations overlap on the host's cores — to measure against.

Table (a): every method at the same noise (the paper's setting; the config's ``pi2.noise``
unless --noise). Table (b): every method at its best noise of the sweep (lowest mean final cost).
Writes ``lwr_vs_ilwr.json`` (per method and noise: final cost per seed, mean/min/max learning
curve), ``lwr_vs_ilwr.md`` (the tables, with the paper's values), ``learning_curves.png``
(Fig. 4: mean cost per update, min-max band over seeds) and ``via_point.png`` (Fig. 6: joint
trajectories of the LWR-PI² and iLWR-PI² final policies through the via-point, seed 0).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from report import _jsonable, environment, markdown_table, write_report  # noqa: E402

from twospace_jax import commands, runner, summary  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402

CONFIG = ROOT / "configs" / "nao.yaml"
METHODS = {  # name: (label, overrides); twospace gets its phase split from --updates
    "lwr": ("LWR-PI²", ["dmp.forcing=lwr"]),
    "ilwr": ("iLWR-PI²", []),
    "twospace": ("iLWR-PI² + two-space (3 phases)", ["twospace.n_phases=3"]),
    "pibb": ("iLWR-PI^BB", ["pi2.method=pibb"]),
    "cma": ("iLWR-PI²-CMA", ["pi2.covariance=adapt"]),
}
PAPER = {  # Fu et al. 2019, Table 1 (NAO, final cost per run)
    "lwr": [1.39e8, 1.58e8, 1.32e8, 2.00e8, 2.06e8, 1.68e8, 2.03e8, 2.40e8, 1.24e8, 1.79e8],
    "ilwr": [2.24e7, 2.21e7, 2.88e7, 2.25e7, 1.74e7, 1.96e7, 1.87e7, 2.03e7, 2.68e7, 1.72e7],
}
PAPER_MEAN = {"lwr": 1.75e8, "ilwr": 2.16e7}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--out", default="results/lwr_vs_ilwr")
    p.add_argument("--backend", choices=("kinematic", "mjx"), default="kinematic")
    p.add_argument("--updates", type=int, default=99, help="PI² updates per run (a multiple of 3: two-space)")
    p.add_argument("--rollouts", type=int, default=None, help="roll-outs per update (default: the config's)")
    p.add_argument("--noise", type=float, default=None, help="table (a)'s noise (default: the config's)")
    p.add_argument("--noises", default="5,10,20,50,100", help="table (b)'s sweep (table (a)'s noise is added)")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--quick", action="store_true", help="2 seeds, 6 updates, noises 10,20: a smoke test")
    p.add_argument("--per-method", action="store_true",
                   help="one program per method, as before the masks (default: one program for all)")
    p.add_argument("--no-cache", action="store_true", help="no persistent compilation cache (default: tsjax's)")
    p.add_argument("--sequential", action="store_true",
                   help="with --per-method: one method after another (default: in threads)")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.updates, args.noises = min(args.seeds, 2), 6, "10,20"
    if args.updates % 3:
        p.error(f"--updates: expected a multiple of 3 (the two-space method has 3 phases), got {args.updates}")
    args.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        p.error(f"--methods: unknown {unknown}; expected some of {list(METHODS)}")
    return args


def method_configs(args, method: str, noises: list[float], phases: bool = False) -> list[config_lib.Config]:
    """One config per noise; ``phases``: a method without refits runs the two-space method's
    three phases with refits off (one program's phase plan)."""
    base = [f"sim.backend={args.backend}", f"pi2.n_updates={args.updates}", *args.overrides]
    if args.rollouts:
        base.append(f"pi2.n_rollouts={args.rollouts}")
    extra = METHODS[method][1]
    if phases and method != "twospace":
        extra = [*extra, *METHODS["twospace"][1], "twospace.refit=off"]
    return [config_lib.load_config(CONFIG, base + extra + [f"pi2.noise={float(n)!r}"]) for n in noises]


def curve_stats(cost: np.ndarray) -> dict:
    """Mean, min and max over seeds of the cost per update ([S, U] -> [U] each)."""
    cost = np.where(np.isfinite(cost), cost, np.nan)
    return {"mean": np.nanmean(cost, 0).tolist(), "min": np.nanmin(cost, 0).tolist(),
            "max": np.nanmax(cost, 0).tolist()}


def run_methods(args, methods: list[str], noises: list[float], model, say) -> dict:
    """One program: all noises x seeds of ``methods``. Returns per method its per-noise results
    and the program's timings."""
    phases = len(methods) > 1 and "twospace" in methods
    cfgs = {m: method_configs(args, m, noises, phases) for m in methods}
    t0 = time.perf_counter()
    problems = [problem_lib.prepare(c, model=model) for m in methods for c in cfgs[m]]
    prepare_time = time.perf_counter() - t0
    results = runner.run_many(problems, seeds=args.seeds, progress=None)
    s = results[0].summary
    say(f"{', '.join(METHODS[m][0] for m in methods)}: {len(noises)} noise(s) x {args.seeds} seeds in one "
        f"program: compile {s['compile_time_s']:.1f} s, run {s['run_time_s']:.2f} s")
    n = len(noises)
    return {m: method_entry(m, noises, results[i * n : (i + 1) * n], prepare_time, len(problems) * args.seeds)
            for i, m in enumerate(methods)}


def method_entry(method: str, noises: list[float], results, prepare_time: float, n_runs: int) -> dict:
    """A method's per-noise results (one Result per noise) and the timings of its program, which
    ran ``n_runs`` runs."""
    s = results[0].summary
    per_noise = {}
    for noise, result in zip(noises, results):
        seeds = summary.per_seed(result)
        per_noise[noise] = {
            "noise": noise,
            "final_costs": [x["final_cost"] for x in seeds],
            "via_error_max": float(max(np.max(x["via_error"]) for x in seeds)),
            "n_failed": int(result.metrics["n_failed"].sum()),
            "curve": curve_stats(np.asarray(result.metrics["cost"], float)),
            "trajectory_seed0": result.trajectories["final"][0],
            "trajectories": result.trajectories,
        }
    return {
        "label": METHODS[method][0],
        "method_name": s["method"],
        "n_rollouts": results[0].summary["n_rollouts_total"] // s["n_updates"],
        "n_updates": s["n_updates"],
        "rollouts_per_run": s["n_rollouts_total"],
        "n_runs": n_runs,
        "prepare_time_s": prepare_time,
        "compile_time_s": s["compile_time_s"],
        "run_time_s": s["run_time_s"],
        "wall_time_s": s["wall_time_s"],
        "per_noise": per_noise,
    }


def stats(values) -> dict:
    v = np.asarray(values, float)
    return {"mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v)),
            "median": float(np.median(v))}


def best_noise(entry: dict) -> float:
    means = {n: np.mean(r["final_costs"]) for n, r in entry["per_noise"].items()}
    return min(means, key=lambda n: means[n] if np.isfinite(means[n]) else np.inf)


def tables(data: dict, noise: float, seeds: int) -> tuple[list[dict], list[dict], list[dict]]:
    """(a) every method at ``noise``; (b) at its best noise; per-seed rows like Table 1."""
    same, best = [], []
    for key, entry in data.items():
        for rows, n in ((same, noise), (best, best_noise(entry))):
            r = entry["per_noise"][n]
            st = stats(r["final_costs"])
            rows.append({"method": entry["label"], "noise": n, "mean_final_cost": st["mean"],
                         "min": st["min"], "max": st["max"], "median": st["median"],
                         "via_error_max_rad": r["via_error_max"], "failed_rollouts": r["n_failed"],
                         "paper_mean": PAPER_MEAN.get(key)})
    per_seed = []
    for i in range(seeds):
        row = {"run": i + 1}
        for key, entry in data.items():
            row[entry["label"]] = entry["per_noise"][noise]["final_costs"][i]
        for key in ("lwr", "ilwr"):
            if key in data and i < len(PAPER[key]):
                row[f"paper {METHODS[key][0]}"] = PAPER[key][i]
        per_seed.append(row)
    mean = {"run": "mean"}
    for key, entry in data.items():
        mean[entry["label"]] = float(np.mean(entry["per_noise"][noise]["final_costs"]))
    for key in ("lwr", "ilwr"):
        if key in data:
            mean[f"paper {METHODS[key][0]}"] = PAPER_MEAN[key]
    per_seed.append(mean)
    return same, best, per_seed


def ratio_lines(data: dict, noise: float) -> list[str]:
    """Mean final cost LWR-PI² / iLWR-PI², ours (same and best noise) against the paper's."""
    if "lwr" not in data or "ilwr" not in data:
        return []
    mean = lambda key, n: float(np.mean(data[key]["per_noise"][n]["final_costs"]))  # noqa: E731
    same = mean("lwr", noise) / mean("ilwr", noise)
    best = mean("lwr", best_noise(data["lwr"])) / mean("ilwr", best_noise(data["ilwr"]))
    return [f"- mean final cost LWR-PI² / iLWR-PI²: paper {PAPER_MEAN['lwr'] / PAPER_MEAN['ilwr']:.1f}x; "
            f"ours {same:.3g}x at the same σ = {noise:g}, {best:.3g}x with each at its best noise "
            f"(LWR σ = {best_noise(data['lwr']):g}, iLWR σ = {best_noise(data['ilwr']):g})", ""]


def plot_curves(data: dict, noise: float, path: pathlib.Path) -> None:
    """Fig. 4: mean cost of the noise-free policy per update (log), min-max band over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, which in zip(axes, ("same", "best")):
        for key, entry in data.items():
            n = noise if which == "same" else best_noise(entry)
            c = entry["per_noise"][n]["curve"]
            u = np.arange(1, len(c["mean"]) + 1)
            line, = ax.plot(u, c["mean"], label=f"{entry['label']} (σ={n:g})", lw=1.6)
            ax.fill_between(u, c["min"], c["max"], color=line.get_color(), alpha=0.15)
        ax.set_yscale("log")
        ax.set_xlabel("PI² update")
        ax.set_title("(a) same noise" if which == "same" else "(b) each method at its best noise")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("cost of the mean policy (mean over seeds, band: min-max)")
    fig.suptitle("NAO via-point task: learning curves (cf. the paper's Fig. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_via_point(data: dict, noise: float, path: pathlib.Path, joints) -> None:
    """Fig. 6: the final LWR-PI² and iLWR-PI² joint trajectories (seed 0) through the via-point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in ("lwr", "ilwr", "twospace") if k in data]
    if not keys:
        return
    traj = data[keys[0]]["per_noise"][noise]["trajectories"]
    t = traj["time"]
    n_dofs = traj["demo"].shape[-1]
    fig, axes = plt.subplots(1, n_dofs, figsize=(4.5 * n_dofs, 4))
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(t, traj["demo"][:, j], "k--", lw=1, label="demonstration")
        for key in keys:
            x = data[key]["per_noise"][noise]["trajectory_seed0"]
            ax.plot(t, x[:, j], lw=1.6, label=f"{data[key]['label']} (final)")
        for v, tv in zip(np.atleast_2d(traj["via_points"]), np.atleast_1d(traj["via_times"])):
            ax.plot([tv], [v[j]], "r*", ms=12, label="via-point" if j == 0 else None)
        ax.plot([t[-1]], [traj["goal"][j]], "ko", ms=6, mfc="none", label="goal" if j == 0 else None)
        ax.set_title(joints[j])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
        ax.grid(alpha=0.3)
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(f"Final policies through the via-point, seed 0, σ={noise:g} (cf. the paper's Fig. 6)")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    if not args.no_cache:
        commands.setup_jax()  # the persistent cache, as `tsjax` has it (TSJAX_CACHE_DIR: its folder)
    out = pathlib.Path(args.out)
    say = lambda msg: print(msg, flush=True)  # noqa: E731
    base = config_lib.load_config(CONFIG, [f"sim.backend={args.backend}", *args.overrides])
    noise = float(args.noise if args.noise is not None else base.pi2.noise)
    noises = sorted({float(n) for n in args.noises.split(",")} | {noise})
    say(f"NAO via-point task ({args.backend}): {len(args.methods)} methods x {len(noises)} noises "
        f"{noises} x {args.seeds} seeds, {args.updates} updates; table (a) at σ={noise:g}")

    started = time.perf_counter()
    # One MJX model for every program (put_model is slow); None for the kinematic task.
    model = problem_lib.prepare(method_configs(args, "ilwr", [noise])[0]).model
    if not args.per_method:
        data = run_methods(args, args.methods, noises, model, say)
    elif args.sequential:
        data = {m: e for m in args.methods for e in run_methods(args, [m], noises, model, say).values()}
    else:  # XLA compiles outside the GIL: the methods' compilations overlap on the host's cores
        with concurrent.futures.ThreadPoolExecutor(len(args.methods)) as pool:
            futures = {m: pool.submit(run_methods, args, [m], noises, model, say) for m in args.methods}
            data = {m: f.result()[m] for m, f in futures.items()}
    total = time.perf_counter() - started
    n_programs = len(data) if args.per_method else 1

    same, best, per_seed = tables(data, noise, args.seeds)
    timing = [{"method": e["label"], "runs_in_program": e["n_runs"], "rollouts_per_run": e["rollouts_per_run"],
               "compile_s": e["compile_time_s"], "run_s": e["run_time_s"], "prepare_s": e["prepare_time_s"],
               "wall_s": e["wall_time_s"]} for e in data.values()]
    methods_json = {key: {
        "label": e["label"], "method": e["method_name"], "n_rollouts": e["n_rollouts"], "n_updates": e["n_updates"],
        "compile_time_s": e["compile_time_s"], "run_time_s": e["run_time_s"],
        "same_noise": {"noise": noise, "final_costs": e["per_noise"][noise]["final_costs"],
                       "mean_curve": e["per_noise"][noise]["curve"]["mean"]},
        "best_noise": {"noise": best_noise(e), "final_costs": e["per_noise"][best_noise(e)]["final_costs"],
                       "mean_curve": e["per_noise"][best_noise(e)]["curve"]["mean"]},
        "sweep": {str(n): {"final_costs": r["final_costs"], "curve": r["curve"], "via_error_max": r["via_error_max"],
                           "n_failed": r["n_failed"]} for n, r in e["per_noise"].items()},
    } for key, e in data.items()}
    meta = {"config": "configs/nao.yaml", "backend": args.backend, "seeds": args.seeds, "updates": args.updates,
            "noise_same": noise, "noises": noises, "overrides": args.overrides, "programs": n_programs,
            "programs_in_threads": args.per_method and not args.sequential, "total_wall_s": total, "device": summary.device_name()}
    json_path, md_path = write_report(out, "lwr_vs_ilwr", same, meta)
    payload = json.loads(json_path.read_text())
    payload.update(methods=_jsonable(methods_json), table_best_noise=_jsonable(best), timing=_jsonable(timing))
    json_path.write_text(json.dumps(payload, indent=2) + "\n")

    env = environment()
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items() if v)
    md = [
        "# LWR-PI² vs iLWR-PI² on the NAO via-point task (the paper's Table 1)", "",
        f"- device: {env.get('device_kind', '?')} ({env.get('backend', '?')}), {env.get('device_count', '?')} "
        f"device(s); CPUs: {env['cpu_count']} ({env.get('cpu_model', '?')}); {versions}",
        f"- task: configs/nao.yaml, backend {args.backend}, {args.seeds} seeds, {args.updates} updates x "
        f"{data[args.methods[0]]['n_rollouts']} roll-outs (the same budget for every method), overrides {args.overrides}",
        (f"- programs: one per method ({len(data)}, --per-method), each batching all {len(noises)} noise levels "
         f"x {args.seeds} seeds, {'one after another' if args.sequential else 'in one thread each'}"
         if args.per_method else f"- programs: one for all {len(data)} methods x {len(noises)} noise levels x "
         f"{args.seeds} seeds (methods without refits run 3 phases with twospace.refit=off)")
        + f"; total wall {total:.1f} s",
        "- paper (Fu et al. 2019, Table 1): mean final cost 1.75e8 (LWR-PI²) vs 2.16e7 (iLWR-PI²); "
        "its updates, roll-outs and noise are not given, and its acceleration weight is illegible "
        "(ours: 1e3), so compare ratios, not absolute values", "",
        *ratio_lines(data, noise),
        f"## (a) every method at the same noise σ = {noise:g}", "", markdown_table(same),
        f"## Per seed at σ = {noise:g} (the paper's runs beside ours for reference)", "", markdown_table(per_seed),
        f"## (b) every method at its best noise of {noises}", "", markdown_table(best),
        "## Timing (compile and run of each method's program; one shared program unless --per-method)", "",
        markdown_table(timing),
    ]
    md_path.write_text("\n".join(md))
    plot_curves(data, noise, out / "learning_curves.png")
    plot_via_point(data, noise, out / "via_point.png", base.task.joints)
    say("\n".join(md[-14:]) if args.quick else "\n".join(md))
    say(f"-> {json_path}, {md_path}, {out / 'learning_curves.png'}, {out / 'via_point.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
