"""Shared fixtures: configs of the shipped tasks, kept tiny so the suite stays fast on 2 CPU cores."""

import dataclasses
import os
import shutil
from pathlib import Path

import jax.numpy as jnp
import pytest
from hypothesis import HealthCheck, settings

from twospace_jax import config as config_lib
from twospace_jax import pi2
from twospace_jax import search, types

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

# Property tests (issue 34): drawn σ0, scales, τ, dt, temperatures, off-grid times, seeds and counts.
# ``ci`` (the default) keeps the suite's budget with a few examples a test on top of its @example
# cases; ``HYPOTHESIS_PROFILE=thorough`` draws many more. No deadline: an example may compile.
# Derandomised, so a CI run is reproducible; ``thorough`` explores afresh. Neither writes an example
# database into the checkout: a failure prints the @reproduce_failure blob instead.
_QUIET = dict(deadline=None, database=None, print_blob=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile("ci", max_examples=6, derandomize=True, **_QUIET)
settings.register_profile("thorough", max_examples=200, **_QUIET)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def cut_to_first_checkpoint(run: Path, out: Path) -> Path:
    """A copy ``out`` of the finished run folder ``run`` as a kill after its first checkpoint leaves
    it: the later checkpoints and the results gone (``tsjax run --resume out`` then finishes it)."""
    shutil.copytree(run, out)
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit())
    assert len(steps) >= 2, steps
    for step in steps[1:]:
        shutil.rmtree(out / "checkpoints" / str(step))
    for name in ("summary.json", "policy.npz", "trajectories.npz", "metrics.jsonl", "basis.npz"):
        (out / name).unlink(missing_ok=True)
    return out


def nao_config(*overrides: str) -> config_lib.Config:
    """The paper's NAO task, kinematic (the DMP is the robot), with overrides."""
    return config_lib.load_config(CONFIGS / "nao.yaml", ("sim.backend=kinematic",) + overrides)


@pytest.fixture(scope="session")
def nao_kinematic() -> config_lib.Config:
    return nao_config()


def make_search(n_rollouts=3, n_steps=5, **choices) -> pi2.Search:
    """A PI² search of the given static choices (a constant noise schedule unless told)."""
    spec = search.SearchSpec(n_rollouts=n_rollouts, **{"schedule": "constant", **choices})
    return pi2.make(n_steps=n_steps, **dataclasses.asdict(spec))


def search_params(noise=1.0, noise_min=0.0, n_valid=100, temperature=10.0, control=0.0,
                  cov_bounds=(0.0, float("inf"))) -> pi2.SearchParams:
    """Search parameters in JAX's default float; by default every roll-out counts and PI²-CMA's
    covariance is bounded as published (by σ_min only)."""
    scalar = lambda v: jnp.asarray(v, types.float_dtype())  # noqa: E731
    return pi2.SearchParams(noise=scalar(noise), noise_min=scalar(noise_min), decay=scalar(1.0),
                            temperature=scalar(temperature), step_size=scalar(1.0),
                            n_valid=jnp.asarray(n_valid, jnp.int32), control=scalar(control),
                            cov_lower=scalar(cov_bounds[0]), cov_upper=scalar(cov_bounds[1]))


# Slow tests (issue 25): a test over SLOW_S seconds says why in its docstring ("Slow: ..."); the
# others are listed at the end of the session, with their time, as ones to make faster. (With
# pytest-xdist the reports, with their user properties, reach the controlling process.)
SLOW_S = 30.0
_SLOW = []


def pytest_collection_modifyitems(items):
    for item in items:
        doc = getattr(getattr(item, "function", None), "__doc__", None) or ""
        item.user_properties.append(("slow_reason", "Slow:" in doc))


def pytest_runtest_logreport(report):
    if report.when == "call" and report.duration > SLOW_S and not dict(report.user_properties).get("slow_reason"):
        _SLOW.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter):
    if _SLOW:
        terminalreporter.write_sep("-", f"tests over {SLOW_S:.0f} s without a 'Slow:' reason in their docstring")
        for node, seconds in sorted(_SLOW, key=lambda x: -x[1]):
            terminalreporter.write_line(f"{seconds:7.1f} s  {node}")
