"""Sweeps: a grid of config settings x seeds, run as ONE batched program (DESIGN §4, §5).

    tsjax sweep configs/nao.yaml --grid pi2.noise=5,10,20 --grid pi2.n_rollouts=5,10,20 --seeds 4

Host code. A grid is ``KEY=v1,v2,...`` (each value parsed as YAML, like ``--set``); the study is
the cartesian product of the grids. Every setting becomes one validated config and one prepared
:class:`~twospace_jax.problem.Problem` (one MJX model shared by all), and ONE
:func:`~twospace_jax.runner.run_many` call runs all settings x seeds: the swept values are traced
(``Hyper``), so nothing recompiles per value. Keys that change the batch's
:class:`~twospace_jax.layout.Signature` (the static ``Spec``/``RefitSpec``, the update plan, the
MJX model) cannot be swept; ``pi2.n_rollouts`` (padded to the largest count and masked) and, for PI²
and PI^BB, ``dmp.forcing``, ``dmp.n_basis``, ``pi2.method`` and ``pi2.covariance`` (masks and switches
of one widened program, see :mod:`batch`) are not part of it, nor is the traced ``twospace.refit``.

Output folder: ``config.yaml`` (the base resolved config plus a ``sweep`` section with the grid,
re-runnable with ``tsjax sweep``), ``sweep.csv`` and ``sweep.json`` (one row per setting; the JSON
names the best setting's config), ``sweep.png`` (mean final cost), ``settings/NNN/`` (one run
directory per setting) and ``checkpoints/`` (for ``tsjax sweep --resume``); see
:mod:`twospace_jax.sweepdir`.
"""

import contextlib
import csv
import dataclasses
import itertools
import json
import math
import shutil
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
import yaml

from twospace_jax import cluster
from twospace_jax import config as config_lib
from twospace_jax import footprint, layout, lock
from twospace_jax import problem as problem_lib
from twospace_jax import rundir, runner, summary, sweepdir
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.interrupt import Interrupted
from twospace_jax.layout import SWEEPABLE_STATIC

FILES = (rundir.CONFIG, "sweep.csv", sweepdir.SUMMARY, "sweep.png", sweepdir.SETTINGS, rundir.CHECKPOINTS)


class Grid(NamedTuple):
    """One ``--grid KEY=v1,v2,...``: the key, each value's text (as given) and parsed value."""

    key: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]
    where: str = "--grid "  # what errors name it by: "--grid KEY", or "sweep.grid.KEY" from a file

    @property
    def name(self) -> str:
        return f"{self.where}{self.key}"


class Setting(NamedTuple):
    """One point of the product: (key, text, value) per grid, in grid order."""

    items: tuple[tuple[str, str, Any], ...]

    @property
    def overrides(self) -> list[str]:
        return [f"{key}={text}" for key, text, _ in self.items]

    @property
    def values(self) -> dict[str, Any]:
        return {key: value for key, _, value in self.items}

    def label(self) -> str:
        return " ".join(self.overrides)


@dataclasses.dataclass
class SweepResult:
    """A finished sweep: its settings, one Result per setting and the summary rows."""

    config_path: Path
    base: Config
    grids: list[Grid]
    overrides: list[str]
    seeds: int
    settings: list[Setting]
    results: list[summary.Result]
    rows: list[dict]  # one per setting, see :func:`summary.sweep_row`

    @property
    def best(self) -> int:
        """Index of the setting with the lowest mean final cost (non-finite never wins)."""
        means = [r["final_cost_mean"] for r in self.rows]
        return int(np.argmin([m if math.isfinite(m) else math.inf for m in means]))


# --------------------------------------------------------------------------------------------
# Grids -> settings -> validated configs.


def _split(text: str) -> list[str]:
    """Split at commas outside brackets and quotes, so ``task.start=[0,0,0],[1,1,1]`` works."""
    items, depth, quote, current = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(current))
            current = []
            continue
        current.append(ch)
    items.append("".join(current))
    return [item.strip() for item in items]


