"""A stop on SIGINT or SIGTERM between two compiled calls (the host loop's), and what it says.

Host code: :func:`stop_on_signals` turns a first signal into a flag the loop reads after the call
in flight; :class:`Interrupted` is what the loop raises then; :func:`unless_stopped` waits for a
compilation in a worker thread so that a signal ends the wait at once.
"""

import contextlib
import signal
import threading
from typing import Callable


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
