"""A batch of runs as ONE program: its signature, the update plan, stacking and seed keys.

Host code. A run of S seeds and a sweep of P settings x S seeds are both a batch of runs
(problem-major, then seed) that one compiled program serves. What a program is compiled for is
the batch's :class:`Signature`: every problem in it must have the same one (:func:`spec_of`
checks it for a run, ``study.configs`` per grid key before anything is prepared).

The choices a comparison varies are data, not part of the signature: the roll-out count (padded
to the largest, masked), and for PI² and PI^BB the forcing, the basis size, the method and the
covariance mode. A batch that mixes the latter is *widened* here, and only here
(:func:`widest`, :func:`widen`): its spec is the superset (iLWR if any run is, the largest basis,
``SearchSpec.switchable``), each run's masks and switches live in its traced parameters
(``pi2.Switch``, ``basis.MaskedBasis``), and :func:`narrow_state` / :func:`narrow_metrics` map a
run's results back to its own shapes. A batch of one choice keeps its dedicated program.
``twospace.refit`` (on/off) is traced anyway (``RefitParams.enabled``).
"""

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import config as config_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import learner, twospace
from twospace_jax import pi2 as pi2_lib
from twospace_jax import problem as problem_lib
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.sim import mjx as mjx_sim

# The shape-fixing keys a batch may vary (padded and masked, or switched; see the module docstring).
SWEEPABLE_STATIC = "pi2.n_rollouts, dmp.forcing, dmp.n_basis, pi2.method (pi2, pibb) and pi2.covariance"


class Plan(NamedTuple):
    """How the updates are cut into compiled calls."""

    n_calls: int
    length: int  # PI² updates per call
    refit_after: tuple[bool, ...]  # per call: is a refit accepted after it?
    phase_of_call: tuple[int, ...]


class Signature(NamedTuple):
    """What one compiled program serves: problems of a batch must agree on both parts."""

    program: tuple  # the static Spec without its roll-out count, the RefitSpec and the Plan
    model: tuple | None  # what the shared MJX model depends on (see problem.model_key)


