"""Robot descriptions and MuJoCo C models: names, ranges, gains, geometry (no JAX compilation)."""

import math

import mujoco
import numpy as np
import pytest

from twospace_jax import robot

# NAO H25 V3.3 link lengths [m] (Aldebaran "H25 - Links - V3.3"); the right arm mirrors y.
SHOULDER_OFFSET_Y = 0.098
SHOULDER_OFFSET_Z = 0.100
UPPER_ARM_LENGTH = 0.105
ELBOW_OFFSET_Y = 0.015
LOWER_ARM_LENGTH = 0.05595
HAND_OFFSET_X = 0.05775


def _site(model: mujoco.MjModel, q) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return data.site(model.site("ee").id).xpos.copy()


@pytest.fixture(scope="module", params=sorted(robot.ROBOTS))
def spec_and_model(request):
    spec = robot.spec(request.param)
    return spec, robot.mj_model(spec, timestep=0.01)


def test_unknown_robot_names_the_valid_ones():
    with pytest.raises(ValueError, match=r"nao.*scara.*MJCF file.*foo"):
        robot.spec("foo")


def test_joint_indices():
    nao = robot.spec("nao")
    assert robot.joint_indices(nao, ["RShoulderRoll", "RElbowYaw", "RElbowRoll"]) == (1, 2, 3)
    with pytest.raises(ValueError, match=r"RKnee.*RShoulderPitch.*RWristYaw"):
        robot.joint_indices(nao, ["RShoulderRoll", "RKnee"])
    with pytest.raises(ValueError, match="duplicate"):
        robot.joint_indices(nao, ["RElbowYaw", "RElbowYaw"])
    with pytest.raises(ValueError, match="sequence"):
        robot.joint_indices(nao, "RElbowYaw")


def test_specs_are_hashable_and_consistent():
    for spec in robot.ROBOTS.values():
        hash(spec)
        assert len(spec.ranges) == spec.n_joints
        assert np.all(spec.lower() < spec.upper())
        assert robot.gains(spec, spec.kp, "kp").shape == (spec.n_joints,)
        assert robot.gains(spec, spec.kd, "kd").shape == (spec.n_joints,)


def test_nao_ranges_are_the_v33_v4_right_arm():
    nao = robot.spec("nao")
    assert nao.joints == ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw")
    assert nao.ranges[1] == (-1.3265, 0.3142)
    assert nao.ranges[3] == (0.0349, 1.5446)
    # The paper's start, goal and via-point (RShoulderRoll, RElbowYaw, RElbowRoll) fit them.
    task = np.array([[0.0705, -0.8054, 1.1137], [-0.15, 0.70, 1.46], [0.03, 0.15, 1.04]])
    idx = robot.joint_indices(nao, ["RShoulderRoll", "RElbowYaw", "RElbowRoll"])
    assert np.all(task >= nao.lower()[list(idx)]) and np.all(task <= nao.upper()[list(idx)])


def test_model_options_and_gains(spec_and_model):
    spec, model = spec_and_model
    assert model.nq == model.nv == model.nu == spec.n_joints
    assert tuple(model.joint(i).name for i in range(model.njnt)) == spec.joints
    assert not model.jnt_limited.any()
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    # Every moving body is gravity-compensated; the actuators are the PD law.
    assert np.all(model.body_gravcomp[model.body_weldid != 0] == 1.0)
    np.testing.assert_allclose(model.actuator_biasprm[:, 1], -robot.gains(spec, spec.kp, "kp"))
    np.testing.assert_allclose(model.actuator_biasprm[:, 2], -robot.gains(spec, spec.kd, "kd"))
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 1.0)
    data = mujoco.MjData(model)
    data.qpos[:] = spec.upper() + 0.5  # beyond the range: still no constraint rows
    mujoco.mj_forward(model, data)
    assert data.nefc == 0 and data.ncon == 0

    custom = robot.mj_model(spec, kp=7.0, kd=0.5, timestep=0.002, solver_iterations=3)
    assert custom.opt.timestep == 0.002 and custom.opt.iterations == 3
    np.testing.assert_allclose(custom.actuator_biasprm[:, 1:3], [[-7.0, -0.5]] * spec.n_joints)


def test_pd_actuator_force_is_the_pd_law(spec_and_model):
    spec, model = spec_and_model
    kp, kd = robot.gains(spec, spec.kp, "kp"), robot.gains(spec, spec.kd, "kd")
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    data.qpos[:] = rng.uniform(spec.lower(), spec.upper())
    data.qvel[:] = rng.normal(size=spec.n_joints)
    q_ref = rng.uniform(spec.lower(), spec.upper())
    qd_ref = rng.normal(size=spec.n_joints)
    data.ctrl[:] = robot.pd_control(kp, kd, q_ref, qd_ref)
    mujoco.mj_forward(model, data)
    expected = kp * (q_ref - data.qpos) + kd * (qd_ref - data.qvel)
    np.testing.assert_allclose(data.actuator_force, expected, rtol=1e-9, atol=1e-9)


