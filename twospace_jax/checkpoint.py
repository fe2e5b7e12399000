"""Checkpoints of a run with orbax: the batched run state, the metrics so far and what produced them.

When a run saves is :class:`Schedule`'s (the host loop asks it after every call). Orbax writes into a temporary folder and
renames it when complete, and the previous checkpoint is kept until the next one is finished, so
a crash during a save never leaves the last good one unusable. PRNG keys are stored as their raw
key data. Orbax's own log lines and errors never reach the user: a failure is one exception here.
In a job of several processes every process holds the same host arrays: process 0 alone saves,
each process restores alone, and orbax is told so (it would otherwise wait for all of them).
"""

import contextlib
import logging
import re
import shutil
import sys
import threading
import time
import traceback
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from twospace_jax import cluster
from twospace_jax.errors import ConfigError, os_reason

NO_CHECKPOINT = "no checkpoint yet: start again with --overwrite"


class SaveError(OSError):
    """A checkpoint could not be written (e.g. a full disk); the previous one is untouched."""


@contextlib.contextmanager
def _manager(directory: Path):
    """An orbax manager of ``directory`` (made here if missing), closed on leaving; orbax's own
    reports are dropped.

    The folder is made here, not by orbax's ``create=True``: orbax 0.11 to 0.12.12 refuse that
    together with ``active_processes`` (NotImplementedError), and every save would fail."""
    _drop_orbax_reports()
    root = Path(directory).resolve()
    root.mkdir(parents=True, exist_ok=True)
    me = jax.process_index()  # this process alone (see the module's docstring)
    alone = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=False, multiprocessing_options=alone)
    with ocp.CheckpointManager(root, options=options) as manager:
        yield manager


def _drop_orbax_reports() -> None:
    """Keep orbax's own reports from the user; the failure itself reaches the caller of
    :func:`save` or :func:`restore` as one exception, which this module turns into one message.

    Orbax logs a damaged checkpoint as an error although we fall back from it; a failed write (a
    full disk) also escapes from its worker threads and, seconds later, from tensorstore's threads
    calling back into orbax's closed event loops ("Event loop is closed"). So the process's error
    hooks are wrapped, for good, to drop just those (see :func:`_from_orbax`); once per hook in place.
    """
    for name in ("absl", "asyncio"):  # asyncio: an orbax future's failure, reported when it is collected
        log = logging.getLogger(name)
        if _not_orbax_record not in log.filters:
            log.addFilter(_not_orbax_record)
    hooks = ((threading, "excepthook", lambda a: (a.exc_value, a.exc_traceback)),
             (sys, "unraisablehook", lambda u: (u.exc_value, u.exc_traceback)),
             (sys, "excepthook", lambda _type, value, tb: (value, tb)))
    for owner, name, exception_of in hooks:
        hook = getattr(owner, name)
        if not getattr(hook, "drops_orbax", False):
            setattr(owner, name, _dropping(hook, exception_of))


def _dropping(hook, exception_of):
    """``hook``, except for reports of an exception of orbax's (:func:`_from_orbax`)."""

    def filtered(*args):
        if not _from_orbax(*exception_of(*args)):
            hook(*args)

    filtered.drops_orbax = True
    return filtered


def _from_orbax(exc, tb) -> bool:
    """Raised in orbax's or tensorstore's code, or asyncio's complaint about a closed event loop."""
    if isinstance(exc, RuntimeError) and str(exc) == "Event loop is closed":
        return True
    return any(_ORBAX_CODE.search(frame.filename) for frame in traceback.extract_tb(tb))


_ORBAX_CODE = re.compile(r"[/\\](orbax|tensorstore)[/\\]")


def _not_orbax_record(record: logging.LogRecord) -> bool:
    """A logging filter: drop orbax's own log records, reports of an exception of orbax's, and
    asyncio's of a future nobody awaited (only orbax runs event loops here; tensorstore fails
    them with errors that carry no Python frames)."""
    if record.exc_info and record.exc_info[1] is not None and _from_orbax(*record.exc_info[1:]):
        return False
    if record.name == "asyncio" and record.getMessage().startswith("Future exception was never retrieved"):
        return False
    return not _ORBAX_CODE.search(record.pathname)


