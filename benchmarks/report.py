"""Benchmark reports: one JSON file and one Markdown table per benchmark, with the environment.

Generic on purpose (every benchmark in this folder uses it)::

    rows = [{"method": "mjx", "batch": 64, "rollouts_per_s": 1.2e4}, ...]
    write_report(out_dir, "throughput", rows, meta={"config": {...}})

writes ``out_dir/throughput.json`` (``{"name", "meta", "environment", "rows"}``) and
``out_dir/throughput.md`` (the meta as a list, then a table whose columns are the union of the
rows' keys in first-seen order). :func:`environment` records the device and library versions but
no host name, user or path.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import sys
import time
from importlib import metadata
from typing import Any

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "optax")


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def environment() -> dict[str, Any]:
    """Device kind, platform, library versions, CPU count, Python version (no host name)."""
    env: dict[str, Any] = {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "system": platform.system(),
        "cpu_count": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "versions": {p: _version(p) for p in PACKAGES},
        "time_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    try:
        import jax

        devices = jax.devices()
        env["backend"] = jax.default_backend()
        env["device_kind"] = devices[0].device_kind
        env["device_count"] = len(devices)
        env["x64"] = bool(jax.config.jax_enable_x64)
    except Exception as err:  # a report without a device is still a report
        env["backend"] = f"unavailable: {err}"
    return env


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # NumPy / JAX scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no inf/nan
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value == 0:
            return "0"
        if abs(value) >= 1e5 or abs(value) < 1e-3:
            return f"{value:.3g}"
        return f"{value:.4g}"
    return str(value).replace("|", "\\|")


def markdown_table(rows: list[dict]) -> str:
    """Rows as a GitHub Markdown table; columns are the union of keys in first-seen order."""
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    if not columns:
        return "(no rows)\n"
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(c)) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def best_time(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn`` (each blocks until its result is ready)."""
    import jax

    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def write_report(
    out_dir: str | os.PathLike, name: str, rows: list[dict], meta: dict | None = None
) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``name.json`` and ``name.md`` into ``out_dir`` (created); return their paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    env = environment()
    payload = {"name": name, "meta": meta, "environment": env, "rows": rows}
    json_path = out / f"{name}.json"
    json_path.write_text(json.dumps(_jsonable(payload), indent=2) + "\n")

    lines = [f"# {name}", ""]
    device = f"{env.get('device_kind', '?')} ({env.get('backend', '?')})"
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items() if v)
    lines += [f"- device: {device}, {env.get('device_count', '?')} device(s)"]
    lines += [f"- CPUs: {env['cpu_count']}, Python {env['python']}, {versions}"]
    lines += [f"- {key}: {_cell(_jsonable(value))}" for key, value in meta.items()]
    lines += ["", markdown_table(rows)]
    md_path = out / f"{name}.md"
    md_path.write_text("\n".join(lines))
    return json_path, md_path


def main(argv=None) -> int:
    """The module's self-check: a demo report (two rows, one infinite cell) into ``OUT``."""
    parser = argparse.ArgumentParser(description="Write a demo report (JSON and Markdown) into OUT: a self-check.")
    parser.add_argument("out", nargs="?", default="report-demo", help="folder of the demo report")
    args = parser.parse_args(argv)
    print(*write_report(args.out, "demo", [{"a": 1, "b": 2.5}, {"a": 3, "c": float("inf")}], {"k": 1}))
    return 0


if __name__ == "__main__":  # tiny self-check: python benchmarks/report.py /tmp/report-demo
    sys.exit(main())
