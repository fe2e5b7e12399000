"""MJX roll-outs against MuJoCo C, tracking quality, divergence as values, FK.

The C side gets its controls from ``oracle.pd_controls``, the PD law written independently of
``sim.mjx.controls``, so a bug in the package's control law cannot pass on both sides.

MJX traces and compiles slowly on CPU (5-20 s per program on 2 cores), so each robot compiles
one batched roll-out (cached per robot) and every test reuses it with new arguments: a new model
(time step), new gains and new references all go through the same executable, which is also what
the no-recompile test checks. The roll-out's ``site`` is FK at the recorded state (it calls
``site_positions``), so comparing it with MuJoCo C checks FK for both robots; ``site_positions``
alone is compiled once, for NAO. Tests compile at LLVM -O0 on CPU: half the compile time, and
the runtimes here are milliseconds either way.
"""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import oracle
import pytest

from twospace_jax import programs, robot
from twospace_jax.sim import mjx as sim_mjx

N_STEPS = 50  # DMP steps of 0.05 s: a 2.5 s movement
DT = 0.05
N_SUBSTEPS = 5
BATCH = 2
OPTIONS = sim_mjx.compiler_options()
if jax.default_backend() == "cpu":
    OPTIONS = {**OPTIONS, "xla_backend_optimization_level": 0}


def min_jerk(q0, q1, n_steps, dt):
    """Minimum-jerk reference at t_1..t_N: positions and velocities, [N, J] each."""
    s = np.arange(1, n_steps + 1) / n_steps
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / (n_steps * dt)
    return q0 + np.outer(pos, q1 - q0), np.outer(vel, q1 - q0)


class Setup:
    def __init__(self, name):
        self.spec = robot.spec(name)
        self.kp = robot.gains(self.spec, self.spec.kp, "kp")
        self.kd = robot.gains(self.spec, self.spec.kd, "kd")
        self.mj = robot.mj_model(self.spec, timestep=DT / N_SUBSTEPS)
        self.model = sim_mjx.make_model(self.mj)
        lo, hi = self.spec.lower(), self.spec.upper()
        self.q0 = lo + 0.2 * (hi - lo)
        q_ref, qd_ref = min_jerk(self.q0, lo + 0.8 * (hi - lo), N_STEPS, DT)
        # Two roll-outs: the smooth reference and a wiggled copy (still inside the ranges).
        wiggle = 0.05 * (hi - lo) * np.sin(np.linspace(0, 3 * np.pi, N_STEPS))[:, None]
        dwiggle = np.gradient(wiggle, DT, axis=0)
        self.q_ref = np.stack([q_ref, q_ref + wiggle])
        self.qd_ref = np.stack([qd_ref, qd_ref + dwiggle])
        # The caller's pattern: vmap over roll-outs, everything else shared.
        batched = jax.vmap(sim_mjx.rollout, in_axes=(None, None, 0, 0, None, None, None))
        self.rollout = jax.jit(batched, static_argnums=6, compiler_options=OPTIONS)
        self.fk = jax.jit(sim_mjx.site_positions, compiler_options=OPTIONS)

    def run(self, model=None, kp=None, kd=None):
        return self.rollout(
            self.model if model is None else model,
            self.q0,
            self.q_ref,
            self.qd_ref,
            self.kp if kp is None else kp,
            self.kd if kd is None else kd,
            N_SUBSTEPS,
        )


@functools.cache
def setup(name) -> Setup:
    return Setup(name)


@pytest.fixture(scope="module", params=sorted(robot.ROBOTS))
def rig(request):
    return setup(request.param)


def c_rollout(mj_model, q0, controls, site_name="ee"):
    """The same controls through MuJoCo C: mj_step in a Python loop. q0: the whole qpos,
    controls: [N, S, nu]; returns qpos [N, nq], qvel [N, nv] and the site's position [N, 3]."""
    data = mujoco.MjData(mj_model)
    data.qpos[:] = q0
    q, qd, site = [], [], []
    for u_n in controls:
        for u in u_n:
            data.ctrl[:] = u
            mujoco.mj_step(mj_model, data)
        q.append(data.qpos.copy())
        qd.append(data.qvel.copy())
        mujoco.mj_kinematics(mj_model, data)
        site.append(data.site(mj_model.site(site_name).id).xpos.copy())
    return np.array(q), np.array(qd), np.array(site)


def test_mjx_matches_mujoco_c(rig):
    """float32 MJX vs float64 C over 250 physics steps, C driven by the test's own PD controls.
    float32 suffices: the gap is rounding (~3e-7 rad measured over 500 steps), not drift; in x64
    the same code agrees with C to round-off (see the x64 test). Asserted: 1e-4 rad. The reported
    accelerations, integrated from rest, give C's velocities (x'' is the mean over each DMP step)."""
    motion = rig.run()
    assert motion.q.shape == (BATCH, N_STEPS, rig.spec.n_joints)
    assert motion.site.shape == (BATCH, N_STEPS, 3)
    for r in range(BATCH):
        controls = oracle.pd_controls(rig.q0, rig.q_ref[r], rig.qd_ref[r], rig.kp, rig.kd, N_SUBSTEPS)
        q, qd, site = c_rollout(rig.mj, rig.q0, controls)
        np.testing.assert_allclose(motion.q[r], q, atol=1e-4, rtol=0)
        np.testing.assert_allclose(motion.qd[r], qd, atol=1e-3, rtol=0)
        np.testing.assert_allclose(np.cumsum(motion.qdd[r], axis=0) * DT, qd, atol=1e-3, rtol=0)
        np.testing.assert_allclose(motion.site[r], site, atol=1e-5, rtol=0)


