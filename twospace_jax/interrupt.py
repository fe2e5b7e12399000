"""A stop on SIGINT or SIGTERM between two compiled calls (the host loop's), and what it says.

Host code: :func:`stop_on_signals` turns a first signal into a flag the loop reads after the call
in flight, and says at once what will happen; :class:`Interrupted` is what the loop raises then
(or a second signal, at once). :func:`stop_at_once` is the stop of a command with no loop to
save (``tsjax eval``): at once, one line.
"""

import contextlib
import os
import signal
import sys
import threading
import time
from typing import Callable

from twospace_jax import progress
from twospace_jax.errors import EXIT_INTERRUPTED


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run between two compiled calls: ``done`` of ``total`` calls
    completed; ``resumable``: a checkpoint holds them (or earlier ones), so ``--resume`` goes on."""

    def __init__(self, done: int, total: int, resumable: bool, at_once: bool = False):
        if at_once:
            what = "stopped at once by a second signal; " + (
                f"the last checkpoint, of call {done}/{total}, is kept" if resumable else "nothing was saved")
        else:
            what = f"interrupted after call {done}/{total}"
        super().__init__(what)
        self.done, self.total, self.resumable, self.at_once = done, total, resumable, at_once


@contextlib.contextmanager
def stop_on_signals(notice=None, abort=None):
    """Inside, a first SIGINT or SIGTERM only sets a flag, so a compiled call or a save in flight
    completes (killing orbax mid-save leaves asyncio tracebacks and a partial checkpoint), and
    ``notice()`` (if given) says at once what will happen; a second one stops at once: it raises
    ``abort()`` (an :class:`Interrupted` saying what was saved), else KeyboardInterrupt. Yields a
    function: has one come? The previous handlers are restored on leaving. Outside the main
    thread nothing changes (Python allows handlers only there).

    "At once" holds while the main thread is inside XLA's compiler too, where Python runs no
    handler until the compile returns (~16 s for SCARA): a watcher thread (:func:`_watch`) answers
    for it."""
    caught, answered = [], []

    def handler(signum, _frame):
        caught.append(signum)
        if len(caught) > 1:
            answered.append(signum)
            raise KeyboardInterrupt if abort is None else abort()
        if notice is not None and not answered:
            try:
                notice()
                answered.append(signum)
            except RuntimeError:  # the signal came while this thread was writing stderr: the watcher says it
                pass

    with _handlers(handler) as previous:
        with _watch(caught, answered, notice, abort) if previous and notice is not None else contextlib.nullcontext():
            yield lambda: bool(caught)


@contextlib.contextmanager
def _handlers(handler):
    """``handler`` for SIGINT and SIGTERM inside, the previous ones restored on leaving; yields the
    previous handlers ({}: not the main thread, where Python allows none and nothing changes)."""
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread
                break
        yield previous
    finally:
        for sig, old in previous.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)


_GRACE_S = 0.3  # how long the watcher leaves the main thread to answer a signal itself


@contextlib.contextmanager
def _watch(caught: list, answered: list, notice, abort):
    """A thread that reads the signal wakeup pipe (written by the C-level handler at once) and,
    where the main thread's handler has not run within :data:`_GRACE_S`, answers for it: the
    notice on a first signal; on a second, the one line of ``abort()`` and exit code 130 (the
    process ends there: the main thread cannot be stopped inside the compiler)."""
    read, write = os.pipe()
    os.set_blocking(write, False)
    try:
        before = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
    except ValueError:  # not the main thread
        os.close(read), os.close(write)
        yield
        return

    def watch():
        seen = 0
        while byte := os.read(read, 1):
            if byte[0] not in (signal.SIGINT, signal.SIGTERM):
                continue
            seen += 1
            time.sleep(_GRACE_S)
            if len(answered) >= min(seen, 2) or (seen > 1 and len(caught) >= seen):
                continue  # the main thread said it (a first signal's notice) or stops (a second's)
            answered.append(seen)
            if seen == 1:
                with contextlib.suppress(RuntimeError):  # a line held by a hung writer: no notice
                    notice()
            else:
                _last_line(f"tsjax: {abort()}")
                os._exit(EXIT_INTERRUPTED)

    thread = threading.Thread(target=watch, name="tsjax-signals", daemon=True)
    thread.start()
    try:
        yield
    finally:
        signal.set_wakeup_fd(before)
        os.close(write)  # the watcher reads end-of-file and ends
        thread.join(timeout=1.0)
        os.close(read)


@contextlib.contextmanager
def stop_at_once(line: str):
    """Inside, a SIGINT or SIGTERM stops at once, for a command whose work is cheap to redo and
    written only at its end (``tsjax eval``): KeyboardInterrupt in the main thread, which the
    command answers with ``line`` and exit 130, having removed what it was writing. Where the main
    thread cannot answer within :data:`_GRACE_S` (inside XLA's compiler or a compiled call, before
    anything is written), a watcher thread prints ``line`` and ends the process, exit 130. The
    previous handlers are restored on leaving; outside the main thread nothing changes."""
    taken, claim = [], threading.Lock()

    def first(who: str) -> bool:  # one answer per process: the main thread's or the watcher's
        with claim:
            taken.append(who)
            return len(taken) == 1

    def handler(_signum, _frame):
        if first("main"):
            raise KeyboardInterrupt

    with _handlers(handler) as previous:
        read, write = os.pipe()
        os.set_blocking(write, False)
        before = signal.set_wakeup_fd(write, warn_on_full_buffer=False) if previous else None

        def watch():
            while byte := os.read(read, 1):
                if byte[0] in (signal.SIGINT, signal.SIGTERM):
                    time.sleep(_GRACE_S)
                    if first("watcher"):
                        _last_line(f"tsjax: {line}")
                        os._exit(EXIT_INTERRUPTED)

        thread = threading.Thread(target=watch, name="tsjax-signals", daemon=True)
        if previous:
            thread.start()
        try:
            yield
        finally:
            if previous:
                signal.set_wakeup_fd(before)
            os.close(write)
            if previous:
                thread.join(timeout=1.0)
            os.close(read)


def _last_line(line: str) -> None:
    """The line a watcher prints before it ends the process: after the bar, unless a writer holds it."""
    try:
        progress.say_line(line)
    except RuntimeError:
        print(line, file=sys.stderr, flush=True)


def unless_stopped(build: Callable, stopped: Callable[[], bool], done: int, total: int):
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


def stopping_notice(now: dict, saves, total: int) -> str:
    """What a first Ctrl-C or SIGTERM will do, said at once (the stop itself waits for the call in flight)."""
    saved = max(now["saved"], saves.step)
    kept = f"the checkpoint of call {saved}/{total} is kept" if saved else "nothing to resume yet"
    if now["compiling"] and now.get("abandon"):
        return f"stopping now: the compile is left unfinished (tsjax exits at once); {kept}"
    if now["compiling"]:
        return f"stopping: the compile cannot be cut short, the run stops when it ends; {kept} " \
               "(Ctrl-C again stops at once)"
    return f"stopping after the call in flight, which will be saved; {kept} so far (Ctrl-C again stops at once)"


def stopped_at_once(now: dict, saves, total: int) -> Interrupted:
    """What a second signal stopped: what is saved (the last checkpoint, or nothing)."""
    saved = max(now["saved"], saves.step)
    return Interrupted(saved, total, resumable=saved > 0, at_once=True)
