"""The field's reference runs (issue 24): the 2010 PI² protocols and PI²-CMA's insensitivity to σ0.

    python benchmarks/peers.py --seeds 10 --out benchmarks/results [--updates 100] [--sigma0 2 20 200] [--only TEXT]

Tasks (``configs/peers/``): the 2010 reference's ``via`` and ``acc2`` protocols on the 2-DOF point
mass in the reference's formulation, and the 1-D via-point task with fixed-σ PI² and PI²-CMA
(``pi2.covariance: adapt``: the default bound std ≤ 2σ0, the published unbounded rule and variants)
from σ0 ∈ {2, 20, 200}. Every setting runs its seeds in one program
(``runner.run(cfg, seeds=N)``); the learning curve is the noise-free cost at updates 0, 10, 20,
50 and after the last (median, min and max over the seeds), beside the reference's numbers where
there are any. Writes peers.json / peers.md (``report.write_report``) and peers.png.
"""

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import runner  # noqa: E402

PEERS = Path(__file__).resolve().parents[1] / "configs" / "peers"
CHECKPOINTS = (0, 10, 20, 50)  # and the final cost, after the last update
# The reference's MATLAB code re-run in Octave (issue 24): the via protocol, std 10, two runs.
REFERENCE = {"via": {"start": 3.39e9, "final": (1.15e9, 1.11e9)}}
SIGMA0 = (2, 20, 200)


def settings(sigma0s=SIGMA0) -> dict[str, tuple[str, list[str]]]:
    """Every setting: its name -> (config of configs/peers, overrides); the 1-D task from each σ0."""
    return {
        "via (2010 protocol)": ("via.yaml", []),
        "acc2 (2010 protocol)": ("acc2.yaml", []),
        **{f"1-D via, {name}, σ0 = {s}": ("via1d.yaml", [f"pi2.covariance={cov}", f"pi2.noise={s}"])
           for name, cov in (("fixed-σ PI²", "fixed"), ("PI²-CMA", "adapt")) for s in sigma0s},
        # Variants: the published unbounded rule, other bounds, PI²-CMA's per-step P taken at t = 0 (this
        # project's first rule, unbounded here), and the episodic PI^BB with fixed σ and adapted (PI^BB-CMA).
        **{f"1-D via, {name}, σ0 = {s}": ("via1d.yaml", [*extra, f"pi2.noise={s}"])
           for name, extra in (("PI²-CMA unbounded (published)", ["pi2.covariance=adapt", "pi2.covariance_max=.inf"]),
                               ("PI²-CMA, std ≤ σ0", ["pi2.covariance=adapt", "pi2.covariance_max=1"]),
                               ("PI²-CMA, std ≤ 3σ0", ["pi2.covariance=adapt", "pi2.covariance_max=3"]),
                               ("PI²-CMA (P at t = 0)", ["pi2.covariance=adapt", "pi2.covariance_weights=start",
                                                         "pi2.covariance_max=.inf"]),
                               ("fixed-σ PI^BB", ["pi2.method=pibb"]),
                               ("PI^BB-CMA", ["pi2.method=pibb", "pi2.covariance=adapt"])) for s in sigma0s},
    }


COMPARED = ("fixed-σ PI²", "PI²-CMA", "PI²-CMA unbounded (published)", "PI²-CMA, std ≤ σ0", "PI²-CMA, std ≤ 3σ0",
            "PI²-CMA (P at t = 0)", "fixed-σ PI^BB", "PI^BB-CMA")


