"""Figures of a run directory (DESIGN §4: ``plots/*.png``). Host code.

:func:`write_all` reads a finished run directory and writes

* ``learning_curve.png``: cost of the mean policy and each cost component per update (log scale),
  best cost dashed, phase boundaries with the outcome of every basis refit, and σ below;
  with several seeds the mean over seeds with a min-max band;
* ``joints.png``: demonstration, imitated and final movement of every learned joint, with the
  via-point (joint-space tasks) and the goal;
* ``end_effector.png``: top and side view of the end-effector path (only when the run recorded one:
  MJX or task-space runs);
* ``basis.png``: the basis activations gamma_i(s) (Eq. 3) of every phase, seed 0.

Figures are built on :class:`matplotlib.figure.Figure` directly, never through ``pyplot``: no global
backend is chosen, no display is needed (``savefig`` renders with Agg) and nothing leaks between calls.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from twospace_jax.errors import ConfigError

PLOTS = "plots"
REQUIRED = ("config.yaml", "summary.json", "metrics.jsonl")  # what makes a folder a run directory
RESULTS = ("trajectories.npz", "basis.npz")  # written by the end of a run
DPI = 100
COMPONENT_COLOURS = {"acc": "tab:orange", "force": "tab:green", "via": "tab:red",
                     "terminal": "tab:purple", "control": "tab:brown"}
COLOURS = {"demo": "0.25", "initial": "tab:blue", "final": "tab:red", "via": "black", "goal": "black"}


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


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def _read_config(path: Path) -> dict:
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
    from twospace_jax import basis as basis_lib

    task = config["task"]
    via_size = 3 if task.get("via", {}).get("space", "joint") == "task" else len(task["joints"])
    shapes = {"time": ("T",), "demo": ("T", "D"), "initial": ("T", "D"), "final": ("S", "T", "D"),
              "goal": ("D",), "via_points": ("V", "P"), "via_times": ("V",)}
    shapes.update({k: v for k, v in (("initial_site", ("N", 3)), ("final_site", ("S", "N", 3))) if k in trajectories})
    sizes = check_shapes(path / "trajectories.npz", trajectories, shapes, {"D": len(task["joints"]), "P": via_size})
    time = trajectories["time"]
    if sizes["T"] < 2 or not np.all(np.diff(time) > 0):
        raise ConfigError(f"{path / 'trajectories.npz'}: array 'time': expected at least 2 increasing times")
    n_phases = sum(1 for k in bases if k.startswith("phase") and k.endswith("_centres"))
    fields = [f"phase{p}_{k}" for p in range(max(n_phases, 1)) for k in basis_lib.Basis._fields]
    check_shapes(path / "basis.npz", bases, {k: ("S", "D", "K") for k in fields},
                  {"S": sizes["S"], "D": sizes["D"]})


def load(run_dir: str | os.PathLike) -> Run:
    """Read and check a run directory; ConfigError naming the file for anything missing or malformed."""
    path = require_run_dir(run_dir)
    config = _read_config(path / "config.yaml")
    summary = _read_json(path / "summary.json")
    trajectories = read_npz(path / "trajectories.npz")
    bases = read_npz(path / "basis.npz")
    _check_arrays(path, config, trajectories, bases)
    metrics = _read_metrics(path / "metrics.jsonl")
    if len(metrics.seeds) != trajectories["final"].shape[0]:
        raise ConfigError(f"{path / 'metrics.jsonl'}: {len(metrics.seeds)} seed(s), but trajectories.npz "
                          f"has {trajectories['final'].shape[0]}")
    return Run(path, config, summary, metrics, trajectories, bases)


# Figures --------------------------------------------------------------------------------------


def _positive(x: np.ndarray) -> np.ndarray:
    """Values a log axis can show: non-positive and non-finite become gaps."""
    x = np.asarray(x, float)
    return np.where(np.isfinite(x) & (x > 0), x, np.nan)


def _nanstat(fn, x: np.ndarray) -> np.ndarray:
    """fn over seeds, NaN (not a warning) where every seed is NaN."""
    with np.errstate(all="ignore"):
        out = np.full(x.shape[1:], np.nan)
        ok = np.any(np.isfinite(x), axis=0)
        out[ok] = fn(x[:, ok], axis=0)
    return out


def learning_curve(run: Run) -> Figure:
    """Cost per update (log y), components, best cost, phase boundaries and refits; σ below."""
    m = run.metrics
    n_seeds, n_updates = m.cost.shape
    u = np.arange(n_updates)
    fig = Figure(figsize=(12, 6.5), dpi=DPI, layout="constrained")
    ax, ax_sigma = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    several = n_seeds > 1
    mean = lambda x: _nanstat(np.nanmean, x) if several else x[0]  # noqa: E731
    # The total is drawn wide and grey underneath, so the component that dominates it stays visible.
    ax.plot(u, _positive(mean(m.cost)), color="black", lw=3.5, alpha=0.45,
            label="total cost" + (f" (mean of {n_seeds} seeds)" if several else ""), zorder=3)
    if several:
        ax.fill_between(u, _positive(_nanstat(np.nanmin, m.cost)), _positive(_nanstat(np.nanmax, m.cost)),
                        color="black", alpha=0.15, lw=0, label="min-max over seeds")
    ax.plot(u, _positive(mean(m.best_cost)), color="black", lw=1.4, ls="--",
            label="best roll-out so far" + (" (mean)" if several else ""), zorder=5)
    for name, values in m.components.items():
        if not np.any(np.nan_to_num(values) != 0):
            continue  # an all-zero component (weight 0) has nothing to show on a log axis
        ax.plot(u, _positive(mean(values)), lw=1.3, color=COMPONENT_COLOURS.get(name),
                label=f"{name} cost" + (" (mean)" if several else ""), zorder=4)
    ax.set_yscale("log")
    ax.set_ylabel("cost of the mean policy")
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(f"{run.summary.get('method', 'PI²')} on {run.config.get('robot', '?')} "
                 f"({run.config.get('sim', {}).get('backend', '?')}): learning curve", fontsize=12)

    # Phase boundaries: a refit happens at the last update of every phase but the last.
    starts = [k for k in range(1, n_updates) if m.phase[k] != m.phase[k - 1]]
    both = (blended_transform_factory(ax.transData, ax.transAxes),
            blended_transform_factory(ax_sigma.transData, ax_sigma.transAxes))
    for k in starts:
        for a in (ax, ax_sigma):
            a.axvline(k - 0.5, color="0.45", lw=1, ls=":")
        kept = np.nan_to_num(m.refit_accepted[:, k - 1], nan=0).sum()
        ax.text(k - 0.5, 0.985, f" phase {m.phase[k] + 1}\n refit kept {kept:.0f}/{n_seeds}",
                transform=both[0], va="top", ha="left", fontsize=8.5, color="0.3")
    refits = np.isfinite(m.refit_accepted)
    for accepted, style in ((1.0, dict(marker="o", color="tab:green", label="refit kept (its cost)")),
                            (0.0, dict(marker="X", color="tab:red", label="refit rejected (its cost)"))):
        seed_idx, upd = np.nonzero(refits & (m.refit_accepted == accepted))
        if upd.size:
            ax.plot(upd + 0.5, _positive(m.refit_cost[seed_idx, upd]), ls="none", ms=8,
                    markeredgecolor="black", zorder=6, **style)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=9)

    ax_sigma.plot(u, mean(m.sigma), color="tab:blue", lw=1.5, label="exploration σ")
    ax_sigma.set_ylabel("σ")
    ax_sigma.set_xlabel("PI² update")
    ax_sigma.grid(True, alpha=0.3)
    ax_sigma.set_xlim(-0.5, n_updates - 0.5)
    failed = np.nansum(m.n_failed, axis=0)
    if np.any(failed > 0):
        twin = ax_sigma.twinx()
        twin.bar(u, failed, color="tab:red", alpha=0.4, width=0.9, label="failed roll-outs")
        twin.set_ylabel("failed roll-outs" + (" (all seeds)" if several else ""), color="tab:red")
    ax_sigma.legend(loc="upper right", fontsize=8.5)
    return fig


def _joint_units(run: Run) -> list[str]:
    """'m' for slide joints (SCARA's prismatic j3), 'rad' for hinges, from the robot's MJCF."""
    import mujoco

    from twospace_jax import robot as robot_lib

    try:
        spec = robot_lib.spec(run.config["robot"])
        model = mujoco.MjModel.from_xml_path(str(spec.path))
        idx = robot_lib.joint_indices(spec, run.joints)
    except (ValueError, KeyError):
        return ["rad"] * len(run.joints)
    slide = mujoco.mjtJoint.mjJNT_SLIDE
    return ["m" if model.jnt_type[i] == slide else "rad" for i in idx]


def joints(run: Run) -> Figure:
    """Demo, imitated and final joint trajectories vs time, via-point(s) and goal."""
    tr = run.trajectories
    t, names, units = tr["time"], run.joints, _joint_units(run)
    n = len(names)
    ncols = 2 if n == 4 else min(n, 3)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(4.6 * ncols, 3.4 * nrows + 0.9), dpi=DPI, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    final = tr["final"]
    for j, (ax, name, unit) in enumerate(zip(axes, names, units)):
        ax.plot(t, tr["demo"][:, j], color=COLOURS["demo"], ls="--", lw=1.5, label="demonstration")
        ax.plot(t, tr["initial"][:, j], color=COLOURS["initial"], lw=1.6, label="imitated (before PI²)")
        for s in range(1, final.shape[0]):
            ax.plot(t, final[s, :, j], color=COLOURS["final"], lw=0.8, alpha=0.45,
                    label="final, other seeds" if s == 1 else None)
        ax.plot(t, final[0, :, j], color=COLOURS["final"], lw=2, label=f"final (seed {run.seed_id(0)})")
        if run.via_space == "joint":
            ax.plot(tr["via_times"], tr["via_points"][:, j], ls="none", marker="D", ms=8,
                    mfc="gold", mec=COLOURS["via"], label="via-point", zorder=6)
        else:
            for k, tv in enumerate(tr["via_times"]):
                ax.axvline(tv, color="0.4", ls=":", lw=1.2, label="via time (task space)" if k == 0 else None)
        ax.plot([t[-1]], [tr["goal"][j]], ls="none", marker="*", ms=13, mfc="white",
                mec=COLOURS["goal"], label="goal", zorder=6)
        ax.set_title(name, fontsize=11)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(0, n - ncols):n]:  # the lowest plot of every column
        ax.set_xlabel("time [s]")
        ax.xaxis.set_tick_params(labelbottom=True)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=9)
    fig.suptitle(f"{run.config.get('robot', '?')} joint trajectories ({run.config.get('sim', {}).get('backend', '?')})",
                 fontsize=12)
    return fig


def has_site_path(run: Run) -> bool:
    """Whether the run recorded an end-effector path (MJX, or task-space via-points)."""
    tr = run.trajectories
    return any(k in tr and np.any(np.nan_to_num(tr[k]) != 0) for k in ("initial_site", "final_site"))


def _forward_sites(run: Run, qs: np.ndarray) -> np.ndarray:
    """End-effector positions [n, 3] for learned-joint values qs [n, D] (other joints 0), by MuJoCo
    forward kinematics; [0, 3] if the robot is unknown."""
    import mujoco

    from twospace_jax import robot as robot_lib

    try:
        spec = robot_lib.spec(run.config["robot"])
        model = robot_lib.mj_model(spec, timestep=0.01)  # a user's robot: with the site it was given
        idx = list(robot_lib.qpos_indices(spec, run.joints))
    except (ValueError, KeyError):
        return np.zeros((0, 3))
    data = mujoco.MjData(model)
    out = []
    for q in np.atleast_2d(qs):
        data.qpos[idx] = q
        mujoco.mj_kinematics(model, data)
        out.append(data.site(spec.site).xpos.copy())
    return np.array(out).reshape(-1, 3)


def end_effector(run: Run) -> Figure:
    """Top (x-y) and side (x-z) view of the initial and final end-effector paths."""
    tr = run.trajectories
    fig = Figure(figsize=(11, 5.2), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, 2)
    if run.via_space == "task":
        via, via_label = tr["via_points"], "via-point (task space)"
    else:  # the end-effector position of the via configuration, for reference
        via, via_label = _forward_sites(run, tr["via_points"]), "via-point configuration (FK)"
    goal = _forward_sites(run, tr["goal"])
    final = tr["final_site"]
    # site[n] is the position after step n, i.e. at time[n + 1] (the trajectories start at time 0).
    dt = float(tr["time"][1] - tr["time"][0])
    at_via = np.clip(np.rint(np.asarray(tr["via_times"]) / dt).astype(int) - 1, 0, final.shape[1] - 1)
    for ax, (a, b), view in zip(axes, ((0, 1), (0, 2)), ("top view", "side view")):
        ax.plot(tr["initial_site"][:, a], tr["initial_site"][:, b], color=COLOURS["initial"], lw=1.6,
                label="imitated (before PI²)")
        for s in range(1, final.shape[0]):
            ax.plot(final[s, :, a], final[s, :, b], color=COLOURS["final"], lw=0.8, alpha=0.45,
                    label="final, other seeds" if s == 1 else None)
        ax.plot(final[0, :, a], final[0, :, b], color=COLOURS["final"], lw=2,
                label=f"final (seed {run.seed_id(0)})")
        ax.plot(final[0, 0, a], final[0, 0, b], ls="none", marker="o", ms=8, mfc="white", mec="black",
                label="start")
        ax.plot(final[0, -1, a], final[0, -1, b], ls="none", marker="s", ms=7, mfc=COLOURS["final"],
                mec="black", label="end (final)")
        if len(via):
            ax.plot(via[:, a], via[:, b], ls="none", marker="D", ms=9, mfc="gold", mec="black",
                    label=via_label, zorder=6)
        if len(at_via):
            ax.plot(final[0, at_via, a], final[0, at_via, b], ls="none", marker="o", ms=6,
                    mfc=COLOURS["final"], mec="black", label="final at the via time", zorder=7)
        if len(goal):
            ax.plot(goal[:, a], goal[:, b], ls="none", marker="*", ms=13, mfc="white", mec="black",
                    label="goal configuration (FK)", zorder=6)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[a]} [m]")
        ax.set_ylabel(f"{'xyz'[b]} [m]")
        ax.set_title(f"{view} ({'xyz'[a]}-{'xyz'[b]})", fontsize=11)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=9)
    fig.suptitle(f"{run.config.get('robot', '?')} end-effector path", fontsize=12)
    return fig


def _refit_accepted(run: Run, seed: int = 0) -> np.ndarray:
    acc = run.bases.get("refit_accepted")
    if acc is None or acc.ndim != 2 or acc.shape[1] < run.n_phases - 1:
        return np.full(max(run.n_phases - 1, 0), np.nan)
    return acc[seed].astype(float)


def basis(run: Run, seed: int = 0) -> Figure:
    """Activations gamma_i(s), s in [0, 1], of the basis every phase started from (rows) per joint."""
    import jax.numpy as jnp

    from twospace_jax import basis as basis_lib

    s = np.linspace(0.0, 1.0, 301)
    names, n_phases = run.joints, run.n_phases
    accepted = _refit_accepted(run, seed)
    per_joint = 4.4 if len(names) <= 3 else 3.4
    fig = Figure(figsize=(per_joint * len(names), 2.7 * n_phases + 0.6), dpi=DPI, layout="constrained")
    rows = np.atleast_1d(fig.subfigures(n_phases, 1))
    for p, sub in enumerate(rows):
        b = basis_lib.Basis(*(jnp.asarray(run.bases[f"phase{p}_{k}"][seed]) for k in basis_lib.Basis._fields))
        gamma = np.asarray(basis_lib.activations(b, jnp.asarray(s)))  # [T, D, K]
        if p == 0:
            how = "initial basis (evenly spaced)"
        elif np.isnan(accepted[p - 1]):
            how = "basis after refit"
        elif accepted[p - 1]:
            how = f"refit {p} accepted: new basis"
        else:
            how = f"refit {p} rejected: basis of phase {p} kept"
        sub.suptitle(f"phase {p + 1} of {n_phases}: {how}", fontsize=11, fontweight="bold")
        axes = np.atleast_1d(sub.subplots(1, len(names), sharey=True))
        for j, ax in enumerate(axes):
            k = gamma.shape[-1]
            for i in range(k):
                ax.plot(s, gamma[:, j, i], color=colormaps["viridis"](i / max(k - 1, 1)), lw=1.3)
            ax.set_title(names[j], fontsize=10)
            ax.set_xlim(0, 1)
            ax.set_ylim(-0.02, 1.05)
            ax.grid(True, alpha=0.3)
            ax.set_xlabel("phase s")
            if j == 0:
                ax.set_ylabel("activation γᵢ(s)")
    fig.suptitle(f"normalised basis activations per phase (seed {run.seed_id(seed)}, "
                 f"K = {run.bases['phase0_centres'].shape[-1]} per joint)", fontsize=12)
    return fig


# Entry points -----------------------------------------------------------------------------------


def write_all(run_dir: Path) -> list[Path]:
    """Write every figure of ``run_dir`` to ``run_dir/plots/`` and return their paths.

    ConfigError (and nothing written) when ``run_dir`` is not a finished run directory, one of its
    files is malformed, or ``plots/`` cannot be written.
    """
    run = load(run_dir)
    out = run.path / PLOTS
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a directory")
    if not os.access(out if out.exists() else run.path, os.W_OK):
        raise ConfigError(f"{out}: not writable")
    figures = {"learning_curve": learning_curve, "joints": joints}
    if has_site_path(run):
        figures["end_effector"] = end_effector
    figures["basis"] = basis
    built = {name: make(run) for name, make in figures.items()}  # every figure before any file
    return _save(out, built)


def _save(out: Path, figures: dict[str, Figure]) -> list[Path]:
    """Save ``figures`` as ``out/<name>.png``, all or none: each goes to a temporary name first, and
    only when all are complete do they take their names. A write that fails (a full disk) leaves no
    PNG, half-written or new, and no ``out`` it made; ConfigError naming ``out``."""
    made = not out.exists()
    temporary = {}
    try:
        out.mkdir(exist_ok=True)
        for name, fig in figures.items():
            temporary[name] = out / f".{name}.tmp.png"
            fig.savefig(temporary[name], dpi=DPI, format="png")
        for name, tmp in temporary.items():
            os.replace(tmp, out / f"{name}.png")
    except OSError as err:
        raise ConfigError(f"{out}: cannot write the plots ({err.strerror or err})") from None
    finally:
        for tmp in temporary.values():
            tmp.unlink(missing_ok=True)
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    return [out / f"{name}.png" for name in figures]


def main(run_dir: str) -> list[Path]:
    """``tsjax plot RUN_DIR``: check the folder, then :func:`write_all`."""
    return write_all(require_run_dir(run_dir))