def test_tracking_with_default_gains(rig):
    """Minimum-jerk over 2.5 s across 60 % of every joint range (the SCARA's J1 moves 3 rad)."""
    motion = rig.run()
    err_q = np.abs(np.asarray(motion.q[0]) - rig.q_ref[0]).max()
    err_qd = np.abs(np.asarray(motion.qd[0]) - rig.qd_ref[0]).max()
    assert err_q < 0.01, err_q  # measured: NAO 0.0029 rad, SCARA 0.0059 rad
    assert err_qd < 0.05, err_qd


def test_gains_and_model_are_traced_not_recompiled(rig):
    before = rig.rollout._cache_size()
    slow = rig.run(kp=0.25 * rig.kp, kd=0.5 * rig.kd)
    other = sim_mjx.make_model(robot.mj_model(rig.spec, timestep=0.5 * DT / N_SUBSTEPS))
    rig.run(model=other)
    assert rig.rollout._cache_size() == before
    # Softer gains must track worse: the gains really reach the actuators.
    err_soft = np.abs(np.asarray(slow.q[0]) - rig.q_ref[0]).max()
    err_default = np.abs(np.asarray(rig.run().q[0]) - rig.q_ref[0]).max()
    assert err_soft > 2 * err_default


def test_unstable_settings_return_values_not_errors(rig):
    """Huge stiffness at a coarse physics step diverges; the roll-out still returns."""
    coarse = sim_mjx.make_model(robot.mj_model(rig.spec, timestep=0.05))
    motion = rig.run(model=coarse, kp=1e7 * np.ones(rig.spec.n_joints))
    q = np.asarray(motion.q)
    assert (not np.all(np.isfinite(q))) or np.abs(q).max() > 1e3


def test_site_positions_match_mujoco_c():
    """FK alone (``site_positions``), NAO: the zero posture and random configurations."""
    rig = setup("nao")
    rng = np.random.default_rng(1)
    q = rng.uniform(rig.spec.lower(), rig.spec.upper(), size=(N_STEPS, rig.spec.n_joints))
    q[0] = 0.0
    site = np.asarray(rig.fk(rig.model, q))
    # All joints 0: UpperArm + LowerArm + HandOffsetX forwards, -(ShoulderOffsetY +
    # ElbowOffsetY) to the right, ShoulderOffsetZ up.
    np.testing.assert_allclose(site[0], [0.105 + 0.05595 + 0.05775, -0.098 - 0.015, 0.1], atol=1e-6)
    data = mujoco.MjData(rig.mj)
    for i in range(len(q)):
        data.qpos[:] = q[i]
        mujoco.mj_kinematics(rig.mj, data)
        np.testing.assert_allclose(site[i], data.site_xpos[0], atol=1e-6)
    # The roll-out's sites are this FK at its recorded joint states.
    motion = rig.run()
    np.testing.assert_allclose(motion.site[0], rig.fk(rig.model, motion.q[0]), atol=1e-6)


def test_controls_hold_modes():
    q0 = jnp.array([0.0, 1.0])
    q_ref = jnp.array([[1.0, 1.0], [2.0, 3.0]])
    qd_ref = jnp.zeros_like(q_ref)
    kp, kd = jnp.array([2.0, 2.0]), jnp.array([0.0, 0.0])
    held = sim_mjx.controls(q0, q_ref, qd_ref, kp, kd, 4, interpolate=False)
    np.testing.assert_allclose(held, np.repeat(2 * np.asarray(q_ref)[:, None], 4, axis=1))
    ramp = sim_mjx.controls(q0, q_ref, qd_ref, kp, kd, 4)
    # Step 0 ramps from kp*q0 towards kp*q_ref[0], step 1 from kp*q_ref[0] towards kp*q_ref[1].
    np.testing.assert_allclose(ramp[0, :, 0], [0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(ramp[1, :, 1], [2.0, 3.0, 4.0, 5.0])


def test_bad_substeps():
    rig = setup("scara")
    with pytest.raises(ValueError, match="n_substeps"):
        sim_mjx.rollout(rig.model, rig.q0, rig.q_ref[0], rig.qd_ref[0], rig.kp, rig.kd, 0)


def test_float64_matches_mujoco_c_exactly():
    """Under jax_enable_x64 the same code runs in float64 and agrees with C to round-off."""
    spec = robot.spec("scara")
    with jax.enable_x64(True):
        mj = robot.mj_model(spec, timestep=DT / N_SUBSTEPS)
        model = sim_mjx.make_model(mj)
        kp, kd = robot.gains(spec, spec.kp, "kp"), robot.gains(spec, spec.kd, "kd")
        lo, hi = spec.lower(), spec.upper()
        q0 = lo + 0.3 * (hi - lo)
        n = 10
        q_ref, qd_ref = min_jerk(q0, lo + 0.6 * (hi - lo), n, DT)
        jitted = jax.jit(sim_mjx.rollout, static_argnums=6, compiler_options=OPTIONS)
        motion = jitted(
            model, q0, q_ref, qd_ref, kp, kd, N_SUBSTEPS
        )
        assert motion.q.dtype == jnp.float64
    q, _, site = c_rollout(mj, q0, oracle.pd_controls(q0, q_ref, qd_ref, kp, kd, N_SUBSTEPS))
    np.testing.assert_allclose(motion.q, q, atol=1e-10, rtol=0)
    np.testing.assert_allclose(motion.site, site, atol=1e-10, rtol=0)


def test_an_xla_option_this_xla_does_not_know_is_left_out():
    """jax 0.11's XLA has no ``xla_cpu_use_fusion_emitters``: asking for it there fails every compile."""
    assert programs._knows("xla_cpu_use_fusion_emitters", False)
    assert not programs._knows("xla_cpu_no_such_option_of_tsjax", True)
    assert programs.compiler_options() == sim_mjx.compiler_options()  # this XLA knows it
