"""Entry point of a run: host code that prepares a problem, jits one program and reports.

Everything that can fail on bad input (config, demonstration, robot) happens in :func:`prepare`,
before anything is compiled or written. :func:`run` then compiles ONE program — a vmapped
two-space iteration (a ``lax.scan`` of PI² updates plus the basis refit) over a batch of runs
(seeds) — times its compilation apart, and calls it once per phase (plain PI²: once per chunk of
updates, so progress can be shown), checkpointing as :class:`_Checkpoints` says. SIGINT and
SIGTERM stop it between two calls, saved (:class:`Interrupted`).
"""

import contextlib
import dataclasses
import functools
import platform
import signal
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import checkpoint as checkpoint_lib
from twospace_jax import config as config_lib
from twospace_jax import cost as cost_lib
from twospace_jax import demo as demo_lib
from twospace_jax import imitation, learner, memory, sharding, twospace
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.sim import mjx as mjx_sim


BASIS_FIELDS = basis_lib.Basis._fields


class Problem(NamedTuple):
    """Everything a run needs, validated and built on the host."""

    config: Config
    spec: problem_lib.Spec
    refit: twospace.RefitSpec | None  # None: plain PI² (one phase)
    hyper: problem_lib.Hyper
    model: Any  # MJX model, or None for a kinematic joint-space task
    basis: basis_lib.Basis
    weights: jax.Array  # imitated weights [D, M]
    lfd_rmse: float
    demo: np.ndarray  # demonstration on the DMP grid [N + 1, D]
    demo_time_scale: float = 1.0  # > 1: a demonstration shorter than the movement was stretched to T


class Plan(NamedTuple):
    """How the updates are cut into compiled calls."""

    n_calls: int
    length: int  # PI² updates per call
    refit_after: tuple[bool, ...]  # per call: is a refit accepted after it?
    phase_of_call: tuple[int, ...]


@dataclasses.dataclass
class Result:
    """What a run produced (host arrays), as written to the run directory."""

    config: Config
    metrics: dict[str, np.ndarray]  # per seed and update: [S, U] (components [S, U, 5]), phase [U]
    summary: dict
    trajectories: dict[str, np.ndarray]
    bases: dict[str, np.ndarray]
    policy: dict[str, np.ndarray]  # final weights and basis of every seed
    state: learner.RunState  # batched over seeds


_BUILD = object()  # prepare()'s default: build the model


def prepare(cfg: Config, model: Any = _BUILD) -> Problem:
    """Validate data files and build the problem: demo, initial basis, imitated weights, model.

    ``model``: reuse a model that :func:`make_model` built for an equal robot and simulation
    setting (a sweep's problems share one; ``mjx.put_model`` is slow); by default it is built here.
    A config of which one run cannot fit in memory is refused first (see :mod:`memory`).
    """
    memory.check_run(cfg)
    spec = problem_lib.spec_from_config(cfg)
    hyper = problem_lib.hyper_from_config(cfg)
    dmp_spec = spec.task.dmp
    scale = 1.0
    if cfg.demo.kind == "file":
        path = demo_lib.resolve(cfg.demo.file, cfg.base_dir)
        t, x = demo_lib.load(path, spec.task.n_dofs, dmp_spec.duration, 2 * dmp_spec.n_basis)
        demo_lib.check_ranges(path, x, cfg.task.joints, spec.task.sim.ranges)
        t, scale = demo_lib.fit_duration(t, dmp_spec.duration, dmp_spec.dt)
    else:
        t, x = demo_lib.minimum_jerk(cfg.task.start, cfg.task.goal, dmp_spec.duration, dmp_spec.n_steps + 1)
    demo = demo_lib.on_grid(t, x, dmp_spec.duration, dmp_spec.n_steps)
    basis = basis_lib.init(spec.task.n_dofs, dmp_spec.n_basis, dmp_spec.width_scale)
    weights, rmse = imitation.imitate(dmp_spec, basis, jnp.asarray(demo, problem_lib.float_dtype()), cfg.dmp.ridge)
    if model is _BUILD:
        model = make_model(cfg, spec)
    return Problem(cfg, spec, refit_spec(cfg), hyper, model, basis, weights, float(rmse), demo, scale)


