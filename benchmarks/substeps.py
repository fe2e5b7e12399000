"""Physics steps per DMP step (``sim.n_substeps``) as a measured choice: tracking error, final cost
and time per PI² update for 1, 2 and 5 substeps on both shipped robots (issue 13, section 3).

    python benchmarks/substeps.py --out bench_out [--substeps 1,2,5] [--robots nao,scara]
        [--updates 100] [--timed-updates 20] [--repeats 3] [--timing-only]

Per robot and substep count (MJX backend, the robot's shipped gains, implicitfast integrator):

* ``tracking_rad``: the largest |q - q_ref| of the imitated policy's simulated movement, over joints
  and steps (q_ref: the DMP reference the PD actuators track); ``tracking_at_gains_x4`` the same
  with stiffer PD gains (kp x 4, kd x 2), and ``stable_up_to_gains_x`` the largest scale s of
  ``GAIN_SCALES`` (kp x s, kd x sqrt(s)) up to which the simulation stays finite and tracks within
  10x the nominal error: the implicitfast integrator's stability margin at that physics step;
* ``final_cost`` / ``via_error`` / ``n_failed``: after a whole run of ``--updates`` PI² updates
  (10 roll-outs; the same seed for every setting); a failed roll-out is a diverged simulation;
* ``ms_per_update``: one compiled PI² update of ``pi2.n_rollouts`` roll-outs, timed as the best of
  ``--repeats`` calls of a ``--timed-updates``-update scan (compilation excluded), and ``compile_s``.

A stiff PD loop at a coarse physics step can go unstable: the shipped models use the implicitfast
integrator, which treats the actuators' damping implicitly, and ``n_failed`` shows whether that is
enough at 1 substep (a 50 ms physics step). Writes ``substeps.json`` and ``substeps.md``.
"""

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import best_time, write_report  # noqa: E402

from twospace_jax import batch, learner, programs, runner, summary  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


GAIN_SCALES = (1, 2, 4, 8, 16, 32)  # kp x s, kd x sqrt(s): stiffer, with the same damping ratio


def tracking_errors(problem) -> dict[float, float]:
    """Largest |q - q_ref| [rad or m] of the imitated policy simulated in MJX, per PD gain scale
    (inf: the simulation diverged). The gains are traced: one program for every scale."""
    evaluate = jax.jit(learner.evaluate_mean, static_argnums=0, compiler_options=programs.compiler_options())
    errors = {}
    for scale in GAIN_SCALES:
        sim = problem.hyper.sim._replace(kp=problem.hyper.sim.kp * scale, kd=problem.hyper.sim.kd * scale**0.5)
        _, reference, motion = evaluate(problem.spec, problem.hyper._replace(sim=sim), problem.model,
                                        problem.basis, problem.weights)
        error = float(np.max(np.abs(np.asarray(motion.q) - np.asarray(reference.x))))
        errors[scale] = error if np.isfinite(error) else float("inf")
    return errors


def stable_scale(errors: dict[float, float], nominal: float) -> float:
    """The largest gain scale up to which every scale tracks (finite, within 10x the nominal error)."""
    stable = 0
    for scale, error in errors.items():
        if not error <= 10 * nominal:
            break
        stable = scale
    return stable


def update_time(problem, n_updates: int, repeats: int) -> tuple[float, float]:
    """(compile seconds, best seconds per update) of a compiled scan of ``n_updates`` PI² updates."""
    hyper = batch.stack(problem.hyper, 1)
    state = programs.initial_state(problem, batch.seed_keys(0, 1))
    args = (hyper, problem.model, state, jnp.asarray(False))
    t0 = time.perf_counter()
    compiled = programs.batched_iteration(problem.spec, None, n_updates).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return compile_s, best_time(lambda: compiled(*args), repeats) / n_updates


def measure(robot: str, substeps: int, args) -> dict:
    overrides = ["sim.backend=mjx", f"sim.n_substeps={substeps}", f"pi2.n_updates={args.updates}"]
    cfg = config_lib.load_config(CONFIGS / f"{robot}.yaml", overrides)
    problem = problem_lib.prepare(cfg)
    timed = problem_lib.prepare(config_lib.load_config(CONFIGS / f"{robot}.yaml", overrides[:2]))
    compile_s, per_update = update_time(timed, args.timed_updates, args.repeats)
    timing = {"robot": robot, "n_substeps": substeps, "compile_s": compile_s, "ms_per_update": 1e3 * per_update}
    if args.timing_only:
        return timing
    result = runner.run(cfg, problem=problem)
    errors = tracking_errors(problem)
    summary = result.summary
    return {
        "robot": robot,
        "n_substeps": substeps,
        "physics_dt_ms": 1e3 * cfg.dmp.dt / substeps,
        "tracking_rad": errors[1],
        "tracking_at_gains_x4": errors[4],
        "stable_up_to_gains_x": stable_scale(errors, errors[1]),
        "initial_cost": summary["initial_cost"],
        "final_cost": summary["final_cost"],
        "via_error_max": float(np.max(summary["via_error"])),
        "n_failed": int(np.sum(result.metrics["n_failed"])),
        "status": summary["status"],
        "compile_s": compile_s,
        "ms_per_update": 1e3 * per_update,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--robots", default="nao,scara")
    parser.add_argument("--substeps", default="1,2,5")
    parser.add_argument("--updates", type=int, default=100, help="PI² updates of the learning run")
    parser.add_argument("--timed-updates", type=int, default=20, help="updates of the timed scan")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--timing-only", action="store_true",
                        help="only compile_s and ms_per_update (the learning and tracking columns are device-independent)")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    meta = {"task": "configs/<robot>.yaml with sim.backend=mjx", "updates": args.updates,
            "timed_updates": args.timed_updates, "device": summary.device_name()}
    rows = []
    for robot in args.robots.split(","):
        for substeps in (int(s) for s in args.substeps.split(",")):
            rows.append(measure(robot, substeps, args))
            print(rows[-1], flush=True)
            paths = write_report(args.out, "substeps", rows, meta)  # after every row: a cut-off run keeps them
    print(f"wrote {', '.join(map(str, paths))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
