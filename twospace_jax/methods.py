"""The search methods by name (``pi2.method``): the one place that says which module implements a
method and what it is, so nothing else asks "which one is it?" (STYLE 14, as evosax's
``algorithms/__init__.py``).

Each entry is a :class:`Method`: its ``make`` (keyword arguments: the fields of
``search.SearchSpec`` and ``n_steps``; returns a :class:`~twospace_jax.search.Search`) and what
the rest of the package needs to know of it. A new method is one module with a ``make`` and one
line in :data:`REGISTRY` (or :func:`register` from outside the package).
"""

import dataclasses
from typing import Callable, NamedTuple

from twospace_jax import gradient, pi2, strategies
from twospace_jax.search import Search, SearchSpec


class Method(NamedTuple):
    """A search method: how to make it, and what it is."""

    make: Callable[..., Search]
    label: str  # as run summaries and plots name it
    pi2_family: bool = False  # PI²'s options apply: re-use, covariance, a batch mixing pi2 / pibb
    gradient: bool = False  # no sampled roll-outs: an update costs one gradient evaluation


REGISTRY: dict[str, Method] = {
    "pi2": Method(pi2.make, "PI²", pi2_family=True),
    "pibb": Method(pi2.make, "PI^BB", pi2_family=True),
    "cma_es": Method(strategies.make, "CMA-ES"),
    "sep_cma_es": Method(strategies.make, "sep-CMA-ES"),
    "snes": Method(strategies.make, "SNES"),
    "adam": Method(gradient.make, "Adam", gradient=True),
}


def register(name: str, method: Method) -> None:
    """Add a method under ``name`` (configs may then name it in ``pi2.method``)."""
    REGISTRY[name] = method


def names() -> tuple[str, ...]:
    """Every method a config may name."""
    return tuple(REGISTRY)


def get(name: str) -> Method:
    """The method ``name``; ValueError for a name no module implements."""
    if name not in REGISTRY:
        raise ValueError(f"unknown search method {name!r}; expected one of {names()}")
    return REGISTRY[name]


def make(spec: SearchSpec, n_steps: int) -> Search:
    """The search method ``spec`` names, made with its static choices (``n_steps``: N)."""
    return get(spec.method).make(n_steps=n_steps, **dataclasses.asdict(spec))


def rollouts_per_update(spec: SearchSpec) -> int:
    """Roll-outs an update consumes, the noise-free mean's not counted: R, or for a gradient
    method its one gradient evaluation (a roll-out and its reverse pass) counted as one."""
    return 1 if get(spec.method).gradient else spec.n_rollouts
