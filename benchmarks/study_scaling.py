"""A study as ONE program against the same runs one after another, and against plain NumPy.

    python benchmarks/study_scaling.py [--out DIR] [--quick] [--backend auto|kinematic|mjx]
        [--settings 1,4,16,64] [--seeds 1] [--updates 100] [--sequential-max 3] [--numpy-max 2]
        [--processes N]

A study is S settings (noise values, log-spaced over [5, 50]) x ``--seeds`` seeds of the NAO
via-point task (configs/nao.yaml), every run ``--updates`` PI² updates of R roll-outs. For each S:

* ``one program``: ``sweeps.run`` = ONE ``runner.run_many`` of all S x seeds runs (compile and
  run timed apart; the noise is traced, so one compilation serves the study);
* ``sequential``: the same runs as single ``runner.run`` calls one after another. Each call
  compiles its own program (``run_many`` lowers and compiles per call; no persistent compilation
  cache here), so a sequential study pays compile + run per run. Measured on ``--sequential-max``
  runs and extrapolated linearly to S x seeds (the per-run cost does not depend on S); the table
  gives the compile and run parts apart, so a reader who assumes a warm cache can use run only;
* ``numpy``: the straightforward NumPy PI² loop: ``tests/reference.py``'s ``learn`` (kinematic),
  or for ``mjx`` the same loop with MuJoCo C roll-outs (``mujoco.rollout``, one MjData per
  thread, every CPU core) tracking the NumPy DMP with the same PD actuators. One process; runs
  one after another, measured on ``--numpy-max`` runs and extrapolated (an ideal all-core
  process pool would divide it by at most the core count — given as ``numpy_all_cores_s``).

With several devices the largest study also runs on 1 device and on all (``TSJAX_DEVICES``, read
by ``sharding.mesh``): throughput in runs x updates per second of run time.

``--processes N`` starts N processes of this script on this machine as one job (what
``cluster.initialize`` reads: JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID), so the
one program spans every process's devices (on CPU: ``XLA_FLAGS=--xla_force_host_platform_device_count=K``
gives each K); under ``srun`` or with those variables set, every task runs the script itself and
``--processes`` is not needed. Process 0 prints and writes the report.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import socket
import subprocess
import sys
import time

import jax
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))  # the NumPy reference: tests/reference.py

import reference  # noqa: E402
from report import write_report  # noqa: E402

from twospace_jax import cluster, runner, sharding, summary, sweeps, types  # noqa: E402
from twospace_jax import config as config_lib  # noqa: E402
from twospace_jax import problem as problem_lib  # noqa: E402
from twospace_jax import robot as robot_lib  # noqa: E402

CONFIG = ROOT / "configs" / "nao.yaml"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="results/study_scaling")
    p.add_argument("--backend", choices=("auto", "kinematic", "mjx"), default="auto",
                   help="auto: mjx on GPU, kinematic on CPU")
    p.add_argument("--settings", default=None, help="study sizes S (default CPU 1,4,16,64; GPU 1,10,100)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per setting (default CPU 1, GPU 10)")
    p.add_argument("--updates", type=int, default=100)
    p.add_argument("--sequential-max", type=int, default=3, help="single runs measured (rest extrapolated)")
    p.add_argument("--numpy-max", type=int, default=2, help="NumPy runs measured (rest extrapolated)")
    p.add_argument("--max-batch", type=int, default=None, help="runner's max_batch for the one program")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--quick", action="store_true", help="S = 1, 4; 10 updates; 1 run each measured")
    p.add_argument("--processes", type=int, default=1, help="processes of one job on this machine")
    args = p.parse_args(argv)
    cluster.initialize()  # before any JAX computation: a job's processes (and srun's tasks) join here
    gpu = jax.default_backend() != "cpu"
    if args.backend == "auto":
        args.backend = "mjx" if gpu else "kinematic"
    if args.seeds is None:
        args.seeds = 10 if gpu else 1
    if args.quick:
        args.settings = "1,4" if args.settings is None else args.settings
        args.updates, args.sequential_max, args.numpy_max = 10, 1, 1
    if args.settings is None:
        args.settings = "1,10,100" if gpu else "1,4,16,64"
    args.settings = [int(s) for s in args.settings.split(",")]
    return args


def overrides(args) -> list[str]:
    return [f"sim.backend={args.backend}", f"pi2.n_updates={args.updates}", *args.overrides]


def noise_grid(n: int) -> sweeps.Grid:
    values = np.geomspace(5.0, 50.0, n) if n > 1 else np.array([20.0])
    return sweeps.parse_grid("pi2.noise=" + ",".join(f"{v:.6g}" for v in values))


def one_program(args, n_settings: int, model, n_devices: int | None = None) -> dict:
    """S settings x seeds as one run_many; compile and run apart."""
    grid = noise_grid(n_settings)
    _, settings, cfgs = sweeps.configs(CONFIG, [grid], overrides(args))
    t0 = time.perf_counter()
    problems = [problem_lib.prepare(c, model=model) for c in cfgs]
    prepare_s = time.perf_counter() - t0
    old = os.environ.get(sharding.DEVICES_ENV)
    if n_devices is not None:
        os.environ[sharding.DEVICES_ENV] = str(n_devices)
    try:
        results = runner.run_many(problems, seeds=args.seeds, max_batch=args.max_batch)
    finally:
        if old is None:
            os.environ.pop(sharding.DEVICES_ENV, None)
        else:
            os.environ[sharding.DEVICES_ENV] = old
    s = results[0].summary
    finals = np.array([x["final_cost"] for r in results for x in summary.per_seed(r)])
    return {"prepare_s": prepare_s, "compile_s": s["compile_time_s"], "run_s": s["run_time_s"],
            "wall_s": s["wall_time_s"], "mean_final_cost": float(np.mean(finals)), "cfgs": cfgs}


def sequential(args, cfgs, model, n_measure: int) -> dict:
    """Single runner.run calls one after another (each compiles): per-run compile and run."""
    compile_s, run_s = [], []
    for cfg in cfgs[:n_measure]:
        problem = problem_lib.prepare(cfg, model=model)
        result = runner.run(cfg, seeds=1, problem=problem)
        compile_s.append(result.summary["compile_time_s"])
        run_s.append(result.summary["run_time_s"])
    return {"compile_per_run_s": float(np.mean(compile_s)), "run_per_run_s": float(np.mean(run_s)),
            "measured": len(compile_s)}


# --------------------------------------------------------------------------------------------
# NumPy baselines.


def _numpy_task(problem: problem_lib.Problem) -> tuple[np.ndarray, dict]:
    hyper, spec = problem.hyper.task, problem.spec.task
    s = np.arange(spec.dmp.n_steps) / spec.dmp.n_steps  # the reference's linear phase
    feats = reference.features(*(np.asarray(a, float) for a in problem.basis), s, spec.dmp.forcing)
    task = {
        "start": np.asarray(hyper.start, float), "goal": np.asarray(hyper.targets.goal, float),
        "via_point": np.asarray(hyper.targets.via_points[0], float),
        "via_step": int(np.argmax(np.asarray(hyper.targets.via_steps[0]))),
        "weights": {k: float(getattr(hyper.cost_weights, k)) for k in ("acc", "force", "via", "terminal")},
    }
    return feats, task


class MujocoTracker:
    """PD tracking of NumPy DMP references with MuJoCo C roll-outs on every core (mjx's twin)."""

    def __init__(self, cfg: config_lib.Config, spec: types.TaskSpec, n_batch: int):
        import mujoco

        self.mujoco = mujoco
        self.model = robot_lib.build(cfg)
        self.kp, self.kd = robot_lib.pd_gains(robot_lib.spec(cfg.robot, cfg.base_dir), cfg.sim.kp, cfg.sim.kd,
                                              robot_lib.start_pose(cfg))
        self.spec, self.n_sub = spec, robot_lib.n_substeps(cfg)
        self.idx = np.asarray(spec.sim.joint_index)
        self.lo, self.hi = (np.asarray(r) for r in zip(*spec.sim.ranges))
        self.nthread = os.cpu_count()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.n_state = mujoco.mj_stateSize(self.model, self.state_spec)
        self.out = np.empty((n_batch, spec.dmp.n_steps * self.n_sub, self.n_state))

    def __call__(self, start, x, xd):
        """x, xd: DMP references [B, N, D] -> simulated q, qd, qdd of the learned joints [B, N, D]."""
        mj, m = self.mujoco, self.model
        batch, n_steps, _ = x.shape
        q_ref = np.zeros((batch, n_steps, m.nu))
        qd_ref = np.zeros((batch, n_steps, m.nu))
        q_ref[..., self.idx] = np.clip(x, self.lo, self.hi)
        qd_ref[..., self.idx] = xd
        q0 = np.zeros(m.nq)
        q0[self.idx] = start
        u = self.kp * q_ref + self.kd * qd_ref  # [B, N, J], first-order hold over the substeps
        u_prev = np.concatenate([np.broadcast_to(self.kp * q0, (batch, 1, m.nu)), u[:, :-1]], axis=1)
        frac = np.arange(self.n_sub) / self.n_sub
        ctrl = (u_prev[:, :, None] + frac[None, None, :, None] * (u - u_prev)[:, :, None]).reshape(batch, -1, m.nu)
        data = mj.MjData(m)
        data.qpos[:] = q0
        state0 = np.empty(self.n_state)
        mj.mj_getState(m, data, state0, self.state_spec)
        mj.rollout.rollout(m, self.datas, np.tile(state0, (batch, 1)), ctrl, state=self.out[:batch],
                           persistent_pool=True)
        rec = self.out[:batch, self.n_sub - 1 :: self.n_sub]  # after each DMP step
        q = rec[..., 1 : 1 + m.nq][..., self.idx]
        qd = rec[..., 1 + m.nq : 1 + m.nq + m.nv][..., self.idx]
        dt = self.spec.dmp.dt
        qdd = np.diff(np.concatenate([np.zeros_like(qd[:, :1]), qd], axis=1), axis=1) / dt
        return q, qd, qdd


def numpy_mujoco_learn(rng, problem, tracker, n_updates, n_rollouts, noise, decay, h):
    """reference.learn's loop with MuJoCo C roll-outs of all R + 1 policies of an update at once."""
    import mujoco.rollout  # noqa: F401

    feats, task = _numpy_task(problem)
    mean = np.asarray(problem.weights, float)
    sigma, history = noise, []
    dt = problem.spec.task.dmp.dt
    for _ in range(n_updates):
        eps = sigma * rng.standard_normal((n_rollouts,) + mean.shape)
        policies = np.concatenate([mean[None], mean + eps])
        trajs = [reference.rollout(feats, w, task["start"], task["goal"], dt=dt) for w in policies]
        q, qd, qdd = tracker(task["start"], np.stack([t["x"] for t in trajs]), np.stack([t["xd"] for t in trajs]))
        costs = np.stack([reference.step_costs({"x": q[r], "xd": qd[r], "xdd": qdd[r], "forcing": trajs[r]["forcing"]},
                                               task["goal"], task["via_point"], task["via_step"], task["weights"])
                          for r in range(len(policies))])
        history.append(costs[0].sum())
        mean = reference.pi2_update(mean, eps, costs[1:], feats, h)
        sigma *= decay
    return mean, np.array(history)


def numpy_baseline(args, cfgs, n_measure: int) -> dict:
    times, finals = [], []
    tracker = None
    for i, cfg in enumerate(cfgs[:n_measure]):
        problem = problem_lib.prepare(cfg, model=None)  # the NumPy loop needs no MJX model
        p = cfg.pi2
        rng = np.random.default_rng(i)
        t0 = time.perf_counter()
        if args.backend == "kinematic":
            feats, task = _numpy_task(problem)
            _, history = reference.learn(rng, np.asarray(problem.weights, float), feats, task, n_updates=args.updates,
                            n_rollouts=p.n_rollouts, noise=p.noise, decay=p.decay, dt=cfg.dmp.dt, h=p.temperature)
        else:
            tracker = tracker or MujocoTracker(cfg, problem.spec.task, p.n_rollouts + 1)
            _, history = numpy_mujoco_learn(rng, problem, tracker, args.updates, p.n_rollouts, p.noise, p.decay, p.temperature)
        times.append(time.perf_counter() - t0)
        finals.append(float(history[-1]))
    # The cost of the mean before the last update: a sanity check that it learns the same task.
    return {"per_run_s": float(np.mean(times)), "measured": len(times), "last_cost_mean": float(np.mean(finals))}


# --------------------------------------------------------------------------------------------


def launch(argv: list[str], n_processes: int) -> int:
    """Run this script as a job of ``n_processes`` processes on localhost; the worst exit code."""
    with socket.socket() as s:  # a free port for the coordinator (process 0)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    job = {cluster.COORDINATOR: f"127.0.0.1:{port}", cluster.N_PROCESSES: str(n_processes)}
    processes = [subprocess.Popen([sys.executable, __file__, *argv],
                                  env={**os.environ, **job, cluster.PROCESS_ID: str(i)})
                 for i in range(n_processes)]
    return max(p.wait() for p in processes)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument("--processes", type=int, default=1)
    n_processes = first.parse_known_args(argv)[0].processes
    if n_processes > 1 and not os.environ.get(cluster.COORDINATOR):  # not yet a process of the job
        return launch(argv, n_processes)
    args = parse_args(argv)
    say = lambda msg: print(msg, flush=True) if cluster.is_writer() else None  # noqa: E731
    n_dev = jax.device_count()
    say(f"study scaling on {summary.device_name()} ({args.backend}): S = {args.settings} x {args.seeds} seed(s), "
        f"{args.updates} updates")
    first = config_lib.load_config(CONFIG, overrides(args))
    model = problem_lib.prepare(first).model  # one MJX model for everything (None: kinematic)

    big = one_program(args, max(args.settings), model)  # also gives the configs of every study
    cfgs = big.pop("cfgs")
    seq = sequential(args, cfgs, model, args.sequential_max)
    say(f"sequential single run: compile {seq['compile_per_run_s']:.2f} s + run {seq['run_per_run_s']:.3f} s "
        f"(mean of {seq['measured']})")
    npy = numpy_baseline(args, cfgs, args.numpy_max)
    say(f"NumPy{' + MuJoCo C' if args.backend == 'mjx' else ''} run: {npy['per_run_s']:.2f} s (mean of {npy['measured']})")

    rows = []
    for n in args.settings:
        one = big if n == max(args.settings) else one_program(args, n, model)
        one.pop("cfgs", None)
        runs = n * args.seeds
        one_total = one["compile_s"] + one["run_s"]
        seq_compile = seq["compile_per_run_s"] * runs
        seq_run = seq["run_per_run_s"] * runs
        numpy_s = npy["per_run_s"] * runs
        rows.append({
            "settings": n, "seeds": args.seeds, "runs": runs,
            "one_compile_s": one["compile_s"], "one_run_s": one["run_s"], "one_total_s": one_total,
            "seq_compile_s": seq_compile, "seq_run_s": seq_run, "seq_total_s": seq_compile + seq_run,
            "seq_measured_runs": min(seq["measured"], runs),
            "speedup_vs_seq_total": (seq_compile + seq_run) / one_total,
            "speedup_vs_seq_run_only": seq_run / one["run_s"],
            "numpy_s": numpy_s, "numpy_all_cores_s": numpy_s / (os.cpu_count() or 1),
            "numpy_measured_runs": min(npy["measured"], runs),
            "speedup_vs_numpy": numpy_s / one_total,
            "runs_x_updates_per_s": runs * args.updates / one["run_s"],
            "mean_final_cost": one["mean_final_cost"],
        })
        say(f"S={n:5d} ({runs} runs): one program {one['compile_s']:.1f} s compile + {one['run_s']:.2f} s run; "
            f"sequential {seq_compile + seq_run:.1f} s ({rows[-1]['speedup_vs_seq_total']:.1f}x); "
            f"NumPy {numpy_s:.1f} s ({rows[-1]['speedup_vs_numpy']:.1f}x)")

    devices = []
    if n_dev > 1 and jax.process_count() == 1:  # TSJAX_DEVICES=1 would leave other processes no device
        n = max(args.settings)
        for count in (1, n_dev):
            one = one_program(args, n, model, n_devices=count)
            devices.append({"devices": count, "runs": n * args.seeds, "compile_s": one["compile_s"], "run_s": one["run_s"],
                            "runs_x_updates_per_s": n * args.seeds * args.updates / one["run_s"]})
            say(f"{count} device(s): compile {one['compile_s']:.1f} s, run {one['run_s']:.2f} s")
        devices[-1]["speedup_vs_1_device"] = devices[0]["run_s"] / devices[-1]["run_s"]

    meta = {"config": "configs/nao.yaml", "backend": args.backend, "updates": args.updates,
            "rollouts": first.pi2.n_rollouts, "seeds": args.seeds, "device": summary.device_name(),
            "sequential": (f"runner.run per run, each compiling (no persistent cache); measured on "
                           f"{seq['measured']} run(s), extrapolated linearly"),
            "numpy": ("tests/reference.py learn (kinematic)" if args.backend == "kinematic" else
                      f"reference PI² loop + mujoco.rollout on {os.cpu_count()} threads")
                     + f"; one process, measured on {npy['measured']} run(s), extrapolated linearly",
            "sequential_per_run": seq, "numpy_per_run": npy, "devices": devices, "overrides": args.overrides,
            "processes": jax.process_count()}
    if not cluster.is_writer():
        return 0
    json_path, md_path = write_report(args.out, "study_scaling", rows, meta)
    if devices:
        from report import markdown_table

        md_path.write_text(md_path.read_text() + "\n## 1 device vs all\n\n" + markdown_table(devices))
    say(md_path.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
