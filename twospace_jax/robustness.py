"""``tsjax eval RUN_DIR --randomize N``: a learned policy replayed on N drawn models, and the
distribution that says how robust it is. Host code.

:func:`evaluate` scores every seed's policy on the same N models (drawn from the config's
``randomize`` ranges with the key of ``seed``; one program, ``programs.robust_scorer``);
:func:`statistics` turns the costs and errors into what ``summary.json`` keeps under
``robustness``: quantiles of the cost, the via-point error and the goal error, the share of
models within a tolerance, and each drawn factor's sensitivity (Spearman's rank correlation with
the via error). ``robustness.npz`` keeps the arrays (the factors and every model's errors), from
which ``plots.robustness`` draws the via error against the most sensitive factors.
"""

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import batch, programs
from twospace_jax import cost as cost_lib
from twospace_jax import policy as policy_lib
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax import types
from twospace_jax.errors import ConfigError
from twospace_jax.sim import dynamics as dynamics_lib

TOLERANCE = 0.01  # m (task-space via-points) or rad: --tolerance's default
ARRAYS = "robustness.npz"  # in the eval folder: the drawn numbers and every model's errors
QUANTILES = (0.05, 0.5, 0.95)
EVAL_STREAM = 0x7E57  # folded into the seed's key: the eval's models are not a run's draws
MAX_MODELS = 1_000_000


def key(seed: int) -> jax.Array:
    """The key of an eval's models: the same seed (and robot, ranges) gives the same models."""
    return jax.random.fold_in(jax.random.key(seed), EVAL_STREAM)


def check(problem: problem_lib.Problem, n_models, tolerance) -> None:
    """ConfigError (one line naming the flag or key) for what ``--randomize`` cannot replay."""
    if isinstance(n_models, bool) or not isinstance(n_models, int) or not 1 <= n_models <= MAX_MODELS:
        raise ConfigError(f"--randomize: expected a number of models in [1, {MAX_MODELS:_}], got {n_models!r}")
    if not (isinstance(tolerance, (int, float)) and np.isfinite(tolerance) and tolerance > 0):
        raise ConfigError(f"--tolerance: expected a positive number (m or rad), got {tolerance!r}")
    if problem.config.randomize is None:
        raise ConfigError("--randomize: the run's config has no randomize section; give the ranges with "
                          "--set randomize.mass.uniform=[0.8,1.2] (docs/robustness.md)")
    if not problem.config.randomize.randomized():
        raise ConfigError("--randomize: every randomize range is the file's value (factor 1, no delay, no noise), "
                          "so all models are the file's; give a range that varies, e.g. "
                          "--set randomize.mass.uniform=[0.8,1.2]")


def describe(cfg) -> str:
    """The run's ``randomize`` line: how many models an update draws and what they vary."""
    r = cfg.randomize
    names = r.randomized()
    if not names:
        return "randomize: every range is the file's value, so nothing varies: the nominal program"
    step = cfg.dmp.dt / robot_lib.n_substeps(cfg)
    parts = []
    for name, (lo, hi, log) in zip(types.RANDOMIZED, r.bounds()):
        if name not in names:
            continue
        if name == "delay":
            parts.append(f"delay {lo:g}–{hi:g} physics steps ({1e3 * lo * step:.3g}–{1e3 * hi * step:.3g} ms)")
        elif name in types.ABSOLUTE:
            parts.append(f"{name} σ {'log-uniform ' if log else ''}in [{lo:g}, {hi:g}]")
        else:
            parts.append(f"{name} ×{'log-uniform ' if log else ''}[{lo:g}, {hi:g}]")
    shared = "shared by its roll-outs" if r.draw == "update" else "for each roll-out"
    score = "their mean" if r.quantile is None else f"their {r.quantile:g}-quantile"
    sims = (cfg.pi2.n_rollouts + 1) * r.per_update
    return (f"randomize: each update draws {r.per_update} model(s) {shared} ({sims} simulations per update): "
            f"{', '.join(parts)}; a roll-out's score is {score}")


def evaluate(problem: problem_lib.Problem, policy: policy_lib.Policy, n_models: int):
    """Every seed's learned policy on the same ``n_models`` drawn models: (its ``learner.Evaluation``
    [S, N, ...] as NumPy, the drawn factors [N, P] in ``dynamics.flat`` order)."""
    basis = basis_lib.Basis(*(jnp.asarray(b) for b in policy.basis))
    weights = jnp.asarray(policy.weights, problem.weights.dtype)
    hyper = batch.stack(problem.hyper, weights.shape[0])
    spec = types.Spec(task=problem.spec.task)
    scored, drawn = programs.robust_scorer()(spec, n_models, hyper, problem.model, basis, weights,
                                             key(problem.config.seed))
    factors = np.asarray(dynamics_lib.flat(jax.tree.map(lambda x: x[0], drawn)))
    return jax.tree.map(np.asarray, scored), factors


