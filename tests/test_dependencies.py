"""The declared dependency ranges and constraints-lowest.txt, which .ci/run installs to test their
lower ends, say the same: one pin per direct dependency (of the package and of every extra, whatever
its name), each exactly its declared lower bound, and nothing else."""

import re
import tomllib

import pytest
from conftest import ROOT
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
DECLARED = [Requirement(r) for r in PROJECT["dependencies"]] + [
    Requirement(r) for extra in PROJECT.get("optional-dependencies", {}).values() for r in extra]


def _pins(text: str) -> dict[str, Version]:
    """name -> version of a constraints file of ``name==version`` lines (# comments, blank lines)."""
    pins = {}
    for line in filter(None, (raw.split("#")[0].strip() for raw in text.splitlines())):
        match = re.fullmatch(r"([A-Za-z0-9._-]+)==([0-9][0-9A-Za-z.]*)", line)
        assert match, f"constraints-lowest.txt: {line!r} is not NAME==VERSION"
        name = canonicalize_name(match[1])
        assert name not in pins, f"constraints-lowest.txt: {match[1]} pinned twice"
        pins[name] = Version(match[2])
    return pins


def _disagreements(declared: list[Requirement], pins: dict[str, Version]) -> list[str]:
    """What a constraints file of ``pins`` gets wrong about ``declared``: a requirement without one
    '>=' bound, a bound not pinned or pinned to another version, a pin of nothing declared."""
    wrong = []
    for req in declared:
        lows = [Version(s.version) for s in req.specifier if s.operator == ">="]
        pin = pins.get(canonicalize_name(req.name))
        if len(lows) != 1:
            wrong.append(f"{req}: needs one '>=' lower bound")
        elif pin is None:
            wrong.append(f"{req}: not pinned, expected {req.name}=={lows[0]}")
        elif pin != lows[0]:
            wrong.append(f"{req}: pinned {req.name}=={pin}, expected {req.name}=={lows[0]}")
        elif not req.specifier.contains(pin, prereleases=True):
            wrong.append(f"{req}: its lower bound lies outside its range")
    names = {canonicalize_name(r.name) for r in declared}
    return wrong + [f"{name}=={v}: not a declared dependency" for name, v in pins.items() if name not in names]


@pytest.mark.smoke
def test_the_lowest_constraints_are_the_declared_lower_bounds():
    pins = _pins((ROOT / "constraints-lowest.txt").read_text())
    assert _disagreements(DECLARED, pins) == []


def test_a_constraints_file_out_of_step_is_caught():
    """The check itself, on an extra named other than 'test': a bound one release above, a missing
    pin, a bound outside its range, a pin of what is not declared."""
    declared = [Requirement("jax>=0.6,<0.12"), Requirement("tensorboardX>=2.6.2"),
                Requirement("numpy>=3,<2"), Requirement("pyyaml<7")]
    pins = _pins("jax==0.6.1\nnumpy==3.0  # comment\nPyYAML==6.0\nscipy==1.11.1\n")
    assert _disagreements(declared, pins) == [
        "jax<0.12,>=0.6: pinned jax==0.6.1, expected jax==0.6",
        "tensorboardX>=2.6.2: not pinned, expected tensorboardX==2.6.2",
        "numpy<2,>=3: its lower bound lies outside its range",
        "pyyaml<7: needs one '>=' lower bound",
        "scipy==1.11.1: not a declared dependency"]
    with pytest.raises(AssertionError, match="is not NAME==VERSION"):
        _pins("jax>=0.6\n")
