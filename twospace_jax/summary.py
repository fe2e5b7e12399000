"""What a run produced: :class:`Result` and every summary of it (per seed, over seeds, per sweep
setting), made on the host after the learning loop.

Host code. The batch's program scored every run's imitated and final policy (its record keeps
their roll-outs, :data:`EVALUATED`); :func:`results` cuts the batch into one Result per problem.
The summaries' keys are those of ``summary.json`` (DESIGN §4) and of a sweep's rows.
"""

import dataclasses
import math
import platform
import time

import jax
import mujoco
import numpy as np
import optax
import orbax.checkpoint

from twospace_jax import batch
from twospace_jax import cost as cost_lib
from twospace_jax import learner, methods, playback
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax import rundir
from twospace_jax import sim as sim_lib
from twospace_jax.config import Config
from twospace_jax.problem import Problem
from twospace_jax.sim import mjx as mjx_sim


@dataclasses.dataclass
class Result:
    """What a run produced (host arrays), as written to the run directory."""

    config: Config
    metrics: dict[str, np.ndarray]  # per seed and update: [S, U] (components [S, U, 5]), phase [U]
    summary: dict
    trajectories: dict[str, np.ndarray]
    bases: dict[str, np.ndarray]
    policy: dict[str, np.ndarray]  # final weights and basis of every seed
    state: learner.RunState  # batched over seeds
    best_policy: dict[str, np.ndarray]  # the lowest-cost noise-free mean of every seed (best_policy.npz)


# The noise-free policies whose roll-outs (learner.Evaluation) a batch's record keeps, as
# "{which}_{field}" [runs, N, ...]: the imitated one (a run's first call) and the final one (its last).
EVALUATED = ("imitated", "final")


def empty_evaluations(n_runs: int, n_steps: int, n_dofs: int, dtype) -> dict[str, np.ndarray]:
    """The :data:`EVALUATED` roll-outs of a batch in its record, preallocated as
    ``rundir.empty_metrics`` is (a checkpoint keeps them: a resumed run has its imitated one)."""
    widths = {"components": len(cost_lib.COMPONENTS), "site": 3}
    return {f"{which}_{field}": np.full((n_runs, n_steps, widths.get(field, n_dofs)), np.nan, dtype)
            for which in EVALUATED for field in learner.Evaluation._fields}


def record_evaluation(metrics: dict, which: str, runs: np.ndarray, evaluation: learner.Evaluation) -> None:
    """Write the roll-outs ``evaluation`` (host arrays [len(runs), N, ...]) of ``runs`` into the record."""
    for field, value in evaluation._asdict().items():
        metrics[f"{which}_{field}"][runs] = value


def _evaluations(metrics: dict) -> tuple[dict, dict[str, learner.Evaluation]]:
    """The record split into its metrics and its :data:`EVALUATED` roll-outs."""
    fields = learner.Evaluation._fields
    keys = {f"{which}_{field}" for which in EVALUATED for field in fields}
    evaluated = {which: learner.Evaluation(*(metrics[f"{which}_{field}"] for field in fields)) for which in EVALUATED}
    return {k: v for k, v in metrics.items() if k not in keys}, evaluated


def results(problems, seeds, spec, schedule, state, metrics, timing, started) -> list[Result]:
    """One Result per problem, in its own shapes (``spec``: the batch's, see ``batch.widen``), from
    the batch's final ``state`` and its record ``metrics``, which holds the roll-outs of every
    run's imitated and final policy (:data:`EVALUATED`: the batch's program made them)."""
    metrics, evaluated = _evaluations(metrics)
    initial, final = evaluated["imitated"], evaluated["final"]
    pick = lambda tree, index: jax.tree.map(lambda x: x[index], tree)  # noqa: E731
    timing = {**timing, "wall_time_s": time.perf_counter() - started}
    out = []
    for i, p in enumerate(problems):
        runs = slice(i * seeds, (i + 1) * seeds)  # a slice: of a whole device array, no operation
        own_state = batch.narrow_state(pick(state, runs), p.spec, spec)
        own_metrics = batch.narrow_metrics(_rows(metrics, runs), p.spec, spec)
        out.append(_result(p, schedule, own_state, own_metrics, pick(final, runs), pick(initial, i * seeds), timing))
    return out


