"""Does robust learning beat nominal learning on randomised models? (issue 26)

Learns configs/scara.yaml nominally (R x K roll-outs per update, the file's model) and robustly
(R roll-outs, each on K drawn models: the same number of simulations per update), for each K of
``--k``, then replays every learned policy on the same ``--models`` drawn models (``tsjax eval
--randomize``) and writes ``OUT/robustness.{json,md}``: the share within tolerance, the p50 / p95
via error and the learning's roll-outs (simulations) per second, compile time apart.

    PYTHONPATH=. python benchmarks/robustness.py                          # full size: 1,000 models, 100 updates
    PYTHONPATH=. python benchmarks/robustness.py --models 20 --updates 4 --rollouts 3 --k 2   # a small CPU run
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax import cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RANGES = ["randomize.mass.uniform=[0.7,1.3]", "randomize.armature.uniform=[0.5,1.5]",
          "randomize.kp.log_uniform=[0.5,2]", "randomize.kd.log_uniform=[0.5,2]"]


def _sets(values):
    return [a for v in values for a in ("--set", v)]


def learn(config: Path, out: Path, sets: list[str]) -> dict:
    assert cli.main(["run", str(config), *_sets(sets), "--out", str(out), "--quiet"]) == 0, out
    return json.loads((out / "summary.json").read_text())


def evaluate(run: Path, out: Path, models: int, tolerance: float) -> dict:
    assert cli.main(["eval", str(run), "--randomize", str(models), "--tolerance", str(tolerance),
                     *_sets(RANGES), "--out", str(out), "--quiet"]) == 0, out
    return json.loads((out / "summary.json").read_text())["robustness"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "scara.yaml"))
    parser.add_argument("--models", type=int, default=1000, help="drawn models of the evaluation")
    parser.add_argument("--updates", type=int, default=100, help="PI² updates of every run")
    parser.add_argument("--rollouts", type=int, default=10, help="R of the robust runs (nominal: R x K)")
    parser.add_argument("--k", type=int, nargs="+", default=[1, 4], help="models per roll-out of the robust runs")
    parser.add_argument("--quantile", type=float, default=None, help="robust score: this quantile (default: the mean)")
    parser.add_argument("--tolerance", type=float, default=0.01, help="via error (m) counted as within tolerance")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)
    common = [f"pi2.n_updates={args.updates}", "twospace.n_phases=1"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k in args.k:
            robust = RANGES + [f"randomize.per_update={k}"] + (
                [f"randomize.quantile={args.quantile}"] if args.quantile is not None else [])
            for name, sets in (("nominal", [f"pi2.n_rollouts={args.rollouts * k}"]),
                               ("robust", [f"pi2.n_rollouts={args.rollouts}"] + robust)):
                run = tmp / f"{name}-{k}"
                s = learn(Path(args.config), run, common + sets)
                r = evaluate(run, tmp / f"{name}-{k}-eval", args.models, args.tolerance)
                rows.append({"learning": name, "K": k, "rollouts_per_update": args.rollouts * k,
                             "final_cost_own": s["final_cost"], "cost_p50": r["cost"]["p50"],
                             "via_p50_m": r["via_error"]["p50"], "via_p95_m": r["via_error"]["p95"],
                             "within_tolerance": r["within_tolerance"]["via"],
                             "most_sensitive": r["most_sensitive"], "compile_s": s.get("compile_time_s"),
                             "run_s": s.get("run_time_s"),
                             "sims_per_s": (args.updates * (args.rollouts * k + (1 if name == "nominal" else k)))
                             / s["run_time_s"] if s.get("run_time_s") else None})
                print(json.dumps(rows[-1]), flush=True)
    meta = {"config": args.config, "models": args.models, "updates": args.updates, "rollouts": args.rollouts,
            "k": args.k, "quantile": args.quantile, "tolerance_m": args.tolerance, "ranges": RANGES}
    for path in write_report(args.out, "robustness", rows, meta):
        print(path)


if __name__ == "__main__":
    main()
