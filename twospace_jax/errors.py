"""The exceptions users see, and the command line's exit codes."""

EXIT_BAD_INPUT = 2  # bad input: nothing was written
EXIT_FAILED = 3  # the run diverged or produced nothing finite (results written, status in summary.json)
EXIT_INTERRUPTED = 130  # Ctrl-C / SIGTERM: the last completed call was checkpointed


class ConfigError(ValueError):
    """A user-facing input error: the message names the key or file and what was expected.

    The command line turns it into one line on stderr and exit code 2, before anything is written.
    """


class AfterRunError(Exception):
    """A step after a run's results were written failed (its plots): one line, exit EXIT_FAILED."""
