"""``sim.contacts: task`` at its threshold (issue 34): geoms just inside and just outside
``contacts.MARGIN`` of the robot in its envelope, and environment pairs that come that close only at
rest, on the small model ``tests/models/margin.xml``: 0.04 m (inside) and 0.12 m (outside both
MARGIN and the 2 x MARGIN that MuJoCo C compares a pair with, the sum of its two raised margins)."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from twospace_jax import contacts

MODEL = Path(__file__).parent / "models" / "margin.xml"


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(MODEL))


def _choice(model, lo_j=0.0, hi_j=0.0):
    lo, hi = model.qpos0.copy(), model.qpos0.copy()
    j = model.joint("j").qposadr[0]
    lo[j], hi[j] = lo_j, hi_j
    robot = {model.body("arm").id}
    return contacts.task_choice(model, robot, lo, hi, np.random.default_rng(0))


def _gap(model, a, b):
    """The surface distance of two spheres at qpos0 (MuJoCo C's own kinematics)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    ga, gb = model.geom(a), model.geom(b)
    return np.linalg.norm(data.geom_xpos[ga.id] - data.geom_xpos[gb.id]) - ga.size[0] - gb.size[0]


def test_the_model_straddles_the_margin(model):
    assert contacts.MARGIN == 0.05
    assert _gap(model, "hand", "inside") == pytest.approx(0.04)
    assert _gap(model, "hand", "outside") == pytest.approx(0.12)
    assert _gap(model, "low", "high") > 0.2  # the balls are apart; each one's gap to the floor is its height - 0.1


def test_a_geom_just_inside_the_margin_is_kept_and_one_just_outside_dropped(model):
    """At j = 0 (the envelope one configuration) the hand comes 0.04 m from 'inside' and 0.12 m
    from 'outside'; the ball 0.04 m above the floor is kept (its rest pair), the one 0.12 m above
    is dropped."""
    dropped, pairs, unsupported = _choice(model)
    assert "inside" not in dropped and "low" not in dropped and "floor" not in dropped
    assert "outside" in dropped and "high" in dropped and "beyond" in dropped
    assert ("world", "high_ball") in pairs and ("world", "low_ball") not in pairs
    assert unsupported == []


def test_a_geom_the_envelope_brings_within_the_margin_is_kept(model):
    """Swung by up to 0.8 rad the hand passes within the margin of 'outside' too, and 0.04 m from
    'beyond' (at 0.5 rad), which it never touches: all are kept."""
    dropped, _, _ = _choice(model, -0.8, 0.8)
    assert "outside" not in dropped and "inside" not in dropped and "beyond" not in dropped
