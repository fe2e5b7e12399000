"""What a run tells the user while it runs: its progress line, and the stream it goes to.

:func:`progress_line` is one status line after a compiled call (a :class:`Bar`: figures first,
and on a terminal only the parts that fit its width, at any width from 60 on); :func:`printer`
prints messages on stderr, redrawing a :class:`Bar` in place on a terminal and breaking any other
message at words to the terminal's width; :func:`say_line` prints one line (a stop, an error, the
last line) the same way on any stream; :func:`end_bar` ends an open bar line before anything else
is printed. Host code.
"""

import contextlib
import os
import shutil
import sys
import textwrap
import threading
import time

import numpy as np

_BAR = {}  # "stream": the stream whose last line is a progress bar not yet ended by a newline
_LIVE = {}  # "report": where the compiled call in flight sends its in-call counts (see tick)
# Held while a line is written and _BAR follows it: the main thread, a signal's notice (the watcher
# thread, or a handler that interrupted the main thread while it held it) and in-call reports write.
_WRITING = threading.Lock()
_WAIT_S = 0.2  # how long a writer waits for it (below interrupt._GRACE_S: a notice then falls to the watcher)

# What the progress line's figures are, said once before the first of them (the final cost, after
# the last update, is a third figure: the last line's, summary.json's final_cost).
LEGEND = ("progress: policy = the mean policy's cost before each update, best = the lowest cost of any "
          "roll-out so far")


class Bar(str):
    """A progress line that a terminal redraws in place: its ``parts``, most important first,
    joined by two spaces; :meth:`fit` keeps the leading parts that fit a width."""

    def __new__(cls, parts):
        bar = super().__new__(cls, "  ".join(parts))
        bar.parts = tuple(parts)
        return bar

    def fit(self, width: int) -> str:
        """The leading parts that fit in ``width`` columns (the first one, cut, if not even it does)."""
        shown = self.parts[0][:width]
        for part in self.parts[1:]:
            if len(shown) + 2 + len(part) > width:
                break
            shown += "  " + part
        return shown


@contextlib.contextmanager
def _writing():
    """Hold :data:`_WRITING`; RuntimeError where it stays taken (the thread that holds it is the
    one a signal handler interrupted, or it hangs): the caller's line is not written."""
    if not _WRITING.acquire(timeout=_WAIT_S):
        raise RuntimeError("another line is being written")
    try:
        yield
    finally:
        _WRITING.release()


def end_bar() -> None:
    """End an open progress-bar line, so that what is printed next starts a line of its own
    (nothing where another thread is writing one: it ends the bar)."""
    with contextlib.suppress(RuntimeError), _writing():
        _end_bar()


def _end_bar() -> None:
    stream = _BAR.pop("stream", None)
    if stream is not None:
        print(file=stream, flush=True)


def _columns(stream) -> int:
    """The width of the terminal ``stream`` shows on (COLUMNS, else 80, where it cannot say)."""
    try:
        columns = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        columns = shutil.get_terminal_size().columns
    return columns if columns > 0 else 80  # some pseudo-terminals report 0


def wrapped(msg: str, stream) -> str:
    """``msg`` broken at words to the width of the terminal ``stream`` shows on (continued lines
    indented two spaces; a word longer than the width, a path, stays whole), as is elsewhere."""
    if not stream.isatty():
        return msg
    width = _columns(stream) - 1  # a line that fills the last column makes some terminals wrap it empty
    return "\n".join(textwrap.fill(line, width, subsequent_indent="  ", break_long_words=False,
                                    break_on_hyphens=False) or line for line in msg.split("\n"))


def say_line(msg: str, stream=None) -> None:
    """Print ``msg`` on ``stream`` (default: stderr) as a line of its own: an open bar is ended
    first, and on a terminal it is broken at words (:func:`wrapped`)."""
    stream = sys.stderr if stream is None else stream
    with _writing():
        _end_bar()
        print(wrapped(msg, stream), file=stream, flush=True)


def printer(quiet: bool, stream=None):
    """Progress messages on ``stream`` (default: stderr), one per line.

    On a terminal a :class:`Bar` is redrawn in place: back to the line's start and cleared to its
    end each time, so a shorter line leaves nothing of a longer one, and fitted to the terminal's
    width (:meth:`Bar.fit`), as a wrapped line could not be redrawn; any other message is broken at
    words to that width (:func:`say_line`). Elsewhere (a log file) every message is a plain line,
    with no control characters.
    """
    if quiet:
        return lambda msg: None
    stream = sys.stderr if stream is None else stream
    redraw = stream.isatty()

    def say(msg: str) -> None:
        if redraw and isinstance(msg, Bar):
            with _writing():
                print("\r\x1b[K" + msg.fit(_columns(stream) - 1), end="", file=stream, flush=True)
                _BAR["stream"] = stream
            return
        say_line(msg, stream)

    return say


def tick(done) -> None:
    """Host code called from inside a compiled call (``programs.reporting``): ``done`` updates of
    the call in flight are done. Goes to the reporter :func:`live` set, if any; a display that
    fails does not fail the run (an exception here would end the compiled call)."""
    report = _LIVE.get("report")
    if report is not None:
        try:
            report(int(done))
        except Exception:  # noqa: BLE001 - progress is a display; the run goes on without it
            _LIVE.pop("report", None)