def demo_note(problem: Problem) -> str | None:
    """The line that says a demonstration was time-scaled (None if it was not)."""
    if problem.demo_time_scale == 1.0:
        return None
    duration = problem.config.dmp.duration
    return (f"demo.file: the {duration / problem.demo_time_scale:g} s demonstration is time-scaled "
            f"x{problem.demo_time_scale:.4g} to the movement's T = {duration:g} s (dmp.n_steps * dmp.dt)")


def refit_spec(cfg: Config) -> twospace.RefitSpec | None:
    t = cfg.twospace
    if t.n_phases == 1:
        return None
    return twospace.RefitSpec(
        n_iter=t.em_iters, mode=t.mode, weight_source=t.weights, weighted=t.weighted, width_min=t.width_min,
        ridge=cfg.dmp.ridge, reset_noise=t.reset_noise,
    )


def make_model(cfg: Config, spec: problem_lib.Spec):
    """The MJX model when the problem needs one (MJX backend or task-space via-points)."""
    if spec.task.sim.backend == "kinematic" and not spec.task.task_space:
        return None
    robot = robot_lib.spec(cfg.robot)
    mj_model = robot_lib.mj_model(
        robot,
        kp=problem_lib.gain(robot, cfg, "kp"),
        kd=problem_lib.gain(robot, cfg, "kd"),
        timestep=cfg.dmp.dt / cfg.sim.n_substeps,
        solver_iterations=cfg.sim.solver_iterations,
    )
    return mjx_sim.make_model(mj_model)


