"""The store of programs that a repeated run does not trace again (issue 13): a program's
StableHLO, exported (``jax.export``) and kept beside JAX's persistent compilation cache.

The persistent cache saves a program's XLA compilation, but every new process still traces and
lowers it: for an MJX program on the 2-core CPU that is ~4 s of Python each for the batch's
program and for the scorer, more than their warm compile. The runner's compile step
(``runner.compiled``) exports a program the first time (tracing and lowering once), stores it
here (:func:`write`) at the :func:`path` of a key of everything that can change what tracing
makes of it, and compiles the exported program; a later process with the same key reads it back
(:func:`read`) and compiles it, which the persistent cache serves. Both runs compile the exported
form, so the second one hits the first one's cache entry. Host code only: nothing here traces.

The key (:func:`_key`): the program's name and static arguments (their ``repr``), the argument
tree with every static leaf of it (an ``mjx.Model``'s NumPy fields by content) and every array's
type and sharding, the source of this package, the versions of JAX, jaxlib and MuJoCo and JAX's
configuration. Whatever cannot be keyed safely (a ``repr`` that shows an address: :class:`Unkeyable`),
no cache folder (``jax_compilation_cache_dir`` unset: the library used outside the command line;
or a job of several processes) or a program JAX cannot export takes the ordinary path,
``jitted.lower(...).compile()``; a stored file that cannot be read is exported again. The
source digest does not see code changed while the process runs (a test's monkeypatch of traced
code): such code needs ``jax_compilation_cache_dir`` unset.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

import jax
import numpy as np

FOLDER = "tsjax-exported"  # inside the compilation cache folder
# JAX options that change no program: its caches' settings (JAX sets one of them itself when its
# cache starts) and what it logs.
_CONFIG_IGNORED = ("cache", "jax_log_compiles", "jax_logging_level", "jax_debug_log_modules")


class Unkeyable(Exception):
    """Something that a key cannot name by content (its repr shows an address)."""


def folder() -> Path | None:
    """Where exported programs live: none without a compilation cache folder, or in a job of
    several processes (each would export for its own devices)."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / FOLDER if cache and jax.process_count() == 1 else None


def path(name: str, static: tuple, in_tree, leaves: list, options: dict | None) -> Path | None:
    """The stored file of program ``name`` for these static values and argument leaves (None: no
    folder, see :func:`folder`). :class:`Unkeyable` where the key cannot name them by content."""
    where = folder()
    if where is None:
        return None
    return where / f"{name}-{_key(name, static, in_tree, leaves, options)}.bin"


def read(path: Path) -> tuple[Any, Any] | None:
    """(exported program, output tree) stored at ``path``; None if absent or unreadable."""
    try:
        blob, out_tree = pickle.loads(path.read_bytes())
        return jax.export.deserialize(bytearray(blob)), out_tree
    except Exception:  # noqa: BLE001 - a missing, partial or foreign file is a miss, not an error
        return None


def write(path: Path, exported, out_tree) -> None:
    """Store an exported program atomically (a temporary name, then rename); a cache that cannot
    be written costs the next run its tracing, nothing else."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(pickle.dumps((bytes(exported.serialize()), out_tree)))
        os.replace(tmp, path)
    except OSError:
        pass
    finally:
        tmp.unlink(missing_ok=True)


def _key(name: str, static: tuple, in_tree, leaves: list, options: dict | None) -> str:
    """The hex digest of everything that can change what tracing ``name`` for these arguments makes."""
    import mujoco

    parts = [name, _text(static), _tree_text(in_tree), [_leaf_text(x) for x in leaves], sorted((options or {}).items()),
             _source_digest(), jax.__version__, jax.lib.__version__, mujoco.__version__, np.__version__,
             sorted((k, repr(v)) for k, v in jax.config.values.items() if not any(i in k for i in _CONFIG_IGNORED)),
             [str(d) for d in jax.devices()]]
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


def _text(value) -> str:
    """``repr(value)``, refused where it names an object by its address rather than its content."""
    text = repr(value)
    if " at 0x" in text or "object at" in text:
        raise Unkeyable(text[:80])
    return text


def _tree_text(tree) -> list:
    """A pytree structure by content: every node's type and static data, NumPy arrays by their bytes."""
    node = tree.node_data()
    here = None if node is None else (f"{node[0].__module__}.{node[0].__qualname__}", _static_text(node[1]))
    return [here, tree.num_leaves, [_tree_text(child) for child in tree.children()]]


def _static_text(data) -> Any:
    """A node's static data by content (mjx keeps NumPy fields in wrappers with an ``array``)."""
    if isinstance(data, (tuple, list)):
        return [_static_text(x) for x in data]
    if isinstance(data, dict):
        return [(_text(k), _static_text(v)) for k, v in sorted(data.items(), key=lambda kv: repr(kv[0]))]
    array = data if isinstance(data, np.ndarray) else getattr(data, "array", None)
    if isinstance(array, np.ndarray):
        return [str(array.dtype), array.shape, hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()]
    return _text(data)


def _leaf_text(x) -> str:
    """An argument leaf's type (shape, dtype, weak type) and placement."""
    return f"{jax.typeof(x)} {_text(getattr(x, 'sharding', type(x).__name__))}"


_SOURCE = {}


def _source_digest() -> str:
    """Digest of this package's Python source: a changed program is a new key."""
    if "digest" not in _SOURCE:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode() + path.read_bytes())
        _SOURCE["digest"] = h.hexdigest()
    return _SOURCE["digest"]