def parse_grid(text: str) -> Grid:
    """``KEY=v1,v2,...`` -> Grid; a malformed grid raises ConfigError naming it."""
    key, raw = config_lib.split_assignment(text, "--grid", "KEY=v1,v2,...", "pi2.noise=5,10,20")
    if not raw.strip():
        raise ConfigError(f"--grid {key}: expected at least one value after '=', e.g. {key}=5,10,20")
    texts = _split(raw)
    values = []
    for item in texts:
        if not item:
            raise ConfigError(f"--grid {key}: empty value in {raw!r} (values are separated by commas)")
        try:
            values.append(config_lib.parse_value(item))
        except yaml.YAMLError as err:
            raise ConfigError(f"--grid {key}: value {item!r} is not valid YAML ({err.problem})") from None
        if values[-1] is None:
            raise ConfigError(f"--grid {key}: value {item!r} is empty (null)")
    if len(set(map(repr, values))) != len(values):
        raise ConfigError(f"--grid {key}: a value appears twice in {raw!r}")
    return Grid(key, tuple(texts), tuple(values))


def parse_grids(texts: Sequence[str]) -> list[Grid]:
    if not texts:
        raise ConfigError("tsjax sweep: at least one --grid KEY=v1,v2,... is required "
                          "(or a sweep's config.yaml, which has its grid)")
    grids = [parse_grid(t) for t in texts]
    keys = [g.key for g in grids]
    for key in keys:
        if keys.count(key) > 1:
            raise ConfigError(f"--grid {key}: given more than once (list all its values in one --grid)")
    return grids


class _QuotingDumper(yaml.SafeDumper):
    """Quotes every string, so that '1e9' stays a string under YAML 1.1 and 1.2 alike."""


_QuotingDumper.add_representer(str, lambda dumper, text: dumper.represent_scalar("tag:yaml.org,2002:str", text,
                                                                                 style='"'))


def value_text(value) -> str:
    """A grid value from a file as override text (YAML flow style) that parses back to the same value."""
    text = yaml.dump(value, Dumper=_QuotingDumper, default_flow_style=True, width=math.inf)
    return text.removesuffix("\n...\n").strip()


def grids_of(section: sweepdir.Section) -> list[Grid]:
    """The grids of a sweep's config.yaml (its ``sweep.grid`` mapping, in order)."""
    where = f"{sweepdir.SECTION}.grid."
    return [Grid(key, tuple(map(value_text, values)), tuple(values), where) for key, values in section.grid.items()]


def product(grids: Sequence[Grid]) -> list[Setting]:
    """The cartesian product of the grids (the last grid varies fastest)."""
    axes = [[(g.key, t, v) for t, v in zip(g.texts, g.values)] for g in grids]
    return [Setting(tuple(items)) for items in itertools.product(*axes)]


def _load(path, raw: dict, overrides: Sequence[str], what: str, grid: Grid | None = None) -> Config:
    """load_config of the mapping ``raw`` (read from ``path``) whose errors name the grid
    (``--grid KEY: ...``); ``what`` names the grid value or setting otherwise."""
    try:
        return config_lib.load_config(path, overrides, raw=raw)
    except ConfigError as err:
        message = str(err)
        if grid and message.startswith(f"{grid.key}:"):
            raise ConfigError(f"{grid.where}{message}") from None
        raise ConfigError(f"{what}: {message}") from None


def configs(path, grids: Sequence[Grid], overrides: Sequence[str] = (),
            raw: dict | None = None) -> tuple[Config, list[Setting], list[Config]]:
    """Validate the base config, every grid value and every setting; refuse static grid keys.

    ``path`` may be a sweep's config.yaml: its base config is swept (its ``sweep`` section is not
    read here). ``raw``: the config's mapping instead of the file's (the Python API's sweep of a
    Config; ``path`` then only says where relative files resolve). Returns (base config,
    settings, one config per setting). Raises ConfigError naming the key.
    """
    if raw is None:
        raw, _ = sweepdir.read(path)
    base = config_lib.load_config(path, overrides, raw=raw)  # --set / file errors as they are
    for grid in grids:
        first = None
        for text in grid.texts:
            cfg = _load(path, raw, [*overrides, f"{grid.key}={text}"], f"{grid.name}={text}", grid)
            signature = layout.signature(cfg)
            first = first or signature
            if signature.program != first.program:
                raise ConfigError(f"{grid.name}: fixes shapes or code paths; only {SWEEPABLE_STATIC} "
                                  "may vary among such keys (set it with --set instead)")
            if signature.model != first.model:
                raise ConfigError(f"{grid.name}: changes the MJX model, which every run of a sweep "
                                  "shares (set it with --set instead)")
    settings = product(grids)
    where = grids[0].where.strip(" .")
    cfgs = [_load(path, raw, [*overrides, *s.overrides], f"{where} setting {s.label()!r}") for s in settings]
    if len({layout.signature(c) for c in cfgs}) > 1:  # single keys passed, so only a combination can do this
        raise ConfigError(f"{where}: together the grids change values that fix shapes or code paths "
                          f"(or the MJX model); only {SWEEPABLE_STATIC} may vary among such keys")
    return base, settings, cfgs


