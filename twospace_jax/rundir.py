"""The run directory (DESIGN §4): config.yaml, metrics.jsonl, summary.json, trajectories.npz,
basis.npz, policy.npz, plots/ and checkpoints/, and the ``.tsjax`` marker of a folder tsjax made.
The one owner of its file names, of the metrics' schema, and of writing and reading a run.

Host code. :func:`make` (run and sweep folders) and :func:`create` run only after every input was
validated; a folder is claimed exclusively, and ``--overwrite`` replaces only a marked one. Each
result file is written to a temporary name and renamed, so a file is either complete or absent.
:func:`load` reads a finished run back (:class:`Run`), checked, for the figures and the renderer.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twospace_jax import basis as basis_lib
from twospace_jax import bundle
from twospace_jax import config as config_lib
from twospace_jax import cost as cost_lib
from twospace_jax import demonstration
from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError

CONFIG = "config.yaml"
METRICS = "metrics.jsonl"
SUMMARY = "summary.json"
TRAJECTORIES = "trajectories.npz"
BASIS = "basis.npz"
POLICY = "policy.npz"
PLOTS = "plots"
CHECKPOINTS = "checkpoints"
REQUIRED = (CONFIG, SUMMARY, METRICS)  # what makes a folder a run directory
RESULTS = (TRAJECTORIES, BASIS)  # written by the end of a run
BASIS_FIELDS = basis_lib.Basis._fields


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
    """Create a run or sweep folder exclusively and mark it as made by tsjax; returns the folder
    to write into.

    ``overwrite`` of a folder that tsjax made (refused as in :func:`check_writable`): the new
    folder is made *beside* it (:func:`staging`), and :func:`replace` puts it in the old one's
    place once it holds something worth keeping (its first checkpoint), so a run stopped before
    that loses nothing. ``unique``: if another process claims ``out`` first, take ``out-2``,
    ``out-3``, ... instead (default names); otherwise that is refused. ConfigError before
    anything is written; an OSError (a full disk) leaves nothing made behind.
    """
    out = Path(out)
    check_writable(out, overwrite, unique)  # again: the folder may have changed since validation
    if overwrite and not unique and out.is_dir() and any(out.iterdir()):  # never a default name: another run's
        staged = staging(out)
        shutil.rmtree(staged, ignore_errors=True)  # a remnant of a killed run with this process id
        if _claim(staged):
            return staged
    out.parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000 if unique else 2):
        folder = out if n == 1 else out.with_name(f"{out.name}-{n}")
        if _claim(folder):
            return folder
    raise ConfigError(f"--out {out}: directory exists and is not empty (another run took it; choose another --out)")


def staging(out: Path) -> Path:
    """Where ``--overwrite`` builds the run that will replace ``out``: beside it, hidden."""
    out = Path(out)
    return out.with_name(f".{out.name}.new-{os.getpid()}")


def replace(folder: Path, out: Path) -> Path:
    """Put ``folder`` (from :func:`make`) at ``out``: a staged folder replaces the old run there
    (renamed aside first, so the name is never empty for long, then deleted). Returns ``out``."""
    folder, out = Path(folder), Path(out)
    if folder == out or not folder.exists():
        return out
    aside = out.with_name(f".{out.name}.removing-{os.getpid()}")
    if out.exists():
        os.replace(out, aside)
    os.replace(folder, out)
    shutil.rmtree(aside, ignore_errors=True)
    return out


def discard(folder: Path, out: Path) -> None:
    """Delete a staged ``folder`` that never replaced ``out`` (the run stopped first): the old run stays."""
    if Path(folder) != Path(out):
        shutil.rmtree(folder, ignore_errors=True)


def _claim(folder: Path) -> bool:
    """Make ``folder`` (atomic mkdir) or take an existing empty one, and write the marker
    exclusively: of processes racing for one folder exactly one gets True. An OSError writing
    the marker (a full disk) is raised after removing what this call made."""
    try:
        folder.mkdir()
        made = True
    except FileExistsError:
        if not folder.is_dir() or any(p.name != MARKER for p in folder.iterdir()):
            return False
        made = False
    try:
        with open(folder / MARKER, "x") as f:
            f.write(_MARKER_TEXT)
    except FileExistsError:
        return False
    except OSError:
        (folder / MARKER).unlink(missing_ok=True)
        if made:
            folder.rmdir()
        raise
    return True


def create(out: Path, cfg, overwrite: bool = False, unique: bool = False):
    """Make the run directory (:func:`make`) with its resolved config (after validation, before
    the run): every file the config names is copied in (:func:`bundled`) and named relative to
    the folder, so that the folder can be moved. Returns (the folder made, the config as the run
    holds it in memory: the one :func:`run_config` reads back). An OSError (a full disk) leaves
    nothing made behind."""
    existed = Path(out).is_dir()  # an empty folder given as --out (make claims only an empty one): it stays
    folder = make(out, overwrite, unique)
    try:
        local = bundled(cfg, folder)
        _atomic(folder / CONFIG, lambda p: p.write_text(yaml.safe_dump(config_lib.to_dict(local), sort_keys=False)))
    except BaseException:
        _unmake(folder, keep=existed and folder == Path(out))
        raise
    return folder, local


def _unmake(folder: Path, keep: bool) -> None:
    """Remove what :func:`create` made in ``folder`` (``keep``: the folder itself was there before)."""
    if not keep:
        shutil.rmtree(folder, ignore_errors=True)
        return
    for child in folder.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)


DEMO = "demo"  # a user's demonstration file, copied in
START = "start"  # init's file (a run folder: its policy.npz), copied in


def bundled(cfg, folder: Path):
    """``cfg`` with every file it names copied into ``folder`` and named relative to it, and
    ``base_dir`` the folder: a user's MJCF model with its assets (:mod:`bundle`; where it cannot
    be copied faithfully, its absolute path), the demonstration (not one shipped in the package)
    and ``init``'s file (a run folder's ``policy.npz`` as ``start/NAME.npz``)."""
    folder = Path(folder)
    changes = {}
    model = cfg.robot.model
    if model not in robot_lib.ROBOTS:
        path = Path(model) if Path(model).is_absolute() else Path(cfg.base_dir) / model
        copied = bundle.copy(str(path), folder)
        changes["robot"] = dataclasses.replace(cfg.robot, model=copied or str(path.resolve()))
    if cfg.demo.kind == "file" and cfg.demo.file:
        path = demonstration.resolve(cfg.demo.file, cfg.base_dir)
        if path.is_file() and demonstration.PACKAGE_DATA not in path.resolve().parents:
            changes["demo"] = dataclasses.replace(cfg.demo, file=_copy_in(path, folder / DEMO / path.name, folder))
    if (path := cfg.init_path) is not None:
        source = path / POLICY if path.is_dir() else path
        changes["init"] = _copy_in(source, folder / START / (f"{path.name}.npz" if path.is_dir() else path.name), folder)
    return dataclasses.replace(cfg, **changes, base_dir=str(folder.resolve()))


def _copy_in(source: Path, target: Path, folder: Path) -> str:
    """Copy ``source`` to ``target`` (in ``folder``); its name relative to the folder."""
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    return target.relative_to(folder).as_posix()


def run_config(folder: Path, overrides=()):
    """The config of the run directory ``folder``, as the run held it: the files it names
    relative to the folder (wherever the folder now lies), so that a checkpoint's fingerprint
    matches a moved folder's. A sweep's config.yaml is refused (``config.SweepFile``)."""
    path = Path(folder) / CONFIG
    raw = config_lib.read_yaml(path)
    if "sweep" in raw:
        raise config_lib.SweepFile(path)
    return config_lib.from_dict(config_lib.apply_overrides(raw, overrides), base_dir=str(Path(folder).resolve()))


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


# --------------------------------------------------------------------------------------------
# The metrics: their schema in memory and their lines in metrics.jsonl.


# metrics column -> the twospace.RefitInfo field it records, on the last update of a phase with a refit
REFIT_COLUMNS = {"refit_accepted": "accepted", "refit_cost": "cost_after", "refit_cost_before": "cost_before",
                 "refit_degenerate": "degenerate", "refit_n_empty": "n_empty"}


def empty_metrics(n_seeds: int, n_updates: int, n_phases: int, basis_shape, dtype) -> dict[str, np.ndarray]:
    """The host-side record of a run, preallocated (so a checkpoint of it has fixed shapes)."""
    shape = (n_seeds, n_updates)
    bases = {f"phase_{name}": np.full((n_seeds, n_phases) + basis_shape, np.nan, dtype) for name in BASIS_FIELDS}
    return {
        **bases,  # the basis each phase started from
        "cost": np.full(shape, np.nan, dtype),
        "components": np.full(shape + (len(cost_lib.COMPONENTS),), np.nan, dtype),
        "best_cost": np.full(shape, np.nan, dtype),
        "sigma": np.full(shape, np.nan, dtype),
        "n_failed": np.zeros(shape, np.int32),
        "wall_time": np.full(shape, np.nan, np.float64),
        # The refit after a phase, set on the phase's last update (see twospace.RefitInfo):
        "refit_accepted": np.zeros(shape, bool),
        "refit_cost": np.full(shape, np.nan, dtype),  # cost of the refit policy in the new basis
        "refit_cost_before": np.full(shape, np.nan, dtype),  # best cost in the old basis
        "refit_degenerate": np.zeros(shape, bool),  # some joint's mixture met degenerate data
        "refit_n_empty": np.zeros(shape, np.int32),  # mixture components re-seeded, all joints
    }


def metrics_lines(metrics: dict[str, np.ndarray], first_seed: int = 0) -> list[str]:
    """One JSON line per update (and seed): phase, update, cost and each component, best cost, σ,
    failed roll-outs, wall time; the last update of a phase also says whether its refit was kept,
    its cost and the best cost before it, whether its mixture met degenerate data and how many
    components were re-seeded."""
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
                row.update({column: metrics[column][i, u] for column in REFIT_COLUMNS})
            lines.append(json.dumps(jsonable(row)))
    return lines


def finish(out: Path, result) -> Path:
    """Write a :class:`twospace_jax.summary.Result` into its run directory."""
    out = Path(out)
    lines = metrics_lines(result.metrics, result.config.seed)
    _atomic(out / METRICS, lambda p: p.write_text("\n".join(lines) + "\n"))
    _atomic(out / SUMMARY, lambda p: p.write_text(json.dumps(jsonable(result.summary), indent=2) + "\n"))
    for name, arrays in ((TRAJECTORIES, result.trajectories), (BASIS, result.bases), (POLICY, result.policy)):
        _atomic(out / name, lambda p, a=arrays: np.savez(p, **a))
    return out


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary name beside ``path``, then rename: complete or absent."""
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class Metrics:
    """metrics.jsonl as arrays: S seeds (in file order of their ids) by U updates."""

    seeds: tuple[int, ...]
    phase: np.ndarray  # [U] 0-based phase of every update
    cost: np.ndarray  # [S, U]
    best_cost: np.ndarray  # [S, U]
    sigma: np.ndarray  # [S, U]
    n_failed: np.ndarray  # [S, U]
    components: dict[str, np.ndarray]  # name -> [S, U]
    refit_accepted: np.ndarray  # [S, U] float: 1 kept, 0 rejected, NaN no refit at that update
    refit_cost: np.ndarray  # [S, U], NaN where no refit


