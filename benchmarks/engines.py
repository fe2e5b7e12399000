"""MuJoCo C inside the program against MJX and against bare ``mujoco.rollout``, per model, in one run.

    python benchmarks/engines.py --out bench_out [--models scara,nao,pusher,franka_kitchen] [--updates 20]
    python benchmarks/engines.py --out bench_out --quick   # the suite's size: SCARA, 2 updates, no process rows

Rows per model (one PI² update = R noisy roll-outs + the noise-free mean, N x S physics steps each):
* ``bare mujoco.rollout``: MuJoCo C's own batched roll-out of the same model and as many roll-outs,
  with open-loop PD commands, on 1 thread and on every core: the floor;
* ``tsjax mujoco``: the learning program with ``sim.backend: mujoco`` (``sim.threads`` 1 and 0 = every
  core), its ms per update timed on the compiled program (best of ``--repeats`` calls of
  ``--updates`` updates), its compile time with the persistent cache off: at -O0, as a run of at
  most ``programs.HOST_O0_UPDATES`` run-updates compiles it, and at XLA's default level, as a longer
  run (and every run before that choice) does;
* ``tsjax mjx``: the same with ``sim.backend: mjx``.
``ratio`` is ms per update over bare ``mujoco.rollout`` at the same thread count (goal: <= 1.5 for
tsjax mujoco at the default level). Then whole processes: the README's quick start (``tsjax run configs/scara.yaml``)
cold (an empty compilation cache and HOME) and warm, and a 50-update run of gymnasium's pusher
from an empty cache (goals: <= 5 s and <= 8 s on a 2-core CPU). The host's load average is in the
report: compare rows of one report only.
"""

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import yaml
from mujoco import rollout as mj_rollout

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import best_time, write_report  # noqa: E402

from twospace_jax import batch, programs  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402
from twospace_jax import robot as robot_lib  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PUSHER_TASK = {"joints": ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint",
                          "r_elbow_flex_joint", "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint"],
               "start": [0.0, 0.0, 0.0, -0.5, 0.0, -0.5, 0.0], "goal": [0.8, 0.6, 0.5, -1.2, 0.5, -0.3, 0.5],
               "via": {"point": [0.2, 0.9, -0.3, -1.6, -0.4, -0.8, 0.2]}}
FRANKA_TASK = {"joints": [f"robot:panda0_joint{i}" for i in range(1, 8)],
               "start": [0.0, -1.2, 0.0, -2.6, 0.0, 1.4, 0.0], "goal": [0.6, -1.1, 0.2, -2.5, 0.4, 1.5, 0.6],
               "via": {"point": [0.3, -0.9, -0.2, -2.2, 0.2, 1.6, 0.4]}}


def _asset(package: str, *parts: str) -> Path | None:
    spec = importlib.util.find_spec(package)
    return None if spec is None else Path(spec.submodule_search_locations[0]).joinpath(*parts)


def configs(folder: Path) -> dict[str, Path]:
    """model name -> config file (third-party models written into ``folder``; missing packages left out)."""
    out = {"scara": ROOT / "configs" / "scara.yaml", "nao": ROOT / "configs" / "nao.yaml"}
    third_party = {
        "pusher": (_asset("gymnasium", "envs", "mujoco", "assets", "pusher.xml"), PUSHER_TASK),
        "franka_kitchen": (_asset("gymnasium_robotics", "envs", "assets", "kitchen_franka", "kitchen_assets",
                                  "kitchen_env_model.xml"), FRANKA_TASK),
    }
    for name, (model, task) in third_party.items():
        if model is not None and model.is_file():
            path = folder / f"{name}.yaml"
            path.write_text(yaml.safe_dump({"robot": {"model": str(model)}, "sim": {"backend": "auto"},
                                            "demo": {"kind": "minimum_jerk"}, "task": task}))
            out[name] = path
    return out


def bare(cfg, threads: int, repeats: int) -> float:
    """ms of one update's roll-outs in bare ``mujoco.rollout``: R + 1 roll-outs of the same model,
    N x S physics steps, open-loop PD commands along a straight line from start to goal."""
    model = robot_lib.build(cfg)
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    n_phys = cfg.dmp.n_steps * robot_lib.n_substeps(cfg)
    index = robot_lib.joint_indices(robot, cfg.task.joints)
    hold = robot_lib.held(robot, cfg.task.hold)
    line = np.linspace(0.0, 1.0, n_phys)[:, None]
    q_ref = np.repeat(hold[None], n_phys, axis=0)
    q_ref[:, index] = np.asarray(cfg.task.start) + line * (np.asarray(cfg.task.goal) - np.asarray(cfg.task.start))
    kp = -model.actuator_biasprm[:, 1]
    control = np.repeat((kp * q_ref)[None], cfg.pi2.n_rollouts + 1, axis=0)
    data = mujoco.MjData(model)
    data.qpos[:] = robot_lib.qpos(robot, model, robot_lib.start_pose(cfg))
    state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    pool = mj_rollout.Rollout(nthread=threads if threads > 1 else 0)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    best = float("inf")
    for _ in range(repeats + 1):  # the first call warms the pool
        t0 = time.perf_counter()
        pool.rollout(model, datas, state[None], control)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def program(cfg, updates: int, repeats: int, options: dict | None = None) -> tuple[float, float]:
    """(compile s, ms per update) of the learning program of ``cfg`` (plain PI², ``updates`` a call),
    compiled as a run compiles it, or with the XLA ``options`` given."""
    problem = problem_lib.prepare(cfg)
    hyper = batch.stack(problem.hyper, 1)
    state = programs.initial_state(problem, batch.seed_keys(0, 1))
    args = (hyper, problem.model, state, jnp.asarray(False))
    jitted = (programs.batched_iteration(problem.spec, None, updates) if options is None else
              jax.jit(batch.iteration(problem.spec, None, updates), compiler_options=options))
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return compile_s, 1e3 * best_time(lambda: compiled(*args), repeats) / updates