def prepare(cfgs: Sequence[Config], progress: Callable[[str], None] | None = None) -> list[problem_lib.Problem]:
    """problem.prepare every config, building the MJX model once (``put_model`` is slow)."""
    say = progress or (lambda _msg: None)
    first = problem_lib.prepare(cfgs[0])
    problems = [first]
    for i, cfg in enumerate(cfgs[1:], 2):
        problems.append(problem_lib.prepare(cfg, model=first.model))
        if i % 25 == 0:
            say(f"prepared {i}/{len(cfgs)} settings")
    layout.spec_of(problems)  # the same check run_many makes, before anything is written
    return problems


# --------------------------------------------------------------------------------------------
# Running and summarising.


def run(
    path,
    grids: Sequence[Grid],
    overrides: Sequence[str] = (),
    *,
    seeds: int = 1,
    max_batch: int | None = None,
    progress: Callable[[str], None] | None = None,
    prepared: tuple | None = None,
    checkpoint_dir: Path | None = None,
    resume: bool = False,
    after_save: Callable[[], Path] | None = None,
) -> SweepResult:
    """Validate, prepare and run a sweep as ONE batched program; nothing is written but the
    checkpoints in ``checkpoint_dir`` (``resume``: continue from the latest one there;
    ``after_save``: see :func:`runner.run_many`).

    ``prepared``: (base, settings, configs, problems) from an earlier validation (sweep_main).
    """
    config_lib.check_count("--seeds", seeds)
    if max_batch is not None:
        config_lib.check_count("--max-batch", max_batch)
    if prepared is None:
        base, settings, cfgs = configs(path, grids, overrides)
        prepared = (base, settings, cfgs, prepare(cfgs, progress))
    base, settings, cfgs, problems = prepared
    results = runner.run_many(list(problems), seeds=seeds, max_batch=max_batch, progress=progress,
                              checkpoint_dir=checkpoint_dir, resume=resume, after_save=after_save)
    rows = [summary.sweep_row(s.values, r) for s, r in zip(settings, results)]
    return SweepResult(Path(path), base, list(grids), list(overrides), seeds, settings, results, rows)


# --------------------------------------------------------------------------------------------
# Writing.


CSV_COLUMNS = ("final_cost_mean", "final_cost_min", "final_cost_max", "best_cost", "via_error_max",
               "n_failed", "n_seeds")


def _text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def write_config(out: Path, base: Config, grids: Sequence[Grid], overrides, seeds: int) -> None:
    """config.yaml: the base resolved config plus a ``sweep`` section (grid, overrides, seeds)."""
    raw = config_lib.to_dict(base)
    raw[sweepdir.SECTION] = {"grid": {g.key: list(g.values) for g in grids}, "overrides": list(overrides),
                             "seeds": seeds}
    (out / rundir.CONFIG).write_text(yaml.safe_dump(raw, sort_keys=False))