def chunk_length(n_updates: int, target_chunks: int = 20) -> int:
    """Updates per compiled call: a divisor of n_updates near n_updates / target_chunks, so one
    program serves every call and progress shows about target_chunks times."""
    want = max(1, n_updates // target_chunks)
    return max(d for d in range(1, want + 1) if n_updates % d == 0)


def plan(cfg: Config) -> Plan:
    """Two-space: one call per phase, a refit after all but the last; plain PI²: equal chunks."""
    n_phases = cfg.twospace.n_phases
    per_phase = cfg.twospace.updates_per_phase(cfg.pi2)
    if n_phases == 1:
        length = chunk_length(per_phase)
        n_calls = per_phase // length
        return Plan(n_calls, length, (False,) * n_calls, (0,) * n_calls)
    return Plan(n_phases, per_phase, tuple(p < n_phases - 1 for p in range(n_phases)), tuple(range(n_phases)))


def signature(cfg: Config, spec: problem_lib.Spec | None = None) -> Signature:
    """The :class:`Signature` of a config (``spec``: its spec, if already built)."""
    spec = spec or problem_lib.spec_from_config(cfg)
    return Signature((_program_spec(spec), problem_lib.refit_spec(cfg), plan(cfg)),
                     problem_lib.model_key(cfg, spec))


def _program_spec(spec: problem_lib.Spec) -> problem_lib.Spec:
    """The spec without what a batch may vary: the roll-out count and, for PI² and PI^BB, the
    forcing, basis size, method and covariance mode (blanked)."""
    spec = spec.with_rollouts(0)
    if spec.search.method not in pi2_lib.METHODS:  # evosax and Adam: every choice stays static
        return spec
    dmp = dataclasses.replace(spec.task.dmp, forcing="", n_basis=0)
    search = dataclasses.replace(spec.search, method="", covariance="")
    return dataclasses.replace(spec, task=dataclasses.replace(spec.task, dmp=dmp), search=search)


def spec_of(problems: list[problem_lib.Problem]) -> problem_lib.Spec:
    """The one static spec of a batch: all problems must have one :class:`Signature`; their
    roll-out counts are padded to the largest (the padded roll-outs are masked, see
    ``SearchParams.n_valid``), and problems of several forcings, basis sizes, methods or
    covariance modes share the :func:`widest` spec. ConfigError otherwise."""
    first = signature(problems[0].config, problems[0].spec)
    if any(signature(p.config, p.spec) != first for p in problems[1:]):
        raise ConfigError("a batch of runs must share every value that fixes shapes or code paths "
                          f"(only {SWEEPABLE_STATIC} may differ) and the MJX model")
    specs = [p.spec for p in problems]
    n_rollouts = max(s.search.n_rollouts for s in specs)
    if all(s.with_rollouts(0) == specs[0].with_rollouts(0) for s in specs[1:]):
        return specs[0].with_rollouts(n_rollouts)  # one choice: the dedicated program
    return widest(specs).with_rollouts(n_rollouts)


def widest(specs: list[problem_lib.Spec]) -> problem_lib.Spec:
    """The superset of specs of one program signature: iLWR if any is, the largest basis, and a
    switchable search (``pi2.make``: method and covariance from each run's ``pi2.Switch``)."""
    first = specs[0]
    dmp = dataclasses.replace(first.task.dmp, forcing="ilwr" if any(s.task.dmp.forcing == "ilwr" for s in specs)
                              else "lwr", n_basis=max(s.task.dmp.n_basis for s in specs))
    search = dataclasses.replace(first.search, method="pi2", covariance="fixed", switchable=True)
    return dataclasses.replace(first, task=dataclasses.replace(first.task, dmp=dmp), search=search)


def weight_index(own: dmp_lib.DMPSpec, wide: dmp_lib.DMPSpec) -> np.ndarray:
    """Where a run's own weights [M] sit in the wider layout of ``wide`` (slopes, then offsets)."""
    slopes = np.arange(own.n_basis)
    return slopes if own.forcing == "lwr" else np.concatenate([slopes, wide.n_basis + slopes])


def widen(problem: problem_lib.Problem, spec: problem_lib.Spec) -> problem_lib.Problem:
    """The problem in the batch's spec: unchanged for a dedicated one; for a switchable one its
    basis masked and padded, its weights placed (:func:`weight_index`), its choices in its
    ``Hyper`` (``pi2.Switch``)."""
    if not spec.search.switchable:
        return problem
    own, wide = problem.spec.task.dmp, spec.task.dmp
    dtype = np.asarray(problem.weights).dtype
    n_dofs = problem.spec.task.n_dofs
    index = weight_index(own, wide)
    mask = np.zeros((n_dofs, wide.n_weights), dtype)
    mask[:, index] = 1.0
    pad = lambda x, value: jnp.pad(x, ((0, 0), (0, wide.n_basis - own.n_basis)), constant_values=value)  # noqa: E731
    b = problem.basis
    basis = basis_lib.MaskedBasis(pad(b.centres, 0.0), pad(b.widths, 1.0), pad(b.log_priors, 0.0), jnp.asarray(mask))
    weights = jnp.zeros((n_dofs, wide.n_weights), dtype).at[:, index].set(problem.weights)
    search = problem.spec.search
    switch = pi2_lib.Switch(episodic=jnp.asarray(search.method == "pibb"),
                            adapt=jnp.asarray(search.covariance == "adapt"), weight_mask=jnp.asarray(mask))
    hyper = problem.hyper._replace(search=problem.hyper.search._replace(switch=switch))
    return problem._replace(spec=spec, hyper=hyper, basis=basis, weights=weights)


def narrow_state(state: learner.RunState, own: problem_lib.Spec, spec: problem_lib.Spec) -> learner.RunState:
    """A run's state (batched over its seeds) in the batch's ``spec`` mapped back to its ``own``
    spec's shapes: its weights, covariances and basis functions only (unchanged if dedicated)."""
    if not spec.search.switchable:
        return state
    index = weight_index(own.task.dmp, spec.task.dmp)
    take = lambda x: x[..., index]  # noqa: E731
    n_basis = own.task.dmp.n_basis
    pi2 = state.pi2._replace(mean=take(state.pi2.mean), cov=take(state.pi2.cov[..., index, :]),
                             reuse_params=take(state.pi2.reuse_params), weight_mask=None)
    basis = basis_lib.Basis(*(x[..., :n_basis] for x in state.basis[:3]))
    return state._replace(pi2=pi2, basis=basis, best_weights=take(state.best_weights),
                          elites=state.elites._replace(params=take(state.elites.params)))


def narrow_metrics(metrics: dict, own: problem_lib.Spec, spec: problem_lib.Spec) -> dict:
    """A run's record in the batch's ``spec`` with its phases' bases cut to its own functions."""
    if not spec.search.switchable:
        return metrics
    n_basis = own.task.dmp.n_basis
    return {k: v[..., :n_basis] if k.startswith("phase_") else v for k, v in metrics.items()}


def stack(tree, n: int):
    """Repeat a pytree along a new leading batch axis."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)


def concatenate(trees: list) -> Any:
    """Batched pytrees joined along their leading axis."""
    return jax.tree.map(lambda *x: jnp.concatenate(x), *trees)


def seed_keys(seed: int, n_seeds: int) -> jax.Array:
    """Seeds seed, seed + 1, ..., each its own typed key (seed alone reproduces the single run).

    The seeds are int32: a seed beyond would wrap onto another run's key, so it is refused."""
    if not 0 <= seed <= seed + n_seeds - 1 < config_lib.SEED_LIMIT:
        raise ConfigError(f"seed: expected seeds seed .. seed + N - 1 in [0, 2^31), "
                          f"got {seed} .. {seed + n_seeds - 1}")
    return jax.vmap(jax.random.key)(jnp.arange(seed, seed + n_seeds))


def initial_states(spec: problem_lib.Spec, hyper: problem_lib.Hyper, basis, weights,
                   keys: jax.Array) -> learner.RunState:
    """The learner's initial state of one problem, one per key [S]. Unjitted: ``runner.initial_state``
    jits it (run op by op, its ~20 device operations would each be compiled by a cold run)."""
    return jax.vmap(lambda k: learner.init(k, spec, hyper, basis, weights))(keys)


def stacked(problems: list[problem_lib.Problem], seeds: int, spec: problem_lib.Spec | None = None,
            init: Callable = initial_states) -> tuple[problem_lib.Hyper, learner.RunState]:
    """(hyper, initial state) of the whole batch [len(problems) x seeds], problem-major, in the
    batch's ``spec`` (:func:`spec_of`; None: the problems' own); ``init``: :func:`initial_states`
    or its jitted form."""
    if spec is not None:
        problems = [widen(p, spec) for p in problems]
    hyper = concatenate([stack(p.hyper, seeds) for p in problems])
    state = concatenate([init(p.spec, p.hyper, p.basis, p.weights, seed_keys(p.config.seed, seeds))
                         for p in problems])
    return hyper, state


def iteration(spec: problem_lib.Spec, refit: twospace.RefitSpec | None, n_updates: int) -> Callable:
    """vmap(two-space iteration) over a leading batch axis of (hyper, state); the model and the
    call's ``last`` switch (the runs' last call: no refit, the final policies scored) are shared.
    Unjitted: the host loop (``runner.batched_iteration``) jits it."""

    def one(hyper, model, state, last):
        return twospace.iteration(spec, refit, n_updates, hyper, model, state, last)

    return jax.vmap(one, in_axes=(0, None, 0, None))


def compiler_options() -> dict:
    """XLA options of our programs (see ``sim.mjx.compiler_options``: MJX on CPU needs one)."""
    return mjx_sim.compiler_options()
