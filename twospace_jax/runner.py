"""Entry point of a run: the host loop that compiles ONE program and calls it, with progress,
checkpoints and a stop on signals.

A batch (:mod:`batch`: a run's seeds, or a sweep's settings x seeds) of prepared problems
(:func:`problem.prepare`: everything that can fail on bad input, before anything is compiled or
written) is laid out (:func:`layout`), its program — a vmapped two-space iteration (a ``lax.scan``
of PI² updates plus the basis refit, made in :mod:`programs`) — compiled once, its compilation
timed apart, and called once per phase (plain PI²: once per chunk of updates, so progress can be
shown), checkpointing as ``checkpoint.Schedule`` says. SIGINT and SIGTERM stop it between two
calls, saved (``interrupt.Interrupted``). The same program scores the imitated and the final
policies (its first and last calls); :mod:`summary` summarises the results. Host code only.
"""

import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import batch
from twospace_jax import checkpoint as checkpoint_lib
from twospace_jax import cluster
from twospace_jax import config as config_lib
from twospace_jax import interrupt
from twospace_jax import layout as layout_lib
from twospace_jax import learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs, progress, rundir, sharding, summary
from twospace_jax.config import Config
from twospace_jax.interrupt import Interrupted, stop_on_signals, unless_stopped
from twospace_jax.progress import in_call_every, in_call_reporter
from twospace_jax.problem import Problem
from twospace_jax.summary import Result
from twospace_jax.types import Hyper, RefitSpec, Spec


class Job(NamedTuple):
    """A batch laid out for the host loop: what runs, in which chunks, and its record."""

    config: Config  # the first problem's: the batch shares every value the loop reads of it
    spec: Spec  # the batch's (roll-outs padded to the largest count)
    schedule: layout_lib.Plan
    model: Any  # the MJX model every run shares (None: kinematic)
    refit: RefitSpec | None
    hyper: Hyper  # [runs]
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
    return run_many([problem or problem_lib.prepare(cfg)], seeds=seeds, **options)[0]


def layout(problems: list[Problem], seeds: int, max_batch: int | None) -> Job:
    """The batch of ``problems`` x ``seeds`` (problem-major, then seed), sharded over every
    device in chunks of at most ``max_batch`` runs. ConfigError for problems one program
    cannot serve (``layout.spec_of``) or seeds out of range."""
    first = problems[0]
    cfg = first.config
    spec = layout_lib.spec_of(problems)
    schedule = layout_lib.plan(cfg)
    n_runs = len(problems) * seeds
    hyper, state = batch.stacked(problems, seeds, spec, init=programs.initializer())
    dtype = np.asarray(first.weights).dtype
    metrics = {**rundir.empty_metrics(n_runs, schedule.n_calls * schedule.length, cfg.twospace.n_phases,
                                      state.basis.centres.shape[1:], dtype),
               **summary.empty_evaluations(n_runs, spec.task.dmp.n_steps, spec.task.n_dofs, dtype)}
    mesh = sharding.mesh()
    chunk = sharding.padded_size(min(n_runs, max_batch or n_runs), mesh.size)
    chunks = [range(i, min(i + chunk, n_runs)) for i in range(0, n_runs, chunk)]
    fingerprint = config_lib.fingerprint([p.config for p in problems], seeds=seeds)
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
    after_save: Callable[[], Path] | None = None,
    abandon_compile: bool = False,
    live: bool = False,
) -> list[Result]:
    """Run several problems x ``seeds`` seeds as ONE batched program; one Result per problem.

    The batch (problem-major, then seed) is sharded over every device; a batch larger than
    ``max_batch`` runs in chunks of that size through the same compiled program.
    ``progress`` receives one-line status messages. With ``checkpoint_dir`` checkpoints are saved
    as ``checkpoint.Schedule`` says; ``resume`` continues from the latest one there. ``finish``
    receives the results before the final checkpoint is saved (the command line writes the run
    directory there), so a failing final save (SaveError, raised after it) cannot lose them.
    ``after_save`` is called after every save and returns the checkpoints' folder from then on.
    SIGINT or SIGTERM stops the run after the compiled call in flight, saved: ``interrupt.Interrupted``;
    with ``abandon_compile`` (the command line's, whose process then exits) one during the
    compilation stops it within a tenth of a second, the compilation left to a daemon thread.
    ``live``: progress on a terminal, from inside a call of many updates too (``progress.in_call_every``).
    """
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    job = layout(problems, seeds, max_batch)
    saves = checkpoint_lib.Schedule(checkpoint_dir, job.meta, checkpoint_every, job.refit is not None, after_save)
    now = {"compiling": True, "saved": 0}  # what a signal would stop: for the line it gets at once
    if resume:
        now["saved"] = checkpoint_lib.resume_step(checkpoint_dir)
    with stop_on_signals(lambda: say(interrupt.stopping_notice(now, saves, job.total)),
                         lambda: interrupt.stopped_at_once(now, saves, job.total)) as stopped:
        state, metrics, done = job.state, job.metrics, 0  # done: compiled calls completed (a checkpoint's step)
        if resume:
            state, metrics, done = checkpoint_lib.resume(checkpoint_dir, state, metrics, job.meta)
            say(f"resumed after call {done}/{job.total}")
        now["abandon"] = abandon_compile and jax.process_count() == 1
        every = in_call_every(job.config, job.schedule, live and progress is not None and jax.process_count() == 1)
        compiled, compile_time = _compile(job, state, say, stopped if now["abandon"] else None, done, every)
        now["compiling"] = False
        if cluster.anywhere(stopped()):  # during compilation: no call completed in this process
            raise Interrupted(done, job.total, resumable=done > 0)
        t0 = time.perf_counter()
        reporter = every and in_call_reporter(say, job.config, job.schedule, done, job.total, t0)
        state = _loop(job, compiled, state, metrics, done, saves, stopped, say, t0, reporter)
        run_time = time.perf_counter() - t0 - saves.seconds

        timing = {"compile_time_s": compile_time, "run_time_s": run_time, "checkpoint_time_s": saves.seconds}
        results = summary.results(problems, seeds, job.spec, job.schedule, state, metrics, timing, started)
        if finish is not None:
            finish(results)
            saves.moved()  # the results are worth keeping: an --overwrite's new run takes the old one's place
        saves.final(job.total, state, metrics, results_written=finish is not None, say=say)
    return results


