"""The exceptions users see, the command line's exit codes, and what an OS error means to a user."""

import errno

EXIT_BAD_INPUT = 2  # bad input: nothing was written
EXIT_FAILED = 3  # the run diverged or produced nothing finite (results written, status in summary.json)
EXIT_INTERRUPTED = 130  # Ctrl-C / SIGTERM: the last completed call was checkpointed


class ConfigError(ValueError):
    """A user-facing input error: the message names the key or file and what was expected.

    The command line turns it into one line on stderr and exit code 2, before anything is written.
    """


class AfterRunError(Exception):
    """A step after a run's results were written failed (its plots): one line, exit EXIT_FAILED."""


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def os_reason(err: OSError) -> str:
    """What an OSError means to a user: 'disk full', 'read-only file system' or its own text."""
    if err.errno in _DISK_FULL:
        return f"disk full: {err.strerror or 'No space left on device'}"
    if err.errno == errno.EROFS:
        return "read-only file system"
    return err.strerror or str(err)


def os_hint(err: OSError, then: str) -> str:
    """``then`` (the command to run next) with the condition under which it helps, or '' where
    waiting does not help (a read-only file system: write elsewhere)."""
    if err.errno in _DISK_FULL:
        return f"; once there is room: {then}"
    if err.errno == errno.EROFS:
        return "; choose an --out on a writable file system"
    return f"; then: {then}"
