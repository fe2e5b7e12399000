"""The Python API (``import twospace_jax as tsj``); the ``tsjax`` command line is a thin layer over
the same library calls.

    cfg = tsj.load_config("configs/nao.yaml", overrides={"pi2.noise": 10})
    result = tsj.run(cfg, seeds=3)
    study = tsj.sweep(cfg, grid={"pi2.noise": [5, 10, 20]}, seeds=5)
    policy = tsj.load_policy("runs/nao-...")
    motion = policy.rollout(start=[...], goal=[...])

Every function raises :class:`~twospace_jax.errors.ConfigError` on bad input (never ``sys.exit``)
and writes nothing unless asked (:meth:`Result.save`).
"""

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from twospace_jax import config as config_lib
from twospace_jax import export, plots
from twospace_jax import policy as policy_lib
from twospace_jax import rundir, runner, summary, sweeps
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError


def _override_texts(overrides: Mapping | Sequence[str]) -> list[str]:
    """``{key: value}`` -> ``["key=value", ...]`` (values as YAML that parses back to them); a
    list of "key=value" strings is kept as it is."""
    if isinstance(overrides, Mapping):
        return [f"{key}={sweeps.value_text(value)}" for key, value in overrides.items()]
    if isinstance(overrides, str):
        raise ConfigError(f"overrides: expected a mapping {{key: value}} or a list of 'key=value', got {overrides!r}")
    return list(overrides)


def load_config(path, overrides: Mapping | Sequence[str] = ()) -> Config:
    """Read, override and validate a YAML config; ``overrides`` is a mapping ``{"pi2.noise": 10}``
    or a list of ``"key=value"`` strings (as ``--set`` takes). ConfigError naming the key or file."""
    return config_lib.load_config(path, _override_texts(overrides))


@dataclasses.dataclass
class Result:
    """A finished run as Python objects: ``summary`` (summary.json's mapping), ``metrics`` (per
    seed and update [S, U], components [S, U, 5]), ``trajectories`` (trajectories.npz's arrays),
    ``policy`` (the learned DMP of every seed) and ``raw``, the runner's own result."""

    config: Config
    summary: dict
    metrics: dict[str, np.ndarray]
    trajectories: dict[str, np.ndarray]
    policy: policy_lib.Policy
    raw: summary.Result

    def save(self, out, overwrite: bool = False, plot: bool = True) -> Path:
        """Write the run directory ``out`` (as ``tsjax run --out`` does, the same safe-folder rules:
        a new or empty folder, or with ``overwrite`` one tsjax made), with its plots unless
        ``plot`` is False; returns it. ConfigError before anything is written for a folder it may not use."""
        folder, _ = rundir.create(Path(out), self.config, overwrite=overwrite)  # beside an old run it replaces
        out = rundir.replace(rundir.finish(folder, self.raw), Path(out))
        if plot:
            plots.write_all(out)
        return out


def _result(raw: summary.Result) -> Result:
    return Result(raw.config, raw.summary, raw.metrics, raw.trajectories,
                  policy_lib.from_config(raw.config, raw.policy), raw)


def run(cfg: Config, seeds: int = 1, *, max_batch: int | None = None,
        progress: Callable[[str], None] | None = None) -> Result:
    """Learn ``cfg``'s movement with ``seeds`` seeds (seed, seed + 1, ...) batched into one program;
    ``progress`` receives one-line messages. Nothing is written (see :meth:`Result.save`)."""
    config_lib.check_count("seeds", seeds)
    if max_batch is not None:
        config_lib.check_count("max_batch", max_batch)
    return _result(runner.run(cfg, seeds=seeds, max_batch=max_batch, progress=progress))


def _grids(grid: Mapping) -> list[sweeps.Grid]:
    """``{key: [v1, v2, ...]}`` -> the sweep's grids; ConfigError for an empty or malformed one."""
    if not isinstance(grid, Mapping) or not grid:
        raise ConfigError(f"grid: expected a mapping {{key: [values]}} with at least one key, got {grid!r}")
    grids = []
    for key, values in grid.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
            raise ConfigError(f"grid {key}: expected a non-empty list of values, got {values!r}")
        if len(set(map(repr, values))) != len(values):
            raise ConfigError(f"grid {key}: a value appears twice in {list(values)!r}")
        grids.append(sweeps.Grid(key, tuple(map(sweeps.value_text, values)), tuple(values), "grid "))
    return grids


def sweep(cfg: Config, grid: Mapping, seeds: int = 1, *, max_batch: int | None = None,
          progress: Callable[[str], None] | None = None) -> sweeps.SweepResult:
    """Every setting of ``grid`` (``{key: [values]}``, their product) x ``seeds`` seeds, from the
    config ``cfg``, as ONE batched program. Returns the study: ``settings``, ``results`` (one
    runner result per setting), ``rows`` (one summary row each) and ``best`` (the index of the
    lowest mean final cost). Nothing is written."""
    grids = _grids(grid)
    config_lib.check_count("seeds", seeds)
    path = Path(cfg.base_dir) / rundir.CONFIG  # where relative files of cfg resolve; never read
    base, settings, cfgs = sweeps.configs(path, grids, raw=config_lib.to_dict(cfg))
    return sweeps.run(path, grids, seeds=seeds, max_batch=max_batch, progress=progress,
                     prepared=(base, settings, cfgs, sweeps.prepare(cfgs, progress)))


def load_policy(path) -> policy_lib.Policy:
    """The learned DMP of a finished run directory (every seed), or of a file ``tsjax export``
    wrote (one seed, no robot): ``policy.rollout(start, goal, seed=0)`` replays it. ConfigError
    for a folder that is not a finished run's, a run that failed, or a file that is not an export."""
    if Path(path).is_file():
        return export.read(path)
    return policy_lib.load(path)
