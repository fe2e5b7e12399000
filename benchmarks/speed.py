"""Compile and run time of one run, one two-space iteration, and the share of the basis refit.

    python benchmarks/speed.py --out bench_out [--mjx] [--updates 100]

Rows: the 100-update kinematic NAO run of issue 2 (10 roll-outs; goal: < 1 s after compilation and
< 20 s of compilation on a 2-core CPU), its LWR / PI^BB / PI²-CMA variants, and one two-space
iteration (a phase of PI² updates + the refit; goal: the refit costs < 5 % of a phase), kinematic
and (with --mjx) MJX. Compilation is timed with ``.lower().compile()`` and the persistent cache
off; run time is the best of several calls of the compiled program, ``block_until_ready``-ed.
"""

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import best_time, write_report  # noqa: E402

from twospace_jax import batch, programs, twospace  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402

NAO = Path(__file__).resolve().parents[1] / "configs" / "nao.yaml"


def measure(name: str, overrides: list[str], repeats: int) -> dict:
    cfg = config_lib.load_config(NAO, overrides)
    problem = problem_lib.prepare(cfg)
    per_phase = cfg.twospace.updates_per_phase(cfg.pi2)
    hyper = batch.stack(problem.hyper, 1)
    state = programs.initial_state(problem, batch.seed_keys(0, 1))
    args = (hyper, problem.model, state, jnp.asarray(True))
    t0 = time.perf_counter()
    compiled = programs.batched_iteration(problem.spec, problem.refit, per_phase).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    phase_s = best_time(lambda: compiled(*args), repeats)
    row = {
        "case": name,
        "backend": cfg.sim.backend,
        "updates": per_phase,
        "rollouts": cfg.pi2.n_rollouts,
        "compile_s": compile_s,
        "run_s": phase_s,
        "ms_per_update": 1e3 * phase_s / per_phase,
    }
    if problem.refit is not None:
        # The refit's share of a phase: the same phase without the refit, on the same state.
        plain = programs.batched_iteration(problem.spec, None, per_phase).lower(*args).compile()
        plain_s = best_time(lambda: plain(*args), repeats)
        # And the refit alone, on the elites a phase really collected.
        trained, _ = plain(*args)
        refit = jax.jit(jax.vmap(lambda h, s: twospace.refit(problem.spec, problem.refit, h, problem.model, s)))
        compiled_refit = refit.lower(hyper, trained).compile()
        refit_s = best_time(lambda: compiled_refit(hyper, trained), repeats)
        row.update(phase_without_refit_s=plain_s, refit_alone_ms=1e3 * refit_s,
                   refit_share=max(phase_s - plain_s, 0.0) / phase_s)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--mjx", action="store_true", help="also time MJX (slow to compile on CPU)")
    parser.add_argument("--mjx-updates", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)

    u = args.updates
    kin = ["sim.backend=kinematic", f"pi2.n_updates={u}"]
    cases = [
        ("iLWR-PI² run", kin),
        ("LWR-PI² run", kin + ["dmp.forcing=lwr"]),
        ("iLWR-PI^BB run", kin + ["pi2.method=pibb"]),
        ("iLWR-PI²-CMA run", kin + ["pi2.covariance=adapt"]),
        ("two-space iteration", kin + [f"pi2.n_updates={3 * u}", "twospace.n_phases=3"]),
    ]
    if args.mjx:
        m = args.mjx_updates
        cases += [
            ("iLWR-PI² run", ["sim.backend=mjx", f"pi2.n_updates={m}"]),
            ("two-space iteration", ["sim.backend=mjx", f"pi2.n_updates={3 * m}", "twospace.n_phases=3"]),
        ]
    rows = []
    for name, overrides in cases:
        rows.append(measure(name, overrides, args.repeats if "mjx" not in overrides[0] else 2))
        print(rows[-1], flush=True)
    meta = {"task": "NAO via-point (configs/nao.yaml)", "goal": "100 updates < 1 s, compile < 20 s; refit < 5 % of a phase"}
    for path in write_report(args.out, "speed", rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