@dataclass(frozen=True)
class Run:
    """Everything the figures need, read and checked before any file is written."""

    path: Path
    config: dict[str, Any]
    summary: dict[str, Any]
    metrics: Metrics
    trajectories: dict[str, np.ndarray]
    bases: dict[str, np.ndarray]

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(self.config["task"]["joints"])

    @property
    def via_space(self) -> str:
        return self.config["task"].get("via", {}).get("space", "joint")

    @property
    def n_seeds(self) -> int:
        return self.trajectories["final"].shape[0]

    def seed_id(self, index: int) -> int:
        """The seed number of seed ``index`` (the run's seeds are config seed + 0, 1, ...)."""
        return int(self.config.get("seed") or 0) + index

    @property
    def n_phases(self) -> int:
        return sum(1 for k in self.bases if k.startswith("phase") and k.endswith("_centres"))


# Reading ----------------------------------------------------------------------------------------


def require_run_dir(run_dir: str | os.PathLike, results: tuple[str, ...] = RESULTS) -> Path:
    """``run_dir`` as a Path if it is a finished run directory; ConfigError naming what is missing."""
    path = Path(run_dir)
    if not path.is_dir():
        raise ConfigError(f"{run_dir}: not a run directory (no such directory)")
    missing = [name for name in REQUIRED if not (path / name).is_file()]
    if missing:
        raise ConfigError(f"{run_dir}: not a run directory (no {', '.join(missing)})")
    missing = [name for name in results if not (path / name).is_file()]
    if missing:
        raise ConfigError(f"{run_dir}: unfinished run directory (no {', '.join(missing)}); "
                          f"resume it with tsjax run --resume {run_dir}")
    return path


