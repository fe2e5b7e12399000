"""The reference runs' pieces (issue 24): the 2-DOF point mass, the 2010 reference's basis and
minimum-jerk start point (tools/reference_start.py) against hand-derived values, and the peers
configs' start: zero weights move on the DMP's spring alone, the reference start is minimum jerk."""

import sys

import numpy as np
import pytest
from conftest import ROOT

from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax import runner

sys.path.insert(0, str(ROOT / "tools"))
import reference_start  # noqa: E402

PEERS = ROOT / "configs" / "peers"
QUICK = ["pi2.n_updates=1", "pi2.n_rollouts=3", "pi2.n_reuse=0"]


def test_the_point_mass_has_two_slide_joints():
    robot = robot_lib.spec("point_mass.xml", str(PEERS))
    assert robot.joints == ("x", "y")
    problem = problem_lib.prepare(config_lib.load_config(PEERS / "via.yaml", ["sim.backend=mjx", *QUICK]))
    assert problem.model is not None


def test_the_reference_basis_by_hand():
    """c_i = exp(-(25/3) 0.5 i/9): c_0 = 1, c_9 = exp(-25/6); σ_i = 0.55 |c_{i+1} - c_i|, the last
    repeated."""
    centres, widths = reference_start.basis()
    assert centres[0] == 1.0 and centres[-1] == pytest.approx(np.exp(-25 / 6), rel=1e-12)
    assert widths[0] == pytest.approx(0.55 * (1 - np.exp(-25 / 54)), rel=1e-12)
    assert widths[-1] == widths[-2]


def _spring(n_steps, dt=0.01, tau=1.0, alpha=25.0):
    """x of the DMP with no forcing from 0 to 1 by the 2010 reference's explicit Euler steps
    (dcp.m, via.yaml's ``dmp.integrator: explicit``), by hand: x <- x + dt/τ v with the old v, and
    v <- v + dt/τ α(α/4 (1 - x_old) - v); [n_steps + 1]."""
    x, v, out = 0.0, 0.0, [0.0]
    for _ in range(n_steps):
        x, v = x + dt / tau * v, v + dt / tau * alpha * (alpha / 4 * (1 - x) - v)
        out.append(x)
    return np.array(out)


def test_the_reference_start_is_minimum_jerk_and_zeros_are_the_spring():
    """From reference_start.npz the DMP (the kinematic backend: the DMP itself, not via.yaml's point
    mass that lags it) follows the minimum-jerk movement 0 -> 1 in 0.5 s (within 0.025 of it: our
    Euler steps against the reference's); from zeros it is the spring alone."""
    trajectories = {}
    for init in ("reference_start.npz", "zeros"):
        result = runner.run(config_lib.load_config(PEERS / "via.yaml", [f"init={init}", "sim.backend=kinematic",
                                                                           *QUICK]))
        trajectories[init] = result.trajectories
    time, q = trajectories["reference_start.npz"]["time"], trajectories["reference_start.npz"]["initial"]
    u = time[:51] / 0.5
    np.testing.assert_allclose(q[:51, 0], 10 * u**3 - 15 * u**4 + 6 * u**5, atol=0.025)
    np.testing.assert_allclose(trajectories["zeros"]["initial"][:, 1], _spring(100), atol=1e-5)
