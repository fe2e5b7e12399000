"""MuJoCo C roll-out: the robot's PD actuators track a joint reference in MuJoCo's own engine,
called from inside the compiled program.

The same robot as :mod:`.mjx`: the same ``mujoco.MjModel`` (``robot.build``: the file's physics
step and substeps, its force limits, the contacts ``sim.contacts`` keeps), the same PD law (the
actuators' bias ``(0, -kp, -kd)`` and the open-loop command ``u = kp q_ref + (kd + b) qd_ref`` of
``mjx.controls``, first-order hold over the substeps) and the same drawn models (``randomize``:
the factors set on a copy of the model, the delay and the PD law's sensor noise applied to the
open-loop commands by ``dynamics.commands``, exactly as in MJX). Only the engine differs: MuJoCo C
in float64 on the host's cores through ``mujoco.rollout`` (its persistent thread pool, one
``MjData`` per thread) instead of MJX's XLA program: on a CPU the faster engine, and nothing of
the physics is compiled (benchmarks/engines.py measures both).

One roll-out is written for one reference, like :func:`.mjx.track`; the ``jax.pure_callback``
inside it is ``vmap``-ped with ``vmap_method="expand_dims"``, so the runs x roll-outs (x drawn
models) of one update reach MuJoCo C as ONE batch of one call, and the one-program rule (DESIGN
§8), sweeps, seeds and masks are unchanged. The program carries a :class:`Model` handle, traced
like the MJX model (a new model of the same sizes compiles nothing new); its ``token`` names the
host's :class:`Engine` in a registry of this process, one engine per distinct model and thread
count. A program with a host callback cannot be serialised by ``jax.export`` nor kept in JAX's
persistent cache: this backend's programs are traced and compiled in every process (they hold no
MJX, and ``programs.HOST_OPTIONS`` compiles them at -O0).

A diverging roll-out: MuJoCo C resets it to its initial state and goes on; from the reset on its
motion is NaN (:func:`_diverged`), a failed roll-out, as MJX's non-finite one, and MuJoCo's
warnings are neither printed nor logged (:func:`_silent`).

The end-effector site: ``robot.build(cfg, site_sensor=True)`` adds a ``framepos`` sensor of it;
``mujoco.rollout`` records after each physics step the sensors MuJoCo computed at that step's
start, so the site of the state after physics step k is the sensor row of step k + 1 and a
roll-out runs one physics step more than it records (its states are not used).
"""

import contextlib
import copy
import functools
import hashlib
import os
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float, Int
from mujoco import rollout as mj_rollout

from twospace_jax import robot as robot_lib
from twospace_jax.sim import dynamics as dynamics_lib
from twospace_jax.sim import mjx as mjx_sim
from twospace_jax.types import Dynamics, Motion, SimParams, SimSpec

# The drawn factors a C model takes (the gains go into its actuators' bias; the delay and the
# noise act on the open-loop commands).
FACTORS = tuple(dict.fromkeys(name for name, _ in dynamics_lib.SCALED.values()))
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


class Model(NamedTuple):
    """The traced handle of a registered :class:`Engine`: what the program needs of the model (the
    fields named as ``mjx.Model``'s, so that the helpers of :mod:`.mjx` and ``dynamics.draw`` read it)."""

    token: Int[Array, ""]  # the engine's key in this process's registry
    qpos0: Float[Array, "nq"]  # the model's qpos0 (the joints that are not driven start there)
    dof_damping: Float[Array, "nv"]  # the dofs' viscous damping (the driven joints' is fed forward)
    body_mass: Float[Array, "nbody"]  # its size and dtype are what a drawn model's factors take
    geom_friction: Float[Array, "ngeom 3"]
    actuator_forcerange: Float[Array, "nu 2"]
    timestep: Float[Array, ""]  # the physics step [s]

    nbody = property(lambda self: self.body_mass.shape[0])
    nv = property(lambda self: self.dof_damping.shape[0])
    ngeom = property(lambda self: self.geom_friction.shape[0])
    nu = property(lambda self: self.actuator_forcerange.shape[0])