def curve(result, n_updates: int) -> np.ndarray:
    """[S, len(CHECKPOINTS) + 1]: the noise-free cost of each seed at the checkpoints and at the end."""
    costs = np.asarray(result.metrics["cost"])
    seeds = result.summary.get("seeds", [result.summary])
    final = np.array([s["final_cost"] for s in seeds])
    return np.column_stack([costs[:, [u for u in CHECKPOINTS if u < n_updates]], final])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--sigma0", type=float, nargs="+", default=list(SIGMA0), help="the 1-D task's start σ0s")
    parser.add_argument("--only", action="append", default=[], metavar="TEXT",
                        help="only the settings whose name contains TEXT (repeatable; default: all)")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    rows, curves = [], {}
    chosen = {name: setting for name, setting in settings([f"{s:g}" for s in args.sigma0]).items()
              if not args.only or any(text in name for text in args.only)}
    if not chosen:
        parser.error(f"--only {args.only}: no setting's name contains it")
    for name, (file, overrides) in chosen.items():
        cfg = config_lib.load_config(PEERS / file, [*overrides, f"pi2.n_updates={args.updates}"])
        start = time.perf_counter()
        values = curve(runner.run(cfg, seeds=args.seeds), args.updates)
        curves[name] = values
        median = np.median(values, axis=0)
        row = {"setting": name, "seeds": args.seeds, "wall_s": round(time.perf_counter() - start, 1)}
        labels = [f"u{u}" for u in CHECKPOINTS if u < args.updates] + [f"u{args.updates}"]
        row.update({label: float(v) for label, v in zip(labels, median)})
        row.update({"final_min": float(values[:, -1].min()), "final_max": float(values[:, -1].max())})
        reference = REFERENCE.get(file.removesuffix(".yaml"))
        if reference:
            row.update({"reference_start": reference["start"], "reference_final": list(reference["final"]),
                        "start_ratio": float(median[0] / reference["start"]),
                        "final_ratio": float(median[-1] / np.mean(reference["final"]))})
        rows.append(row)
        print(row, flush=True)
    for cov in COMPARED:
        finals = [np.median(v[:, -1]) for k, v in curves.items() if k.startswith(f"1-D via, {cov}, σ0")]
        if not finals:  # left out by --only
            continue
        rows.append({"setting": f"1-D via, {cov}: max/min of the final medians over σ0",
                     "spread": float(max(finals) / min(finals))})
    meta = {"seeds": args.seeds, "updates": args.updates, "statistic": "median over seeds (final: min, max)"}
    print(*write_report(args.out, "peers", rows, meta))
    plot(curves, args.updates, Path(args.out) / "peers.png")
    plot_sigma0(curves, args.updates, Path(args.out) / "peers_sigma0.png")


def plot(curves: dict, n_updates: int, path: Path) -> None:
    """Learning curves (median, min-max band) of the protocols and of the 1-D task."""
    x = [u for u in CHECKPOINTS if u < n_updates] + [n_updates]
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    groups = (("via (2010", axes[0]), ("acc2", axes[1]), ("1-D via, fixed-σ PI², σ0", axes[2]),
              ("1-D via, PI²-CMA, σ0", axes[2]), ("1-D via", axes[3]))
    for name, values in curves.items():
        ax = next(a for prefix, a in groups if name.startswith(prefix))
        (line,) = ax.plot(x, np.median(values, axis=0), marker="o", label=name.removeprefix("1-D via, "))
        ax.fill_between(x, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.15)
    ref = REFERENCE["via"]
    axes[0].plot([0, n_updates, n_updates], [ref["start"], *ref["final"]], "k*", ms=10, label="reference (Octave)")
    titles = ("2010 via protocol", "2010 acc2 protocol", "1-D via-point: PI² and PI²-CMA, σ0 ∈ {2, 20, 200}",
              "1-D via-point: variants")
    for (title, ax) in zip(titles, axes):
        ax.set(title=title, xlabel="update", ylabel="cost (noise-free)", yscale="log")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(path)


def plot_sigma0(curves: dict, n_updates: int, path: Path) -> None:
    """The README's picture: the 1-D task from σ0 = 2, 20 and 200, fixed-σ PI² beside PI²-CMA
    (the default rule), median and min-max band over the seeds, on one cost scale."""
    x = [u for u in CHECKPOINTS if u < n_updates] + [n_updates]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, method in zip(axes, ("fixed-σ PI²", "PI²-CMA")):
        for name, values in curves.items():
            if name.startswith(f"1-D via, {method}, σ0"):
                (line,) = ax.plot(x, np.median(values, axis=0), marker="o", label=name.split(", ")[-1])
                ax.fill_between(x, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.15)
        ax.set(title=f"1-D via-point task: {method}", xlabel="update", yscale="log")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("cost (noise-free; median, min-max of the seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(path)


if __name__ == "__main__":
    main()
