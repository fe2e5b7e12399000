"""A learned policy: the DMP of a finished run, usable without the run's config.

:func:`load` reads a run directory's ``policy.npz`` (the final basis and weights of every seed; or
``best_policy.npz``, the best mean policy of each) and
the DMP's settings, start and goal from its ``config.yaml``; :meth:`Policy.rollout` replays the
learned movement from any start to any goal (the DMP's generalisation, ``dmp.rollout``), on the
learned time grid or at another rate. Host code around one jitted roll-out.
"""

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import config as config_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import problem as problem_lib
from twospace_jax import programs, rundir
from twospace_jax import sim as sim_lib
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError

# Version of the DMP formulas in ``dmp.py`` and ``basis.py`` (phase, gate, basis, forcing, Euler
# steps): an exported policy names it, so a reader knows which equations its numbers belong to.
FORMULAS = "tsjax-dmp-1"
POLICY = "policy.npz"


class Motion(NamedTuple):
    """A DMP's joint trajectory at times ``time`` [T] (s): positions q, velocities q' and
    accelerations q'' [T, D]. ``q[0]`` is the start, at rest; ``qdd[n]`` is the mean acceleration
    over the step ending at ``time[n]``, (qd[n] - qd[n-1]) / dt (0 at the start)."""

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclasses.dataclass(frozen=True)
class Policy:
    """The learned DMP of every seed of a run: its static settings, basis and weights [S, D, ...],
    the start and goal it learned for [D], and the joint names. ``config``: the run's config
    (the robot and simulator settings ``rollout(simulate=True)`` needs), None for a policy read
    from an exported file."""

    spec: dmp_lib.DMPSpec
    joints: tuple[str, ...]
    basis: basis_lib.Basis  # NumPy [S, D, K] each
    weights: np.ndarray  # [S, D, M]
    start: np.ndarray  # [D]
    goal: np.ndarray  # [D]
    config: Config | None = None

    @property
    def n_seeds(self) -> int:
        return self.weights.shape[0]

    def rollout(self, start=None, goal=None, seed: int = 0, *, rate: float | None = None,
                simulate: bool = False) -> Motion:
        """The movement of seed index ``seed`` from ``start`` to ``goal`` (default: the learned
        ones; D joint values each), on the learned grid (every ``dmp.dt`` s) or ``rate`` samples
        per second. ``simulate``: what the run's robot does when its PD controllers track this
        reference in MuJoCo MJX (``sim.*`` of the run), instead of the reference itself.
        ConfigError for values of the wrong shape, a seed the run lacks or a rate that does not fit."""
        start, goal = (self._joint_values(name, value, default) for name, value, default in
                       (("start", start, self.start), ("goal", goal, self.goal)))
        if not (isinstance(seed, int) and 0 <= seed < self.n_seeds):
            raise ConfigError(f"seed: expected a seed index in [0, {self.n_seeds}), got {seed!r}")
        spec = self.spec if rate is None else at_rate(self.spec, rate)
        basis = basis_lib.Basis(*(np.asarray(b[seed]) for b in self.basis))
        if simulate:
            return self._simulated(spec, basis, self.weights[seed], start, goal)
        trajectory = programs.dmp_rollout()(spec, basis, jnp.asarray(self.weights[seed]), jnp.asarray(start),
                                          jnp.asarray(goal))
        return motion(spec, start, trajectory.x, trajectory.xd, trajectory.xdd)

    def _joint_values(self, name: str, value, default: np.ndarray) -> np.ndarray:
        if value is None:
            return default
        array = np.asarray(value, dtype=float)
        if array.shape != default.shape or not np.all(np.isfinite(array)):
            raise ConfigError(f"{name}: expected {default.size} finite joint values ({', '.join(self.joints)}), "
                              f"got {value!r}")
        return array

    def _simulated(self, spec, basis, weights, start, goal) -> Motion:
        """The MJX motion of the run's robot tracking the DMP from ``start`` to ``goal``."""
        if self.config is None:
            raise ConfigError("simulate: this policy has no robot (it was read from an exported file); "
                              "load it from its run directory")
        cfg = _with_task(self.config, start, goal, spec)
        if not sim_lib.physical(cfg.sim.backend):  # the DMP was the robot: track it on the fastest engine here
            cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, backend=sim_lib.AUTO))
        problem_spec = problem_lib.spec_from_config(cfg)
        model = problem_lib.make_model(cfg, problem_spec)
        trajectory = programs.dmp_rollout()(spec, basis, jnp.asarray(weights), jnp.asarray(start), jnp.asarray(goal))
        tracked = programs.tracking()(problem_spec.task.sim, problem_lib.hyper_from_config(cfg).sim, model, trajectory,
                        jnp.asarray(start), False)
        return motion(spec, start, tracked.q, tracked.qd, tracked.qdd)