def _rows(metrics: dict[str, np.ndarray], runs) -> dict[str, np.ndarray]:
    """The metrics of some runs of the batch."""
    return {k: v[runs] for k, v in metrics.items()}


def _result(problem, schedule, state, metrics, final, initial, timing) -> Result:
    """One problem's Result: its seeds' summaries, trajectories, bases and policy."""
    cfg = problem.config
    seeds = metrics["cost"].shape[0]
    weights = np.asarray(state.pi2.mean)
    per_seed = [_seed_summary(problem, jax.tree.map(lambda x: x[i], final), weights[i], metrics, i)
                for i in range(seeds)]
    initial_cost = float(np.sum(initial.components))
    for i, s in enumerate(per_seed):
        s["seed"] = cfg.seed + i
        s["improved"] = bool(s["final_cost"] < initial_cost)  # NaN: not improved
        s["best_policy"] = best_of(metrics["cost"][i], s["final_cost"])
    phases = np.repeat(np.asarray(schedule.phase_of_call), schedule.length)
    common = {
        "lfd_rmse": problem.lfd_rmse,
        "initial_cost": initial_cost,
        "method": method_name(cfg),
        "n_updates": int(phases.size),
        "n_phases": cfg.twospace.n_phases,
        "n_rollouts_total": int(phases.size) * methods.rollouts_per_update(problem.spec.search),
        "demo_time_scale": problem.demo_time_scale,
        "backend": problem.spec.task.sim.backend,
        "backend_choice": problem_lib.backend_note(cfg),
        **timing,
        "device": device_name(),
        "versions": versions(),
    }
    movements = trajectories(problem, initial, final)
    if sim_lib.get(problem.spec.task.sim.backend).physical and robot_lib.spec(cfg.robot, cfg.base_dir).user:
        common["robot"] = {**robot_lib.describe(cfg), "contact_pairs": mjx_sim.contact_pairs(robot_lib.build(cfg)),
                           "contacts": robot_lib.contact_choice(cfg)}
        movements["final_qpos"] = _add_playback(problem, state, per_seed)
    summary = {**per_seed[0], **common} if seeds == 1 else _seeds_summary(cfg, per_seed, common)
    metrics = {**metrics, "phase": phases}
    finals = np.array([s["best_policy"]["update"] == metrics["cost"].shape[1] for s in per_seed])
    return Result(cfg, metrics, summary, movements, _bases(problem, state, metrics), _policy(problem, state), state,
                  _best_policy(state, finals))


def _add_playback(problem: Problem, state, per_seed: list[dict]) -> np.ndarray:
    """Add each seed's ``actuators`` (forces of its final policy played back in MuJoCo C) and,
    where that play-back blew up, ``diverged`` (the first joint, time and physics step); returns
    the play-backs' whole configurations [S, N + 1, nq] (``trajectories.npz: final_qpos``)."""
    robot = robot_lib.spec(problem.config.robot, problem.config.base_dir)
    configurations = []
    for i, s in enumerate(per_seed):
        basis = jax.tree.map(lambda x: x[i], state.basis)
        played = playback.play(problem, np.asarray(state.pi2.mean[i]), basis)
        s["actuators"] = playback.actuators(robot, played.force)
        if played.diverged:
            s["diverged"] = played.diverged._asdict()
        if problem.config.sim.contacts != "off":
            s["contacts_touched"] = playback.dropped_touched(problem, played.qpos)
        configurations.append(played.qpos)
    return np.stack(configurations)


def best_of(costs: np.ndarray, final_cost: float) -> dict:
    """The best noise-free mean policy of a seed: ``update`` N, the policy after N updates (0: the
    start point, U = len(``costs``): the final one), and its ``cost``. ``costs`` [U]: the mean's cost
    before each update (metrics.jsonl's ``cost``, NaN where not finite); the final policy wins a tie."""
    finite = np.where(np.isfinite(costs), costs, np.inf)
    u = int(np.argmin(finite))
    if not finite[u] < (final_cost if np.isfinite(final_cost) else np.inf):  # a NaN final cost loses too
        return {"update": len(costs), "cost": float(final_cost)}
    return {"update": u, "cost": float(finite[u])}


