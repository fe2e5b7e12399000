"""What a run tells the user while it runs: its progress line, and the stream it goes to.

:func:`progress_line` is one status line after a compiled call (a :class:`Bar`: figures first,
and on a terminal only the parts that fit its width, at any width from 60 on); :func:`printer`
prints messages on stderr, redrawing a :class:`Bar` in place on a terminal; :func:`end_bar` ends an
open bar line before anything else is printed. Host code.
"""

import os
import shutil
import sys

import numpy as np

_BAR = {}  # "stream": the stream whose last line is a progress bar not yet ended by a newline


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


def end_bar() -> None:
    """End an open progress-bar line, so that what is printed next starts a line of its own."""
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


def printer(quiet: bool, stream=None):
    """Progress messages on ``stream`` (default: stderr), one per line.

    On a terminal a :class:`Bar` is redrawn in place: back to the line's start and cleared to its
    end each time, so a shorter line leaves nothing of a longer one, and fitted to the terminal's
    width (:meth:`Bar.fit`), as a wrapped line could not be redrawn. Elsewhere (a log file) every
    message is a plain line, with no control characters.
    """
    if quiet:
        return lambda msg: None
    stream = sys.stderr if stream is None else stream
    redraw = stream.isatty()

    def say(msg: str) -> None:
        if redraw and isinstance(msg, Bar):
            print("\r\x1b[K" + msg.fit(_columns(stream) - 1), end="", file=stream, flush=True)
            _BAR["stream"] = stream
            return
        end_bar()
        print(msg, file=stream, flush=True)

    return say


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


def progress_line(cfg, schedule, call, metrics, runs, rows, info, first_call=0) -> Bar:
    """One status line for the runs of the current chunk after a compiled call: cost, best cost
    and σ first (means and the minimum over the chunk's runs, labelled so, when it has several),
    then the update and phase, the refit's outcome and failed roll-outs, the time so far and left
    (see :func:`_timing`), and last the bar."""
    last = rows.stop - 1
    total = schedule.n_calls * schedule.length
    done = round(20 * rows.stop / total)
    at = lambda name: metrics[name][runs, last]  # noqa: E731
    mean, least = ("mean ", "min ") if runs.size > 1 else ("", "")
    parts = [f"{mean}cost {np.nanmean(at('cost')):.4g}", f"{least}best {np.nanmin(at('best_cost')):.4g}",
             f"{mean}σ {np.nanmean(at('sigma')):.3g}", f"update {rows.stop}/{total}"]
    if cfg.twospace.n_phases > 1:
        parts.append(f"phase {schedule.phase_of_call[call] + 1}/{cfg.twospace.n_phases}")
    if info is not None and schedule.refit_after[call]:
        parts.append(f"refit kept {int(np.sum(at('refit_accepted')))}/{runs.size}")
    failed = int(metrics["n_failed"][runs, rows].sum())
    if failed:
        parts.append(f"failed roll-outs {failed}")
    parts += [_timing(schedule, call, metrics, runs, first_call), f"[{'#' * done}{'.' * (20 - done)}]"]
    return Bar(parts)