def _to_disk(state) -> dict[str, np.ndarray]:
    """The state as a flat dict of host arrays: raw key data, and no zero-size leaves (orbax
    refuses them; they hold nothing, e.g. an empty re-use buffer)."""
    leaves = jax.tree.leaves(state._replace(key=jax.random.key_data(state.key)))
    return {f"leaf{i:03d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x)}


def _from_disk(flat: dict, like_state):
    like = like_state._replace(key=jax.random.key_data(like_state.key))
    leaves, treedef = jax.tree.flatten(like)
    leaves = [flat.get(f"leaf{i:03d}", x) for i, x in enumerate(leaves)]
    state = jax.tree.unflatten(treedef, [jnp.asarray(x) for x in leaves])
    return state._replace(key=jax.random.wrap_key_data(state.key))


def save(directory: Path, step: int, state, metrics: dict[str, np.ndarray], meta: dict) -> None:
    """Save after ``step`` compiled calls; blocks until the checkpoint is complete on disk.

    Raises SaveError (naming the folder and the cause) if it cannot be written. Only the
    writing process (:func:`cluster.is_writer`) saves."""
    if not cluster.is_writer():
        return
    try:
        with _manager(directory) as manager:
            for stale in (s for s in manager.all_steps() if s >= step):  # damaged ones a resume skipped:
                manager.delete(stale)  # orbax would silently not save over (or after) them
            manager.save(
                step,
                args=ocp.args.Composite(
                    state=ocp.args.StandardSave(_to_disk(state)),
                    history=ocp.args.StandardSave(metrics),
                    meta=ocp.args.JsonSave({**meta, "step": step}),
                ),
            )
            manager.wait_until_finished()
    except Exception as err:  # noqa: BLE001 - orbax and tensorstore wrap OS errors in their own types
        _remove_partial(directory)
        raise SaveError(f"{directory}: checkpoint {step} not saved ({_cause(err)})") from None


def _remove_partial(directory: Path) -> None:
    """Delete the temporary folders of a failed save (orbax's ``*.orbax-checkpoint-tmp*``): they are
    this save's, and the previous checkpoint stays as it was."""
    for tmp in Path(directory).glob("*.orbax-checkpoint-tmp*"):
        shutil.rmtree(tmp, ignore_errors=True)


def _cause(err: BaseException) -> str:
    """Why ``err`` happened, in one line: the first OS error's text down its chain of causes (e.g.
    'disk full: No space left on device'); where the chain holds none, the innermost error's type
    and first line (e.g. 'NotImplementedError: Option create=True ... is not supported.')."""
    chain = [err]
    while (inner := chain[-1].__cause__ or chain[-1].__context__) is not None and inner not in chain:
        chain.append(inner)
    os_error = next((e for e in chain if isinstance(e, OSError)), None)
    if os_error is not None and os_error.strerror:
        return os_reason(os_error)
    cause = os_error or chain[-1]
    first_line = str(cause).strip().split("\n")[0]
    return f"{type(cause).__name__}: {first_line}" if first_line else type(cause).__name__


def _readable_steps(manager, directory: Path):
    """(step, meta) of the checkpoints whose metadata reads, newest first."""
    for step in sorted(manager.all_steps(), reverse=True):
        try:
            meta = manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        except Exception:  # noqa: BLE001 - damaged (e.g. a crash mid-write): try the previous one
            continue
        yield step, meta


def _open(directory: Path):
    """The manager of a run's checkpoints; ConfigError if the run never completed one (it was
    stopped before its first compiled call finished, or its first save never completed)."""
    directory = Path(directory)
    if not directory.is_dir() or not any(p.name.isdigit() for p in directory.iterdir()):
        raise ConfigError(f"--resume {directory.parent}: {NO_CHECKPOINT}")
    return _manager(directory)


def resume_step(directory: Path) -> int:
    """The step of the latest readable checkpoint (0 where there is none)."""
    try:
        return int(read_meta(directory).get("step", 0))
    except ConfigError:
        return 0


def read_meta(directory: Path) -> dict:
    """The metadata of the latest readable checkpoint (ConfigError if there is none)."""
    with _open(directory) as manager:
        for _, meta in _readable_steps(manager, directory):
            return meta
    raise ConfigError(f"--resume {directory.parent}: holds no complete checkpoint ({NO_CHECKPOINT})")


def restore(directory: Path, like_state, like_metrics: dict, expected_fingerprint: str):
    """The latest readable checkpoint: (state, metrics, meta). ConfigError if none is usable."""
    with _open(directory) as manager:
        for step, meta in _readable_steps(manager, directory):
            if meta.get("fingerprint") != expected_fingerprint:
                raise ConfigError(f"--resume: checkpoint {step} in {directory} belongs to another config")
            try:
                restored = manager.restore(
                    step,
                    args=ocp.args.Composite(
                        state=ocp.args.StandardRestore(_to_disk(like_state)),
                        history=ocp.args.StandardRestore(like_metrics),
                    ),
                )
            except Exception:  # noqa: BLE001 - damaged arrays: try the previous one
                continue
            return _from_disk(restored["state"], like_state), dict(restored["history"]), meta
    raise ConfigError(f"--resume: no readable checkpoint in {directory}")


# --------------------------------------------------------------------------------------------
# When a run saves, and where it resumes.


class Schedule:
    """When a run saves: a two-space run after every phase; plain PI² after its first call, at
    most ``every`` seconds apart, and at the end of each ``--max-batch`` chunk; any run when it is
    stopped by a signal, and finally after its results are written (``final``).

    ``after_save`` (if given) is called after every save and returns where the checkpoints are
    from then on (``--overwrite`` moves the new run into the old one's place at its first save)."""

    def __init__(self, directory: Path | None, meta: dict, every: float, two_space: bool, after_save=None):
        self.directory, self.meta, self.every, self.two_space = directory, meta, every, two_space
        self.enabled = directory is not None
        self.after_save = after_save
        self.last = time.perf_counter()
        self.seconds = 0.0  # time spent saving (kept out of the run time)
        self.step = 0  # the last step saved by this process (0: none)

    def due(self, done: int, chunk_end: bool) -> bool:
        return self.two_space or done == 1 or chunk_end or time.perf_counter() - self.last > self.every

    def save(self, done: int, state, metrics) -> None:
        t = time.perf_counter()
        save(self.directory, done, state, metrics, self.meta)
        self.step = done
        self.moved()
        self.last = time.perf_counter()
        self.seconds += self.last - t

    def moved(self) -> None:
        """Something worth keeping was written (a checkpoint, the results): ``after_save`` may move
        the run (see the class), and the checkpoints are where it says from then on."""
        if self.after_save is not None:
            self.directory = self.after_save()

    def final(self, done: int, state, metrics, *, results_written: bool, say) -> None:
        """The last checkpoint. Failing, it raises SaveError if the results are already on disk
        (the caller must say so), and otherwise only reports, as the results are still to return."""
        if not self.enabled:
            return
        say("saving the checkpoint ...")
        try:
            self.save(done, state, metrics)
        except SaveError as err:
            if results_written:
                raise SaveError(f"{err}; the results are written") from None
            say(f"warning: {err}")


def resume(directory: Path, state, metrics: dict, meta: dict):
    """(state, metrics, calls done) from the latest checkpoint; ConfigError if it cut the batch
    into other chunks than this run would (another --max-batch or device count)."""
    state, metrics, saved = restore(directory, state, metrics, meta["fingerprint"])
    if saved.get("chunks", meta["chunks"][:1]) != meta["chunks"]:
        raise ConfigError(f"--resume: {directory} ran in chunks {saved.get('chunks')} of the batch, this "
                          f"machine would run {meta['chunks']} (another device count): resume it where it ran")
    return state, metrics, int(saved["step"])