def _best_policy(state, finals: np.ndarray) -> dict[str, np.ndarray]:
    """best_policy.npz's arrays: per seed the final policy where ``finals`` [S], else the best mean
    the learner kept (``learner.BestMean``), in policy.npz's names and shapes."""
    best = state.best_mean
    pick = lambda final, kept: np.where(finals.reshape((-1,) + (1,) * (np.ndim(final) - 1)), final, kept)  # noqa: E731
    return {"weights": pick(np.asarray(state.pi2.mean), np.asarray(best.weights)),
            **{k: pick(np.asarray(v), np.asarray(getattr(best.basis, k))) for k, v in state.basis._asdict().items()}}


def worse_note(summary: dict, out) -> str:
    """What the last line of a run adds when its final policy costs more than the start point's:
    the best policy's update and cost, and how to take it (``''`` for a run that improved)."""
    seeds = summary.get("seeds", [summary])
    worse = [s for s in seeds if not s["improved"]]
    if not worse:
        return ""
    best = worse[0]["best_policy"]
    n = best["update"]
    which = "the start itself" if n == 0 else f"the one after {n} update{'s' if n > 1 else ''}"
    of = f" in {len(worse)}/{len(seeds)} seeds (seed {worse[0]['seed']}: " if len(seeds) > 1 else " ("
    return (f"; worse than where it started{of}the best policy is {which}, cost {best['cost']:.4g}: "
            f"tsjax eval {out} --policy best)")


def _seeds_summary(cfg: Config, per_seed: list[dict], common: dict) -> dict:
    """The top level of a several-seed summary: every per-seed key as a list over seeds (costs as
    their mean, with ``*_stats`` mean/min/max), the worst status, and the per-seed entries."""
    summary = {**common, "seed": cfg.seed, "n_seeds": len(per_seed), "seeds": per_seed,
               "status": overall_status(per_seed), "improved": all(s["improved"] for s in per_seed)}
    for key in ("final_cost", "best_cost"):
        values = np.array([s[key] for s in per_seed])
        summary[key] = float(values.mean())
        summary[f"{key}_stats"] = {"mean": float(values.mean()), "min": float(values.min()),
                                   "max": float(values.max())}
    summary["cost_components"] = {
        name: float(np.mean([s["cost_components"][name] for s in per_seed])) for name in cost_lib.COMPONENTS
    }
    for key in per_seed[0]:
        summary.setdefault(key, [s[key] for s in per_seed])  # via_error, terminal_error, phase_costs, ...
    return summary


STATUSES = ("ok", "all_failed", "diverged")  # best to worst


def overall_status(per_seed: list[dict]) -> str:
    """The worst status of the seeds."""
    return max((s["status"] for s in per_seed), key=STATUSES.index)


def status_line(cfg: Config, summary: dict) -> str | None:
    """What went wrong and which key to change, in one line (None for a run that is ok)."""
    status = summary["status"]
    if status == "ok":
        return None
    per_seed = summary.get("seeds", [summary])
    n = sum(s["status"] == status for s in per_seed)
    of = f"in {n}/{len(per_seed)} seed(s)"
    if status == "diverged":
        return (f"run diverged: the final policy or its cost is not finite {of}; "
                f"lower pi2.step_size or pi2.noise")
    fix = sim_lib.get(cfg.sim.backend).fix
    first = next((s["diverged"] for s in per_seed if "diverged" in s), None)
    if first:  # a user's robot: its final policy played back in MuJoCo C
        fix = (f"played back in MuJoCo C, joint {first['joint']!r} diverged first, at t = {first['time']:.4g} s "
               f"(physics step {first['step']} of {summary['robot']['physics_step_s']:.3g} s); {fix}")
    if cfg.randomize is not None and cfg.randomize.randomized():
        fix += "; or narrow the randomize ranges (a drawn model may be unstable: a long delay, a low kd)"
    return f"run failed: every roll-out of the last update failed {of}; {fix}"


