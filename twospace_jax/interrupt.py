"""A stop on SIGINT or SIGTERM between two compiled calls (the host loop's), and what it says.

Host code: :func:`stop_on_signals` turns a first signal into a flag the loop reads after the call
in flight; :class:`Interrupted` is what the loop raises then.
"""

import contextlib
import signal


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
