"""Entry point of a run: the host loop that compiles ONE program and calls it, with progress,
checkpoints and a stop on signals.

A batch (:mod:`batch`: a run's seeds, or a sweep's settings x seeds) of prepared problems
(:func:`problem.prepare`: everything that can fail on bad input, before anything is compiled or
written) is laid out (:func:`layout`), its program — a vmapped two-space iteration (a ``lax.scan``
of PI² updates plus the basis refit) — compiled once, its compilation timed apart, and called once
per phase (plain PI²: once per chunk of updates, so progress can be shown), checkpointing as
:class:`_Checkpoints` says. SIGINT and SIGTERM stop it between two calls, saved
(:class:`Interrupted`). The same program scores the imitated and the final policies (its first and
last calls); :mod:`summary` summarises the results.
"""

import contextlib
import functools
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import aot, batch, cluster, imitation, learner, rundir, sharding, summary, twospace
from twospace_jax import checkpoint as checkpoint_lib
from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import sim as sim_lib
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax.batch import seed_keys, stack  # noqa: F401 - re-exported
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.problem import Problem, prepare  # noqa: F401 - re-exported: runner.prepare is public
from twospace_jax.summary import Result  # noqa: F401 - re-exported: twospace_jax.Result

class Job(NamedTuple):
    """A batch laid out for the host loop: what runs, in which chunks, and its record."""

    config: Config  # the first problem's: the batch shares every value the loop reads of it
    spec: problem_lib.Spec  # the batch's (roll-outs padded to the largest count)
    schedule: batch.Plan
    model: Any  # the MJX model every run shares (None: kinematic)
    refit: twospace.RefitSpec | None
    hyper: problem_lib.Hyper  # [runs]
    state: learner.RunState  # [runs], initial
    metrics: dict[str, np.ndarray]  # the record, empty (rundir.empty_metrics)
    mesh: Any
    chunk: int  # runs per compiled call (padded to a multiple of the device count)
    chunks: list[range]  # the runs of each chunk
    meta: dict  # what every checkpoint records: fingerprint, seeds, max_batch, chunks

    @property
    def n_runs(self) -> int:
        return self.chunks[-1].stop

    @property
    def total(self) -> int:
        """Compiled calls of the whole batch."""
        return len(self.chunks) * self.schedule.n_calls


def run(
    cfg: Config,
    *,
    seeds: int = 1,
    problem: Problem | None = None,
    **options,
) -> Result:
    """Run the config's learning for ``seeds`` seeds batched into one program (see :func:`run_many`)."""
    return run_many([problem or prepare(cfg)], seeds=seeds, **options)[0]


def batched_iteration(spec: problem_lib.Spec, refit: twospace.RefitSpec | None, n_updates: int) -> Callable:
    """The batch's program: jit of :func:`batch.iteration` (a vmapped two-space iteration), with
    the compiler options our programs need (``batch.compiler_options``)."""
    return jax.jit(batch.iteration(spec, refit, n_updates), compiler_options=batch.compiler_options())


@functools.cache
def scorer() -> Callable:
    """learner.evaluate_mean jitted (spec static) and batched over runs (hyper, basis, weights):
    scores noise-free policies of a replay (a run's own are scored by its program). Made on first
    use, not at import: asking for the compiler options initialises the backend, which must wait
    for ``jax.distributed.initialize()`` in a job of several processes."""
    batched = jax.vmap(learner.evaluate_mean, in_axes=(None, 0, None, 0, 0))
    return jax.jit(batched, static_argnums=0, compiler_options=batch.compiler_options())


@functools.cache
def _initializer() -> Callable:
    """:func:`batch.initial_states` jitted (spec static): ONE program, not ~20 device operations
    that a cold run would each compile (~40 ms apiece on the 2-core CPU)."""
    return jax.jit(batch.initial_states, static_argnums=0)


def initial_state(problem: Problem, keys: jax.Array) -> learner.RunState:
    """The learner's initial state of one problem, one per key [S] (:func:`batch.initial_states`)."""
    return _initializer()(problem.spec, problem.hyper, problem.basis, problem.weights, keys)


@functools.cache
def imitator() -> Callable:
    """:func:`imitation.imitate` jitted (its DMP spec static): a demonstration's fit and roll-out
    as ONE program, not ~60 device operations that a cold run would each compile (~30 ms apiece
    on the 2-core CPU). ``problem.prepare`` imitates with it."""
    return jax.jit(imitation.imitate, static_argnums=0)


