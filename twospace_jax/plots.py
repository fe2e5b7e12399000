"""Figures of a run directory (DESIGN §4: ``plots/*.png``). Host code.

:func:`write_all` reads a finished run directory and writes

* ``learning_curve.png``: cost of the mean policy and each cost component per update (log scale),
  best cost dashed, phase boundaries with the outcome of every basis refit, and σ below;
  with several seeds the mean over seeds with a min-max band;
* ``joints.png``: demonstration, imitated and final movement of every learned joint, with the
  via-point (joint-space tasks) and the goal;
* ``end_effector.png``: top view above side view of the end-effector path, at one scale (only
  when the run recorded one: MJX or task-space runs);
* ``basis.png``: the basis activations gamma_i(s) (Eq. 3) of every phase, seed 0, the initial basis
  dashed beneath every refit one;

An eval folder (``tsjax eval``) gets only ``joints.png`` and ``end_effector.png``, labelled as a
replay at the evaluated task (docs/plots.md);

and :func:`sweep` the figure of a sweep folder, ``sweep.png`` (mean final cost per setting).

Figures are built on :class:`matplotlib.figure.Figure` directly, never through ``pyplot``: no global
backend is chosen, no display is needed (``savefig`` renders with Agg) and nothing leaks between calls.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.transforms import blended_transform_factory

from twospace_jax import basis as basis_lib
from twospace_jax import programs
from twospace_jax import robot as robot_lib
from twospace_jax import robustness as robustness_lib
from twospace_jax.errors import ConfigError
from twospace_jax.rundir import PLOTS, Run, load, require_run_dir  # the run directory's reader

DPI = 100
SWEEP_DPI = 120
COMPONENT_COLOURS = {"acc": "tab:orange", "force": "tab:green", "via": "tab:red",
                     "terminal": "tab:purple", "control": "tab:brown"}
COLOURS = {"demo": "0.25", "initial": "tab:blue", "final": "tab:red", "via": "black", "goal": "black"}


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
    """'m' for slide joints (SCARA's prismatic j3), 'rad' for hinges (``RobotSpec.units``)."""
    try:
        spec = robot_lib.spec(run.config["robot"])
        units = dict(zip(spec.joints, spec.units()))
        return [units[name] for name in run.joints]  # by name: a user's model's order
    except (ValueError, KeyError):
        return ["rad"] * len(run.joints)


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
                    mfc="gold", mec=COLOURS["via"], label=f"via-point ({_task_label(run)})", zorder=6)
        else:
            for k, tv in enumerate(tr["via_times"]):
                ax.axvline(tv, color="0.4", ls=":", lw=1.2, label="via time (task space)" if k == 0 else None)
        ax.plot([t[-1]], [tr["goal"][j]], ls="none", marker="*", ms=13, mfc="white",
                mec=COLOURS["goal"], label=f"goal ({_task_label(run)})", zorder=6)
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
    fig.suptitle(_title(run, "joint trajectories"), fontsize=12)
    return fig


def is_eval(run: Run) -> bool:
    """Whether ``run`` is a ``tsjax eval`` folder (a learned policy replayed at a new task)."""
    return "eval_of" in run.summary


def _task_label(run: Run) -> str:
    """Whose task the via-point and goal are: the training task, or the evaluated one."""
    return "evaluated task" if is_eval(run) else "training task"


def _title(run: Run, what: str) -> str:
    """A figure's title: ``what`` of the run, or of the replay of an eval folder."""
    title = f"{run.config.get('robot', '?')} {what} ({run.config.get('sim', {}).get('backend', '?')})"
    if is_eval(run):
        where = "on drawn models (tsjax eval --randomize)" if "robustness" in run.summary else "at a new task (tsjax eval)"
        title += f"\nreplay of {Path(str(run.summary['eval_of'])).name}'s learned policy {where}"
    return title


def has_site_path(run: Run) -> bool:
    """Whether the run recorded an end-effector path (MJX, or task-space via-points)."""
    tr = run.trajectories
    return any(k in tr and np.any(np.nan_to_num(tr[k]) != 0) for k in ("initial_site", "final_site"))


def _forward_sites(run: Run, qs: np.ndarray) -> np.ndarray:
    """End-effector positions [n, 3] for learned-joint values qs [n, D] (other joints 0), by MuJoCo
    forward kinematics; [0, 3] if the robot is unknown."""
    try:
        spec = robot_lib.spec(run.config["robot"])
        model = robot_lib.mj_model(spec, timestep=0.01, contacts="off")  # kinematics, with the site it was given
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