@contextlib.contextmanager
def live(report):
    """Inside, the compiled call's in-call counts go to ``report(done)`` (None: nowhere)."""
    if report is not None:
        _LIVE["report"] = report
    try:
        yield
    finally:
        _LIVE.pop("report", None)


# The simulated steps (roll-outs x models x steps x substeps x updates) a compiled call must hold
# for progress from inside it: ~8 s on the 2-core CPU (the 1000-update phase). A program
# that reports from inside its calls is neither stored nor cached (``programs.reporting``): a
# terminal run compiles it every time (SCARA's two-space config: 29-37 s, against 1.3 s warm; its
# 50-update phases of 55k steps run in 0.5 s each and report after each call only).
IN_CALL_MIN_STEPS = 1_000_000


def in_call_every(cfg, schedule, live: bool) -> int:
    """Updates between two progress lines from inside a call (0: none): where the progress shows
    on a terminal (``live``) and a call holds more updates than ~20 lines a run need (a two-space
    phase is one call; plain PI²'s ~20 chunks need none) and at least :data:`IN_CALL_MIN_STEPS`."""
    every = max(1, schedule.n_calls * schedule.length // 20)
    models = cfg.randomize.per_update if cfg.randomize is not None else 1
    steps = schedule.length * (cfg.pi2.n_rollouts + 1) * models * cfg.dmp.n_steps * (cfg.sim.n_substeps or 1)
    return every if live and every < schedule.length and steps >= IN_CALL_MIN_STEPS else 0


def in_call_reporter(say, cfg, schedule, first: int, total: int, t0: float):
    """``reporter(chunk, call)``: where call ``call`` of chunk ``chunk`` sends its in-call counts
    (:func:`tick`): ``say`` gets a line (:func:`in_call_line`) for each new count (one after a
    larger one is dropped) but the call's last, which the line after the call says. ``first``
    of the ``total`` calls were done before this process began (a resume); ``t0``: the first
    call's start."""

    def reporter(chunk: int, call: int):
        seen, before = [0], (chunk * schedule.n_calls + call - first) * schedule.length

        def report(done: int) -> None:
            if seen[0] < done < schedule.length:
                seen[0] = done
                share = (before + done) / ((total - first) * schedule.length)
                say(in_call_line(cfg, schedule, call, done, time.perf_counter() - t0, share))

        return report

    return reporter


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


def _figures(metrics, runs, row: int) -> list[str]:
    """The mean policy's cost, the best cost and σ of update ``row`` (means and the minimum over
    the chunk's runs, labelled so, when it has several); see :data:`LEGEND`."""
    at = lambda name: metrics[name][runs, row]  # noqa: E731
    mean, least = ("mean ", "min ") if runs.size > 1 else ("", "")
    return [f"{mean}policy {np.nanmean(at('cost')):.4g}", f"{least}best {np.nanmin(at('best_cost')):.4g}",
            f"{mean}σ {np.nanmean(at('sigma')):.3g}"]


def _bar(done: int, total: int) -> str:
    cells = round(20 * done / total)
    return f"[{'#' * cells}{'.' * (20 - cells)}]"


def progress_line(cfg, schedule, call, metrics, runs, rows, info, first_call=0) -> Bar:
    """One status line for the runs of the current chunk after a compiled call: the policy's cost,
    the best cost and σ first (:func:`_figures`), then the update and phase, the refit's outcome and failed
    roll-outs, the time so far and left (see :func:`_timing`), and last the bar."""
    last = rows.stop - 1
    total = schedule.n_calls * schedule.length
    at = lambda name: metrics[name][runs, last]  # noqa: E731
    parts = [*_figures(metrics, runs, last), f"update {rows.stop}/{total}"]
    if cfg.twospace.n_phases > 1:
        parts.append(f"phase {schedule.phase_of_call[call] + 1}/{cfg.twospace.n_phases}")
    if info is not None and schedule.refit_after[call]:
        parts.append(f"refit kept {int(np.sum(at('refit_accepted')))}/{runs.size}")
    failed = int(metrics["n_failed"][runs, rows].sum())
    if failed:
        parts.append(f"failed roll-outs {failed}")
    parts += [_timing(schedule, call, metrics, runs, first_call), _bar(rows.stop, total)]
    return Bar(parts)


def in_call_line(cfg, schedule, call, done, elapsed: float, share: float) -> Bar:
    """The status line of a compiled call in flight, ``done`` of its updates done (``tick``): the
    update and phase, the time so far (``elapsed`` s since the first call began) and left, where
    ``share`` of this process's updates are done, and the bar. No figures: those of the call in
    flight come after it (a finished call's would be read as the current update's)."""
    total = schedule.n_calls * schedule.length
    update = call * schedule.length + done
    parts = [f"update {update}/{total}"]
    if cfg.twospace.n_phases > 1:
        parts.append(f"phase {schedule.phase_of_call[call] + 1}/{cfg.twospace.n_phases}")
    left = f", ~{_clock(elapsed * (1 - share) / share)} left" if 0 < share < 1 else ""
    return Bar([*parts, f"{_clock(elapsed)} elapsed{left}", _bar(update, total)])
