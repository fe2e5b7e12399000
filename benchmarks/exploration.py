"""Exploration that means the same on every joint (issue 28): weight units against trajectory units.

    python benchmarks/exploration.py --out benchmarks/results [--seeds 3] [--only nao|arm7|refit] [--updates 100]

Two tables, each row one whole run (``runner.run``, every seed batched in one program):

* **NAO** (configs/nao.yaml, kinematic, ``demo.kind: minimum_jerk``, 100 updates, defaults
  otherwise): the first joint's goal is start - span for spans 0.2205 (the paper's goal, -0.15),
  0.1, 0.01, 0.001 and 0, under ``pi2.noise_units`` ``weights`` (σ0 = 20, the file's) and
  ``trajectory`` (σ0 = the default a user's robot gets: 5 % of the narrowest learned joint's
  range). Final cost and that joint's via error, mean and worst over the seeds.
* **arm7** (configs/arm7.yaml, MJX as shipped): joint j7's goal is its start + 0.05 rad and its
  via-point its start + 0.4 rad; the file as it is (weight units, σ0 = 60) against the defaults
  of a user's robot (the file's ``pi2.noise`` and ``pi2.noise_units`` left out: trajectory units,
  σ0 from the task). Per-joint via errors of seed 0's final policy, 100 updates.
* **refit**: what a two-space refit's basis does to σ's meaning (the scale c of exploration.py's
  (E2) is the initial basis's and kept): the NAO task (span 0.2205, trajectory units, 4 phases)
  and, per accepted basis, max_k ‖L_j[k]‖ relative to the initial basis's, per joint.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

import jax.numpy as jnp  # noqa: E402

from twospace_jax import basis as basis_lib  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import exploration, runner, summary  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NAO, ARM7 = ROOT / "configs" / "nao.yaml", ROOT / "configs" / "arm7.yaml"
SPANS = (0.2205, 0.1, 0.01, 0.001, 0.0)
NAO_TASK = ("sim.backend=kinematic", "demo.kind=minimum_jerk")  # and pi2.n_updates: --updates
ARM_JOINT, ARM_SPAN, ARM_VIA = 6, 0.05, 0.4  # j7: goal start + 0.05, via-point start + 0.4


def nao_row(units: str, span: float, seeds: int, updates: int) -> dict:
    """One NAO run: the first joint's goal at start - span, ``units``, σ0 the unit's default."""
    task = (*NAO_TASK, f"pi2.n_updates={updates}")
    base = config_lib.load_config(NAO, task)
    goal = list(base.task.goal)
    goal[0] = base.task.start[0] - span
    noise = config_lib.default_noise(base, units)
    cfg = config_lib.load_config(NAO, task + (f"task.goal={goal}", f"pi2.noise_units={units}",
                                                  f"pi2.noise={noise}"))
    per_seed = summary.per_seed(runner.run(cfg, seeds=seeds))
    costs = [s["final_cost"] for s in per_seed]
    via = [s["via_error"][0] for s in per_seed]
    return {"units": units, "noise": noise, "span": span, "final_cost_mean": float(np.mean(costs)),
            "final_cost_max": float(np.max(costs)), "via_error_joint1_mean": float(np.mean(via)),
            "via_error_joint1_max": float(np.max(via))}


def arm7_raw(defaults: bool, updates: int) -> dict:
    """arm7.yaml's mapping with j7's goal and via-point moved; ``defaults``: the exploration keys
    left out (a user's robot: trajectory units, σ0 from the task)."""
    raw = config_lib.read_yaml(ARM7)
    raw["pi2"]["n_updates"] = updates
    task = raw["task"]
    start = task["start"][ARM_JOINT]
    task["goal"][ARM_JOINT] = start + ARM_SPAN
    task["via"]["point"][ARM_JOINT] = start + ARM_VIA
    if defaults:
        for key in ("noise", "noise_units"):
            raw["pi2"].pop(key)
    return raw


def arm7_row(defaults: bool, updates: int) -> dict:
    cfg = config_lib.load_config(ARM7, raw=arm7_raw(defaults, updates))
    s = runner.run(cfg).summary
    via = [float(v) for v in s["via_error"]]
    return {"exploration": "defaults (trajectory)" if defaults else "as in the file (weights)",
            "units": cfg.pi2.noise_units, "noise": cfg.pi2.noise, "final_cost": s["final_cost"],
            **{f"via_error_j{j + 1}": v for j, v in enumerate(via)}, "via_error_max": max(via)}


def refit_rows(seeds: int, updates: int) -> list[dict]:
    """Per phase and seed: the peak gain of (E1) of the basis in use relative to the initial one's."""
    task = (*NAO_TASK, f"pi2.n_updates={updates}")
    base = config_lib.load_config(NAO, task)
    cfg = config_lib.load_config(NAO, task + ("pi2.noise_units=trajectory", "twospace.n_phases=4",
                                                  f"pi2.noise={config_lib.default_noise(base, 'trajectory')}"))
    dmp = problem_lib.spec_from_config(cfg).task.dmp
    initial = exploration.peak_gain(dmp, basis_lib.init(len(cfg.task.joints), dmp.n_basis, dmp.width_scale))
    bases = runner.run(cfg, seeds=seeds).bases
    rows = []
    for phase in range(cfg.twospace.n_phases):
        for seed in range(seeds):
            basis = basis_lib.Basis(*(jnp.asarray(bases[f"phase{phase}_{name}"][seed]) for name in basis_lib.Basis._fields))
            ratio = exploration.peak_gain(dmp, basis) / initial
            rows.append({"phase": phase, "seed": seed, **{f"gain_ratio_joint{j + 1}": float(r) for j, r in enumerate(ratio)}})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--only", choices=("nao", "arm7", "refit"))
    parser.add_argument("--updates", type=int, default=100, help="PI² updates of every run (the refit run: of its 4 phases)")
    args = parser.parse_args(argv)
    if args.only in (None, "refit"):
        rows = refit_rows(args.seeds, args.updates)
        print(rows, flush=True)
        meta = {"task": "configs/nao.yaml as the NAO table (span 0.2205), trajectory units, twospace.n_phases 4",
                "what": "max_k ||L_j[k]|| (E1) of each phase's basis / the initial basis's: the factor by which "
                        "sigma's movement std changes after a refit (the scale is kept)"}
        for path in write_report(args.out, "exploration_refit", rows, meta):
            print(f"wrote {path}")
    if args.only in (None, "nao"):
        rows = []
        for units in ("weights", "trajectory"):
            for span in SPANS:
                rows.append(nao_row(units, span, args.seeds, args.updates))
                print(rows[-1], flush=True)
        meta = {"task": f"configs/nao.yaml, kinematic, demo.kind minimum_jerk, {args.updates} updates x 10 roll-outs; "
                        "the first joint's goal = start - span",
                "seeds": args.seeds,
                "acceptance": "trajectory units: final costs of spans 0.2205, 0.01 and 0 within 2x"}
        for path in write_report(args.out, "exploration_nao", rows, meta):
            print(f"wrote {path}")
    if args.only in (None, "arm7"):
        rows = []
        for defaults in (False, True):
            rows.append(arm7_row(defaults, args.updates))
            print(rows[-1], flush=True)
        meta = {"task": f"configs/arm7.yaml (MJX, 50 DMP steps x 4 physics steps, {args.updates} updates x 10 "
                        f"roll-outs); "
                        f"j7's goal = start + {ARM_SPAN} rad, its via-point start + {ARM_VIA} rad",
                "acceptance": "defaults reach the via-point within 0.05 rad on every joint"}
        for path in write_report(args.out, "exploration_arm7", rows, meta):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
