"""What compile time goes to: tracing/lowering vs XLA, plain PI² vs two-space, and XLA flags.

    python benchmarks/compile_time.py --out bench_out [--robot nao] [--variants default,autotune0]

Per program (the batched iteration of ``configs/<robot>.yaml`` with the MJX backend, one run:
plain PI² over 20 updates, and a two-space phase of 20 updates + the refit) and per XLA flag
variant, in a fresh subprocess each (flags must be set before JAX starts; the persistent cache is
off): ``lower_s`` (Python tracing + lowering to StableHLO), ``compile_s`` (XLA), the count of MuJoCo
physics-step subgraphs traced into the program, and ``ratio`` (the two-space program's lower +
compile over plain PI²'s, same variant). Variants (``VARIANTS``): XLA's defaults, GPU autotuning off
(``--xla_gpu_autotune_level=0``), and command buffers off; on a CPU only the defaults apply.
Writes ``compile_time.json`` and ``compile_time.md``.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {
    "default": "",
    "autotune0": "--xla_gpu_autotune_level=0",
    "no_command_buffer": "--xla_gpu_enable_command_buffer=",
}
PROGRAMS = {"plain PI²": ["pi2.n_updates=20"], "two-space phase": ["pi2.n_updates=40", "twospace.n_phases=2"]}


def measure(robot: str, overrides: list[str]) -> dict:
    """In this process: lower and compile one program; count the physics steps traced into it."""
    import jax
    import jax.numpy as jnp

    from twospace_jax import batch, programs
    from twospace_jax import config as config_lib
    from twospace_jax import problem as problem_lib
    from twospace_jax.sim import mjx as mjx_sim

    jax.config.update("jax_enable_compilation_cache", False)
    traced = []
    step = mjx_sim.mjx.step
    mjx_sim.mjx.step = lambda *a, **k: traced.append(1) or step(*a, **k)
    cfg = config_lib.load_config(ROOT / "configs" / f"{robot}.yaml", ["sim.backend=mjx", *overrides])
    problem = problem_lib.prepare(cfg)
    args = (batch.stack(problem.hyper, 1), problem.model, programs.initial_state(problem, batch.seed_keys(0, 1)),
            jnp.asarray(True))
    t0 = time.perf_counter()
    program = programs.batched_iteration(problem.spec, problem.refit, cfg.twospace.updates_per_phase(cfg.pi2))
    lowered = program.lower(*args)
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    return {"lower_s": t1 - t0, "compile_s": t2 - t1, "physics_step_subgraphs": len(traced),
            "device": jax.devices()[0].device_kind}


def in_subprocess(robot: str, program: str, variant: str) -> dict:
    env = {**os.environ, "XLA_FLAGS": " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), VARIANTS[variant]) if f)}
    out = subprocess.run([sys.executable, __file__, "--child", robot, program], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--robot", default="nao")
    parser.add_argument("--variants", default=None, help=f"comma-separated of {', '.join(VARIANTS)} (GPU: all)")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.child[0], PROGRAMS[args.child[1]])))
        return 0
    import jax

    gpu = jax.default_backend() == "gpu"
    variants = args.variants.split(",") if args.variants else (list(VARIANTS) if gpu else ["default"])
    rows = []
    for variant in variants:
        per = {}
        for program in PROGRAMS:
            per[program] = in_subprocess(args.robot, program, variant)
            rows.append({"variant": variant, "xla_flags": VARIANTS[variant], "program": program, **per[program]})
            print(rows[-1], flush=True)
        total = {p: r["lower_s"] + r["compile_s"] for p, r in per.items()}
        rows[-1]["ratio"] = total["two-space phase"] / total["plain PI²"]
        write_report(args.out, "compile_time", rows, {"robot": args.robot, "backend": "mjx", "runs": 1,
                                                      "updates per program": 20})
    return 0


if __name__ == "__main__":
    sys.exit(main())
