"""``tsjax eval``: replay a learned policy at a new task (start, goal, via-points, cost weights).

The DMP generalises: the same basis and weights drive the movement from any start to any goal.
:func:`evaluate` scores every seed's learned policy, and the policy imitated from the run's
demonstration, on the changed task, noise-free, exactly as a run scores its final policy.
:func:`main` writes the result as a run directory of its own (a new folder, never the run's):
``config.yaml`` (the changed config), ``summary.json``, ``trajectories.npz`` and ``plots/``, with
the run's ``metrics.jsonl``, ``basis.npz`` and ``policy.npz`` copied (they say how the policy was
learned), so that ``tsjax plot``, ``export`` and ``eval`` read it like any run; its plots show only
the replay (``plots.is_eval``: no learning curve or basis of the training). Host code.
"""

import json
import shutil
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import batch
from twospace_jax import config as config_lib
from twospace_jax import learner
from twospace_jax import policy as policy_lib
from twospace_jax import problem as problem_lib
from twospace_jax import programs, robustness, rundir
from twospace_jax import summary as summary_lib
from twospace_jax import types
from twospace_jax.errors import ConfigError

ALLOWED = ("task.", "cost.")  # what a replay may change: the learned policy fixes everything else
FIXED = ("task.joints",)  # the policy's joints (and so its shapes)
COPIED = ("metrics.jsonl", "basis.npz", policy_lib.POLICY)


def check_overrides(overrides, randomize: bool = False) -> None:
    """ConfigError naming the first ``--set`` key that is not a task or cost key (or, with
    ``--randomize``, a randomize key), or fixed by the policy."""
    allowed = ALLOWED + ("randomize.", "randomize=") if randomize else ALLOWED
    for text in overrides:
        key, _ = config_lib.split_assignment(text, "--set", "KEY=VALUE", "task.goal=[0.1,0.2,0.3]")
        if not (key + "=").startswith(allowed) or any(key == k or key.startswith(f"{k}.") for k in FIXED):
            extra = ", randomize.* (with --randomize)" if randomize else ""
            raise ConfigError(f"--set {key}: tsjax eval changes only the task (task.start, task.goal, task.via, "
                              f"...), cost.*{extra}; the learned policy fixes the rest")


def evaluate(problem: problem_lib.Problem, policy: policy_lib.Policy):
    """(imitated, learned) scored on ``problem``'s task: each a ``learner.Evaluation``, the learned
    ones with a leading seed axis [S, ...]."""
    basis = basis_lib.Basis(*(jnp.asarray(np.concatenate([np.asarray(i)[None], b]))
                              for i, b in zip(problem.basis, policy.basis)))
    weights = jnp.concatenate([problem.weights[None], jnp.asarray(policy.weights, problem.weights.dtype)])
    hyper = batch.stack(problem.hyper, weights.shape[0])  # the run's scorer: one task, many policies
    spec = types.Spec(task=problem.spec.task)
    # Through the store of exported programs, as a run's program: a repeated eval neither traces MJX
    # (~4 s of Python on the 2-core CPU) nor compiles again.
    score = programs.compiled_program(programs.scorer(), (hyper, problem.model, basis, weights), static=(spec,),
                                      options=programs.compiler_options(), name="scorer")
    scored = learner.evaluation(*score(hyper, problem.model, basis, weights))
    pick = lambda index: jax.tree.map(lambda x: np.asarray(x[index]), scored)  # noqa: E731
    return pick(0), pick(slice(1, None))


def seed_summary(problem: problem_lib.Problem, scored) -> dict:
    """Cost, its components, via-point, terminal errors and status of one scored policy."""
    out = summary_lib.scores(problem, scored)
    return {**out, "status": "ok" if np.isfinite(out["final_cost"]) else "diverged"}


def summary(problem: problem_lib.Problem, imitated, learned, run_dir: Path, method: str) -> dict:
    """summary.json of a replay: the per-seed scores (several seeds: ``seeds`` and their mean cost)."""
    n = learned.components.shape[0]
    per_seed = [seed_summary(problem, jax.tree.map(lambda x: x[i], learned)) for i in range(n)]
    cfg = problem.config
    common = {"eval_of": str(run_dir), "method": method, "task": config_lib.to_dict(cfg)["task"],
              "initial_cost": seed_summary(problem, imitated)["final_cost"], "lfd_rmse": problem.lfd_rmse,
              "seed": cfg.seed, "n_seeds": n}
    if n == 1:
        return {**per_seed[0], **common}
    for i, s in enumerate(per_seed):
        s["seed"] = cfg.seed + i
    return {**common, "final_cost": float(np.mean([s["final_cost"] for s in per_seed])), "seeds": per_seed,
            "status": summary_lib.overall_status(per_seed)}


def default_out(run_dir: Path) -> Path:
    """``<run>-eval-<YYYYmmdd-HHMMSS>`` beside the run directory."""
    return run_dir.parent / f"{run_dir.name}-eval-{time.strftime('%Y%m%d-%H%M%S')}"


def _check_out(run_dir: Path, out: Path) -> None:
    """Refuse an output folder that is the run directory or holds it."""
    place, run = out.resolve(), run_dir.resolve()
    if place == run or place in run.parents:
        raise ConfigError(f"--out {out}: is the run directory or holds it; tsjax eval writes a new folder")


def main(run_dir: str, overrides, out: str | None, say, randomize: int | None = None,
         tolerance: float = robustness.TOLERANCE) -> tuple[Path, dict]:
    """``tsjax eval RUN_DIR --set task.goal=...``: validate everything, then write the new folder
    (its plots are the caller's); returns (folder, summary). ConfigError, before anything is
    written, on bad input. ``randomize``: also replay on that many drawn models (the config's
    ``randomize`` ranges), summarised under ``robustness`` (:mod:`.robustness`)."""
    policy = policy_lib.load(run_dir)
    source = Path(run_dir)
    check_overrides(overrides, randomize is not None)
    cfg = config_lib.load_config(source / rundir.CONFIG, overrides)
    target = Path(out) if out else default_out(source)
    _check_out(source, target)
    rundir.check_writable(target, False, unique=out is None)
    problem = problem_lib.prepare(cfg)  # demo and robot errors surface here
    if randomize is not None:
        robustness.check(problem, randomize, tolerance)
    say(f"tsjax eval: {source} at start {list(cfg.task.start)}, goal {list(cfg.task.goal)} -> {target}")
    imitated, learned = evaluate(problem, policy)
    method = rundir.read_json(source / "summary.json").get("method", "?")
    result = summary(problem, imitated, learned, source, method)
    target, _ = rundir.create(target, cfg, unique=out is None)
    for name in COPIED:
        rundir._atomic(target / name, lambda p, n=name: shutil.copyfile(source / n, p))
    if randomize is not None:
        say(f"replaying on {randomize} drawn models ...")
        result["robustness"], arrays = robustness.summary(problem, policy, randomize, tolerance)
        rundir._atomic(target / robustness.ARRAYS, lambda p: np.savez(p, **arrays))
    text = json.dumps(rundir.jsonable(result), indent=2) + "\n"
    rundir._atomic(target / "summary.json", lambda p: p.write_text(text))
    trajectories = summary_lib.trajectories(problem, imitated, learned)
    rundir._atomic(target / "trajectories.npz", lambda p: np.savez(p, **trajectories))
    return target, result
