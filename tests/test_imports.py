"""The package's import graph stays as docs/design.md §6 draws it (issue 23): no cycle, no import
inside a function except a documented lazy load of a heavy dependency, the records in leaves and
``jax.jit`` only where programs are made. Read from the source with ``ast``, nothing imported."""

import ast
import collections
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "twospace_jax"

# A function-level import is allowed only here, each a lazy load of a heavy (or optional)
# dependency, and only with a comment on its line saying "lazy:" and why.
LAZY = {
    ("cli", "commands"): "JAX and MuJoCo load after MUJOCO_GL is checked",
    ("commands", "plots"): "matplotlib loads (and caches fonts) only where a run's figures are drawn",
    ("strategies", "evosax"): "evosax loads only for its strategies",
    ("sweeps", "plots"): "matplotlib loads only where a sweep's figure is drawn",
    ("render", "imageio.v2"): "an optional writer of MP4s",
    ("render", "imageio_ffmpeg"): "an optional writer of MP4s",
    ("render", "PIL"): "the GIF writer's",
}
RECORDS = ("types", "search", "errors")  # leaves: they import nothing of the package but each other
JIT_MODULES = {"programs"}  # where jax.jit is called (the command line and host loop call programs)


def _modules() -> dict[str, Path]:
    return {".".join(p.relative_to(PACKAGE).with_suffix("").parts).removesuffix(".__init__") or "__init__": p
            for p in PACKAGE.rglob("*.py")}


def _target(module: str, path: Path, node: ast.ImportFrom | ast.Import, alias: ast.alias, known) -> str | None:
    """The package module an import names (``twospace_jax.`` stripped), or None for another package's."""
    if isinstance(node, ast.Import):
        name = alias.name
    else:
        base = node.module or ""
        if node.level:
            parts = ("twospace_jax." + module).split(".")
            parts = parts[: len(parts) - node.level + (path.name == "__init__.py")]
            base = ".".join(parts + ([base] if base else []))
        name = f"{base}.{alias.name}" if f"{base}.{alias.name}".removeprefix("twospace_jax.") in known else base
    if name != "twospace_jax" and not name.startswith("twospace_jax."):
        return None
    short = name.removeprefix("twospace_jax.")
    return short if short in known else None


def _imports() -> tuple:
    """Every import of the package at PACKAGE, read once per session (issue 25: a test that read it
    again per core module took 39 s on the loaded 2-core host); see :func:`_walk_imports`."""
    return _imports_of(PACKAGE)


@functools.cache
def _imports_of(package: Path) -> tuple:
    del package  # the cache key: _walk_imports reads PACKAGE, which a test may point elsewhere
    return tuple(_walk_imports())


def _walk_imports():
    """(module, imported package module or external name, inside a function?, line text) of every import."""
    known = _modules()
    for module, path in known.items():
        source = path.read_text()
        lines = source.splitlines()
        tree = ast.parse(source)
        inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for alias in node.names:
                target = _target(module, path, node, alias, known)
                external = alias.name if isinstance(node, ast.Import) else (node.module or "")
                yield module, target or external, target is not None, id(node) in inner, lines[node.lineno - 1]


def _graph() -> dict[str, set[str]]:
    graph = collections.defaultdict(set)
    for module, target, ours, _, _ in _imports():
        if ours and target != module:
            graph[module].add(target)
    return graph


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for module in sorted(_modules()):
        if module not in state:
            visit(module, [module])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_import_inside_a_function_but_a_documented_lazy_load():
    found = {(m, t): line for m, t, _, inner, line in _imports() if inner}
    undocumented = [f"{m}: {t}" for (m, t), line in found.items() if (m, t) not in LAZY or "lazy:" not in line.partition("#")[2]]
    assert not undocumented, f"function-level imports that are no documented lazy load: {undocumented}"


def test_no_type_checking_imports():
    offenders = [m for m, p in _modules().items() if "TYPE_CHECKING" in p.read_text()]
    assert not offenders, offenders


@pytest.mark.parametrize("record", RECORDS)
def test_records_are_leaves(record):
    """The static/traced records import nothing of the package but other records (STYLE 13)."""
    imported = {t for m, t, ours, _, _ in _imports() if m == record and ours}
    assert imported <= set(RECORDS), f"{record} imports {sorted(imported - set(RECORDS))}"


def test_the_core_never_imports_the_config():
    """The maths core works on records: it never imports what builds them from a config."""
    core = ("basis", "dmp", "imitation", "cost", "task", "gmm", "pi2", "strategies", "gradient", "methods",
            "learner", "twospace", "batch", "sim", "sim.kinematic", "sim.mjx")
    builders = {"config", "problem", "demonstration", "footprint", "runner", "programs", "commands", "cli"}
    offenders = {m: sorted({t for mm, t, ours, _, _ in _imports() if mm == m and ours} & builders) for m in core}
    assert not any(offenders.values()), offenders


def test_jax_jit_is_called_only_where_programs_are_made():
    offenders = []
    for module, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr == "jit" and isinstance(node.value, ast.Name)
                    and node.value.id == "jax" and module not in JIT_MODULES):
                offenders.append(f"{module}:{node.lineno}")
    assert not offenders, offenders


def test_runner_is_only_the_host_loop():
    source = (PACKAGE / "runner.py").read_text()
    assert len(source.splitlines()) < 250
    assert "noqa: F401" not in source, "runner re-exports nothing"


def test_the_checks_see_a_cycle_and_a_lazy_import(tmp_path, monkeypatch):
    """The walk itself: a two-module cycle and an undocumented function-level import are found."""
    package = tmp_path / "twospace_jax"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from twospace_jax import b\n")
    (package / "b.py").write_text("def f():\n    from twospace_jax import a\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", package)
    with pytest.raises(AssertionError, match="a -> b -> a"):
        test_the_import_graph_has_no_cycle()
    with pytest.raises(AssertionError, match="b: a"):
        test_no_import_inside_a_function_but_a_documented_lazy_load()