def scores(problem: Problem, evaluated: learner.Evaluation) -> dict:
    """What a summary says of one scored policy (a run's final one, a replay's): its cost and
    cost components, its via-point errors and its terminal error and velocity."""
    hyper = problem.hyper.task
    totals = np.asarray(cost_lib.totals(evaluated.components))
    via_steps = np.asarray(hyper.targets.via_steps).argmax(axis=-1)
    reached = np.asarray(evaluated.site if problem.spec.task.task_space else evaluated.q)[via_steps]
    via_error = np.abs(reached - np.asarray(hyper.targets.via_points))
    return {
        "final_cost": float(totals.sum()),
        "cost_components": {name: float(v) for name, v in zip(cost_lib.COMPONENTS, totals)},
        "via_error": via_error[0].tolist() if via_error.shape[0] == 1 else via_error.tolist(),
        "terminal_error": np.abs(np.asarray(evaluated.q)[-1] - np.asarray(hyper.targets.goal)).tolist(),
        "terminal_velocity": np.abs(np.asarray(evaluated.qd)[-1]).tolist(),
    }


def _seed_summary(problem: Problem, final, weights: np.ndarray, metrics, i: int) -> dict:
    scored = scores(problem, final)
    final_cost = scored["final_cost"]
    phase_end = [float(c) for c in metrics["cost"][i, _phase_ends(problem, metrics)]]
    return {
        "final_cost": final_cost,
        "best_cost": float(np.nanmin(np.append(metrics["best_cost"][i], final_cost))),
        **{key: scored[key] for key in ("cost_components", "via_error", "terminal_error", "terminal_velocity")},
        "phase_costs": phase_end,
        "refits_accepted": int(metrics["refit_accepted"][i].sum()),
        "refits": _refits(metrics, i),
        "status": _status(weights, final_cost, int(metrics["n_failed"][i, -1]), int(problem.hyper.search.n_valid)),
    }


def _refits(metrics, i: int) -> list[dict]:
    """Seed ``i``'s basis refits, in order: the best cost in the old basis (``before``), the refit
    policy's cost in the new one (``after``) and whether it was kept."""
    done = np.flatnonzero(np.isfinite(metrics["refit_cost"][i]))
    return [{"before": float(metrics["refit_cost_before"][i, u]), "after": float(metrics["refit_cost"][i, u]),
             "accepted": bool(metrics["refit_accepted"][i, u])} for u in done]


def refit_line(summary: dict) -> str | None:
    """One line on what each basis refit gained (seed 0's where there are several), or None
    without refits: ``basis refits (best cost before -> after): 1: 3.1e5 -> 2.9e5 (-6 %, kept); ...``."""
    first = summary.get("seeds", [summary])[0]
    refits = first.get("refits") or []
    if not refits:
        return None

    def one(k, r):
        change = f"{100 * (r['after'] / r['before'] - 1):+.0f} %, " if r["before"] else ""
        return f"{k}: {r['before']:.4g} -> {r['after']:.4g} ({change}{'kept' if r['accepted'] else 'rejected'})"

    of = " of seed 0" if "seeds" in summary else ""
    return f"basis refits{of} (best cost before -> after): " + "; ".join(one(k, r) for k, r in enumerate(refits, 1))


def _status(weights: np.ndarray, final_cost: float, last_failed: int, n_rollouts: int) -> str:
    """``all_failed``: every roll-out of the last update failed (no update could be made);
    ``diverged``: the final policy or its cost is not finite; else ``ok``."""
    if last_failed >= n_rollouts:
        return "all_failed"
    return "ok" if np.all(np.isfinite(weights)) and np.isfinite(final_cost) else "diverged"


def _phase_ends(problem: Problem, metrics) -> list[int]:
    n_updates = metrics["cost"].shape[1]
    n_phases = problem.config.twospace.n_phases
    per_phase = n_updates // n_phases
    return [(p + 1) * per_phase - 1 for p in range(n_phases)]


def _with_start(hyper, x) -> np.ndarray:
    """Prepend the start state (t = 0) to recorded trajectories (t_1..t_N): [..., N + 1, D]."""
    x = np.asarray(x)
    start = np.broadcast_to(np.asarray(hyper.start), x.shape[:-2] + (1, x.shape[-1]))
    return np.concatenate([start, x], axis=-2)


