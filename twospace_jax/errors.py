"""The one exception users see: bad input, named by its key or file."""


class ConfigError(ValueError):
    """A user-facing input error: the message names the key or file and what was expected.

    The command line turns it into one line on stderr and exit code 2, before anything is written.
    """