def chunk_length(n_updates: int, target_chunks: int = 20) -> int:
    """Updates per compiled call: a divisor of n_updates near n_updates / target_chunks, so one
    program serves every call and progress shows about target_chunks times."""
    want = max(1, n_updates // target_chunks)
    return max(d for d in range(1, want + 1) if n_updates % d == 0)


def plan(cfg: Config) -> Plan:
    n_phases = cfg.twospace.n_phases
    per_phase = cfg.twospace.updates_per_phase(cfg.pi2)
    if n_phases == 1:
        length = chunk_length(per_phase)
        n_calls = per_phase // length
        return Plan(n_calls, length, (False,) * n_calls, (0,) * n_calls)
    return Plan(n_phases, per_phase, tuple(p < n_phases - 1 for p in range(n_phases)), tuple(range(n_phases)))


def batched_iteration(spec: problem_lib.Spec, refit: twospace.RefitSpec | None, n_updates: int) -> Callable:
    """jit(vmap(two-space iteration)) over a leading batch axis of (hyper, state)."""

    def one(hyper, model, state, refit_enabled):
        return twospace.iteration(spec, refit, n_updates, hyper, model, state, refit_enabled)

    return jax.jit(jax.vmap(one, in_axes=(0, None, 0, None)), compiler_options=compiler_options())


def compiler_options() -> dict:
    """XLA options of our programs (see ``sim.mjx.compiler_options``: MJX on CPU needs one)."""
    return mjx_sim.compiler_options()


def stack(tree, n: int):
    """Repeat a pytree along a new leading batch axis."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)


def initial_state(problem: Problem, keys: jax.Array) -> learner.RunState:
    return jax.vmap(lambda k: learner.init(k, problem.spec, problem.hyper, problem.basis, problem.weights))(keys)


def seed_keys(seed: int, n_seeds: int) -> jax.Array:
    """Seeds seed, seed + 1, ..., each its own typed key (seed alone reproduces the single run).

    The seeds are int32: a seed beyond would wrap onto another run's key, so it is refused."""
    if not 0 <= seed <= seed + n_seeds - 1 < config_lib.SEED_LIMIT:
        raise ConfigError(f"seed: expected seeds seed .. seed + N - 1 in [0, 2^31), "
                          f"got {seed} .. {seed + n_seeds - 1}")
    return jax.vmap(jax.random.key)(jnp.arange(seed, seed + n_seeds))


def _empty_metrics(n_seeds: int, n_updates: int, n_phases: int, basis_shape, dtype) -> dict[str, np.ndarray]:
    """The host-side record of a run, preallocated (so a checkpoint of it has fixed shapes)."""
    shape = (n_seeds, n_updates)
    bases = {f"phase_{name}": np.full((n_seeds, n_phases) + basis_shape, np.nan, dtype) for name in BASIS_FIELDS}
    return {
        **bases,  # the basis each phase started from
        "cost": np.full(shape, np.nan, dtype),
        "components": np.full(shape + (len(cost_lib.COMPONENTS),), np.nan, dtype),
        "best_cost": np.full(shape, np.nan, dtype),
        "sigma": np.full(shape, np.nan, dtype),
        "n_failed": np.zeros(shape, np.int32),
        "wall_time": np.full(shape, np.nan, np.float64),
        "refit_accepted": np.zeros((n_seeds, n_updates), bool),  # set on the last update of a phase
        "refit_cost": np.full(shape, np.nan, dtype),
    }


def run(
    cfg: Config,
    *,
    seeds: int = 1,
    problem: Problem | None = None,
    **options,
) -> Result:
    """Run the config's learning for ``seeds`` seeds batched into one program (see :func:`run_many`)."""
    return run_many([problem or prepare(cfg)], seeds=seeds, **options)[0]


def batch_spec(problems: list[Problem]) -> problem_lib.Spec:
    """The one static spec of a batch: all problems must agree but for their roll-out counts,
    which are padded to the largest (the padded roll-outs are masked, see ``SearchParams.n_valid``)."""
    n_rollouts = max(p.spec.search.n_rollouts for p in problems)
    spec = problems[0].spec.with_rollouts(n_rollouts)
    for p in problems[1:]:
        if (p.spec.with_rollouts(n_rollouts) != spec or p.refit != problems[0].refit
                or plan(p.config) != plan(problems[0].config)):  # e.g. twospace.n_phases, same total
            raise ConfigError("a batch of runs must share every value that fixes shapes or code paths "
                              "(only pi2.n_rollouts may differ)")
    return spec


def run_many(
    problems: list[Problem],
    *,
    seeds: int = 1,
    progress: Callable[[str], None] | None = None,
    checkpoint_dir: Path | None = None,
    resume: bool = False,
    checkpoint_every: float = 30.0,
    max_batch: int | None = None,
    finish: Callable[[list[Result]], None] | None = None,
) -> list[Result]:
    """Run several problems x ``seeds`` seeds as ONE batched program; one Result per problem.

    The batch (problem-major, then seed) is sharded over every device; a batch larger than
    ``max_batch`` runs in chunks of that size through the same compiled program.
    ``progress`` receives one-line status messages. With ``checkpoint_dir`` checkpoints are saved
    as :class:`_Checkpoints` says; ``resume`` continues from the latest one there. ``finish``
    receives the results before the final checkpoint is saved (the command line writes the run
    directory there), so a failing final save (SaveError, raised after it) cannot lose them.
    SIGINT or SIGTERM stops the run after the compiled call in flight, saved: :class:`Interrupted`.
    """
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    first = problems[0]
    cfg, model = first.config, first.model
    spec = batch_spec(problems)
    schedule = plan(cfg)
    n_runs = len(problems) * seeds
    hyper = jax.tree.map(lambda *x: jnp.concatenate(x), *(stack(p.hyper, seeds) for p in problems))
    state = jax.tree.map(lambda *x: jnp.concatenate(x), *(
        initial_state(p, seed_keys(p.config.seed, seeds)) for p in problems))
    metrics = _empty_metrics(n_runs, schedule.n_calls * schedule.length, cfg.twospace.n_phases,
                             first.basis.centres.shape, np.asarray(first.weights).dtype)
    mesh = sharding.mesh()
    chunk = sharding.padded_size(min(n_runs, max_batch or n_runs), mesh.size)
    chunks = [range(i, min(i + chunk, n_runs)) for i in range(0, n_runs, chunk)]
    total = len(chunks) * schedule.n_calls  # compiled calls of the whole run
    fingerprint = checkpoint_lib.fingerprint({"configs": [config_lib.to_dict(p.config) for p in problems],
                                              "seeds": seeds})
    meta = {"fingerprint": fingerprint, "n_calls": schedule.n_calls, "seeds": seeds, "max_batch": max_batch,
            "chunks": [[c.start, c.stop] for c in chunks]}
    saves = _Checkpoints(checkpoint_dir, meta, checkpoint_every, first.refit is not None)
    with stop_on_signals() as stopped:
        done = 0  # compiled calls completed: the step of a checkpoint
        if resume:
            state, metrics, done = _restore(checkpoint_dir, state, metrics, meta)
            say(f"resumed after call {done}/{total}")
        what = (f"{schedule.length} updates x {spec.search.n_rollouts} roll-outs x {n_runs} run(s)"
                f"{f' in chunks of {chunk}' if len(chunks) > 1 else ''} ({spec.task.sim.backend})")
        say(f"compiling {what}{' + basis refit' if first.refit else ''} on {device_name()} ...")
        t0 = time.perf_counter()
        placed = sharding.place(mesh, *(sharding.take(x, chunks[0], chunk) for x in (hyper, state)))
        compiled = batched_iteration(spec, first.refit, schedule.length).lower(
            placed[0], model, placed[1], jnp.asarray(True)).compile()
        compile_time = time.perf_counter() - t0
        say(f"compiled in {compile_time:.1f} s")
        if stopped():  # during compilation: no call completed in this process
            raise Interrupted(done, total, resumable=done > 0)

        t0 = time.perf_counter()
        for index, rows_b in enumerate(chunks):
            start = done - index * schedule.n_calls  # calls of this chunk already done (resume)
            if start >= schedule.n_calls:
                continue
            runs = np.asarray(rows_b)
            chunk_hyper, chunk_state = sharding.place(mesh, *(sharding.take(x, rows_b, chunk) for x in (hyper, state)))
            calls = _calls(compiled, model, schedule, mesh, chunk_hyper, chunk_state, runs, metrics, start, t0)
            for call, rows, chunk_state, info in calls:
                done += 1
                say(_progress_line(cfg, schedule, call, metrics, runs, rows, info, start))
                chunk_end = call + 1 == schedule.n_calls
                saving = saves.enabled and (stopped() or (done < total and saves.due(done, chunk_end)))
                if chunk_end or saving:
                    state = _merge(state, chunk_state, rows_b)
                if saving:
                    saves.save(done, state, metrics)
                if stopped():
                    raise Interrupted(done, total, resumable=saves.enabled)
        run_time = time.perf_counter() - t0 - saves.seconds

        say("scoring the imitated and the final policies ...")
        results = _results(problems, seeds, spec, schedule, model, hyper, state, metrics,
                           {"compile_time_s": compile_time, "run_time_s": run_time,
                            "checkpoint_time_s": saves.seconds}, started)
        if finish is not None:
            finish(results)
        saves.final(total, state, metrics, results_written=finish is not None, say=say)
    return results


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run between two compiled calls: ``done`` of ``total`` calls
    completed; ``resumable``: a checkpoint holds them (or earlier ones), so ``--resume`` goes on."""

    def __init__(self, done: int, total: int, resumable: bool):
        super().__init__(f"interrupted after call {done}/{total}")
        self.done, self.total, self.resumable = done, total, resumable


@contextlib.contextmanager
def stop_on_signals():
    """Inside, a first SIGINT or SIGTERM only sets a flag, so a compiled call or a save in flight
    completes (killing orbax mid-save leaves asyncio tracebacks and a partial checkpoint); a
    second one stops at once (KeyboardInterrupt). Yields a function: has one come? The previous
    handlers are restored on leaving. Outside the main thread nothing changes (Python allows
    handlers only there)."""
    caught = []

    def handler(signum, _frame):
        caught.append(signum)
        if len(caught) > 1:
            raise KeyboardInterrupt

    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread
                break
        yield lambda: bool(caught)
    finally:
        for sig, old in previous.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)


class _Checkpoints:
    """When a run saves: a two-space run after every phase; plain PI² after its first call, at
    most ``every`` seconds apart, and at the end of each ``--max-batch`` chunk; any run when it is
    stopped by a signal, and finally after its results are written (``final``)."""

    def __init__(self, directory: Path | None, meta: dict, every: float, two_space: bool):
        self.directory, self.meta, self.every, self.two_space = directory, meta, every, two_space
        self.enabled = directory is not None
        self.last = time.perf_counter()
        self.seconds = 0.0  # time spent saving (kept out of the run time)

    def due(self, done: int, chunk_end: bool) -> bool:
        return self.two_space or done == 1 or chunk_end or time.perf_counter() - self.last > self.every

    def save(self, done: int, state, metrics) -> None:
        t = time.perf_counter()
        checkpoint_lib.save(self.directory, done, state, metrics, self.meta)
        self.last = time.perf_counter()
        self.seconds += self.last - t

    def final(self, done: int, state, metrics, *, results_written: bool, say) -> None:
        """The last checkpoint. Failing, it raises SaveError if the results are already on disk
        (the caller must say so), and otherwise only reports, as the results are still to return."""
        if not self.enabled:
            return
        say("saving the checkpoint ...")
        try:
            self.save(done, state, metrics)
        except checkpoint_lib.SaveError as err:
            if results_written:
                raise checkpoint_lib.SaveError(f"{err}; the results are written") from None
            say(f"warning: {err}")


def _restore(directory: Path, state, metrics: dict, meta: dict):
    """(state, metrics, calls done) from the latest checkpoint; ConfigError if it cut the batch
    into other chunks than this run would (another --max-batch or device count)."""
    state, metrics, saved = checkpoint_lib.restore(directory, state, metrics, meta["fingerprint"])
    if saved.get("chunks", meta["chunks"][:1]) != meta["chunks"]:
        raise ConfigError(f"--resume: {directory} ran in chunks {saved.get('chunks')} of the batch, this "
                          f"machine would run {meta['chunks']} (another device count): resume it where it ran")
    return state, metrics, int(saved["step"])


def _calls(compiled, model, schedule: Plan, mesh, hyper, state, runs: np.ndarray, metrics, start: int, t0: float):
    """The compiled calls ``start``.. of one chunk of runs, recorded into ``metrics``; yields
    (call, its metric rows, the chunk's state, refit info) after each."""
    for call in range(start, schedule.n_calls):
        phase = schedule.phase_of_call[call]
        if call == 0 or schedule.phase_of_call[call - 1] != phase:
            for name in BASIS_FIELDS:
                metrics[f"phase_{name}"][runs, phase] = np.asarray(getattr(state.basis, name))[: runs.size]
        state = sharding.reshard(mesh, state)  # several devices: see reshard
        state, (m, info) = compiled(hyper, model, state, jnp.asarray(schedule.refit_after[call]))
        rows = slice(call * schedule.length, (call + 1) * schedule.length)
        for name in learner.UpdateLog._fields:
            metrics[name][runs, rows] = np.asarray(getattr(m, name))[: runs.size]
        metrics["wall_time"][runs, rows] = time.perf_counter() - t0
        if schedule.refit_after[call]:
            metrics["refit_accepted"][runs, rows.stop - 1] = np.asarray(info.accepted)[: runs.size]
            metrics["refit_cost"][runs, rows.stop - 1] = np.asarray(info.cost_after)[: runs.size]
        yield call, rows, state, info


def _merge(state, part, rows: range):
    """The whole batch's state with rows [start, stop) taken from one chunk's (padded) state."""
    part = jax.device_get(part)
    return jax.tree.map(lambda whole, x: whole.at[rows.start : rows.stop].set(x[: len(rows)]), state, part)


def _results(problems, seeds, spec, schedule, model, hyper, state, metrics, timing, started) -> list[Result]:
    """Score the imitated and the final policy of every run and make one Result per problem."""
    n_runs = len(problems) * seeds
    # The imitated and the final policy of every run, scored in ONE batched call: one compilation
    # (an MJX scorer compiles for ~10 s on a GPU), not one per batch shape.
    imitated = [jax.tree.map(lambda *x: jnp.concatenate(x), *(stack(getattr(p, f), seeds) for p in problems))
                for f in ("basis", "weights")]
    joined = lambda a, b: jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)  # noqa: E731
    scored = _evaluator()(_scoring_spec(spec), joined(hyper, hyper), model, joined(imitated[0], state.basis),
                          joined(imitated[1], state.pi2.mean))
    jax.block_until_ready(scored)
    pick = lambda tree, index: jax.tree.map(lambda x: x[index], tree)  # noqa: E731
    initial, final = pick(scored, slice(0, n_runs)), pick(scored, slice(n_runs, None))
    timing = {**timing, "wall_time_s": time.perf_counter() - started}  # scoring (and its compilation) included
    results = []
    for i, p in enumerate(problems):
        runs = np.arange(i * seeds, (i + 1) * seeds)
        results.append(_result(p, schedule, pick(state, runs), _rows(metrics, runs), pick(final, runs),
                               pick(initial, i * seeds), timing))
    return results


@functools.cache
def _evaluator():
    """The policy scorer of the entry point, jitted once (spec static), batched over runs.

    Made on first use, not at import: asking for the backend's compiler options initialises it,
    which must wait for ``jax.distributed.initialize()`` on a cluster."""
    batched = jax.vmap(learner.evaluate_mean, in_axes=(None, 0, None, 0, 0))
    return jax.jit(batched, static_argnums=0, compiler_options=compiler_options())


def _scoring_spec(spec: problem_lib.Spec) -> problem_lib.Spec:
    """The spec without what a noise-free evaluation ignores (search settings), so that studies
    which differ only in those (PI², PI^BB, PI²-CMA, two-space) share one compiled scorer."""
    return problem_lib.Spec(task=spec.task)


def _rows(metrics: dict[str, np.ndarray], runs) -> dict[str, np.ndarray]:
    """The metrics of some runs of the batch."""
    return {k: v[runs] for k, v in metrics.items()}


def _clock(seconds: float) -> str:
    """A duration as m:ss (h:mm:ss from an hour on)."""
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def _timing(schedule, call, metrics, runs, first_call) -> str:
    """The time the calls of this process took so far (``wall_time``: since the first one began,
    compilation apart) and, until the last call, the time left at that rate: the chunks before this
    one are done, this one has done its calls from ``first_call`` (a resumed run's start) to ``call``."""
    elapsed = float(metrics["wall_time"][runs[0], (call + 1) * schedule.length - 1])
    calls = schedule.n_calls - first_call  # per chunk, in this process
    done = runs[0] * calls + runs.size * (call + 1 - first_call)  # run-calls
    left = metrics["cost"].shape[0] * calls - done
    return f"{_clock(elapsed)} elapsed" + (f", ~{_clock(elapsed * left / done)} left" if left > 0 else "")


def _progress_line(cfg, schedule, call, metrics, runs, rows, info, first_call=0) -> str:
    """One status line for the runs of the current chunk after a compiled call, with the time so
    far and the time left (see :func:`_timing`) before the numbers, so a narrow terminal keeps it."""
    last = rows.stop - 1
    total = schedule.n_calls * schedule.length
    done = round(20 * rows.stop / total)
    at = lambda name: metrics[name][runs, last]  # noqa: E731
    line = (f"[{'#' * done}{'.' * (20 - done)}] phase {schedule.phase_of_call[call] + 1}/{cfg.twospace.n_phases}  "
            f"update {rows.stop}/{total}  {_timing(schedule, call, metrics, runs, first_call)}  "
            f"cost {np.nanmean(at('cost')):.4g}  best {np.nanmin(at('best_cost')):.4g}  "
            f"sigma {np.nanmean(at('sigma')):.3g}")
    if info is not None and schedule.refit_after[call]:
        line += f"  refit accepted {int(np.sum(at('refit_accepted')))}/{runs.size}"
    failed = int(metrics["n_failed"][runs, rows].sum())
    if failed:
        line += f"  failed roll-outs {failed}"
    return line


def _result(problem, schedule, state, metrics, final, initial, timing) -> Result:
    cfg = problem.config
    seeds = metrics["cost"].shape[0]
    weights = np.asarray(state.pi2.mean)
    per_seed = [_seed_summary(problem, jax.tree.map(lambda x: x[i], final), weights[i], metrics, i)
                for i in range(seeds)]
    for i, s in enumerate(per_seed):
        s["seed"] = cfg.seed + i
    phases = np.repeat(np.asarray(schedule.phase_of_call), schedule.length)
    common = {
        "lfd_rmse": problem.lfd_rmse,
        "initial_cost": float(jnp.sum(initial[0])),
        "method": method_name(cfg),
        "n_updates": int(phases.size),
        "n_phases": cfg.twospace.n_phases,
        "n_rollouts_total": int(phases.size) * learner.rollouts_per_update(problem.spec),
        "demo_time_scale": problem.demo_time_scale,
        **timing,
        "device": device_name(),
        "versions": versions(),
    }
    summary = {**per_seed[0], **common} if seeds == 1 else _seeds_summary(cfg, per_seed, common)
    metrics = {**metrics, "phase": phases}
    return Result(cfg, metrics, summary, _trajectories(problem, initial, final),
                  _bases(problem, state, metrics), _policy(problem, state), state)


def _seeds_summary(cfg: Config, per_seed: list[dict], common: dict) -> dict:
    """The top level of a several-seed summary: every per-seed key as a list over seeds (costs as
    their mean, with ``*_stats`` mean/min/max), the worst status, and the per-seed entries."""
    summary = {**common, "seed": cfg.seed, "n_seeds": len(per_seed), "seeds": per_seed,
               "status": overall_status(per_seed)}
    for key in ("final_cost", "best_cost"):
        values = np.array([s[key] for s in per_seed])
        summary[key] = float(values.mean())
        summary[f"{key}_stats"] = {"mean": float(values.mean()), "min": float(values.min()),
                                   "max": float(values.max())}
    summary["cost_components"] = {
        name: float(np.mean([s["cost_components"][name] for s in per_seed])) for name in cost_lib.COMPONENTS
    }
    for key in per_seed[0]:
        summary.setdefault(key, [s[key] for s in per_seed])  # via_error, terminal_error, phase_costs, ...
    return summary


STATUSES = ("ok", "all_failed", "diverged")  # best to worst


def overall_status(per_seed: list[dict]) -> str:
    """The worst status of the seeds."""
    return max((s["status"] for s in per_seed), key=STATUSES.index)


def status_line(cfg: Config, summary: dict) -> str | None:
    """What went wrong and which key to change, in one line (None for a run that is ok)."""
    status = summary["status"]
    if status == "ok":
        return None
    per_seed = summary.get("seeds", [summary])
    n = sum(s["status"] == status for s in per_seed)
    of = f"in {n}/{len(per_seed)} seed(s)"
    if status == "diverged":
        return (f"run diverged: the final policy or its cost is not finite {of}; "
                f"lower pi2.step_size or pi2.noise")
    fix = "raise sim.n_substeps or lower sim.kp" if cfg.sim.backend == "mjx" else "lower pi2.noise"
    return f"run failed: every roll-out of the last update failed {of}; {fix}"


def _seed_summary(problem: Problem, final, weights: np.ndarray, metrics, i: int) -> dict:
    spec, hyper = problem.spec.task, problem.hyper.task
    components, _, motion = final
    totals = np.asarray(cost_lib.totals(components))
    via_steps = np.asarray(hyper.targets.via_steps).argmax(axis=-1)
    reached = np.asarray(motion.site if spec.task_space else motion.q)[via_steps]
    via_error = np.abs(reached - np.asarray(hyper.targets.via_points))
    q = np.asarray(motion.q)
    final_cost = float(totals.sum())
    phase_end = [float(c) for c in metrics["cost"][i, _phase_ends(problem, metrics)]]
    return {
        "final_cost": final_cost,
        "best_cost": float(np.nanmin(np.append(metrics["best_cost"][i], final_cost))),
        "cost_components": {name: float(v) for name, v in zip(cost_lib.COMPONENTS, totals)},
        "via_error": via_error[0].tolist() if via_error.shape[0] == 1 else via_error.tolist(),
        "terminal_error": np.abs(q[-1] - np.asarray(hyper.targets.goal)).tolist(),
        "terminal_velocity": np.abs(np.asarray(motion.qd)[-1]).tolist(),
        "phase_costs": phase_end,
        "refits_accepted": int(metrics["refit_accepted"][i].sum()),
        "status": _status(weights, final_cost, int(metrics["n_failed"][i, -1]), int(problem.hyper.search.n_valid)),
    }


def _status(weights: np.ndarray, final_cost: float, last_failed: int, n_rollouts: int) -> str:
    """``all_failed``: every roll-out of the last update failed (no update could be made);
    ``diverged``: the final policy or its cost is not finite; else ``ok``."""
    if last_failed >= n_rollouts:
        return "all_failed"
    return "ok" if np.all(np.isfinite(weights)) and np.isfinite(final_cost) else "diverged"


def _phase_ends(problem: Problem, metrics) -> list[int]:
    n_updates = metrics["cost"].shape[1]
    n_phases = problem.config.twospace.n_phases
    per_phase = n_updates // n_phases
    return [(p + 1) * per_phase - 1 for p in range(n_phases)]


def _with_start(hyper, x) -> np.ndarray:
    """Prepend the start state (t = 0) to recorded trajectories (t_1..t_N): [..., N + 1, D]."""
    x = np.asarray(x)
    start = np.broadcast_to(np.asarray(hyper.start), x.shape[:-2] + (1, x.shape[-1]))
    return np.concatenate([start, x], axis=-2)


def _trajectories(problem: Problem, initial, final) -> dict[str, np.ndarray]:
    """Demo, imitated and final movements (final: per seed [S, N + 1, D]), with time and sites."""
    hyper = problem.hyper.task
    n_steps, dt = problem.spec.task.dmp.n_steps, problem.spec.task.dmp.dt
    _, init_traj, init_motion = initial
    _, final_traj, final_motion = final
    return {
        "time": np.arange(n_steps + 1) * dt,
        "demo": problem.demo,
        "initial": _with_start(hyper, init_motion.q),
        "initial_reference": _with_start(hyper, init_traj.x),
        "initial_site": np.asarray(init_motion.site),
        "final": _with_start(hyper, final_motion.q),
        "final_reference": _with_start(hyper, final_traj.x),
        "final_site": np.asarray(final_motion.site),
        "via_points": np.asarray(hyper.targets.via_points),
        "via_times": (np.asarray(hyper.targets.via_steps).argmax(-1) + 1) * dt,
        "goal": np.asarray(hyper.targets.goal),
    }


def _bases(problem: Problem, state, metrics) -> dict[str, np.ndarray]:
    """Every basis used: ``phase{p}_{field}`` [S, D, K] (the one phase p started from; a rejected
    refit leaves it unchanged), ``final_{field}``, and which refits were accepted [S, P - 1]."""
    out = {}
    for p in range(problem.config.twospace.n_phases):
        out.update({f"phase{p}_{k}": metrics[f"phase_{k}"][:, p] for k in BASIS_FIELDS})
    out.update({f"final_{k}": np.asarray(v) for k, v in state.basis._asdict().items()})
    ends = _phase_ends(problem, metrics)[:-1]
    out["refit_accepted"] = metrics["refit_accepted"][:, ends]
    return out


def _policy(problem: Problem, state) -> dict[str, np.ndarray]:
    return {"weights": np.asarray(state.pi2.mean), **{k: np.asarray(v) for k, v in state.basis._asdict().items()}}


def method_name(cfg: Config) -> str:
    forcing = {"lwr": "LWR", "ilwr": "iLWR"}[cfg.dmp.forcing]
    algorithm = {"pi2": "PI²", "pibb": "PI^BB", "cma_es": "CMA-ES", "sep_cma_es": "sep-CMA-ES", "snes": "SNES",
                 "adam": "Adam"}[cfg.pi2.method]
    suffix = "-CMA" if cfg.pi2.covariance == "adapt" else ""
    two = f" + {cfg.twospace.n_phases - 1} refits" if cfg.twospace.n_phases > 1 else ""
    return f"{forcing}-{algorithm}{suffix}{two}"


def device_name() -> str:
    device = jax.devices()[0]
    kind = getattr(device, "device_kind", "")
    return f"{device.platform}:{kind} x{jax.device_count()}"


def versions() -> dict:
    import mujoco
    import optax
    import orbax.checkpoint

    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "optax": optax.__version__,
        "orbax": getattr(orbax.checkpoint, "__version__", "?"),
        "numpy": np.__version__,
    }