def _metrics_row(line: str) -> tuple[int, int, int, dict[str, float]]:
    """One line of metrics.jsonl: (seed, update, phase, {name: value}); values None/absent -> NaN.
    ValueError, KeyError or TypeError for anything else."""
    row = json.loads(line)
    if not isinstance(row, dict):
        raise TypeError(f"expected a JSON object, got {type(row).__name__}")
    seed, update, phase = int(row.get("seed", 0)), int(row["update"]), int(row["phase"])
    if update < 0 or phase < 0:
        raise ValueError(f"update {update} and phase {phase} must be at least 0")
    values = {k: np.nan if v is None else float(v) for k, v in row.items()
              if k.startswith("cost") or k in ("best_cost", "sigma", "n_failed", "refit_cost")}
    if "refit_accepted" in row:
        values["refit_accepted"] = float(bool(row["refit_accepted"]))
    return seed, update, phase, values


def _read_metrics(path: Path) -> Metrics:
    """metrics.jsonl as arrays; ConfigError naming the file (and line) for anything malformed."""
    try:
        text = path.read_text()
    except (OSError, ValueError) as err:  # ValueError: not UTF-8
        raise ConfigError(f"{path}: unreadable ({err})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rows.append(_metrics_row(line))
        except (ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"{path}:{number}: not a metrics line ({err})") from None
    if not rows:
        raise ConfigError(f"{path}: no metrics (empty file)")
    seeds = tuple(sorted({seed for seed, *_ in rows}))
    n_updates = 1 + max(update for _, update, *_ in rows)
    if len({(seed, update) for seed, update, *_ in rows}) != len(rows) or len(rows) != len(seeds) * n_updates:
        raise ConfigError(f"{path}: expected one line per seed and update 0..{n_updates - 1}, "
                          f"got {len(rows)} lines for {len(seeds)} seed(s)")
    names = [k[len("cost_"):] for k in rows[0][3] if k.startswith("cost_")]

    def grid():
        return np.full((len(seeds), n_updates), np.nan)

    cost, best, sigma, failed, acc, refit = grid(), grid(), grid(), grid(), grid(), grid()
    comps = {name: grid() for name in names}
    phase = np.zeros(n_updates, int)
    for seed, u, p, row in rows:
        i = seeds.index(seed)
        phase[u] = p
        cost[i, u], best[i, u] = row.get("cost", np.nan), row.get("best_cost", np.nan)
        sigma[i, u], failed[i, u] = row.get("sigma", np.nan), row.get("n_failed", 0.0)
        for name in names:
            comps[name][i, u] = row.get(f"cost_{name}", np.nan)
        if "refit_accepted" in row:
            acc[i, u], refit[i, u] = row["refit_accepted"], row.get("refit_cost", np.nan)
    return Metrics(seeds, phase, cost, best, sigma, failed, comps, acc, refit)


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an .npz file; ConfigError naming it if it is not a complete, plain archive."""
    try:
        with np.load(path) as f:  # allow_pickle stays off: object arrays are refused
            return {name: f[name] for name in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        reason = " ".join(str(err).split()) or type(err).__name__
    except (AttributeError, TypeError):  # np.load gave one array (.npy), which is no context manager
        reason = "a single array, not an archive of named arrays"
    raise ConfigError(f"{path}: not a readable .npz archive ({reason})")


def read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def read_config(path: Path) -> dict:
    """The parts of config.yaml the figures read, checked: task.joints (names), task.via.space,
    sim, robot and seed."""
    try:
        config = yaml.safe_load(path.read_text())
    except (OSError, ValueError, yaml.YAMLError) as err:
        raise ConfigError(f"{path}: not valid YAML ({' '.join(str(err).split())})") from None
    task = config.get("task") if isinstance(config, dict) else None
    joints = task.get("joints") if isinstance(task, dict) else None
    if not (isinstance(joints, list) and joints and all(isinstance(j, str) for j in joints)):
        raise ConfigError(f"{path}: task.joints: expected a list of joint names")
    via = task.get("via", {})
    if not (isinstance(via, dict) and via.get("space", "joint") in ("joint", "task")):
        raise ConfigError(f"{path}: task.via: expected a mapping with space joint or task")
    for key, kind, what in (("sim", dict, "a dict"), ("robot", (str, dict), "a str or a dict"),
                            ("seed", int, "an int")):
        if config.get(key) is not None and not isinstance(config[key], kind):
            raise ConfigError(f"{path}: {key}: expected {what}")
    robot = config.get("robot")
    model = robot.get("model") if isinstance(robot, dict) else robot
    if isinstance(model, str) and model not in robot_lib.ROBOTS and not Path(model).is_absolute():
        model = str(path.parent / model)  # a model copied into the run folder: relative to it
        config["robot"] = {**robot, "model": model} if isinstance(robot, dict) else model
    return config


def check_shapes(path: Path, arrays: dict[str, np.ndarray], shapes: dict[str, tuple], sizes: dict) -> dict:
    """Check that each array of ``shapes`` is there, numeric, and of that shape, whose letters are
    sizes shared by all arrays (``sizes`` gives some; the others are set where first seen).
    Returns the sizes; ConfigError naming the file and the array otherwise."""
    sizes = dict(sizes)
    for name, shape in shapes.items():
        if name not in arrays:
            raise ConfigError(f"{path}: no array {name!r}")
        array = arrays[name]
        if not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
            raise ConfigError(f"{path}: array {name!r} holds {array.dtype}, expected numbers")
        if array.ndim == len(shape):
            for letter, n in zip(shape, array.shape):
                if isinstance(letter, str):  # a number is a fixed size
                    sizes.setdefault(letter, n)
        want = tuple(sizes.get(letter, letter) for letter in shape)
        if array.shape != want or 0 in array.shape:
            raise ConfigError(f"{path}: array {name!r} has shape {array.shape}, "
                              f"expected ({', '.join(map(str, want))}), none of them 0")
    return sizes


def _check_arrays(path: Path, config: dict, trajectories: dict, bases: dict) -> None:
    """The shapes the figures rely on: T times, D = len(task.joints) joints, S seeds, V via-points
    of P = D (joint space) or 3 (task space) values, N end-effector positions, K basis functions."""
    task = config["task"]
    via_size = 3 if task.get("via", {}).get("space", "joint") == "task" else len(task["joints"])
    shapes = {"time": ("T",), "demo": ("T", "D"), "initial": ("T", "D"), "final": ("S", "T", "D"),
              "goal": ("D",), "via_points": ("V", "P"), "via_times": ("V",)}
    shapes.update({k: v for k, v in (("initial_site", ("N", 3)), ("final_site", ("S", "N", 3))) if k in trajectories})
    sizes = check_shapes(path / TRAJECTORIES, trajectories, shapes, {"D": len(task["joints"]), "P": via_size})
    time = trajectories["time"]
    if sizes["T"] < 2 or not np.all(np.diff(time) > 0):
        raise ConfigError(f"{path / TRAJECTORIES}: array 'time': expected at least 2 increasing times")
    n_phases = sum(1 for k in bases if k.startswith("phase") and k.endswith("_centres"))
    fields = [f"phase{p}_{k}" for p in range(max(n_phases, 1)) for k in BASIS_FIELDS]
    check_shapes(path / BASIS, bases, {k: ("S", "D", "K") for k in fields},
                  {"S": sizes["S"], "D": sizes["D"]})


def load(run_dir: str | os.PathLike) -> Run:
    """Read and check a run directory; ConfigError naming the file for anything missing or malformed."""
    path = require_run_dir(run_dir)
    config = read_config(path / CONFIG)
    summary = read_json(path / SUMMARY)
    trajectories = read_npz(path / TRAJECTORIES)
    bases = read_npz(path / BASIS)
    _check_arrays(path, config, trajectories, bases)
    metrics = _read_metrics(path / METRICS)
    if len(metrics.seeds) != trajectories["final"].shape[0]:
        raise ConfigError(f"{path / METRICS}: {len(metrics.seeds)} seed(s), but trajectories.npz "
                          f"has {trajectories['final'].shape[0]}")
    return Run(path, config, summary, metrics, trajectories, bases)
