"""One writer per folder: a lock on a run's or sweep's folder name, held for the command's life.

Host code. :func:`hold` takes an exclusive ``flock`` on ``.<name>.lock`` beside the folder (beside,
not inside: ``--overwrite`` builds the new run beside the old one and renames it into place, and a
lock inside would move with it). The kernel releases a ``flock`` when its process ends, however it
ends (an exception, ``os._exit``, SIGKILL), so a crashed run never leaves a folder locked; on a
normal exit the lock file is removed as well. A second command for the same folder gets one line
(ConfigError, exit 2) and touches nothing.
"""

import contextlib
import fcntl
import os
from pathlib import Path

from twospace_jax.errors import ConfigError


def path_of(folder: Path) -> Path:
    """The lock file of ``folder``: ``.<name>.lock`` in its parent."""
    folder = Path(folder).absolute()
    return folder.with_name(f".{folder.name}.lock")


def _acquire(path: Path, folder: Path) -> int:
    """An open descriptor of ``path`` holding its exclusive lock; ConfigError if another process has it.

    The lock file is removed when released, so a process that opened it just before may lock a
    file no longer there: it checks that the locked file is still the one at ``path``, else retries.
    Writing the pid can fail (a full disk: the file is made, its bytes are not): the OSError then
    names ``path``, and a lock file this call made is removed."""
    while True:
        try:
            fd, made = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644), True
        except FileExistsError:
            try:
                fd, made = os.open(path, os.O_RDWR), False
            except FileNotFoundError:  # released and removed in between: take it anew
                continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ConfigError(f"{folder}: another tsjax command (pid {holder}) is writing it; wait for it to "
                              "end or choose another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError as err:
                if made:
                    path.unlink(missing_ok=True)
                os.close(fd)
                raise OSError(err.errno, err.strerror, str(path)) from None
            return fd
        os.close(fd)


@contextlib.contextmanager
def hold(folder: Path):
    """Inside, this process is the one writer of ``folder`` (see the module's docstring)."""
    folder = Path(folder)
    folder.absolute().parent.mkdir(parents=True, exist_ok=True)
    path = path_of(folder)
    fd = _acquire(path, folder)
    try:
        yield
    finally:
        path.unlink(missing_ok=True)  # still holding it: a newcomer finds it gone, or its own
        os.close(fd)