class Engine:
    """A model on the host: its ``mujoco.rollout`` pool, one ``MjData`` per thread, and the copies
    of the model that carry each roll-out's gains and drawn factors (made once, written in place)."""

    def __init__(self, model: mujoco.MjModel, n_threads: int):
        model = copy.copy(model)  # its own: the caller's may change after its digest was taken
        self.model, self.n_threads = model, n_threads
        sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, robot_lib.SITE_SENSOR)
        self.site = int(model.sensor_adr[sensor]) if sensor >= 0 else None  # its address in sensordata
        self.pool = mj_rollout.Rollout(nthread=n_threads if n_threads > 1 else 0)
        self.datas = [mujoco.MjData(model) for _ in range(n_threads)]
        self.state0 = np.zeros(mujoco.mj_stateSize(model, _STATE))
        mujoco.mj_getState(model, mujoco.MjData(model), self.state0, _STATE)  # time 0, qpos0, at rest
        self.copies: list[mujoco.MjModel] = []
        self.lock = threading.Lock()  # one caller at a time: the pool and the copies are shared

    def models(self, kp: np.ndarray, kd: np.ndarray, factors: dict[str, np.ndarray]) -> list[mujoco.MjModel]:
        """[B] copies of the model with the roll-outs' gains kp, kd [B, nu] in the actuators' bias
        and the drawn factors ({name: [B, n]}) applied as ``dynamics.apply`` applies them in MJX."""
        while len(self.copies) < len(kp):
            self.copies.append(copy.copy(self.model))
        out = self.copies[:len(kp)]
        for b, m in enumerate(out):
            m.actuator_biasprm[:, 1], m.actuator_biasprm[:, 2] = -kp[b], -kd[b]
            drawn = dynamics_lib.scaled(self.model, Dynamics(**{name: f[b] for name, f in factors.items()}))
            for field in dynamics_lib.SCALED:  # every field, so that no earlier call's draw stays
                getattr(m, field)[...] = drawn.get(field, getattr(self.model, field))
        return out

    def run(self, qpos, u, kp, kd, factors: dict[str, np.ndarray], n_substeps: int):
        """Roll out B references from rest: qpos [B, nq] initial positions, u [B, N * S, nu] the
        actuators' commands, kp and kd [B, nu], factors {name: [B, n]}.

        Returns qpos [B, N, nq] and qvel [B, N, nv] after each DMP step's S physics steps, and the
        site [B, N, 3] at those states (zeros without a site sensor), all float64; NaN from where
        the roll-out diverged on (see :func:`_diverged`)."""
        m = self.model
        n_phys = u.shape[1]
        state = np.repeat(self.state0[None], len(u), axis=0)
        state[:, 1:1 + m.nq] = qpos  # FULLPHYSICS: time, qpos, qvel, act, ...
        control = np.concatenate([u, u[:, -1:]], axis=1)  # one step more: its sensors are the last state's
        shared = not factors and (kp == kp[:1]).all() and (kd == kd[:1]).all()
        with self.lock, _silent():
            models = self.models(kp[:1], kd[:1], {}) * len(u) if shared else self.models(kp, kd, factors)
            states, sensors = self.pool.rollout(models, self.datas, state, control)
        bad = _diverged(states[..., 0], m.opt.timestep)
        rows = np.arange(n_substeps - 1, n_phys, n_substeps)
        recorded = np.where(bad[:, rows, None], np.nan, states[:, rows])
        site = (np.zeros(recorded.shape[:2] + (3,)) if self.site is None
                else np.where(bad[:, rows + 1, None], np.nan, sensors[:, rows + 1, self.site:self.site + 3]))
        return recorded[..., 1:1 + m.nq], recorded[..., 1 + m.nq:1 + m.nq + m.nv], site


def _diverged(time: np.ndarray, timestep: float) -> np.ndarray:
    """[B, T] whether each roll-out had diverged by each physics step: MuJoCo C resets a diverging
    simulation (a non-finite or huge qpos, qvel or qacc) to its initial state, time 0, and goes on;
    a finite motion from qpos0 would be scored as a good roll-out, so from the reset on it is NaN,
    a failed roll-out, as MJX's non-finite one. ``time`` [B, T]: the recorded states' times."""
    expected = timestep * np.arange(1, time.shape[1] + 1)
    return np.cumsum(np.abs(time - expected) > 0.5 * timestep, axis=1) > 0


@contextlib.contextmanager
def _silent():
    """MuJoCo C's warnings (a diverging roll-out's "Nan, Inf or huge value in QACC") neither printed
    nor logged to MUJOCO_LOG.TXT: the run counts failed roll-outs itself. The handler is MuJoCo's one
    global hook; MuJoCo's own is back afterwards."""
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(None)


_ENGINES: dict[int, Engine] = {}
_TOKENS: dict[tuple[str, int], int] = {}  # (the model's digest, threads) -> its engine's token


def n_threads(value: int = 0) -> int:
    """The thread count of ``sim.threads`` (0: every core this process may run on)."""
    if value > 0:
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def make_model(mj_model: mujoco.MjModel, site: str = "", threads: int = 0) -> Model:
    """Register ``mj_model`` and return its traced handle. Built by ``robot.build(cfg,
    site_sensor=True)``, the model records the end-effector site (``site``: its name, for MJX's
    signature; the sensor is what counts) on ``threads`` threads (0: every core, see :func:`n_threads`)."""
    del site
    key = (_digest(mj_model), n_threads(threads))
    if key not in _TOKENS:  # an equal model (a sweep's, a replay's, a test's) shares its engine
        _TOKENS[key] = len(_TOKENS) + 1
        _ENGINES[_TOKENS[key]] = Engine(mj_model, key[1])
    token = _TOKENS[key]
    dtype = jnp.zeros(()).dtype
    arrays = {name: jnp.asarray(getattr(mj_model, name), dtype)
              for name in ("qpos0", "dof_damping", "body_mass", "geom_friction", "actuator_forcerange")}
    return Model(token=jnp.asarray(token, jnp.int32), timestep=jnp.asarray(mj_model.opt.timestep, dtype), **arrays)


