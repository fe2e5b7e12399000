"""The run directory (DESIGN §4): config.yaml, metrics.jsonl, summary.json, trajectories.npz, basis.npz.

Host code. Files are written into a sibling temporary folder and moved into place at the end, so a
run directory is either complete or absent — never half-written.
"""

import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import yaml

from twospace_jax import config as config_lib
from twospace_jax import cost as cost_lib
from twospace_jax.errors import ConfigError


def check_writable(out: Path, overwrite: bool) -> None:
    """Refuse (ConfigError) an output folder that exists, unless ``overwrite``, or cannot be made."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"--out {out}: directory exists and is not empty (pass --overwrite to replace it)")
    parent = out.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--out {out}: {parent} is not writable")


def jsonable(value):
    """NumPy scalars/arrays -> Python; non-finite floats -> None (strict JSON has no inf/NaN)."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def metrics_lines(metrics: dict[str, np.ndarray], phases: np.ndarray | None = None) -> list[str]:
    """One JSON line per update: phase, update, cost and each component, best cost, σ, failures, time."""
    n = len(metrics["cost"])
    phases = np.zeros(n, int) if phases is None else phases
    lines = []
    for u in range(n):
        row = {
            "phase": int(phases[u]),
            "update": u,
            "cost": metrics["cost"][u],
            **{f"cost_{name}": metrics["components"][u, i] for i, name in enumerate(cost_lib.COMPONENTS)},
            "best_cost": metrics["best_cost"][u],
            "sigma": metrics["sigma"][u],
            "n_failed": int(metrics["n_failed"][u]),
            "wall_time": metrics["wall_time"][u],
        }
        lines.append(json.dumps(jsonable(row)))
    return lines


def write(out: Path, result, overwrite: bool = False) -> Path:
    """Write a :class:`twospace_jax.runner.Result` to ``out`` atomically; returns ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (staging / "config.yaml").write_text(yaml.safe_dump(config_lib.to_dict(result.config), sort_keys=False))
        lines = metrics_lines(result.metrics, result.metrics.get("phase"))
        (staging / "metrics.jsonl").write_text("\n".join(lines) + "\n")
        (staging / "summary.json").write_text(json.dumps(jsonable(result.summary), indent=2) + "\n")
        np.savez(staging / "trajectories.npz", **result.trajectories)
        np.savez(staging / "basis.npz", **result.bases)
        if out.exists():
            if not overwrite:
                raise ConfigError(f"--out {out}: directory exists (pass --overwrite to replace it)")
            shutil.rmtree(out)
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out