@functools.cache
def activations() -> Callable:
    """:func:`basis.activations` jitted, for a plot of a basis: one program, not ~10 operations."""
    return jax.jit(basis_lib.activations)


def compiled_program(jitted, args: tuple, static: tuple = (), options: dict | None = None, name: str = "",
                     key: tuple = ()) -> Callable:
    """``jitted(*static, *args)`` compiled for ``args``: a callable of ``args`` alone, traced once
    per key across processes (:mod:`aot` stores the exported program; without a store, or for a
    program it cannot key or export, ``jitted.lower(...).compile()``).

    ``jitted``: a ``jax.jit`` function whose static arguments are ``static`` (its first ones);
    ``options``: its compiler options (an exported program is compiled with them again);
    ``name``: the stored file's prefix; ``key``: whatever else made ``jitted`` (the values
    a closure holds), each with a ``repr`` that shows its content.
    """
    leaves, in_tree = jax.tree.flatten(args)
    try:
        path = aot.path(name, static + key, in_tree, leaves, options)
    except aot.Unkeyable:
        path = None
    loaded = None if path is None else aot.read(path)
    if path is not None and loaded is None:
        loaded = _export(jitted, static, in_tree, leaves)
        if loaded is not None:
            aot.write(path, *loaded)
    if loaded is None:  # no store, unkeyable, or JAX cannot export it (a host callback, ...)
        return jitted.lower(*static, *args).compile()
    exported, out_tree = loaded

    def program(*xs):
        return exported.call(*xs)

    program.__name__ = _function_name(jitted)  # jit(NAME) in JAX's logs and compile events, as before
    executable = jax.jit(program).lower(*leaves).compile(options or None)
    return lambda *a: jax.tree.unflatten(out_tree, executable(*jax.tree.leaves(a)))


def _export(jitted, static: tuple, in_tree, leaves) -> tuple[Any, Any] | None:
    """(exported program of the flat leaves, the output tree), or None where JAX cannot export it."""
    out_tree = []
    function = jitted.__wrapped__  # the jitted Python function: a nested jit may take no compiler options

    def flat(*xs):
        out = function(*static, *jax.tree.unflatten(in_tree, xs))
        out_leaves, tree = jax.tree.flatten(out)
        out_tree.append(tree)
        return out_leaves

    flat.__name__ = _function_name(jitted)

    try:
        exported = jax.export.export(jax.jit(flat))(*leaves)
        exported.serialize()  # what cannot be serialised fails here, not in the next process
    except Exception:  # noqa: BLE001 - any reason export refuses it: the ordinary path serves
        return None
    return exported, out_tree[0]


def _function_name(jitted) -> str:
    """The jitted function's name: the exported program keeps it (``jit(one)``), so what counts
    compilations by name sees the same program with or without the store."""
    return getattr(jitted.__wrapped__, "__name__", "program")


@functools.cache
def dmp_rollout() -> Callable:
    """dmp.rollout jitted (spec static): a learned policy's own movement (``Policy.rollout``)."""
    return jax.jit(dmp_lib.rollout, static_argnums=0)


@functools.cache
def tracking() -> Callable:
    """sim.simulate jitted (sim spec and the sites flag static): what the robot's PD controllers
    make of a movement (``Policy.rollout(simulate=True)``), compiled once, not per call."""
    return jax.jit(sim_lib.simulate, static_argnums=(0, 5), compiler_options=batch.compiler_options())