def write(out: Path, study: SweepResult) -> None:
    """sweep.csv, sweep.json and sweep.png of a finished study (config.yaml is written before)."""
    keys = [g.key for g in study.grids]
    with open(out / "sweep.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["setting", *keys, *CSV_COLUMNS])
        for i, row in enumerate(study.rows):
            writer.writerow([i, *(_text(row[k]) for k in keys), *(row[c] for c in CSV_COLUMNS)])
    first = study.results[0].summary
    best = study.best
    n = len(study.rows)
    config_of = lambda i: str(sweepdir.setting_config(Path(), i, n))  # noqa: E731 - relative to the folder
    payload = {
        "config": str(study.config_path),
        "grid": {g.key: list(g.values) for g in study.grids},
        "overrides": study.overrides,
        "seeds": study.seeds,
        "n_settings": len(study.rows),
        "n_runs": len(study.rows) * study.seeds,
        "n_programs": 1,
        "method": first["method"],
        "device": first["device"],
        "versions": first["versions"],
        "compile_time_s": first["compile_time_s"],
        "run_time_s": first["run_time_s"],
        "wall_time_s": first["wall_time_s"],
        "best": {"setting": best, "config": config_of(best), **{k: study.rows[best][k] for k in keys},
                 "final_cost_mean": study.rows[best]["final_cost_mean"]},
        "rows": [{"setting": i, "config": config_of(i), **row} for i, row in enumerate(study.rows)],
    }
    (out / "sweep.json").write_text(json.dumps(rundir.jsonable(payload), indent=2) + "\n")
    from twospace_jax import plots  # lazy: matplotlib loads (and caches fonts) only where a figure is drawn

    plots.sweep(study).savefig(out / "sweep.png", dpi=plots.SWEEP_DPI)


def _default_out(config_path: str) -> Path:
    return rundir.default_out(f"{Path(config_path).stem}-sweep")


def describe_best(study: SweepResult) -> str:
    row = study.rows[study.best]
    setting = study.settings[study.best].label()
    return (f"best {setting}: mean final cost {row['final_cost_mean']:.4g} "
            f"(min {row['final_cost_min']:.4g}, max {row['final_cost_max']:.4g} over {row['n_seeds']} seed(s))")


def _from_config(config, grids: Sequence[str], overrides: Sequence[str], seeds: int | None):
    """(grids, overrides to record, seed count) of a sweep: from the command line, or from a
    sweep's own config.yaml (its ``sweep:`` section; ``overrides`` still apply to its base)."""
    _, section = sweepdir.read(config)
    if section is None:
        return parse_grids(grids), list(overrides), 1 if seeds is None else seeds
    if grids or seeds is not None:
        raise ConfigError(f"{'--grid' if grids else '--seeds'}: {config} is a sweep's config, which has its "
                          f"grid and seeds (edit its '{sweepdir.SECTION}:' section, or sweep another config)")
    return grids_of(section), [*section.overrides, *overrides], section.seeds


def sweep(
    config: str,
    grids: Sequence[str] = (),
    overrides: Sequence[str] = (),
    *,
    seeds: int | None = None,
    out: str | None = None,
    overwrite: bool = False,
    max_batch: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Path, SweepResult]:
    """Validate everything, then write the output folder and run ONE program: (folder, study).

    ``config`` is a config with ``grids`` (``KEY=v1,v2,...``) and ``seeds`` (default 1), or a
    sweep's config.yaml, which brings both (giving them too is refused). Raises ConfigError before
    anything is written on any bad input (config, grid, override, demonstration, output folder).
    """
    say = progress or (lambda _msg: None)
    parsed, recorded, seeds = _from_config(config, grids, overrides, seeds)
    config_lib.check_count("--seeds", seeds)
    if max_batch is not None:
        config_lib.check_count("--max-batch", max_batch)
    base, settings, cfgs = configs(config, parsed, overrides)
    target = Path(out) if out else _default_out(config)
    rundir.check_writable(target, overwrite, unique=out is None)
    problems = prepare(cfgs, say)  # demo, start-file and robot errors surface here, before any file exists
    footprint.check_batch(cfgs, seeds, max_batch)  # and a batch that cannot fit
    say(f"tsjax sweep: {len(settings)} setting(s) x {seeds} seed(s) of {summary.method_name(base)} "
        f"on {base.robot} ({base.sim.backend}) -> {target}")  # once validated: a refusal is one line alone
    cluster.agree_configs(cfgs, seeds, max_batch)  # every process of a job runs the same sweep

    if not cluster.is_writer():  # only process 0 of a job writes
        return target, _run_into(target, target, config, parsed, recorded, seeds,
                                 (base, settings, cfgs, problems), max_batch, say)
    with contextlib.ExitStack() as held:
        if out is not None:
            held.enter_context(lock.hold(target))  # one writer per folder, for the sweep's life
        folder = rundir.make(target, overwrite, unique=out is None)  # beside an old sweep it replaces
        if out is None:
            target = folder
            held.enter_context(lock.hold(target))
        try:
            write_config(folder, base, parsed, recorded, seeds)
            sweepdir.create_settings(folder, cfgs)
        except OSError:  # a full disk: nothing half-made is left
            shutil.rmtree(folder, ignore_errors=True)
            raise
        try:
            return target, _run_into(folder, target, config, parsed, recorded, seeds,
                                     (base, settings, cfgs, problems), max_batch, say)
        finally:
            rundir.discard(folder, target)  # stopped before its first checkpoint: an old sweep stays


def resume(
    folder,
    *,
    max_batch: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Path, SweepResult]:
    """Continue the interrupted sweep in ``folder`` from its latest checkpoint: (folder, study).

    Raises ConfigError, before anything is written, for a folder that is not a sweep's or holds
    no complete checkpoint, or whose checkpoint belongs to another sweep.
    """
    say = progress or (lambda _msg: None)
    folder = Path(folder)
    section = sweepdir.resumable(folder)
    config_lib.check_count("--seeds", section.seeds)
    if max_batch is not None:
        config_lib.check_count("--max-batch", max_batch)
    path = folder / rundir.CONFIG
    grids = grids_of(section)
    base, settings, cfgs = configs(path, grids)
    problems = prepare(cfgs, say)  # run_many says where it resumes, or why the checkpoint does not fit
    with lock.hold(folder) if cluster.is_writer() else contextlib.nullcontext():
        return folder, _run_into(folder, folder, path, grids, section.overrides, section.seeds,
                                 (base, settings, cfgs, problems), max_batch, say, resume=True)


def _run_into(folder: Path, target: Path, config, grids, overrides, seeds, prepared, max_batch, say,
              resume=False) -> SweepResult:
    """Run a validated sweep, checkpointing into ``folder``, then write every result there;
    ``folder`` replaces ``target`` (an ``--overwrite``'s old sweep) at the first checkpoint.
    Stopped by a signal: :class:`Interrupted` with ``folder`` set to ``target``."""
    where = {"folder": folder}

    def moved() -> Path:
        where["folder"] = rundir.replace(where["folder"], target)
        return target / rundir.CHECKPOINTS

    try:
        result = run(config, grids, overrides, seeds=seeds, max_batch=max_batch, progress=say, prepared=prepared,
                     checkpoint_dir=folder / rundir.CHECKPOINTS, resume=resume, after_save=moved)
    except Interrupted as stop:
        stop.folder = target
        stop.replacing = where["folder"] != target
        raise
    if cluster.is_writer():
        sweepdir.finish_settings(where["folder"], result.results)
        write(where["folder"], result)
        rundir.replace(where["folder"], target)
    return result


def sweep_main(
    config: str | None,
    grids: list[str],
    overrides: list[str],
    seeds: int | None,
    out: str | None,
    overwrite: bool,
    max_batch: int | None,
    progress: Callable[[str], None] | None,
    resume_dir: str | None = None,
) -> tuple[Path, SweepResult]:
    """``tsjax sweep`` (``resume_dir``: ``tsjax sweep --resume``): :func:`sweep` or :func:`resume`;
    returns (output folder, study), whose lines to print :func:`report` gives. Bad input raises
    ConfigError (exit code 2) before anything is written."""
    if resume_dir is not None:
        return resume(resume_dir, max_batch=max_batch, progress=progress)
    return sweep(config, grids, overrides, seeds=seeds, out=out, overwrite=overwrite, max_batch=max_batch,
                 progress=progress)


def report(target: Path, study: SweepResult) -> list[str]:
    """What ``tsjax sweep`` prints when done: the best setting (lowest mean final cost) with the
    timing and, last, its re-runnable config."""
    s = study.results[0].summary
    best = sweepdir.setting_config(target, study.best, len(study.settings))
    return [f"{describe_best(study)}; {len(study.settings) * study.seeds} runs in one program: compile "
            f"{s['compile_time_s']:.1f} s, run {s['run_time_s']:.2f} s -> {target}",
            f"best setting's config: {best} (re-run: tsjax run {best}"
            f"{f' --seeds {study.seeds}' if study.seeds > 1 else ''})"]


def failed_settings(study: SweepResult) -> list[int]:
    """Indices of the settings whose run failed or diverged in some seed (``status`` not ok)."""
    return [i for i, r in enumerate(study.results) if r.summary["status"] != "ok"]