def errors(problem: problem_lib.Problem, scored) -> dict[str, np.ndarray]:
    """Per policy and model [S, N]: total cost, via error (the largest distance of a via-point,
    m for the end-effector site, rad for joints) and goal error (distance of q_N from the goal)."""
    task = problem.hyper.task
    via_steps = np.asarray(task.targets.via_steps).argmax(axis=-1)
    reached = (scored.site if problem.spec.task.task_space else scored.q)[..., via_steps, :]  # [S, N, V, P]
    via = np.linalg.norm(reached - np.asarray(task.targets.via_points), axis=-1).max(axis=-1)
    goal = np.linalg.norm(scored.q[..., -1, :] - np.asarray(task.targets.goal), axis=-1)
    cost = np.asarray(cost_lib.totals(scored.components)).sum(axis=-1)
    return {"cost": cost, "via_error": via, "goal_error": goal}


def rank_correlation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's rank correlation of every column of ``x`` [N, P] with ``y`` [N] (NaN where a
    column or ``y`` does not vary; a non-finite y ranks last)."""
    def ranks(a):
        return np.argsort(np.argsort(a, axis=0, kind="stable"), axis=0).astype(float)

    y = np.where(np.isfinite(y), y, np.inf)
    rx, ry = ranks(x), ranks(y)
    rx, ry = rx - rx.mean(axis=0), ry - ry.mean()
    spread = np.sqrt((rx**2).sum(axis=0) * (ry**2).sum())
    varies = (np.ptp(x, axis=0) > 0) & (np.ptp(y) > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(varies, (rx * ry[:, None]).sum(axis=0) / np.where(spread > 0, spread, 1.0), np.nan)


def _quantiles(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    out = {f"p{round(100 * q)}": float(np.quantile(values, q)) if finite.size == values.size else
           (float(np.quantile(finite, q)) if finite.size else float("nan")) for q in QUANTILES}
    return {**out, "mean": float(np.mean(values)), "max": float(np.max(values))}


def statistics(errs: dict, factors: np.ndarray, labels: list[str], tolerance: float) -> dict:
    """What ``summary.json`` says of one policy on the N models (see the module's docstring)."""
    via, goal = errs["via_error"], errs["goal_error"]
    rho = rank_correlation(factors, via)
    sensitivity = {label: float(r) for label, r in zip(labels, rho) if np.isfinite(r)}
    ranked = sorted(sensitivity, key=lambda k: -abs(sensitivity[k]))
    return {
        "cost": _quantiles(errs["cost"]),
        "via_error": _quantiles(via),
        "goal_error": _quantiles(goal),
        "within_tolerance": {"via": float(np.mean(via <= tolerance)), "goal": float(np.mean(goal <= tolerance)),
                             "both": float(np.mean((via <= tolerance) & (goal <= tolerance)))},
        "n_failed": int(np.sum(~np.isfinite(errs["cost"]))),
        "sensitivity": {k: sensitivity[k] for k in ranked},  # |rho| high to low
        "most_sensitive": ranked[0] if ranked else None,
    }


def labels(problem: problem_lib.Problem) -> list[str]:
    """The names of the drawn factors (``dynamics.labels`` of the robot's MuJoCo model)."""
    return dynamics_lib.labels(robot_lib.build(problem.config), problem.spec.task.sim.randomized)


def summary(problem: problem_lib.Problem, policy: policy_lib.Policy, n_models: int, tolerance: float):
    """(``summary.json``'s ``robustness`` entry, the arrays of ``robustness.npz``)."""
    scored, factors = evaluate(problem, policy, n_models)
    errs = errors(problem, scored)
    names = labels(problem)
    per_seed = [statistics({k: v[i] for k, v in errs.items()}, factors, names, tolerance)
                for i in range(policy.weights.shape[0])]
    bounds = problem.config.randomize.bounds()
    out = {"n_models": n_models, "tolerance": tolerance, "seed": problem.config.seed,
           "per_update": problem.config.randomize.per_update,
           "ranges": {name: {"low": lo, "high": hi, "distribution": "log_uniform" if log else "uniform"}
                      for name, (lo, hi, log) in zip(types.RANDOMIZED, bounds)
                      if name in problem.spec.task.sim.randomized},
           **(per_seed[0] if len(per_seed) == 1 else {"seeds": per_seed})}
    arrays = {"factors": factors, "labels": np.asarray(names), **errs,
              "site": scored.site.astype(np.float32), "tolerance": np.asarray(tolerance)}
    if problem.spec.task.task_space:  # where the paths must pass
        arrays["via_points"] = np.asarray(problem.hyper.task.targets.via_points, np.float32)
    return out, arrays