def layout(problems: list[Problem], seeds: int, max_batch: int | None) -> Job:
    """The batch of ``problems`` x ``seeds`` (problem-major, then seed), sharded over every
    device in chunks of at most ``max_batch`` runs. ConfigError for problems one program
    cannot serve (:func:`batch.spec_of`) or seeds out of range."""
    first = problems[0]
    cfg = first.config
    spec = batch.spec_of(problems)
    schedule = batch.plan(cfg)
    n_runs = len(problems) * seeds
    hyper, state = batch.stacked(problems, seeds, spec, init=_initializer())
    dtype = np.asarray(first.weights).dtype
    metrics = {**rundir.empty_metrics(n_runs, schedule.n_calls * schedule.length, cfg.twospace.n_phases,
                                      state.basis.centres.shape[1:], dtype),
               **summary.empty_evaluations(n_runs, spec.task.dmp.n_steps, spec.task.n_dofs, dtype)}
    mesh = sharding.mesh()
    chunk = sharding.padded_size(min(n_runs, max_batch or n_runs), mesh.size)
    chunks = [range(i, min(i + chunk, n_runs)) for i in range(0, n_runs, chunk)]
    fingerprint = checkpoint_lib.fingerprint({"configs": [config_lib.to_dict(p.config) for p in problems],
                                              "seeds": seeds})
    meta = {"fingerprint": fingerprint, "n_calls": schedule.n_calls, "seeds": seeds, "max_batch": max_batch,
            "chunks": [[c.start, c.stop] for c in chunks]}
    return Job(cfg, spec, schedule, first.model, first.refit, hyper, state, metrics, mesh, chunk, chunks, meta)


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
    abandon_compile: bool = False,
) -> list[Result]:
    """Run several problems x ``seeds`` seeds as ONE batched program; one Result per problem.

    The batch (problem-major, then seed) is sharded over every device; a batch larger than
    ``max_batch`` runs in chunks of that size through the same compiled program.
    ``progress`` receives one-line status messages. With ``checkpoint_dir`` checkpoints are saved
    as :class:`_Checkpoints` says; ``resume`` continues from the latest one there. ``finish``
    receives the results before the final checkpoint is saved (the command line writes the run
    directory there), so a failing final save (SaveError, raised after it) cannot lose them.
    SIGINT or SIGTERM stops the run after the compiled call in flight, saved: :class:`Interrupted`;
    with ``abandon_compile`` (the command line's, whose process then exits) one during the
    compilation stops it within a tenth of a second, the compilation left to a daemon thread.
    """
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    job = layout(problems, seeds, max_batch)
    saves = _Checkpoints(checkpoint_dir, job.meta, checkpoint_every, job.refit is not None)
    with stop_on_signals() as stopped:
        state, metrics, done = job.state, job.metrics, 0  # done: compiled calls completed (a checkpoint's step)
        if resume:
            state, metrics, done = _restore(checkpoint_dir, state, metrics, job.meta)
            say(f"resumed after call {done}/{job.total}")
        compiled, compile_time = _compile(job, state, say, stopped if abandon_compile else None, done)
        if cluster.anywhere(stopped()):  # during compilation: no call completed in this process
            raise Interrupted(done, job.total, resumable=done > 0)
        t0 = time.perf_counter()
        state = _loop(job, compiled, state, metrics, done, saves, stopped, say, t0)
        run_time = time.perf_counter() - t0 - saves.seconds

        timing = {"compile_time_s": compile_time, "run_time_s": run_time, "checkpoint_time_s": saves.seconds}
        results = summary.results(problems, seeds, job.spec, job.schedule, state, metrics, timing, started)
        if finish is not None:
            finish(results)
        saves.final(job.total, state, metrics, results_written=finish is not None, say=say)
    return results


def _compile(job: Job, state, say, stopped, done: int) -> tuple[Any, float]:
    """The batch's program compiled for one chunk (every chunk's shape), and the seconds it took.
    Given ``stopped``, a process that runs alone stops waiting for it when a signal comes: Interrupted."""
    what = (f"{job.schedule.length} updates x {job.spec.search.n_rollouts} roll-outs x {job.n_runs} run(s)"
            f"{f' in chunks of {job.chunk}' if len(job.chunks) > 1 else ''} ({job.spec.task.sim.backend})")
    say(f"compiling {what}{' + basis refit' if job.refit else ''} on {summary.device_name()} ...")
    t0 = time.perf_counter()
    placed = sharding.place(job.mesh, *(sharding.take(x, job.chunks[0], job.chunk) for x in (job.hyper, state)))

    def build():
        return compiled_program(batched_iteration(job.spec, job.refit, job.schedule.length),
                                (placed[0], job.model, placed[1], jnp.asarray(True)),
                                static=(), options=batch.compiler_options(), name="iteration",
                                key=(job.spec, job.refit, job.schedule.length))

    # A job of several processes compiles in step (every process stops, or none: after it). The
    # worker thread does not see the caller's thread-local JAX settings (jax.enable_x64(...)).
    alone = stopped is not None and jax.process_count() == 1
    compiled = _unless_stopped(build, stopped, done, job.total) if alone else build()
    seconds = time.perf_counter() - t0
    say(f"compiled in {seconds:.1f} s")
    return compiled, seconds