def _view_limits(points: np.ndarray, least: float = 0.15, pad: float = 0.06) -> np.ndarray:
    """(low, high) per axis [3, 2] of ``points`` [n, 3], padded, and each span at least ``least``
    of the largest (a flat SCARA path still gets a readable side view): the limits of two views at
    one scale, whose panels can then be sized to their spans."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    span = np.maximum(hi - lo, 1e-3)
    span = np.maximum(span, least * span.max()) * (1 + 2 * pad)
    centre = (lo + hi) / 2
    return np.stack([centre - span / 2, centre + span / 2], axis=1)


def end_effector(run: Run) -> Figure:
    """Top (x-y) view above the side (x-z) view of the initial and final end-effector paths, as in
    a technical drawing: one shared x axis and one scale (equal aspect), each panel as tall as its
    span, so neither wastes the figure."""
    tr = run.trajectories
    if run.via_space == "task":
        via, via_label = tr["via_points"], f"via-point ({_task_label(run)})"
    else:  # the end-effector position of the via configuration, for reference
        via, via_label = _forward_sites(run, tr["via_points"]), f"via-point configuration (FK, {_task_label(run)})"
    goal = _forward_sites(run, tr["goal"])
    final = tr["final_site"]
    limits = _view_limits(np.concatenate([tr["initial_site"], final.reshape(-1, 3), via.reshape(-1, 3),
                                          goal.reshape(-1, 3)]))
    spans = limits[:, 1] - limits[:, 0]
    scale = min(7.0 / spans[0], 7.0 / (spans[1] + spans[2]))  # inches per metre: the plots fit 7 x 7 in
    fig = Figure(figsize=(max(scale * spans[0], 5.0) + 1.0, scale * (spans[1] + spans[2]) + 2.6), dpi=DPI,
                 layout="constrained")  # + the legend's rows below
    axes = fig.subplots(2, 1, sharex=True, height_ratios=(spans[1], spans[2]))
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
                    label=f"goal configuration (FK, {_task_label(run)})", zorder=6)
        ax.set_xlim(*limits[a])
        ax.set_ylim(*limits[b])
        ax.set_aspect("equal", adjustable="box")
        ax.set_ylabel(f"{'xyz'[b]} [m]")
        ax.set_title(f"{view} ({'xyz'[a]}-{'xyz'[b]})", fontsize=11)
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("x [m]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=9)
    fig.suptitle(_title(run, "end-effector path"), fontsize=12)
    return fig


def _refit_accepted(run: Run, seed: int = 0) -> np.ndarray:
    acc = run.bases.get("refit_accepted")
    if acc is None or acc.ndim != 2 or acc.shape[1] < run.n_phases - 1:
        return np.full(max(run.n_phases - 1, 0), np.nan)
    return acc[seed].astype(float)


def basis(run: Run, seed: int = 0) -> Figure:
    """Activations gamma_i(s), s in [0, 1], of the basis every phase started from (rows) per joint."""
    s = np.linspace(0.0, 1.0, 301)
    names, n_phases = run.joints, run.n_phases
    accepted = _refit_accepted(run, seed)
    per_joint = 4.4 if len(names) <= 3 else 3.4
    fig = Figure(figsize=(per_joint * len(names), 2.7 * n_phases + 0.6), dpi=DPI, layout="constrained")
    rows = np.atleast_1d(fig.subfigures(n_phases, 1))
    gammas = [np.asarray(programs.activations()(basis_lib.Basis(*(jnp.asarray(run.bases[f"phase{p}_{k}"][seed])
                                                               for k in basis_lib.Basis._fields)), jnp.asarray(s)))
              for p in range(n_phases)]  # each [T, D, K]
    for p, sub in enumerate(rows):
        gamma = gammas[p]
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
            if p > 0:  # the initial basis beneath, to see what the refits moved
                for i in range(gammas[0].shape[-1]):
                    ax.plot(s, gammas[0][:, j, i], color="0.6", lw=0.9, ls="--",
                            label="initial basis" if i == 0 else None)
            for i in range(k):
                ax.plot(s, gamma[:, j, i], color=colormaps["viridis"](i / max(k - 1, 1)), lw=1.3)
            if p > 0 and j == 0:
                ax.legend(loc="upper right", fontsize=8)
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


def sweep_costs(study) -> np.ndarray:
    """Mean final cost of a ``sweeps.SweepResult`` over its first two swept axes [len(a0), len(a1)] (one
    axis: [len(a0)]); with more axes, the best (lowest) over the others. Non-finite costs are NaN."""
    shape = tuple(len(g.values) for g in study.grids)
    means = np.array([r["final_cost_mean"] for r in study.rows], float).reshape(shape)
    means = np.where(np.isfinite(means), means, np.nan)
    if len(shape) > 2:
        with np.errstate(all="ignore"):
            filled = np.where(np.isnan(means), np.inf, means)
            means = filled.min(axis=tuple(range(2, len(shape))))
            means = np.where(np.isfinite(means), means, np.nan)
    return means


def sweep(study) -> Figure:
    """``sweep.png`` of a ``sweeps.SweepResult``: a heatmap of the mean final cost (log colours, annotated,
    best boxed) over the first two swept axes; for one axis a line with the seeds' min-max band.
    Tick labels are the grid values as written."""
    table = sweep_costs(study)
    shown = study.grids[:2]
    if table.ndim == 1:
        fig = Figure(figsize=(6, 4), layout="tight")
        ax = fig.add_subplot()
        lows, highs = ([r[k] for r in study.rows] for k in ("final_cost_min", "final_cost_max"))
        _sweep_line(ax, table, np.array(lows, float), np.array(highs, float))
        ax.set_xticks(np.arange(table.size), shown[0].texts)
        ax.set_xlabel(shown[0].key)
    else:
        fig = Figure(figsize=(1.2 * table.shape[1] + 3, 0.8 * table.shape[0] + 2), layout="tight")
        ax = fig.add_subplot()
        _sweep_heatmap(fig, ax, table)
        ax.set_yticks(range(table.shape[0]), shown[0].texts)
        ax.set_xticks(range(table.shape[1]), shown[1].texts)
        ax.set_ylabel(shown[0].key)
        ax.set_xlabel(shown[1].key)
    title = f"{study.config_path.stem}: mean final cost over {study.seeds} seed(s)"
    if len(study.grids) > 2:
        title += f"\n(best over {', '.join(g.key for g in study.grids[2:])})"
    ax.set_title(title, fontsize=10)
    return fig


def _sweep_line(ax, table: np.ndarray, lows: np.ndarray, highs: np.ndarray) -> None:
    """One swept axis: mean final cost per value [V], min-max over seeds, failed values marked."""
    x = np.arange(table.size)
    ax.plot(x, table, "o-")
    ax.fill_between(x, np.where(np.isfinite(lows), lows, np.nan), np.where(np.isfinite(highs), highs, np.nan),
                    alpha=0.2, label="min-max over seeds")
    finite = np.isfinite(table)
    if finite.any() and np.nanmin(table) > 0:
        ax.set_yscale("log")
    for xi, value in zip(x, table):
        if np.isfinite(value):
            ax.annotate(f"{value:.3g}", (xi, value), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=8)
        else:
            ax.axvline(xi, color="red", ls=":", lw=1)
            ax.annotate("failed", (xi, 0.02), xycoords=("data", "axes fraction"), ha="center",
                        color="red", fontsize=8)
    if finite.any():
        i = int(np.nanargmin(table))
        ax.plot([x[i]], [table[i]], "r*", ms=12, label="best")
    ax.set_ylabel("final cost")
    ax.legend()


def _sweep_heatmap(fig: Figure, ax, table: np.ndarray) -> None:
    """Two swept axes: mean final cost [V0, V1] in log colours, each cell annotated, the best boxed."""
    finite = table[np.isfinite(table) & (table > 0)]
    norm = LogNorm(finite.min(), max(finite.max(), finite.min() * 1.0001)) if finite.size else None
    image = ax.imshow(np.ma.masked_invalid(table), norm=norm, cmap="viridis_r", aspect="auto")
    fig.colorbar(image, ax=ax, label="mean final cost")
    best = np.unravel_index(np.nanargmin(table), table.shape) if finite.size else None
    for (i, j), value in np.ndenumerate(table):
        text = f"{value:.3g}" if np.isfinite(value) else "failed"
        bright = norm is not None and np.isfinite(value) and norm(value) < 0.5  # viridis_r: low is yellow
        colour = "red" if not np.isfinite(value) else "black" if bright else "white"  # failed: on white
        ax.text(j, i, text, ha="center", va="center", fontsize=8, color=colour,
                fontweight="bold" if (i, j) == best else "normal")
    if best is not None:
        ax.add_patch(Rectangle((best[1] - 0.5, best[0] - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=2))


# Entry points -----------------------------------------------------------------------------------


ROBUSTNESS_PANELS = 8  # the most sensitive factors shown


def robustness(run: Run) -> Figure:
    """``robustness.png`` of an eval with ``--randomize``: seed 0's via error on every drawn model
    against each of the most sensitive factors (|Spearman's rho|, in the panel's title), the
    tolerance dashed; the distribution of the via error; and the end-effector paths of the models
    (within tolerance blue, outside red; a task-space via-point marked)."""
    try:
        with np.load(run.path / robustness_lib.ARRAYS) as data:
            factors, names, via = data["factors"], [str(n) for n in data["labels"]], data["via_error"][0]
            tolerance = float(data["tolerance"])
            site = data["site"][0]
            targets = data["via_points"] if "via_points" in data else np.zeros((0, 3))
    except (OSError, KeyError, ValueError, IndexError) as err:
        raise ConfigError(f"{run.path / robustness_lib.ARRAYS}: not a robustness file of tsjax eval ({err})") from None
    rho = robustness_lib.rank_correlation(factors, via)
    order = [i for i in np.argsort(-np.nan_to_num(np.abs(rho), nan=-1.0)) if np.isfinite(rho[i])][:ROBUSTNESS_PANELS]
    paths = bool(np.any(site))
    n = len(order) + 1 + paths
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.0 * cols, 3.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    finite = np.isfinite(via)
    for ax, i in zip(axes, order):
        ax.scatter(factors[finite, i], via[finite], s=6, alpha=0.5)
        ax.axhline(tolerance, color="k", ls="--", lw=0.8)
        ax.set_xlabel(f"{names[i]} ({_unit(names[i])})")
        ax.set_ylabel("via error")
        ax.set_title(f"rho = {rho[i]:+.2f}", fontsize=9)
    ax = axes[len(order)]
    ax.hist(via[finite], bins=min(50, max(5, finite.sum() // 10)))
    ax.axvline(tolerance, color="k", ls="--", lw=0.8)
    ax.set_xlabel("via error")
    ax.set_ylabel("models")
    ax.set_title(f"{np.mean(via <= tolerance):.0%} within {tolerance:g}", fontsize=9)
    if paths:
        _paths(axes[len(order) + 1], site, via <= tolerance, targets)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{_title(run, 'robustness')}: {len(via)} drawn models")
    return fig


PATHS_SHOWN = 200  # end-effector paths drawn in the robustness figure


def _unit(label: str) -> str:
    name = label.partition(":")[0]
    return {"delay": "physics steps", "position_noise": "std", "velocity_noise": "std"}.get(name, "scale factor")


def _paths(ax, site: np.ndarray, within: np.ndarray, targets: np.ndarray) -> None:
    """The end-effector paths [N, steps, 3] of the first models, in the plane of the two
    coordinates that spread most, and the via-points [V, 3] (task space)."""
    finite = np.all(np.isfinite(site), axis=(1, 2))
    shown = np.flatnonzero(finite)[:PATHS_SHOWN]
    a, b = np.argsort(-np.ptp(site[finite].reshape(-1, 3), axis=0) if finite.any() else -np.ones(3))[:2]
    for i in shown:
        ax.plot(site[i, :, a], site[i, :, b], color="tab:blue" if within[i] else "tab:red", lw=0.5, alpha=0.3)
    if len(targets):
        ax.plot(targets[:, a], targets[:, b], "k+", ms=12, mew=2, label="via-point")
        ax.legend(fontsize=8)
    axis = "xyz"
    ax.set_xlabel(f"{axis[a]} (m)")
    ax.set_ylabel(f"{axis[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"end-effector paths ({len(shown)} models; red: outside)", fontsize=9)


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
    trained = not is_eval(run)  # an eval folder shows the replay, not the training it copied
    figures = {"learning_curve": learning_curve, "joints": joints} if trained else {"joints": joints}
    if has_site_path(run):
        figures["end_effector"] = end_effector
    if trained:
        figures["basis"] = basis
    if (run.path / robustness_lib.ARRAYS).is_file():  # tsjax eval --randomize
        figures["robustness"] = robustness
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