def process(argv: list[str], home: Path, cache: Path) -> float:
    """Wall seconds of one ``tsjax`` process (``python -m twospace_jax.cli``) with its own HOME and cache."""
    env = {**{k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "TSJAX_"))},
           "HOME": str(home), "TSJAX_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "twospace_jax.cli", *argv], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{argv}: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    return wall


def processes(folder: Path, models: dict[str, Path], repeats: int) -> list[dict]:
    """The quick start cold and warm, and pusher's 50 updates cold, as processes (medians)."""
    rows = []
    cases = [("quick start: tsjax run configs/scara.yaml", ["run", str(ROOT / "configs" / "scara.yaml")])]
    if "pusher" in models:
        cases.append(("pusher, 50 updates (sim.backend: auto)", ["run", str(models["pusher"]), "--set",
                                                                  "pi2.n_updates=50"]))
    for name, argv in cases:
        cold, warm = [], []
        for i in range(repeats):
            run = folder / f"proc{len(rows)}_{i}"
            cold.append(process(argv + ["--out", str(run / "cold"), "--quiet"], run / "home", run / "cache"))
            warm.append(process(argv + ["--out", str(run / "warm"), "--quiet"], run / "home", run / "cache"))
        rows.append({"model": name, "engine": "process", "cold_s": statistics.median(cold),
                     "warm_s": statistics.median(warm), "runs": repeats})
    return rows


def measure(name: str, path: Path, updates: int, repeats: int, mjx: bool) -> list[dict]:
    rows = []
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    base = config_lib.load_config(path, ["twospace.n_phases=1", f"pi2.n_updates={updates}"])
    steps = base.dmp.n_steps * robot_lib.n_substeps(base)
    floor = {}
    for threads in sorted({1, cores}):
        floor[threads] = bare(base, threads, repeats)
        rows.append({"model": name, "engine": "bare mujoco.rollout", "threads": threads, "physics_steps": steps,
                     "ms_per_update": floor[threads]})
    for threads in sorted({1, cores}):
        cfg = config_lib.load_config(path, ["twospace.n_phases=1", f"pi2.n_updates={updates}", "sim.backend=mujoco",
                                            f"sim.threads={threads}"])
        compile_s, ms = program(cfg, updates, repeats)
        rows.append({"model": name, "engine": "tsjax mujoco, -O0 (runs of few updates)", "threads": threads,
                     "physics_steps": steps, "compile_s": compile_s, "ms_per_update": ms, "ratio": ms / floor[threads]})
        # XLA's default level: a run of more than programs.HOST_O0_UPDATES run-updates (and every run before).
        compile_s, ms = program(cfg, updates, repeats, programs.compiler_options())
        rows.append({"model": name, "engine": "tsjax mujoco, default -O (long runs)", "threads": threads,
                     "physics_steps": steps, "compile_s": compile_s, "ms_per_update": ms,
                     "ratio": ms / floor[threads]})
    if mjx:
        cfg = config_lib.load_config(path, ["twospace.n_phases=1", f"pi2.n_updates={updates}", "sim.backend=mjx"])
        compile_s, ms = program(cfg, updates, max(1, repeats // 2))
        rows.append({"model": name, "engine": "tsjax mjx", "threads": cores, "physics_steps": steps,
                     "compile_s": compile_s, "ms_per_update": ms, "ratio": ms / floor[cores]})
    for row in rows:
        print(row, flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--models", default="scara,nao,pusher,franka_kitchen",
                        help="comma-separated; third-party models whose package is missing are left out")
    parser.add_argument("--updates", type=int, default=20, help="updates per timed call")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls (best) and processes (median)")
    parser.add_argument("--no-mjx", action="store_true", help="leave out the MJX rows (slow to compile on a CPU)")
    parser.add_argument("--no-processes", action="store_true", help="leave out the whole-process rows")
    parser.add_argument("--quick", action="store_true",
                        help="the suite's size: SCARA, 2 updates, 1 repeat, no MJX or process rows")
    args = parser.parse_args(argv)
    if args.quick:
        args.models, args.updates, args.repeats, args.no_mjx, args.no_processes = "scara", 2, 1, True, True
    jax.config.update("jax_enable_compilation_cache", False)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        available = configs(folder)
        wanted = [m.strip() for m in args.models.split(",") if m.strip()]
        unknown = [m for m in wanted if m not in ("scara", "nao", "pusher", "franka_kitchen")]
        if unknown:
            parser.error(f"--models: unknown {unknown}; expected scara, nao, pusher, franka_kitchen")
        rows = [row for m in wanted if m in available
                for row in measure(m, available[m], args.updates, args.repeats, not args.no_mjx)]
        if not args.no_processes:
            rows += processes(folder, available, max(1, min(args.repeats, 3)))
    meta = {"updates_per_call": args.updates, "repeats": args.repeats, "load_average": os.getloadavg(),
            "goal": "tsjax mujoco <= 1.5x bare mujoco.rollout at the same threads; quick start cold <= 5 s; "
                    "pusher 50 updates cold <= 8 s (2-core CPU)"}
    for path in write_report(args.out, "engines", rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