def test_bad_gains_and_options():
    nao = robot.spec("nao")
    with pytest.raises(ValueError, match="kp must be a number or 5 numbers"):
        robot.mj_model(nao, kp=(1.0, 2.0), timestep=0.01)
    with pytest.raises(ValueError, match="kd must be finite"):
        robot.mj_model(nao, kd=-1.0, timestep=0.01)
    with pytest.raises(ValueError, match="timestep"):
        robot.mj_model(nao, timestep=0.0)


def test_nao_zero_posture_geometry():
    """All joints 0: the arm points forwards, the hand at the sum of the link lengths."""
    nao = robot.spec("nao")
    model = robot.mj_model(nao, timestep=0.01)
    ee = _site(model, np.zeros(5))
    expected = [
        UPPER_ARM_LENGTH + LOWER_ARM_LENGTH + HAND_OFFSET_X,  # 0.21870
        -SHOULDER_OFFSET_Y - ELBOW_OFFSET_Y,  # -0.113: right arm, both offsets negative
        SHOULDER_OFFSET_Z,  # 0.100
    ]
    np.testing.assert_allclose(ee, expected, atol=1e-12)
    np.testing.assert_allclose(ee, [0.2187, -0.113, 0.1], atol=1e-12)
    shoulder = model.body("RShoulder").pos
    np.testing.assert_allclose(shoulder, [0.0, -SHOULDER_OFFSET_Y, SHOULDER_OFFSET_Z])
    assert math.isclose(np.linalg.norm(ee - shoulder), math.hypot(0.2187, 0.015), rel_tol=1e-12)


def test_nao_joint_axes_and_signs():
    """RShoulderPitch about Y (+ lowers the arm), RShoulderRoll about Z (- swings it out to the
    right), RElbowYaw about X (twist), RElbowRoll about Z (+ bends the forearm inwards)."""
    nao = robot.spec("nao")
    model = robot.mj_model(nao, timestep=0.01)
    reach = UPPER_ARM_LENGTH + LOWER_ARM_LENGTH + HAND_OFFSET_X
    shoulder = np.array([0.0, -SHOULDER_OFFSET_Y, SHOULDER_OFFSET_Z])
    down = _site(model, [math.pi / 2, 0, 0, 0, 0]) - shoulder
    np.testing.assert_allclose(down, [0.0, -ELBOW_OFFSET_Y, -reach], atol=1e-12)
    out = _site(model, [0, -math.pi / 2, 0, 0, 0]) - shoulder
    np.testing.assert_allclose(out, [-ELBOW_OFFSET_Y, -reach, 0.0], atol=1e-12)
    forearm = LOWER_ARM_LENGTH + HAND_OFFSET_X
    bent = _site(model, [0, 0, 0, math.pi / 2, 0]) - shoulder
    np.testing.assert_allclose(bent, [UPPER_ARM_LENGTH, -ELBOW_OFFSET_Y + forearm, 0], atol=1e-12)
    # RElbowYaw twists the bent forearm about the upper arm: +90 deg turns it from +y to +z.
    twisted = _site(model, [0, 0, math.pi / 2, math.pi / 2, 0]) - shoulder
    np.testing.assert_allclose(twisted, [UPPER_ARM_LENGTH, -ELBOW_OFFSET_Y, forearm], atol=1e-12)
    # RWristYaw spins the hand about its own axis: the site on that axis does not move.
    np.testing.assert_allclose(_site(model, [0, 0, 0, 0, 1.0]), _site(model, np.zeros(5)))


def test_scara_geometry():
    scara = robot.spec("scara")
    model = robot.mj_model(scara, timestep=0.01)
    np.testing.assert_allclose(_site(model, [0, 0, 0, 0]), [0.6, 0.0, 0.25], atol=1e-12)
    np.testing.assert_allclose(_site(model, [0, 0, 0.2, 0]), [0.6, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(_site(model, [math.pi / 2, 0, 0, 0]), [0, 0.6, 0.25], atol=1e-12)
    np.testing.assert_allclose(
        _site(model, [0, math.pi / 2, 0, 0]), [0.325, 0.275, 0.25], atol=1e-12
    )
    np.testing.assert_allclose(_site(model, [0, 0, 0, 1.0]), [0.6, 0.0, 0.25], atol=1e-12)
