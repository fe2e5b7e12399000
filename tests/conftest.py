"""Shared fixtures: configs of the shipped tasks, kept tiny so the suite stays fast on 2 CPU cores."""

from pathlib import Path

import pytest

from twospace_jax import config as config_lib

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def nao_config(*overrides: str) -> config_lib.Config:
    """The paper's NAO task, kinematic (the DMP is the robot), with overrides."""
    return config_lib.load_config(CONFIGS / "nao.yaml", ("sim.backend=kinematic",) + overrides)


@pytest.fixture(scope="session")
def nao_kinematic() -> config_lib.Config:
    return nao_config()
