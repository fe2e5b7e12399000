"""Helpers for bad-input tests: run ``tsjax`` in-process and assert the whole contract — the exit
code, exactly one stderr line naming the key or file, no traceback, and what is on disk afterwards."""

import os
from pathlib import Path

from twospace_jax import cli


def snapshot(root: Path) -> dict[str, bytes | str | None]:
    """Every path under ``root``: relative path -> file bytes (None for a directory, the target's
    name for a symbolic link, which is not followed)."""
    root = Path(root)

    def content(p: Path):
        return os.readlink(p) if p.is_symlink() else None if p.is_dir() else p.read_bytes()

    return {str(p.relative_to(root)): content(p) for p in sorted(root.rglob("*"))}


def call(capsys, argv) -> tuple[int, str, str]:
    """``tsjax *argv`` in this process: (exit code, stdout, stderr); argparse's exits included."""
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exit_:
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def refused(capsys, argv, message: str, *, root: Path, code: int = 2, after: dict | None = None) -> str:
    """Assert ``tsjax *argv`` exits ``code`` with one stderr line containing ``message`` and no
    traceback, and that the tree under ``root`` is then ``after`` (default: exactly as before).
    Returns the line."""
    before = snapshot(root)
    got, out, err = call(capsys, argv)
    lines = err.strip().splitlines()
    assert "Traceback" not in out + err, err
    assert got == code, (got, err)
    assert len(lines) == 1, err
    assert message in lines[0], (message, lines[0])
    assert snapshot(root) == (before if after is None else after)
    return lines[0]