def trajectories(problem: Problem, initial, final) -> dict[str, np.ndarray]:
    """Demo, imitated and final movements (final: per seed [S, N + 1, D]), with time and sites."""
    hyper = problem.hyper.task
    n_steps, dt = problem.spec.task.dmp.n_steps, problem.spec.task.dmp.dt
    return {
        "time": np.arange(n_steps + 1) * dt,
        "demo": problem.demo,
        "initial": _with_start(hyper, initial.q),
        "initial_reference": _with_start(hyper, initial.reference),
        "initial_site": np.asarray(initial.site),
        "final": _with_start(hyper, final.q),
        "final_reference": _with_start(hyper, final.reference),
        "final_site": np.asarray(final.site),
        "via_points": np.asarray(hyper.targets.via_points),
        "via_times": (np.asarray(hyper.targets.via_steps).argmax(-1) + 1) * dt,
        "goal": np.asarray(hyper.targets.goal),
    }


def _bases(problem: Problem, state, metrics) -> dict[str, np.ndarray]:
    """Every basis used: ``phase{p}_{field}`` [S, D, K] (the one phase p started from; a rejected
    refit leaves it unchanged), ``final_{field}``, and which refits were accepted [S, P - 1]."""
    out = {}
    for p in range(problem.config.twospace.n_phases):
        out.update({f"phase{p}_{k}": metrics[f"phase_{k}"][:, p] for k in rundir.BASIS_FIELDS})
    out.update({f"final_{k}": np.asarray(v) for k, v in state.basis._asdict().items()})
    ends = _phase_ends(problem, metrics)[:-1]
    out["refit_accepted"] = metrics["refit_accepted"][:, ends]
    return out


def _policy(problem: Problem, state) -> dict[str, np.ndarray]:
    return {"weights": np.asarray(state.pi2.mean), **{k: np.asarray(v) for k, v in state.basis._asdict().items()}}


def method_name(cfg: Config) -> str:
    forcing = {"lwr": "LWR", "ilwr": "iLWR"}[cfg.dmp.forcing]
    algorithm = methods.get(cfg.pi2.method).label
    suffix = "-CMA" if cfg.pi2.covariance == "adapt" else ""
    two = f" + {cfg.twospace.n_phases - 1} refits" if cfg.twospace.n_phases > 1 else ""
    if two and not cfg.twospace.refit:
        two += " (off)"
    return f"{forcing}-{algorithm}{suffix}{two}"


def device_name() -> str:
    device = jax.devices()[0]
    kind = getattr(device, "device_kind", "")
    return f"{device.platform}:{kind} x{jax.device_count()}"


def versions() -> dict:
    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "optax": optax.__version__,
        "orbax": getattr(orbax.checkpoint, "__version__", "?"),
        "numpy": np.__version__,
    }


# --------------------------------------------------------------------------------------------
# A sweep's setting.


def per_seed(result: Result) -> list[dict]:
    """Per-seed summaries of a Result (a one-seed Result is its own)."""
    return result.summary["seeds"] if "seeds" in result.summary else [result.summary]


def sweep_row(values: dict, result: Result) -> dict:
    """One sweep row: the swept ``values``, final cost mean/min/max over seeds, best cost, via
    error max, failed roll-outs in total; plus (JSON only) the per-seed final costs and the mean curve."""
    seeds = per_seed(result)
    final = np.array([s["final_cost"] for s in seeds], float)
    finite = final[np.isfinite(final)]
    via = max((float(np.max(s["via_error"])) for s in seeds), default=math.nan)
    cost = np.asarray(result.metrics["cost"], float)
    with np.errstate(invalid="ignore"):
        curve = np.where(np.all(np.isfinite(cost), axis=0), cost.mean(axis=0), np.inf)
    return {
        **values,
        "final_cost_mean": float(final.mean()),
        "final_cost_min": float(finite.min()) if finite.size else math.inf,
        "final_cost_max": float(final.max()),
        "best_cost": float(np.min([s["best_cost"] for s in seeds])),
        "via_error_max": via,
        "n_failed": int(np.sum(result.metrics["n_failed"])),
        "n_seeds": len(seeds),
        "final_costs": final.tolist(),
        "curve": curve.tolist(),
    }