def _with_task(cfg: Config, start, goal, spec: dmp_lib.DMPSpec) -> Config:
    """The run's config with another start, goal and time grid (for the simulator's model)."""
    task = dataclasses.replace(cfg.task, start=tuple(map(float, start)), goal=tuple(map(float, goal)))
    dmp = dataclasses.replace(cfg.dmp, n_steps=spec.n_steps, dt=spec.dt, n_substeps=spec.n_substeps)
    return dataclasses.replace(cfg, task=task, dmp=dmp)


def motion(spec: dmp_lib.DMPSpec, start, q, qd, qdd) -> Motion:
    """A :class:`Motion` from the states after each step [N, D], with the start (at rest) prepended."""
    start = np.asarray(start)[None]
    zeros = np.zeros_like(start)
    return Motion(np.arange(spec.n_steps + 1) * spec.dt, np.concatenate([start, np.asarray(q)]),
                  np.concatenate([zeros, np.asarray(qd)]), np.concatenate([zeros, np.asarray(qdd)]))


def at_rate(spec: dmp_lib.DMPSpec, rate: float, key: str = "rate") -> dmp_lib.DMPSpec:
    """The DMP on a grid of ``rate`` samples per second over the same duration T (the phase and gate
    are functions of t / T, so the movement is the same, sampled finer or coarser). ConfigError
    naming ``key`` unless T x rate is a whole number of steps at which the Euler steps are stable."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise ConfigError(f"{key}: expected a positive finite number of samples per second, got {rate!r}")
    steps, most = round(spec.duration * rate), int(config_lib.RANGES["dmp.n_steps"].high)
    if not 2 <= steps <= most or abs(steps - spec.duration * rate) > 1e-6 * steps:
        raise ConfigError(f"{key}: expected a rate giving a whole number of steps in [2, {most:_}] over the "
                          f"movement's T = {spec.duration:g} s, got {rate!r} Hz")
    sub_steps = spec.n_substeps * max(1, math.ceil(spec.n_steps / steps))  # keep the step h = dt / n_substeps
    if spec.alpha_x >= config_lib.EULER_LIMIT * steps * sub_steps:
        raise ConfigError(f"{key}: {rate!r} Hz is too coarse for dmp.alpha_x = {spec.alpha_x:g} (the Euler steps "
                          "would diverge)")
    return dataclasses.replace(spec, n_steps=steps, dt=spec.duration / steps, n_substeps=sub_steps)


def from_config(cfg: Config, arrays: dict[str, np.ndarray]) -> Policy:
    """The policy of a run of ``cfg`` whose final basis and weights are ``arrays`` (policy.npz's)."""
    spec = problem_lib.spec_from_config(cfg).task.dmp
    return Policy(spec, cfg.task.joints, basis_lib.Basis(*(np.asarray(arrays[f]) for f in basis_lib.Basis._fields)),
                  np.asarray(arrays["weights"]), np.asarray(cfg.task.start, float), np.asarray(cfg.task.goal, float),
                  cfg)


POLICIES = {"final": POLICY, "best": rundir.BEST_POLICY}  # --policy: the final mean (default) or the best one


def load(run_dir, policy: str = "final") -> Policy:
    """The ``policy`` of a finished run directory: ``final``, the final mean policy of a successful
    run (policy.npz, what the paper reports), or ``best``, the noise-free mean of lowest cost at any
    update (best_policy.npz; summary.json's ``best_policy`` says which update), also of a run that
    ended worse or diverged. ConfigError naming the folder or file for a missing folder, one that
    is not a run's, a corrupt file, a failed run's final policy or a best one that is not finite."""
    if policy not in POLICIES:
        raise ConfigError(f"--policy: expected one of {', '.join(POLICIES)}, got {policy!r}")
    name = POLICIES[policy]
    path = rundir.require_run_dir(run_dir, (POLICY,))
    summary = rundir.read_json(path / rundir.SUMMARY)
    if policy == "final" and summary.get("status") != "ok":
        raise ConfigError(f"{run_dir}: the run failed (status {summary.get('status')!r} in summary.json); its final "
                          f"policy is not usable (--policy best takes the best one it had)")
    if policy == "best":
        if not (path / name).is_file():
            raise ConfigError(f"{run_dir}: no {name} (an eval's folder, or a run made before tsjax kept its best "
                              "policy); --policy final reads policy.npz")
        costs = [s.get("best_policy", {}).get("cost") for s in summary.get("seeds", [summary])]
        if not all(isinstance(c, (int, float)) and math.isfinite(c) for c in costs):
            raise ConfigError(f"{run_dir}: its best policy's cost is not finite in every seed (summary.json: "
                              "best_policy); it has no usable policy")
    cfg = config_lib.load_config(path / rundir.CONFIG)
    spec = problem_lib.spec_from_config(cfg).task
    arrays = rundir.read_npz(path / name)
    shapes = {"weights": ("S", "D", "M"), **{f: ("S", "D", "K") for f in basis_lib.Basis._fields}}
    rundir.check_shapes(path / name, arrays, shapes, {"D": spec.n_dofs, "M": spec.dmp.n_weights,
                                                      "K": spec.dmp.n_basis})
    return from_config(cfg, arrays)

