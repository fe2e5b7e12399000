"""Every compiled program of the package, and the store of programs that a repeated run does
not trace again: the one module (with the command line and the host loop's callers) that calls
``jax.jit``. Library code stays pure and unjitted (STYLE 5); what is jitted is made here, once
per process (``functools.cache``), and compiled through :func:`compiled_program`.

The programs: :func:`batched_iteration` (a run's or a sweep's one program: the vmapped two-space
iteration of :mod:`.batch`), :func:`imitator` (a demonstration's fit and roll-out),
:func:`initial_state`, :func:`scorer` (a replay's noise-free policies), :func:`robust_scorer` (them on
drawn models), :func:`dmp_rollout` and
:func:`tracking` (a learned policy's own movement and the robot's), :func:`activations` (a basis
plot). :func:`compiler_options` are every program's XLA options.

The store (issue 13): a program's StableHLO, exported (``jax.export``) and kept beside JAX's
persistent compilation cache. The persistent cache saves a program's XLA compilation, but every
new process still traces and lowers it: for an MJX program on the 2-core CPU that is ~4 s of
Python. :func:`compiled_program` exports a program the first time (tracing and lowering once),
stores it (:func:`write`) at the :func:`path` of a key of everything that can change what tracing
makes of it, and compiles the exported program; a later process with the same key reads it back
(:func:`read`) and compiles it, which the persistent cache serves. Both runs compile the exported
form, so the second one hits the first one's cache entry.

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

import functools
import hashlib
import os
import pickle
from pathlib import Path
from typing import Any, Callable

import jax
import mujoco
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import batch
from twospace_jax import dmp as dmp_lib
from twospace_jax import exploration, imitation, learner, progress
from twospace_jax import sim as sim_lib
from twospace_jax.sim import mjx as mjx_sim
from twospace_jax.types import RefitSpec, Spec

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


# --------------------------------------------------------------------------------------------
# The programs.


# A program whose physics runs on the host (MuJoCo C, ``sim.Backend.host``) is compiled in every
# process (JAX's persistent cache keeps no program with a host callback), and what XLA compiles of
# it is the DMP, the cost and the search, not the physics. At -O0 that compiles in a quarter of the
# time (the quick start's two-phase program: 0.5 s against 2.1 s on 2 cores) and runs 0.6-0.8 ms
# slower per run and update (benchmarks/engines.py): the faster choice up to about HOST_O0_UPDATES
# run-updates (a study of many runs or a long run takes the default level).
HOST_OPTIONS = {"xla_backend_optimization_level": 0}
HOST_O0_UPDATES = 1000


def compiler_options(spec: Spec | None = None, runs: int = 1) -> dict:
    """XLA options of our programs (see ``sim.mjx.compiler_options``: MJX on CPU needs one), and
    :data:`HOST_OPTIONS` for a CPU program of ``spec`` whose physics runs on the host, for ``runs``
    runs of at most :data:`HOST_O0_UPDATES` updates in all; only those this XLA knows."""
    host = spec is not None and sim_lib.get(spec.task.sim.backend).host and jax.default_backend() == "cpu"
    quick = host and runs * spec.search.n_updates <= HOST_O0_UPDATES
    wanted = {**mjx_sim.compiler_options(), **(HOST_OPTIONS if quick else {})}
    return {name: value for name, value in wanted.items() if _knows(name, value)}


@functools.cache
def _knows(name: str, value) -> bool:
    """Whether this XLA compiles with the option (a tiny program, once per process): jax 0.11's XLA
    has no ``xla_cpu_use_fusion_emitters`` ("No such compile option"), and asking for it fails."""
    try:
        jax.jit(lambda x: x + 1).lower(0.0).compile({name: value})
    except Exception:  # noqa: BLE001 - XLA's error for an option it does not know is a plain one
        return False
    return True


def batched_iteration(spec: Spec, refit: RefitSpec | None, n_updates: int, report_every: int = 0,
                      runs: int = 1) -> Callable:
    """The batch's program: jit of :func:`batch.iteration` (a vmapped two-space iteration), with
    the compiler options of its spec's programs for ``runs`` runs (:func:`compiler_options`); with ``report_every``,
    the same program telling the host its progress from inside the call (:func:`reporting`)."""
    report = reporting(report_every) if report_every else None
    return jax.jit(batch.iteration(spec, refit, n_updates, report), compiler_options=compiler_options(spec, runs))


def reporting(every: int) -> Callable:
    """The in-call progress of a call's ``lax.scan``: after every ``every``-th update, the count of
    updates done goes to the host (``progress.tick``, host code) through a ``jax.debug.callback``
    of that count alone. The count is the scan's, not batched, so under ``vmap`` it is one call
    per report, and unordered (JAX refuses an ordered effect on several devices): ``progress.tick``
    drops a count that comes after a larger one. It waits for the round's state (an optimization
    barrier), so a report is never ahead of the work; no number changes (tests/test_terminal.py).
    A program with a host callback is neither exported nor kept in JAX's persistent cache, so
    only a run whose progress shows on a terminal asks for it (``runner.live_every``)."""

    def report(i, state) -> None:
        i, _ = jax.lax.optimization_barrier((i, state))
        due = ((i + 1) % every == 0)
        jax.lax.cond(due, lambda: jax.debug.callback(progress.tick, i + 1), lambda: None)

    return report


@functools.cache
def scorer() -> Callable:
    """learner.evaluate_mean jitted (spec static) and batched over runs (hyper, basis, weights):
    scores noise-free policies of a replay (a run's own are scored by its program). Made on first
    use, not at import: asking for the compiler options initialises the backend, which must wait
    for ``jax.distributed.initialize()`` in a job of several processes."""
    batched = jax.vmap(learner.evaluate_mean, in_axes=(None, 0, None, 0, 0))
    return jax.jit(batched, static_argnums=0, compiler_options=compiler_options())


@functools.cache
def robust_scorer() -> Callable:
    """:func:`learner.evaluate_on_models` jitted (spec and the model count static) and batched over
    policies (hyper, basis, weights), every policy on the same models (the key is shared): a
    replay's ``--randomize``, one program."""
    batched = jax.vmap(learner.evaluate_on_models, in_axes=(None, None, 0, None, 0, 0, None))
    return jax.jit(batched, static_argnums=(0, 1), compiler_options=compiler_options())


@functools.cache
def initializer() -> Callable:
    """:func:`batch.initial_states` jitted (spec static): ONE program, not ~20 device operations
    that a cold run would each compile (~40 ms apiece on the 2-core CPU)."""
    return jax.jit(batch.initial_states, static_argnums=0)


def initial_state(problem, keys: jax.Array) -> learner.RunState:
    """The learner's initial state of one problem, one per key [S] (:func:`batch.initial_states`)."""
    return initializer()(problem.spec, problem.hyper, problem.basis, problem.weights, keys)


@functools.cache
def imitator() -> Callable:
    """:func:`imitation.imitate` jitted (its DMP spec static): a demonstration's fit and roll-out
    as ONE program, not ~60 device operations that a cold run would each compile (~30 ms apiece
    on the 2-core CPU). ``problem.prepare`` imitates with it."""
    return jax.jit(imitation.imitate, static_argnums=0)


@functools.cache
def movement_std() -> Callable:
    """:func:`exploration.movement_std` jitted (its DMP spec and units static): the run's check of a
    too wide σ as one program, not ~100 eager operations (~1 s of a cold SCARA run on 2 cores)."""
    return jax.jit(exploration.movement_std, static_argnums=(0, 5))


@functools.cache
def activations() -> Callable:
    """:func:`basis.activations` jitted, for a plot of a basis: one program, not ~10 operations."""
    return jax.jit(basis_lib.activations)


def exportable(spec: Spec, every: int = 0) -> bool:
    """Whether a program of ``spec`` can go into the store: it has no host callback (in-call
    progress ``every`` few updates, a backend that runs on the host: ``sim.Backend.host``)."""
    return not (every or sim_lib.get(spec.task.sim.backend).host)


def compiled_program(jitted, args: tuple, static: tuple = (), options: dict | None = None, name: str = "",
                     key: tuple = (), exportable: bool = True) -> Callable:
    """``jitted(*static, *args)`` compiled for ``args``: a callable of ``args`` alone, traced once
    per key across processes (:func:`write` stores the exported program; without a store, or for a
    program it cannot key or export, ``jitted.lower(...).compile()``).

    ``jitted``: a ``jax.jit`` function whose static arguments are ``static`` (its first ones);
    ``options``: its compiler options (an exported program is compiled with them again);
    ``name``: the stored file's prefix; ``key``: whatever else made ``jitted`` (the values
    a closure holds), each with a ``repr`` that shows its content; ``exportable``: False for a
    program with a host callback (``sim.Backend.host``), which ``jax.export`` cannot serialise: it
    skips the store rather than trace the program twice.
    """
    leaves, in_tree = jax.tree.flatten(args)
    try:
        stored = path(name, static + key, in_tree, leaves, options) if exportable else None
    except Unkeyable:
        stored = None
    loaded = None if stored is None else read(stored)
    if stored is not None and loaded is None:
        loaded = _export(jitted, static, in_tree, leaves)
        if loaded is not None:
            write(stored, *loaded)
    if loaded is None:  # no store, unkeyable, or JAX cannot export it (a host callback, ...)
        return jitted.lower(*static, *args).compile()
    exported, out_tree = loaded

    def program(*xs):
        return exported.call(*xs)

    program.__name__ = _function_name(jitted)  # jit(NAME) in JAX's logs and compile events, as before
    executable = jax.jit(program).lower(*leaves).compile(options or None)
    return lambda *a: jax.tree.unflatten(out_tree, executable(*jax.tree.leaves(a)))


def _export(jitted, static: tuple, in_tree, leaves) -> tuple[Any, Any] | None:
    """(exported program of the flat leaves, the output tree), or None where JAX cannot export it."""
    out_tree = []
    function = jitted.__wrapped__  # the jitted Python function: a nested jit may take no compiler options

    def flat(*xs):
        out = function(*static, *jax.tree.unflatten(in_tree, xs))
        out_leaves, tree = jax.tree.flatten(out)
        out_tree.append(tree)
        return out_leaves

    flat.__name__ = _function_name(jitted)

    try:
        exported = jax.export.export(jax.jit(flat))(*leaves)
        exported.serialize()  # what cannot be serialised fails here, not in the next process
    except Exception:  # noqa: BLE001 - any reason export refuses it: the ordinary path serves
        return None
    return exported, out_tree[0]


def _function_name(jitted) -> str:
    """The jitted function's name: the exported program keeps it (``jit(one)``), so what counts
    compilations by name sees the same program with or without the store."""
    return getattr(jitted.__wrapped__, "__name__", "program")


@functools.cache
def dmp_rollout() -> Callable:
    """dmp.rollout jitted (spec static): a learned policy's own movement (``Policy.rollout``)."""
    return jax.jit(dmp_lib.rollout, static_argnums=0)


@functools.cache
def tracking() -> Callable:
    """sim.simulate jitted (sim spec and the sites flag static): what the robot's PD controllers
    make of a movement (``Policy.rollout(simulate=True)``), compiled once, not per call."""
    return jax.jit(sim_lib.simulate, static_argnums=(0, 5), compiler_options=compiler_options())