def _compile(job: Job, state, say, stopped=None, done: int = 0, every: int = 0) -> tuple[Any, float]:
    """The batch's program compiled for one chunk (every chunk's shape; ``every``: ``progress.in_call_every``)
    and its seconds. Given ``stopped``, a signal ends the wait: Interrupted (``interrupt.unless_stopped``)."""
    plan, search = job.schedule, job.spec.search
    calls = f"{plan.length} of the {plan.n_calls * plan.length} updates a call" if plan.n_calls > 1 else \
        f"all {plan.length} updates in one call"
    what = (f"{calls}{', then the basis refit' if job.refit else ''}; {search.n_rollouts} roll-outs x "
            f"{job.n_runs} run(s){f' in chunks of {job.chunk}' if len(job.chunks) > 1 else ''}")
    say(f"compiling the learning program ({what}; {job.spec.task.sim.backend} on {summary.device_name()}) ...")
    t0 = time.perf_counter()
    placed = sharding.place(job.mesh, *(sharding.take(x, job.chunks[0], job.chunk) for x in (job.hyper, state)))

    def build():  # with a host callback (every, MuJoCo C's), JAX can neither export nor cache it
        jitted, spec = programs.batched_iteration(job.spec, job.refit, plan.length, every, job.n_runs), job.spec
        return programs.compiled_program(jitted, (placed[0], job.model, placed[1], jnp.asarray(True)), name="iteration",
                                         options=programs.compiler_options(spec, job.n_runs),
                                         key=(spec, job.refit, plan.length), exportable=programs.exportable(spec, every))

    # The worker thread does not see the caller's thread-local JAX settings (jax.enable_x64(...)):
    # only the command line, a process that runs alone, abandons a compilation.
    compiled = build() if stopped is None else unless_stopped(build, stopped, done, job.total)
    seconds = time.perf_counter() - t0
    say(f"compiled in {seconds:.1f} s\n{progress.LEGEND}")
    return compiled, seconds


def _loop(job: Job, compiled, state, metrics, done: int, saves, stopped, say, t0: float, reporter=None):
    """The host loop: every compiled call of every chunk after the first ``done`` (a resumed run's), recorded into
    ``metrics``, a progress line after each (and inside it: ``progress.in_call_reporter``), checkpoints when due
    and a stop between two calls when a signal came. Returns the whole batch's final state."""
    schedule = job.schedule
    for index, rows_b in enumerate(job.chunks):
        start = done - index * schedule.n_calls  # calls of this chunk already done (resume)
        if start >= schedule.n_calls:
            continue
        runs = np.asarray(rows_b)
        placed = sharding.place(job.mesh, *(sharding.take(x, rows_b, job.chunk) for x in (job.hyper, state)))
        report = reporter and (lambda call, i=index: reporter(i, call))  # noqa: E731
        for call, rows, chunk_state, info in _calls(compiled, job, *placed, runs, metrics, start, t0, report):
            done += 1
            say(progress.progress_line(job.config, schedule, call, metrics, runs, rows, info, start))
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


def _calls(compiled, job: Job, hyper, state, runs: np.ndarray, metrics, start: int, t0: float, report=None):
    """The compiled calls ``start``.. of one chunk of runs, recorded into ``metrics`` (with the
    imitated policies' roll-outs from the first call, the final ones' from the last); yields
    (call, its metric rows, the chunk's state, refit info) after each (``report``: see ``progress.live``)."""
    schedule = job.schedule
    gathered = lambda tree: jax.tree.map(lambda x: sharding.gather(x)[: runs.size], tree)  # noqa: E731
    for call in range(start, schedule.n_calls):
        phase = schedule.phase_of_call[call]
        if call == 0 or schedule.phase_of_call[call - 1] != phase:
            for name in rundir.BASIS_FIELDS:
                metrics[f"phase_{name}"][runs, phase] = gathered(getattr(state.basis, name))
        state = sharding.reshard(job.mesh, state)  # several devices: see reshard
        last = call + 1 == schedule.n_calls
        with progress.live(report and report(call)):  # until its metrics are gathered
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