def _digest(mj_model: mujoco.MjModel) -> str:
    """The model's content, as MuJoCo saves it (every field, the gains and the physics step too)."""
    buffer = np.empty(mujoco.mj_sizeModel(mj_model), np.uint8)
    mujoco.mj_saveModel(mj_model, None, buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def _simulate(n_substeps: int, names: tuple[str, ...], dtype, token, qpos, u, kp, kd, *factors):
    """The host side of one batched call: the arguments' leading batch axes broadcast together
    (``expand_dims`` gave an argument size 1 on the axes it is not batched on: a drawn mass is
    batched over models where the commands need not be); the motion in ``dtype``."""
    token, qpos, u, kp, kd, *factors = (np.asarray(x) for x in (token, qpos, u, kp, kd, *factors))
    lead = np.broadcast_shapes(u.shape[:-3], qpos.shape[:-1], kp.shape[:-1], kd.shape[:-1],
                               *(f.shape[:-1] for f in factors))

    def flat(x, tail: int):  # [*lead, *tail dims] -> [B, *tail dims]
        dims = x.shape[x.ndim - tail:]
        return np.broadcast_to(x, lead + dims).reshape(-1, *dims)

    eng = _ENGINES[int(token.flat[0])]
    n_steps = u.shape[-3]
    q, qd, site = eng.run(flat(qpos, 1), flat(u, 3).reshape(-1, n_steps * n_substeps, u.shape[-1]),
                          flat(kp, 1), flat(kd, 1), {n: flat(f, 1) for n, f in zip(names, factors)}, n_substeps)
    return tuple(x.reshape(lead + x.shape[1:]).astype(dtype) for x in (q, qd, site))


def rollout(model: Model, spec: SimSpec, q0, q_ref, qd_ref, kp, kd, dynamics: Dynamics | None) -> Motion:
    """Track (q_ref, qd_ref) [N, J] from rest at q0 [J] with PD actuators in MuJoCo C: the motion
    of :func:`.mjx.rollout` for the same arguments (``dynamics``: a drawn model, or None)."""
    dtype = q_ref.dtype
    kp, kd = (jnp.broadcast_to(jnp.asarray(g, dtype), q0.shape) for g in (kp, kd))
    if dynamics is not None:  # the drawn gains: the PD law's feedback and reference term alike
        kp, kd = (g if f is None else g * f for g, f in ((kp, dynamics.kp), (kd, dynamics.kd)))
    damping = mjx_sim.joint_damping(model, spec.dof_index).astype(dtype)
    u = mjx_sim.controls(q0, q_ref, qd_ref, kp, kd, spec.n_substeps, damping=damping)
    if dynamics is not None:
        u = dynamics_lib.commands(u, kp * q0, kp, kd, dynamics, spec.delay_max)
    names = tuple(n for n in FACTORS if dynamics is not None and getattr(dynamics, n) is not None)
    n_steps = q_ref.shape[0]
    shapes = tuple(jax.ShapeDtypeStruct((n_steps, n), dtype) for n in (model.qpos0.shape[0], model.nv, 3))
    qpos, qvel, site = jax.pure_callback(
        functools.partial(_simulate, spec.n_substeps, names, np.dtype(dtype)), shapes, model.token,
        mjx_sim.configuration(model, q0, spec.qpos_index), u, kp, kd, *(getattr(dynamics, n) for n in names),
        vmap_method="expand_dims")
    q, qd = mjx_sim.pick(qpos, spec.qpos_index), mjx_sim.pick(qvel, spec.dof_index)
    return Motion(q=q, qd=qd, qdd=mjx_sim.acceleration(qd, model.timestep.astype(dtype) * spec.n_substeps), site=site)


def track(spec: SimSpec, params: SimParams, model: Model, trajectory, start, sites: bool = True) -> Motion:
    """The learned joints' motion when the robot's PD actuators track a ``dmp.Trajectory`` [N, D]
    from rest at ``start`` [D] in MuJoCo C: :func:`.mjx.track` on the other engine."""
    del sites
    q0, q_ref, qd_ref = mjx_sim.references(spec, params, trajectory, start)
    motion = rollout(model, spec, q0, q_ref, qd_ref, params.kp, params.kd, params.dynamics)
    return mjx_sim.learned(spec, motion)
