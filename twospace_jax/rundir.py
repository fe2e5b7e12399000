"""The run directory (DESIGN §4): config.yaml, metrics.jsonl, summary.json, trajectories.npz,
basis.npz, policy.npz, plots/ and checkpoints/.

Host code. :func:`create` runs only after every input was validated; each result file is written
to a temporary name and renamed, so a file is either complete or absent.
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

CONFIG = "config.yaml"
CHECKPOINTS = "checkpoints"


def check_writable(out: Path, overwrite: bool) -> None:
    """Refuse (ConfigError) an output folder that exists, unless ``overwrite``, or cannot be made."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"--out {out}: directory exists and is not empty (pass --overwrite to replace it)")
    target = out.resolve() if out.exists() else out.resolve().parent
    while not target.exists():
        target = target.parent
    try:  # a real probe: permission bits say nothing to root or on read-only file systems
        tempfile.TemporaryDirectory(dir=target).cleanup()
    except OSError as err:
        raise ConfigError(f"--out {out}: {target} is not writable ({err.strerror})") from None


def create(out: Path, cfg, overwrite: bool = False) -> Path:
    """Make the run directory with its resolved config (after validation, before the run)."""
    out = Path(out)
    if out.exists() and overwrite:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    _atomic(out / CONFIG, lambda p: p.write_text(yaml.safe_dump(config_lib.to_dict(cfg), sort_keys=False)))
    return out


def is_run(path: Path) -> bool:
    return (Path(path) / CONFIG).is_file()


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
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


def metrics_lines(metrics: dict[str, np.ndarray], first_seed: int = 0) -> list[str]:
    """One JSON line per update (and seed): phase, update, cost and each component, best cost, σ,
    failed roll-outs, wall time; the last update of a phase also says whether its refit was kept."""
    n_seeds, n_updates = metrics["cost"].shape
    lines = []
    for i in range(n_seeds):
        for u in range(n_updates):
            row = {"phase": int(metrics["phase"][u]), "update": u}
            if n_seeds > 1:
                row["seed"] = first_seed + i
            row["cost"] = metrics["cost"][i, u]
            row.update({f"cost_{name}": metrics["components"][i, u, k] for k, name in enumerate(cost_lib.COMPONENTS)})
            row.update(best_cost=metrics["best_cost"][i, u], sigma=metrics["sigma"][i, u],
                       n_failed=int(metrics["n_failed"][i, u]), wall_time=metrics["wall_time"][i, u])
            if np.isfinite(metrics["refit_cost"][i, u]):
                row.update(refit_accepted=bool(metrics["refit_accepted"][i, u]),
                           refit_cost=metrics["refit_cost"][i, u])
            lines.append(json.dumps(jsonable(row)))
    return lines


def finish(out: Path, result) -> Path:
    """Write a :class:`twospace_jax.runner.Result` into its run directory."""
    out = Path(out)
    lines = metrics_lines(result.metrics, result.config.seed)
    _atomic(out / "metrics.jsonl", lambda p: p.write_text("\n".join(lines) + "\n"))
    _atomic(out / "summary.json", lambda p: p.write_text(json.dumps(jsonable(result.summary), indent=2) + "\n"))
    for name, arrays in (("trajectories", result.trajectories), ("basis", result.bases), ("policy", result.policy)):
        _atomic(out / f"{name}.npz", lambda p, a=arrays: np.savez(p, **a))
    return out


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
