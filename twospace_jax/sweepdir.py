"""The folder of a sweep: what makes it re-runnable, resumable and no dead end.

    SWEEP_DIR/config.yaml        the base config plus a ``sweep:`` section (grid, overrides, seeds):
                                 ``tsjax sweep SWEEP_DIR/config.yaml`` runs the whole sweep again
    SWEEP_DIR/sweep.csv, .json   one row per setting; sweep.json names the best setting's config
    SWEEP_DIR/settings/NNN/      one run directory per setting (config.yaml, summary.json with every
                                 seed, policy.npz, metrics.jsonl, trajectories.npz, basis.npz):
                                 ``tsjax run .../config.yaml`` re-runs it, ``tsjax plot ...`` draws it
    SWEEP_DIR/checkpoints/       ``tsjax sweep --resume SWEEP_DIR`` continues from the latest one

Host code below :mod:`twospace_jax.sweeps` (which builds, runs and tabulates the sweep).
"""

import json
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from twospace_jax import checkpoint as checkpoint_lib
from twospace_jax import config as config_lib
from twospace_jax import rundir
from twospace_jax.errors import ConfigError

SECTION = "sweep"  # the top-level key that makes a config.yaml a sweep's
SECTION_KEYS = ("grid", "overrides", "seeds")
SETTINGS = "settings"
SUMMARY = "sweep.json"


class Section(NamedTuple):
    """The ``sweep:`` section of a sweep's config.yaml, validated."""

    grid: dict[str, list[Any]]  # key -> its values, in grid order
    overrides: list[str]  # the --set the base config was resolved with (already applied to it)
    seeds: int


def split(raw: dict) -> tuple[dict, Section | None]:
    """A config file's mapping -> (the config without a ``sweep`` section, that section or None).

    ConfigError names the key of a malformed section (``sweep.grid.pi2.noise: ...``)."""
    if SECTION not in raw:
        return raw, None
    return {k: v for k, v in raw.items() if k != SECTION}, _section(raw[SECTION])


def read(path) -> tuple[dict, Section | None]:
    """:func:`split` of a config file (errors name the file, as for any config)."""
    return split(config_lib.read_yaml(path))


def _section(raw) -> Section:
    if not isinstance(raw, dict):
        raise ConfigError(f"{SECTION}: expected a mapping with keys {list(SECTION_KEYS)}, got {raw!r}")
    unknown = sorted(set(raw) - set(SECTION_KEYS))
    if unknown:
        raise ConfigError(f"{SECTION}.{unknown[0]}: unknown key; expected one of {list(SECTION_KEYS)}")
    overrides = raw.get("overrides") or []
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise ConfigError(f"{SECTION}.overrides: expected a list of KEY=VALUE strings, got {overrides!r}")
    seeds = raw.get("seeds", 1)
    config_lib.check_count(f"{SECTION}.seeds", seeds)
    return Section(_grid(raw.get("grid")), overrides, seeds)


def _grid(grid) -> dict[str, list[Any]]:
    """Check the grid's shape; what each value means is checked with the config (sweeps.configs)."""
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"{SECTION}.grid: expected a mapping of dotted keys to lists of values, "
                          f"e.g. {{pi2.noise: [5, 10, 20]}}, got {grid!r}")
    for key, values in grid.items():
        if not isinstance(key, str) or not all(key.split(".")):
            raise ConfigError(f"{SECTION}.grid: expected dotted config keys, got {key!r}")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{SECTION}.grid.{key}: expected a non-empty list of values, got {values!r}")
        if len(set(map(repr, values))) != len(values):
            raise ConfigError(f"{SECTION}.grid.{key}: a value appears twice in {values!r}")
    return grid


# --------------------------------------------------------------------------------------------
# Settings: one run directory each.


def setting_dir(folder: Path, index: int, n_settings: int) -> Path:
    """``folder/settings/NNN`` (at least three digits, more for 1000 settings or more)."""
    return Path(folder) / SETTINGS / f"{index:0{max(3, len(str(n_settings - 1)))}d}"


def setting_config(folder: Path, index: int, n_settings: int) -> Path:
    """The re-runnable config.yaml of one setting."""
    return setting_dir(folder, index, n_settings) / rundir.CONFIG


def create_settings(folder: Path, cfgs: Sequence[config_lib.Config]) -> None:
    """One run directory with its resolved config (and copies of the files it names) per setting,
    before the sweep runs."""
    for i, cfg in enumerate(cfgs):
        rundir.create(setting_dir(folder, i, len(cfgs)), cfg)  # the sweep runs the configs it validated


def finish_settings(folder: Path, results: Sequence) -> None:
    """Write each setting's :class:`~twospace_jax.summary.Result` (every seed) into its directory.
    No plots: a 100-setting sweep stays fast; ``tsjax plot SWEEP_DIR/settings/NNN`` draws one."""
    for i, result in enumerate(results):
        rundir.finish(setting_dir(folder, i, len(results)), result)


# --------------------------------------------------------------------------------------------
# Resume, and the one line that points a misdirected command at the right one.


def resumable(folder) -> Section:
    """The sweep section of a sweep folder that holds a checkpoint; ConfigError naming what is not."""
    folder = Path(folder)
    path = folder / rundir.CONFIG
    if not path.is_file():
        raise ConfigError(f"--resume {folder}: not a sweep folder (no {rundir.CONFIG})")
    _, section = read(path)
    if section is None:
        raise ConfigError(f"--resume {folder}: not a sweep folder (its {rundir.CONFIG} has no '{SECTION}:' "
                          f"section); a run directory resumes with tsjax run --resume {folder}")
    if not (folder / rundir.CHECKPOINTS).is_dir():
        raise ConfigError(f"--resume {folder}: no {rundir.CHECKPOINTS}/ (the sweep stopped before its first "
                          f"checkpoint; run it again with tsjax sweep {path} --out NEW_DIR)")
    checkpoint_lib.read_meta(folder / rundir.CHECKPOINTS)  # ConfigError when none is complete
    return section


def best_config(folder: Path) -> Path | None:
    """The best setting's config named by a finished sweep's sweep.json (None: none readable)."""
    try:
        best = json.loads((Path(folder) / SUMMARY).read_text())["best"]["config"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return Path(folder) / best if isinstance(best, str) else None


def run_hint(refused: config_lib.SweepFile) -> str:
    """Why ``tsjax run`` refuses a sweep's config.yaml (``config.SweepFile``), and what to run
    instead: the sweep, its best setting or its resume (one line)."""
    folder = refused.path.parent
    hint = str(refused)
    best = best_config(folder)
    if best is not None:
        return f"{hint}, or its best setting alone with tsjax run {best}"
    if (folder / rundir.CHECKPOINTS).is_dir():
        return f"{hint}, or continue it with tsjax sweep --resume {folder}"
    return hint
