"""Roll-out throughput: our batched MJX roll-out vs bare MJX stepping vs MuJoCo C threads.

    python benchmarks/throughput.py --robot nao --batches 16,64,256 --steps 100 --substeps 5 \\
        --out results/throughput [--quick]

For each batch size B (roll-outs of ``steps`` DMP steps, each ``substeps`` physics steps):

* ``ours``: ``jax.jit(jax.vmap(twospace_jax.sim.mjx.rollout))`` on the robot's task (NAO: the
  paper's joint-space task, min-jerk from start to goal plus smooth per-roll-out noise, the
  unlearned joints at 0), returning q, qd, qdd and the end-effector site per DMP step;
* ``mjx_bare``: ``jax.jit`` of ``lax.scan(vmap(mjx.step))`` over the same physics steps with the
  same model and the same pre-computed controls, returning only the final state;
* ``mujoco_c``: ``mujoco.rollout.rollout`` with one MjData per thread, ``nthread = os.cpu_count()``,
  the same controls (run in chunks so that its full-state output stays under ~0.5 GB).

Compilation (``.lower().compile()``) is timed separately from the steady state (best of
``--repeats`` calls, each ended by ``block_until_ready``). A PI²-scale call of 10 roll-outs is
always added. Host code only: the library functions stay unjitted.
"""

from __future__ import annotations

import argparse
import functools
import os
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from mujoco import mjx

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from report import best_time, write_report  # noqa: E402

from twospace_jax import robot  # noqa: E402
from twospace_jax.sim import mjx as sim_mjx  # noqa: E402

# The paper's NAO task (DESIGN §3): learned joints and their start / goal [rad].
NAO_LEARNED = ("RShoulderRoll", "RElbowYaw", "RElbowRoll")
NAO_START = (0.0705, -0.8054, 1.1137)
NAO_GOAL = (-0.15, 0.70, 1.46)
PI2_ROLLOUTS = 10

GPU_BATCHES = (16, 64, 256, 1024, 4096, 16384, 65536, 131072)
CPU_BATCHES = (16, 64, 256, 1024)
QUICK_BATCHES = (2, 8)


def task(spec: robot.RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal of all J joints: the paper's task for NAO, 20 % -> 80 % of the ranges else."""
    if spec.name == "nao":
        q0, q1 = np.zeros(spec.n_joints), np.zeros(spec.n_joints)
        idx = list(robot.joint_indices(spec, NAO_LEARNED))
        q0[idx], q1[idx] = NAO_START, NAO_GOAL
        return q0, q1
    lo, hi = spec.lower(), spec.upper()
    return lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo)


def references(key, spec, q0, q1, batch, n_steps, dt, sigma=0.05, n_bumps=10):
    """[B, N, J] position and velocity references: min-jerk plus smooth Gaussian-bump noise
    (what a PI² update's noisy roll-outs look like), clipped to the joint ranges."""
    s = jnp.arange(1, n_steps + 1) / n_steps
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    base = q0 + blend[:, None] * (q1 - q0)
    centres = jnp.linspace(0, 1, n_bumps)
    bumps = jnp.exp(-0.5 * ((s[:, None] - centres) * n_bumps) ** 2) * s[:, None]  # [N, K]
    eps = sigma * jax.random.normal(key, (batch, n_bumps, spec.n_joints))
    q_ref = base + jnp.einsum("nk,bkj->bnj", bumps, eps)
    q_ref = jnp.clip(q_ref, spec.lower(), spec.upper())
    qd_ref = jnp.gradient(q_ref, dt, axis=1)
    return q_ref, qd_ref


def compile_timed(jitted, *args):
    start = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - start


def memory_per_rollout(compiled, batch):
    """Bytes per roll-out from XLA's memory analysis (temporaries + outputs + arguments) / B."""
    try:
        mem = compiled.memory_analysis()
        total = mem.temp_size_in_bytes + mem.output_size_in_bytes + mem.argument_size_in_bytes
        return total / batch
    except Exception:  # not every backend reports it
        return None


