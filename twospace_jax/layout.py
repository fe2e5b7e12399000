"""Which problems ONE compiled program serves, and how a run's updates are cut into its calls.

Host code. A run of S seeds and a sweep of P settings x S seeds are both a batch of runs
(problem-major, then seed) that one compiled program serves. What a program is compiled for is
the batch's :class:`Signature`: every problem in it must have the same one (:func:`spec_of`
checks it for a run, ``sweeps.configs`` per grid key before anything is prepared). The choices a
comparison varies are data, not part of the signature (see :mod:`.batch`): the roll-out count,
and for PI²'s family the forcing, the basis size, the method and the covariance mode, which
:func:`widest` makes the batch's superset spec. :class:`Plan`: the calls of one run.
"""

import dataclasses
from typing import NamedTuple

from twospace_jax import methods
from twospace_jax import problem as problem_lib
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError
from twospace_jax.types import RANDOMIZED, Spec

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


def signature(cfg: Config, spec: Spec | None = None) -> Signature:
    """The :class:`Signature` of a config (``spec``: its spec, if already built)."""
    spec = spec or problem_lib.spec_from_config(cfg)
    return Signature((_program_spec(spec), problem_lib.refit_spec(cfg), plan(cfg)),
                     problem_lib.model_key(cfg, spec))


def _program_spec(spec: Spec) -> Spec:
    """The spec without what a batch may vary: the roll-out count, the randomised quantities
    (:func:`randomizing`) and, for PI² and PI^BB, the forcing, basis size, method and covariance
    mode (blanked)."""
    sim = dataclasses.replace(spec.task.sim, randomized=(), delay_max=0)
    spec = dataclasses.replace(spec.with_rollouts(0), task=dataclasses.replace(spec.task, sim=sim))
    if not methods.get(spec.search.method).pi2_family:  # evosax and Adam: every choice stays static
        return spec
    dmp = dataclasses.replace(spec.task.dmp, forcing="", n_basis=0)
    search = dataclasses.replace(spec.search, method="", covariance="")
    return dataclasses.replace(spec, task=dataclasses.replace(spec.task, dmp=dmp), search=search)


def spec_of(problems: list[problem_lib.Problem]) -> Spec:
    """The one static spec of a batch: all problems must have one :class:`Signature`; their
    roll-out counts are padded to the largest (the padded roll-outs are masked, see
    ``SearchParams.n_valid``), and problems of several forcings, basis sizes, methods or
    covariance modes share the :func:`widest` spec. ConfigError otherwise."""
    first = signature(problems[0].config, problems[0].spec)
    if any(signature(p.config, p.spec) != first for p in problems[1:]):
        raise ConfigError("a batch of runs must share every value that fixes shapes or code paths "
                          f"(only {SWEEPABLE_STATIC} may differ) and the MJX model")
    specs = randomizing(p.spec for p in problems)
    n_rollouts = max(s.search.n_rollouts for s in specs)
    if all(s.with_rollouts(0) == specs[0].with_rollouts(0) for s in specs[1:]):
        return specs[0].with_rollouts(n_rollouts)  # one choice: the dedicated program
    return widest(specs).with_rollouts(n_rollouts)


def randomizing(specs) -> list[Spec]:
    """The specs with one set of randomised quantities, the union of theirs, and the longest delay
    line (a run whose range of a quantity has zero width then draws it at the file's value)."""
    specs = list(specs)
    names = {n for s in specs for n in s.task.sim.randomized}
    sim = {"randomized": tuple(n for n in RANDOMIZED if n in names),
           "delay_max": max(s.task.sim.delay_max for s in specs)}
    return [dataclasses.replace(s, task=dataclasses.replace(s.task, sim=dataclasses.replace(s.task.sim, **sim)))
            for s in specs]


def widest(specs: list[Spec]) -> Spec:
    """The superset of specs of one program signature: iLWR if any is, the largest basis, and a
    switchable search (``pi2.make``: method and covariance from each run's ``search.Switch``)."""
    first = specs[0]
    dmp = dataclasses.replace(first.task.dmp, forcing="ilwr" if any(s.task.dmp.forcing == "ilwr" for s in specs)
                              else "lwr", n_basis=max(s.task.dmp.n_basis for s in specs))
    search = dataclasses.replace(first.search, method="pi2", covariance="fixed", switchable=True)
    return dataclasses.replace(first, task=dataclasses.replace(first.task, dmp=dmp), search=search)
