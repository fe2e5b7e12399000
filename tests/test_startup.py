"""Start-up (issue 13): programs exported once and read back untraced (programs.py) give the same
numbers as a run without the cache; anything the key cannot name takes the ordinary path; the
command as a process, cold and then warm, ends with all its output written."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, ROOT, nao_config

from twospace_jax import programs, runner


def _cache_folder(folder):
    """Use ``folder`` as the compilation cache for a while, the previous setting restored after."""
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None if folder is None else str(folder))
    try:
        yield None if folder is None else folder / programs.FOLDER
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


@pytest.fixture
def cache(tmp_path):
    """A compilation cache folder of the test's own."""
    yield from _cache_folder(tmp_path / "xla")


def no_export(*_args):
    raise AssertionError("traced and exported again instead of reading the stored program")


def numbers(result) -> dict[str, np.ndarray]:
    """Everything numeric of a run but its wall times."""
    out = {f"metrics/{k}": v for k, v in result.metrics.items() if k != "wall_time"}
    out.update({f"trajectories/{k}": v for k, v in result.trajectories.items()})
    out.update({f"policy/{k}": v for k, v in result.policy.items()})
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key], equal_nan=True), key


@pytest.fixture(scope="module")
def config():
    return nao_config("pi2.n_updates=4", "pi2.n_rollouts=4")


@pytest.fixture(scope="module")
def uncached(config):
    """The run without a cache folder: the ordinary path (jit, lower, compile)."""
    for _ in _cache_folder(None):
        return numbers(runner.run(config))


@pytest.fixture(scope="module")
def shared(tmp_path_factory, config):
    """A cache folder shared by this module's runs, filled by a first (cold) run: (folder, its
    numbers, the names of the programs XLA compiled)."""
    names = []

    def compiled_names(event, _duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            names.append(str(kwargs.get("fun_name")))

    # JAX's own persistent cache off for this run (it may serve XLA's part from an earlier one):
    # every program is compiled, and its name reported.
    jax.config.update("jax_enable_compilation_cache", False)
    jax.monitoring.register_event_duration_secs_listener(compiled_names)
    try:
        for folder in _cache_folder(tmp_path_factory.mktemp("aot") / "xla"):
            cold = numbers(runner.run(config))
            jax.monitoring.unregister_event_duration_listener(compiled_names)
            jax.config.update("jax_enable_compilation_cache", True)
            yield folder, cold, names
    finally:
        jax.config.update("jax_enable_compilation_cache", True)


def test_a_cold_run_stores_its_program_and_gives_the_same_numbers(shared, uncached):
    folder, cold, names = shared
    assert [p.name.split("-")[0] for p in folder.iterdir()] == ["iteration"]  # it scores its policies too
    assert_same(cold, uncached)
    assert "jit(one)" in names and "jit(evaluate_mean)" not in names  # the jitted function's name, as without it


def test_a_repeated_run_reads_its_programs_untraced(config, shared, uncached, monkeypatch):
    read, original = [], programs.read
    monkeypatch.setattr(programs, "read", lambda path: read.append(original(path)) or read[-1])
    monkeypatch.setattr(programs, "_export", no_export)
    assert_same(numbers(runner.run(config)), uncached)
    assert len(read) == 1 and None not in read  # the iteration, from the folder


def test_an_unreadable_stored_program_is_exported_again(config, shared, uncached):
    folder = shared[0]
    for path in folder.iterdir():
        path.write_bytes(b"not a program")
    assert_same(numbers(runner.run(config)), uncached)
    assert all(path.stat().st_size > 1000 for path in folder.iterdir())  # rewritten whole


def test_another_shape_or_static_value_is_another_program(cache, monkeypatch):
    scaled = jax.jit(lambda factor, x: x * factor, static_argnums=0)
    for factor, x in ((2.0, jnp.ones(3)), (3.0, jnp.ones(3)), (2.0, jnp.ones(4)), (2.0, jnp.ones(3, jnp.int32))):
        assert np.array_equal(programs.compiled_program(scaled, (x,), static=(factor,), name="scaled")(x), x * factor)
    assert len(list(cache.iterdir())) == 4
    monkeypatch.setattr(programs, "_export", no_export)
    assert np.array_equal(programs.compiled_program(scaled, (jnp.ones(3),), static=(3.0,), name="scaled")(jnp.ones(3)), 3 * jnp.ones(3))


class _Static:
    """A pytree node whose static data is an array in a wrapper (as mjx.Model keeps NumPy fields)."""

    def __init__(self, value, table):
        self.value, self.table = value, table


class _Wrapped:
    def __init__(self, array):
        self.array = array

    def __eq__(self, other):
        return np.array_equal(self.array, other.array)

    def __hash__(self):
        return hash(self.array.tobytes())


jax.tree_util.register_pytree_node(_Static, lambda s: ((s.value,), _Wrapped(s.table)),
                                   lambda aux, children: _Static(children[0], aux.array))


def test_static_arrays_of_the_argument_tree_are_keyed_by_content(cache):
    lookup = jax.jit(lambda s: s.value * jnp.asarray(s.table).sum())
    for table in (np.arange(3.0), np.arange(3.0) + 1, np.arange(3.0)):
        arg = _Static(jnp.ones(2), table)
        assert np.array_equal(programs.compiled_program(lookup, (arg,), name="lookup")(arg), jnp.ones(2) * table.sum())
    assert len(list(cache.iterdir())) == 2  # the third table is the first one's content


class _Opaque:
    """A static argument whose repr shows only its address: the key cannot name it."""

    def __init__(self, factor):
        self.factor = factor

    def __hash__(self):
        return hash(self.factor)

    def __eq__(self, other):
        return self.factor == other.factor


def test_what_the_key_cannot_name_takes_the_ordinary_path(cache):
    scaled = jax.jit(lambda s, x: x * s.factor, static_argnums=0)
    assert np.array_equal(programs.compiled_program(scaled, (jnp.ones(2),), static=(_Opaque(5.0),))(jnp.ones(2)), 5 * jnp.ones(2))
    assert not cache.exists()


def test_without_a_cache_folder_nothing_is_exported(monkeypatch):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        monkeypatch.setattr(programs, "_export", no_export)
        scaled = jax.jit(lambda x: x * 2)
        assert np.array_equal(programs.compiled_program(scaled, (jnp.ones(2),), name="scaled")(jnp.ones(2)), 2 * jnp.ones(2))
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_the_command_as_a_process_cold_then_warm(tmp_path):
    """``python -m twospace_jax.cli`` ends at once after main (cli.entry): its piped stdout (the
    JSON summary) is complete, and the warm run, reading the stored programs, repeats the cold one."""
    env = {**os.environ, "TSJAX_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    finals = []
    for name in ("cold", "warm"):
        done = subprocess.run([sys.executable, "-m", "twospace_jax.cli", "run", str(CONFIGS / "nao.yaml"), "--set",
                               "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--quiet", "--json",
                               "--out", str(tmp_path / name)], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        printed = json.loads(done.stdout)
        assert printed["final_cost"] == json.loads((tmp_path / name / "summary.json").read_text())["final_cost"]
        finals.append(printed["final_cost"])
    assert finals[0] == finals[1]
    assert len(list((tmp_path / "cache" / programs.FOLDER).iterdir())) == 1