def device_peak_bytes():
    try:
        stats = jax.devices()[0].memory_stats()
        return None if stats is None else stats.get("peak_bytes_in_use")
    except Exception:
        return None


def ours(model, q0, q_ref, qd_ref, kp, kd, n_substeps, repeats, options):
    batched = jax.vmap(
        functools.partial(sim_mjx.rollout, n_substeps=n_substeps),
        in_axes=(None, None, 0, 0, None, None),
    )
    jitted = jax.jit(batched, compiler_options=options)
    compiled, t_compile = compile_timed(jitted, model, q0, q_ref, qd_ref, kp, kd)
    jax.block_until_ready(compiled(model, q0, q_ref, qd_ref, kp, kd))  # warm-up
    t_run = best_time(lambda: compiled(model, q0, q_ref, qd_ref, kp, kd), repeats)
    return t_compile, t_run, memory_per_rollout(compiled, q_ref.shape[0])


def _bare_scan(model, data, controls):
    """[T, B, J] controls through vmap(mjx.step): the MJX floor, no bookkeeping."""
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    def body(d, u):
        return step(model, d.replace(ctrl=u)), None

    data, _ = jax.lax.scan(body, data, controls)
    return data.qpos, data.qvel


def mjx_bare(model, q0, controls_btj, repeats, options):
    batch = controls_btj.shape[0]
    data = jax.vmap(lambda q: mjx.make_data(model).replace(qpos=q))(
        jnp.broadcast_to(q0, (batch, q0.shape[0]))
    )
    controls = jnp.swapaxes(controls_btj, 0, 1)  # [T, B, J]
    jitted = jax.jit(_bare_scan, compiler_options=options)
    compiled, t_compile = compile_timed(jitted, model, data, controls)
    jax.block_until_ready(compiled(model, data, controls))
    t_run = best_time(lambda: compiled(model, data, controls), repeats)
    return t_compile, t_run, memory_per_rollout(compiled, batch)


