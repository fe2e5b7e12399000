"""A batch of runs as ONE program: its signature, the update plan, stacking and seed keys.

Host code. A run of S seeds and a sweep of P settings x S seeds are both a batch of runs
(problem-major, then seed) that one compiled program serves. What a program is compiled for is
the batch's :class:`Signature`: every problem in it must have the same one (:func:`spec_of`
checks it for a run, ``study.configs`` per grid key before anything is prepared).
"""

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from twospace_jax import config as config_lib
from twospace_jax import learner, twospace
from twospace_jax import problem as problem_lib
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.sim import mjx as mjx_sim

SWEEPABLE_STATIC = "pi2.n_rollouts"  # the one shape-fixing key a batch may vary (padded + masked)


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
    return Signature((spec.with_rollouts(0), problem_lib.refit_spec(cfg), plan(cfg)),
                     problem_lib.model_key(cfg, spec))


def spec_of(problems: list[problem_lib.Problem]) -> problem_lib.Spec:
    """The one static spec of a batch: all problems must have one :class:`Signature`; their
    roll-out counts are padded to the largest (the padded roll-outs are masked, see
    ``SearchParams.n_valid``). ConfigError otherwise."""
    first = signature(problems[0].config, problems[0].spec)
    if any(signature(p.config, p.spec) != first for p in problems[1:]):
        raise ConfigError("a batch of runs must share every value that fixes shapes or code paths "
                          f"(only {SWEEPABLE_STATIC} may differ) and the MJX model")
    return problems[0].spec.with_rollouts(max(p.spec.search.n_rollouts for p in problems))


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


def initial_state(problem: problem_lib.Problem, keys: jax.Array) -> learner.RunState:
    """The learner's initial state of one problem, one per key [S]."""
    return jax.vmap(lambda k: learner.init(k, problem.spec, problem.hyper, problem.basis, problem.weights))(keys)


def stacked(problems: list[problem_lib.Problem], seeds: int) -> tuple[problem_lib.Hyper, learner.RunState]:
    """(hyper, initial state) of the whole batch [len(problems) x seeds], problem-major."""
    hyper = concatenate([stack(p.hyper, seeds) for p in problems])
    state = concatenate([initial_state(p, seed_keys(p.config.seed, seeds)) for p in problems])
    return hyper, state


def iteration(spec: problem_lib.Spec, refit: twospace.RefitSpec | None, n_updates: int) -> Callable:
    """vmap(two-space iteration) over a leading batch axis of (hyper, state); the model and the
    refit switch are shared. Unjitted: the host loop (``runner.batched_iteration``) jits it."""

    def one(hyper, model, state, refit_enabled):
        return twospace.iteration(spec, refit, n_updates, hyper, model, state, refit_enabled)

    return jax.vmap(one, in_axes=(0, None, 0, None))


def compiler_options() -> dict:
    """XLA options of our programs (see ``sim.mjx.compiler_options``: MJX on CPU needs one)."""
    return mjx_sim.compiler_options()