def _unless_stopped(build: Callable, stopped: Callable[[], bool], done: int, total: int):
    """``build()`` in a worker thread while this one waits, so that a signal ends the wait within
    a tenth of a second: Interrupted, the compilation left to itself (XLA cannot be stopped, and
    Python handles a signal only between bytecodes of the main thread; ``tsjax`` then exits at
    once, see ``cli.entry``)."""
    out: list = []

    def work():
        try:
            out.append((True, build()))
        except BaseException as err:  # noqa: BLE001 - raised again in the waiting thread
            out.append((False, err))

    worker = threading.Thread(target=work, name="tsjax-compile", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
        if stopped():
            raise Interrupted(done, total, resumable=done > 0)
    ok, value = out[0]
    if not ok:
        raise value
    return value


def _loop(job: Job, compiled, state, metrics, done: int, saves, stopped, say, t0: float):
    """The host loop: every compiled call of every chunk after the first ``done`` (a resumed
    run's), recorded into ``metrics``, a progress line after each, checkpoints when due and a
    stop between two calls when a signal came. Returns the whole batch's final state."""
    schedule = job.schedule
    for index, rows_b in enumerate(job.chunks):
        start = done - index * schedule.n_calls  # calls of this chunk already done (resume)
        if start >= schedule.n_calls:
            continue
        runs = np.asarray(rows_b)
        placed = sharding.place(job.mesh, *(sharding.take(x, rows_b, job.chunk) for x in (job.hyper, state)))
        for call, rows, chunk_state, info in _calls(compiled, job, *placed, runs, metrics, start, t0):
            done += 1
            say(_progress_line(job.config, schedule, call, metrics, runs, rows, info, start))
            chunk_end = call + 1 == schedule.n_calls
            stop = cluster.anywhere(stopped())  # every process gathers and stops, or none
            saving = saves.enabled and (stop or (done < job.total and cluster.anywhere(saves.due(done, chunk_end))))
            if chunk_end or saving:
                state = _merge(state, chunk_state, rows_b)
            if saving:
                saves.save(done, state, metrics)
            if stop:
                raise Interrupted(done, job.total, resumable=saves.enabled)
    return state


def _calls(compiled, job: Job, hyper, state, runs: np.ndarray, metrics, start: int, t0: float):
    """The compiled calls ``start``.. of one chunk of runs, recorded into ``metrics`` (with the
    imitated policies' roll-outs from the first call, the final ones' from the last); yields
    (call, its metric rows, the chunk's state, refit info) after each."""
    schedule = job.schedule
    gathered = lambda tree: jax.tree.map(lambda x: sharding.gather(x)[: runs.size], tree)  # noqa: E731
    for call in range(start, schedule.n_calls):
        phase = schedule.phase_of_call[call]
        if call == 0 or schedule.phase_of_call[call - 1] != phase:
            for name in rundir.BASIS_FIELDS:
                metrics[f"phase_{name}"][runs, phase] = gathered(getattr(state.basis, name))
        state = sharding.reshard(job.mesh, state)  # several devices: see reshard
        last = call + 1 == schedule.n_calls
        state, (m, info, ends) = compiled(hyper, job.model, state, jnp.asarray(last))
        rows = slice(call * schedule.length, (call + 1) * schedule.length)
        for name in learner.UpdateLog._fields:
            metrics[name][runs, rows] = gathered(getattr(m, name))
        if call == 0:
            summary.record_evaluation(metrics, "imitated", runs, gathered(ends.start))
        if last:
            summary.record_evaluation(metrics, "final", runs, gathered(ends.end))
        metrics["wall_time"][runs, rows] = time.perf_counter() - t0
        if schedule.refit_after[call]:
            for column, field in rundir.REFIT_COLUMNS.items():
                metrics[column][runs, rows.stop - 1] = gathered(getattr(info, field))
        yield call, rows, state, info


def _merge(state, part, rows: range):
    """The whole batch's state with rows [start, stop) taken from one chunk's (padded) state; a
    chunk of the whole batch is that state, unpadded (host arrays: no device operation, each of
    which a cold run would compile)."""
    part = sharding.gather(part)
    if rows.start == 0 and rows.stop == jax.tree.leaves(state)[0].shape[0]:
        return jax.tree.map(lambda x: x[: len(rows)], part)
    return jax.tree.map(lambda whole, x: whole.at[rows.start : rows.stop].set(x[: len(rows)]), state, part)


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