def mujoco_c(mj_model, q0, controls_btj, repeats, nthread):
    """MuJoCo's thread-pool roll-outs; chunks bound the (B, T, nstate) float64 output."""
    batch, n_phys, _ = controls_btj.shape
    data = mujoco.MjData(mj_model)
    data.qpos[:] = q0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(mj_model, spec))
    mujoco.mj_getState(mj_model, data, state0, spec)
    datas = [mujoco.MjData(mj_model) for _ in range(nthread)]
    chunk = int(max(1, min(batch, 5e8 // (n_phys * state0.size * 8))))
    initial = np.tile(state0, (chunk, 1))
    out = np.empty((chunk, n_phys, state0.size))
    controls = np.asarray(controls_btj, dtype=np.float64)

    def run():
        for start in range(0, batch, chunk):
            ctrl = controls[start : start + chunk]
            n = ctrl.shape[0]
            mujoco.rollout.rollout(
                mj_model,
                datas,
                initial[:n],
                ctrl,
                state=out[:n],
                persistent_pool=True,
            )
        return out

    run()  # warm-up: starts the thread pool
    return 0.0, best_time(run, repeats), None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--robot", default="nao", choices=sorted(robot.ROBOTS))
    parser.add_argument("--batches", default=None, help="comma-separated batch sizes")
    parser.add_argument("--steps", type=int, default=100, help="DMP steps per roll-out")
    parser.add_argument("--substeps", type=int, default=5, help="physics steps per DMP step")
    parser.add_argument("--dt", type=float, default=0.05, help="DMP time step [s]")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--methods", default="ours,mjx_bare,mujoco_c")
    parser.add_argument("--out", default="results/throughput")
    parser.add_argument("--name", default=None, help="report name (default throughput_<robot>)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument(
        "--xla-defaults",
        action="store_true",
        help="jit without sim.mjx.compiler_options() (on CPU: keep XLA's new fusion emitters)",
    )
    args = parser.parse_args(argv)

    on_gpu = jax.default_backend() == "gpu"
    if args.quick:
        batches, args.steps, args.repeats = QUICK_BATCHES, min(args.steps, 10), 1
    elif args.batches:
        batches = tuple(int(b) for b in args.batches.split(","))
    else:
        batches = GPU_BATCHES if on_gpu else CPU_BATCHES
    batches = tuple(sorted(set(batches) | {PI2_ROLLOUTS}))
    methods = tuple(m.strip() for m in args.methods.split(","))
    unknown = set(methods) - {"ours", "mjx_bare", "mujoco_c"}
    if unknown:
        parser.error(f"unknown methods {sorted(unknown)}; valid: ours, mjx_bare, mujoco_c")
    nthread = os.cpu_count() or 1
    options = {} if args.xla_defaults else sim_mjx.compiler_options()

    spec = robot.spec(args.robot)
    timestep = args.dt / args.substeps
    mj_model = robot.mj_model(spec, timestep=timestep)
    model = sim_mjx.make_model(mj_model)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    kp = jnp.asarray(robot.gains(spec, spec.kp, "kp"), dtype)
    kd = jnp.asarray(robot.gains(spec, spec.kd, "kd"), dtype)
    start, goal = task(spec)
    q0 = jnp.asarray(start, dtype)
    n_phys = args.steps * args.substeps
    to_controls = jax.jit(
        jax.vmap(
            functools.partial(sim_mjx.controls, n_substeps=args.substeps),
            in_axes=(None, 0, 0, None, None),
        )
    )

    name = args.name or f"throughput_{args.robot}"
    rows = []
    for batch in batches:
        key = jax.random.key(batch)
        q_ref, qd_ref = references(key, spec, start, goal, batch, args.steps, args.dt)
        q_ref, qd_ref = q_ref.astype(dtype), qd_ref.astype(dtype)
        controls = to_controls(q0, q_ref, qd_ref, kp, kd).reshape(batch, n_phys, spec.n_joints)
        for method in methods:
            if method == "ours":
                t_compile, t_run, mem = ours(
                    model, q0, q_ref, qd_ref, kp, kd, args.substeps, args.repeats, options
                )
            elif method == "mjx_bare":
                t_compile, t_run, mem = mjx_bare(model, q0, controls, args.repeats, options)
            else:
                t_compile, t_run, mem = mujoco_c(
                    mj_model, np.asarray(start), controls, args.repeats, nthread
                )
            row = {
                "method": method,
                "batch": batch,
                "compile_s": t_compile,
                "run_s": t_run,
                "rollouts_per_s": batch / t_run,
                "physics_steps_per_s": batch * n_phys / t_run,
                "us_per_physics_step_per_rollout": 1e6 * t_run / (batch * n_phys),
                "bytes_per_rollout": mem,
            }
            if method == "mujoco_c":
                row["threads"] = nthread
            rows.append(row)
            print(
                f"{method:9s} B={batch:7d}  compile {t_compile:7.2f} s  run {t_run:9.4f} s  "
                f"{row['rollouts_per_s']:10.1f} roll-outs/s  {row['physics_steps_per_s']:.3g} steps/s",
                flush=True,
            )
        # After every batch size: a run cut short by a time limit still leaves its rows.
        json_path, md_path = write_report(args.out, name, rows, meta(args, timestep, n_phys, dtype, options))
    print(f"wrote {json_path} and {md_path}")
    return 0


def meta(args, timestep, n_phys, dtype, options) -> dict:
    return {
        "robot": args.robot,
        "dmp_steps": args.steps,
        "substeps": args.substeps,
        "dmp_dt_s": args.dt,
        "physics_timestep_s": timestep,
        "physics_steps_per_rollout": n_phys,
        "repeats": args.repeats,
        "dtype": str(np.dtype(dtype)),
        "quick": args.quick,
        "pi2_scale_batch": PI2_ROLLOUTS,
        "compiler_options": options,
        "device_peak_bytes": device_peak_bytes(),
        "note": "run_s is the best of `repeats` steady-state calls; compile_s is lower()+compile()",
    }


if __name__ == "__main__":
    raise SystemExit(main())
