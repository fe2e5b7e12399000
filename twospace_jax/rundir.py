"""The run directory (DESIGN §4): config.yaml, metrics.jsonl, summary.json, trajectories.npz,
basis.npz, policy.npz, plots/ and checkpoints/, and the ``.tsjax`` marker of a folder tsjax made.

Host code. :func:`make` (run and sweep folders) and :func:`create` run only after every input was
validated; a folder is claimed exclusively, and ``--overwrite`` replaces only a marked one. Each
result file is written to a temporary name and renamed, so a file is either complete or absent.
"""

import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from twospace_jax import config as config_lib
from twospace_jax import cost as cost_lib
from twospace_jax.errors import ConfigError

CONFIG = "config.yaml"
CHECKPOINTS = "checkpoints"


MARKER = ".tsjax"  # in every run and sweep folder tsjax made: only those may be replaced
_MARKER_TEXT = "This folder was made by tsjax; `--overwrite` may replace it.\n"


def default_out(stem: str) -> Path:
    """``runs/<stem>-<YYYYmmdd-HHMMSS>``: the default name of a run or sweep folder. Two runs
    started in the same second share it; :func:`make` with ``unique=True`` then adds a suffix."""
    return Path("runs") / f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_writable(out: Path, overwrite: bool, unique: bool = False) -> None:
    """Refuse (ConfigError naming ``--out``) a folder that :func:`make` could not claim: a file,
    a non-empty folder (with ``overwrite``: one tsjax did not make, or a protected one), or a
    place that cannot be written. ``unique`` (a default name): only the last, as a taken name
    gets a suffix. Reads only."""
    out = Path(out)
    if not unique:
        _check_claimable(out, overwrite)
    target = out.resolve() if out.exists() and not unique else out.resolve().parent
    while not target.exists():
        target = target.parent
    try:  # a real probe: permission bits say nothing to root or on read-only file systems
        tempfile.TemporaryDirectory(dir=target).cleanup()
    except OSError as err:
        raise ConfigError(f"--out {out}: {target} is not writable ({err.strerror})") from None


def _check_claimable(out: Path, overwrite: bool) -> None:
    """Refuse what is at ``out`` unless it is nothing, an empty folder or (``overwrite``) a
    replaceable one."""
    if out.is_symlink() and not out.exists():
        raise ConfigError(f"--out {out}: is a broken symbolic link")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    if overwrite and out.exists():
        _check_replaceable(out)
    elif out.exists() and any(out.iterdir()):
        hint = "pass --overwrite to replace it" if (out / MARKER).is_file() else "tsjax did not make it"
        raise ConfigError(f"--out {out}: directory exists and is not empty ({hint}; choose another --out)")


def _check_replaceable(out: Path) -> None:
    """Refuse to replace anything but a real folder that tsjax made, away from cwd and home."""
    if out.is_symlink():
        raise ConfigError(f"--out {out}: is a symbolic link; --overwrite replaces only a folder tsjax made")
    place = out.resolve()
    cwd, home = Path.cwd().resolve(), Path.home().resolve()
    if place == cwd or place in cwd.parents:
        raise ConfigError(f"--out {out}: is the current folder or one of its parents; --overwrite refuses it")
    if place == home or place in home.parents:
        raise ConfigError(f"--out {out}: is the home folder or one of its parents; --overwrite refuses it")
    if os.path.ismount(place):
        raise ConfigError(f"--out {out}: is a filesystem root (mount point); --overwrite refuses it")
    if any(out.iterdir()) and not (out / MARKER).is_file():
        raise ConfigError(f"--out {out}: has no {MARKER} marker, so tsjax did not make it; "
                          "--overwrite replaces only folders tsjax made")


def make(out: Path, overwrite: bool = False, unique: bool = False) -> Path:
    """Create a run or sweep folder exclusively and mark it as made by tsjax; returns it.

    ``overwrite``: first replace a folder that tsjax made (refused as in :func:`check_writable`).
    ``unique``: if another process claims ``out`` first, take ``out-2``, ``out-3``, ... instead
    (default names); otherwise that is refused. ConfigError before anything is written.
    """
    out = Path(out)
    check_writable(out, overwrite, unique)  # again: the folder may have changed since validation
    if overwrite and not unique and out.is_dir() and (out / MARKER).is_file():
        _remove(out)  # never a default name: that one is another run's, started in the same second
    out.parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000 if unique else 2):
        folder = out if n == 1 else out.with_name(f"{out.name}-{n}")
        if _claim(folder):
            return folder
    raise ConfigError(f"--out {out}: directory exists and is not empty (another run took it; choose another --out)")


def _claim(folder: Path) -> bool:
    """Make ``folder`` (atomic mkdir) or take an existing empty one, and write the marker
    exclusively: of processes racing for one folder exactly one gets True."""
    try:
        folder.mkdir()
    except FileExistsError:
        if not folder.is_dir() or any(p.name != MARKER for p in folder.iterdir()):
            return False
    try:
        with open(folder / MARKER, "x") as f:
            f.write(_MARKER_TEXT)
    except FileExistsError:
        return False
    return True


def _remove(folder: Path) -> None:
    """Delete a folder tsjax made: renamed aside first, so its name is free at once and a failure
    halfway through leaves a hidden remnant, not a half-deleted run under the user's name."""
    aside = folder.with_name(f".{folder.name}.removing-{os.getpid()}")
    os.replace(folder, aside)
    shutil.rmtree(aside)


def create(out: Path, cfg, overwrite: bool = False, unique: bool = False) -> Path:
    """Make the run directory (:func:`make`) with its resolved config (after validation, before
    the run); returns the folder made."""
    out = make(out, overwrite, unique)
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
