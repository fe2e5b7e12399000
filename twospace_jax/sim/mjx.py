"""MJX roll-out: the robot's PD actuators track a joint reference in MuJoCo MJX.

One roll-out is written for one reference and ``vmap``-ped and jitted by the caller::

    batched = jax.vmap(rollout, in_axes=(None, None, 0, 0, None, None, None))
    run = jit(batched, static_argnums=6, compiler_options=compiler_options())
    motion = run(model, q0, q_ref, qd_ref, kp, kd, n_substeps)  # fields [R, N, ...]

The model is an argument (never a closure) and the PD gains are traced arrays, so neither a new
model nor a gain sweep recompiles; only ``n_substeps`` and the shapes are static.

Timing: DMP step n (n = 0..N-1) spans ``n_substeps`` physics steps of ``model.opt.timestep``, so
``dt = n_substeps * model.opt.timestep``; state n is recorded after them, at t_{n+1}, the time of
the DMP's own state n. Within the step the control follows the reference by a first-order hold
(default; tracking error ~1e-3 rad on the NAO task) or holds reference n (zero-order hold: the
setpoint then runs up to one DMP step ahead and the robot leads by ~dt/2 times its speed, ~0.03
rad), see :func:`controls`. PD gains are applied through the actuator bias, see ``_with_gains``.
"""

from __future__ import annotations  # annotations name mjx.Model without loading MJX

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

from twospace_jax.mjx_modules import collision_driver, mjx

from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError
from twospace_jax.sim import dynamics as dynamics_lib
from twospace_jax.types import Dynamics, Motion, SimParams, SimSpec


# More geom pairs than this are refused before compiling: MJX's JAX collision code runs every
# pair at every physics step of every roll-out (no broad phase), vmapped per group of equal geom
# types. Compile time and memory hardly grow with capsule-box pairs (8 s / 0.62 GB at 16 pairs,
# 16 s / 0.68 GB at 1,024; gymnasium-robotics' Franka kitchen, 3,736 candidate pairs with meshes,
# grew past 12 GB); the time per update grows with each pair's price (PAIR_US, MESH_PAIR_US).
MAX_CONTACT_PAIRS = 256

# What MJX's collision costs, by the kind of pair: µs per geom pair, physics step and roll-out on
# the 2-core CPU (10 roll-outs batched, float32), measured by benchmarks/contact_pairs.py
# (benchmarks/results/contact_pairs.md): that row's step less the pair-free one, over its pairs.
PAIR_US = {
    "plane-sphere": 1.3, "capsule-plane": 0.99, "box-plane": 3.78, "ellipsoid-plane": 1.8, "cylinder-plane": 4.25,
    "sphere-sphere": 5.74, "capsule-sphere": 15.78, "cylinder-sphere": 24.29, "ellipsoid-sphere": 16.7,
    "box-sphere": 3.77, "capsule-capsule": 1.0, "box-capsule": 7.26, "capsule-ellipsoid": 17.31,
    "capsule-cylinder": 26.5, "ellipsoid-ellipsoid": 24.74, "cylinder-ellipsoid": 14.06, "cylinder-cylinder": 27.81,
    "box-box": 13.82,
}
# A mesh's price grows with its convex hull (MJX collides hulls: mesh-mesh tests every edge of one
# against every edge of the other, about V^2.4 here): µs by hull vertices, of the mesh or, mesh-mesh,
# of each hull.
MESH_PAIR_US = {
    "mesh-plane": {16: 7.77, 128: 10.38},
    "mesh-sphere": {16: 2.31, 128: 8.38},
    "capsule-mesh": {16: 8.64, 128: 48.03},
    "box-mesh": {16: 54.93, 128: 393.59},
    "mesh-mesh": {8: 41.8, 16: 187.27, 32: 1123.78, 64: 6890.68, 128: 32349.48},
}
# The pair-free step a run's pairs are weighed against: µs per physics step and roll-out of a
# chain of n hinges, contacts disabled (same benchmark), by degrees of freedom.
STEP_US = {1: 3.36, 6: 15.65, 12: 46.77}
# Kept pairs that cost more than this many pair-free steps are said before compiling, with the
# dearest pairs and the ways out: an update then takes about that many times as long as without.
COST_BOUND = 10.0


def compiler_options() -> dict[str, bool]:
    """XLA options for jitting MJX roll-outs on the default backend: pass to ``jax.jit``.

    On CPU, XLA's new fusion emitters duplicate MJX's long chains of tiny quaternion ops into huge
    fused kernels: measured here (jax 0.10.2, 2 cores), batched ``mjx.kinematics`` ran 120x and a
    whole batched roll-out 35x slower than with the classic emitters, and compiled slower too.
    ``jit(f, compiler_options=compiler_options())`` (or the environment variable
    ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``) turns them off. Other backends: no options
    (and ``programs.compiler_options`` leaves out what this XLA does not know).
    """
    if jax.default_backend() == "cpu":
        return {"xla_cpu_use_fusion_emitters": False}
    return {}


def make_model(mj_model: mujoco.MjModel) -> mjx.Model:
    """Put a model built by :func:`twospace_jax.robot.mj_model` on the default device.

    The JAX implementation is chosen explicitly: it is the one that ``vmap``s over roll-outs with
    traced gains, on CPU and GPU alike (MJX-Warp batches differently and is not differentiable).
    What MJX cannot simulate is a ConfigError naming the feature (and the geoms of a pair it
    cannot collide), raised before anything is compiled.
    """
    check_collisions(mj_model)
    try:
        return mjx.put_model(mj_model, impl="jax")
    except NotImplementedError as err:
        raise ConfigError(f"robot: MJX cannot simulate this model: {' '.join(str(err).split())}") from None


def check_collisions(mj_model: mujoco.MjModel) -> None:
    """ConfigError when MJX would check more than :data:`MAX_CONTACT_PAIRS` geom pairs (with the
    count by geom types and their price, :func:`pair_price`), or naming the first pair of geoms
    that may touch and that MJX has no collision function for (``mjx.put_model`` would only name
    their types)."""
    pairs = contact_pairs(mj_model)
    if pairs["total"] > MAX_CONTACT_PAIRS:
        kinds = ", ".join(f"{k} {n}" for k, n in list(pairs.items())[1:])
        price = pair_price(mj_model)
        raise ConfigError(f"sim.contacts: MJX would check {pairs['total']} geom pairs at every physics step ({kinds}), "
                          f"more than the {MAX_CONTACT_PAIRS} allowed: they cost every roll-out about "
                          f"{format_us(price['pairs_us'])} a physics step (2-core CPU, {times(price['ratio'])} the pair-free "
                          f"step of {format_us(price['step_us'])}); exclude pairs (contype/conaffinity, <exclude body1 "
                          "body2>) or set sim.contacts: task or off")
    for g1, g2, _ in collision_driver.geom_pairs(mj_model):
        types = mj_model.geom_type[[g1, g2]]
        if not collision_driver.has_collision_fn(*types):
            a, b = (f"geom {_name(mj_model, g)!r} ({mujoco.mjtGeom(t).name[len('mjGEOM_'):].lower()}, "
                    f"body {mj_model.body(mj_model.geom_bodyid[g]).name!r})" for g, t in zip((g1, g2), types))
            raise ConfigError(f"robot: MJX cannot collide {a} with {b}; change a geom's type, exclude the pair "
                              "(contype/conaffinity, <exclude>) or set sim.contacts: off")


def _kind(mj_model: mujoco.MjModel, g1: int, g2: int) -> str:
    return "-".join(sorted(mujoco.mjtGeom(t).name[len("mjGEOM_"):].lower() for t in mj_model.geom_type[[g1, g2]]))


def contact_pairs(mj_model: mujoco.MjModel) -> dict:
    """The geom pairs MJX checks at every physics step, counted by geom types: ``{"total": n,
    "capsule-plane": k, ...}`` (mesh pairs are what makes MJX slow to compile and to step)."""
    counts: dict[str, int] = {}
    for g1, g2, _ in collision_driver.geom_pairs(mj_model):
        kind = _kind(mj_model, g1, g2)
        counts[kind] = counts.get(kind, 0) + 1
    return {"total": sum(counts.values()), **dict(sorted(counts.items(), key=lambda kv: -kv[1]))}


def hull_vertices(mj_model: mujoco.MjModel, geom: int) -> int:
    """The vertices of a mesh geom's convex hull, the shape MuJoCo and MJX collide (the mesh's own
    vertices where MuJoCo kept no hull)."""
    mesh = int(mj_model.geom_dataid[geom])
    adr = int(mj_model.mesh_graphadr[mesh])
    return int(mj_model.mesh_graph[adr]) if adr >= 0 else int(mj_model.mesh_vertnum[mesh])


def _interpolated(table: dict[int, float], x: float) -> float:
    """``table`` (x -> µs) at ``x``, piecewise linear in log-log, extrapolated along its end segments."""
    xs, ys = np.log(list(table)), np.log(np.maximum(list(table.values()), 1e-3))
    i = int(np.clip(np.searchsorted(xs, np.log(x)), 1, len(xs) - 1))
    slope = (ys[i] - ys[i - 1]) / (xs[i] - xs[i - 1])
    return float(np.exp(ys[i - 1] + slope * (np.log(x) - xs[i - 1])))


def pair_us(mj_model: mujoco.MjModel, g1: int, g2: int) -> float:
    """One geom pair's price, µs per physics step and roll-out (:data:`PAIR_US`; a mesh's by its hull,
    :data:`MESH_PAIR_US`, mesh-mesh at the geometric mean of the two hulls; a kind not measured, a
    height field's, at the dearest primitive pair's)."""
    kind = _kind(mj_model, g1, g2)
    if kind in MESH_PAIR_US:
        meshes = [hull_vertices(mj_model, g) for g in (g1, g2)
                  if mj_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        return _interpolated(MESH_PAIR_US[kind], math.prod(meshes) ** (1 / len(meshes)))
    return PAIR_US.get(kind, max(PAIR_US.values()))


def step_us(mj_model: mujoco.MjModel) -> float:
    """The pair-free physics step's price, µs per roll-out: :data:`STEP_US` at the model's dofs."""
    return _interpolated(STEP_US, max(1, mj_model.nv))


def pair_price(mj_model: mujoco.MjModel) -> dict:
    """What the geom pairs MJX checks cost, priced by their kinds (2-core CPU): ``{"pairs_us": total
    µs per physics step and roll-out, "step_us": the pair-free step's (:func:`step_us`), "ratio":
    pairs_us / step_us, "dearest": ["'geom'-'geom' (kind, hulls a x b) µs", ...] the five dearest}``."""
    priced = []
    for g1, g2, _ in collision_driver.geom_pairs(mj_model):
        hulls = [str(hull_vertices(mj_model, g)) for g in (g1, g2) if mj_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        what = _kind(mj_model, g1, g2) + (f", hull{'s' * (len(hulls) > 1)} {' x '.join(hulls)}" if hulls else "")
        priced.append((pair_us(mj_model, g1, g2), f"{_name(mj_model, g1)!r}-{_name(mj_model, g2)!r} ({what})"))
    priced.sort(key=lambda p: -p[0])
    total, step = sum(us for us, _ in priced), step_us(mj_model)
    return {"pairs_us": total, "step_us": step, "ratio": total / step,
            "dearest": [f"{name} {format_us(us)}" for us, name in priced[:5]]}


def cost_note(mj_model: mujoco.MjModel) -> str | None:
    """None, or, where the pairs MJX checks cost more than :data:`COST_BOUND` pair-free steps, what
    they cost, the dearest pairs and the ways out (said before compiling)."""
    price = pair_price(mj_model)
    if price["ratio"] <= COST_BOUND:
        return None
    n = len(list(collision_driver.geom_pairs(mj_model)))
    return (f"sim.contacts: the {n} geom pair(s) MJX checks cost about {format_us(price['pairs_us'])} a physics step and "
            f"roll-out (2-core CPU), {times(price['ratio'])} the pair-free step of {format_us(price['step_us'])} (more "
            f"than {COST_BOUND:g}x): an update takes about {times(price['ratio'] + 1)} as long as with sim.contacts: off; "
            f"dearest: {'; '.join(price['dearest'])}. Cap the meshes' hulls (sim.mesh_hull), exclude pairs "
            "(contype/conaffinity, <exclude body1 body2>) or set sim.contacts: task or off")


def format_us(us: float) -> str:
    """µs as ``'12.3 µs'``, from 1,000 ``'4.56 ms'``, from 10^6 ``'1.2 s'``."""
    return f"{us / 1e6:,.3g} s" if us >= 1e6 else f"{us / 1e3:.3g} ms" if us >= 1e3 else f"{us:.3g} µs"


def times(ratio: float) -> str:
    """A ratio as ``'7.3x'`` or, from 100, ``'1,234x'``."""
    return f"{ratio:,.0f}x" if ratio >= 100 else f"{ratio:.2g}x"


def _name(mj_model: mujoco.MjModel, geom: int) -> str:
    return mj_model.geom(geom).name or f"#{geom}"


def _site_id(model: mjx.Model, name: str = "ee") -> int:
    site = mjx.name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if site is None or site < 0:
        raise ValueError(f"model has no site named {name!r}")
    return int(site)


def _with_gains(model: mjx.Model, kp: Array, kd: Array) -> mjx.Model:
    """The model with actuator bias (0, -kp, -kd): force = ctrl - kp q - kd qd.

    The bias (not a force computed by hand) carries kd, so the implicitfast integrator treats the
    damping implicitly: that is what keeps stiff gains stable at a coarse physics step.
    """
    bias = model.actuator_biasprm
    bias = bias.at[:, 1].set(-kp).at[:, 2].set(-kd)
    return model.replace(actuator_biasprm=bias)


def controls(
    q0: Float[Array, "joints"],
    q_ref: Float[Array, "steps joints"],
    qd_ref: Float[Array, "steps joints"],
    kp: Float[Array, "*joints"],
    kd: Float[Array, "*joints"],
    n_substeps: int,
    interpolate: bool = True,
    damping: Float[Array, "*joints"] | float = 0.0,
) -> Float[Array, "steps substeps joints"]:
    """Actuator controls ``u = kp q_ref + (kd + damping) qd_ref`` for every physics step: [N, n_substeps, J].

    ``damping`` [J] is the driven joints' own viscous damping (the file's ``joint/damping``): its
    force ``-damping qd`` is fed forward along the reference, so the joint force is
    ``kp (q_ref - q) + kd (qd_ref - qd) + damping qd_ref`` and a robot whose joints are damped far
    more than its PD gains (a Franka's 100 N m s/rad against kd ~ 10) tracks the reference instead
    of lagging it by (kd + damping) / kp seconds. The loop's poles (and its stability) are
    unchanged: the term does not depend on the state. 0 (every shipped robot) leaves u as it was.

    ``interpolate=True`` (first-order hold): the reference is a piecewise-linear signal through
    (t_0, q0 at rest), (t_1, reference 0), ..., and physics step k of DMP step n uses its value at
    the step's start time t_n + k h, the time of the state the PD law sees (MuJoCo computes the
    force from the state at the start of the step). ``interpolate=False`` (zero-order hold):
    reference n is held for all substeps of DMP step n; the setpoint is then up to one DMP step
    ahead of the robot, which leads by about dt/2 times the joint speed.
    """
    q_ref = jnp.asarray(q_ref)
    u = robot_lib.pd_control(kp, kd + jnp.asarray(damping, q_ref.dtype), q_ref, jnp.asarray(qd_ref, q_ref.dtype))
    if not interpolate:
        return jnp.broadcast_to(u[:, None], (u.shape[0], n_substeps, u.shape[1]))
    u_prev = jnp.concatenate([(kp * jnp.asarray(q0, q_ref.dtype))[None], u[:-1]], axis=0)
    frac = jnp.arange(n_substeps, dtype=q_ref.dtype) / n_substeps
    return u_prev[:, None] + frac[None, :, None] * (u - u_prev)[:, None]


def rollout(
    model: mjx.Model,
    q0: Float[Array, "joints"],
    q_ref: Float[Array, "steps joints"],
    qd_ref: Float[Array, "steps joints"],
    kp: Float[Array, "*joints"],
    kd: Float[Array, "*joints"],
    n_substeps: int,
    interpolate: bool = True,
    qpos_index: tuple[int, ...] = (),
    dof_index: tuple[int, ...] = (),
    site: str = "ee",
    dynamics: Dynamics | None = None,
    delay_max: int = 0,
) -> Motion:
    """Track (q_ref, qd_ref) from rest at q0 with PD actuators; return the simulated motion.

    Args:
      model: from :func:`make_model`; J joints are actuated, actuator i drives joint i.
      q0: [J] initial joint positions (velocities start at 0; the rest of qpos at qpos0).
      q_ref, qd_ref: [N, J] position and velocity references at t_1..t_N, already clipped to
        the joint ranges by the caller (the shipped models have no joint-limit constraints).
      kp, kd: scalar or [J] PD gains (traced: a gain sweep does not recompile).
      n_substeps: physics steps per reference step (static).
      interpolate: first-order (default) or zero-order hold of the reference over the
        substeps (static), see :func:`controls`.
      qpos_index, dof_index: the joints' qpos / qvel addresses (static; empty: joint i is qpos
        i and qvel i, the shipped robots); site: the end-effector site's name (static).
      dynamics, delay_max: a drawn model (``randomize``; None: the file's), see :func:`_drawn` and
        ``dynamics.commands`` (a delay line of ``delay_max`` physics steps, static); the PD law
        feeds the file's damping b forward, the value the controller believes in.

    Returns:
      Motion with q, qd, qdd: [N, J] for all J joints and site: [N, 3], the world position of
      ``site``, recorded after the n_substeps physics steps of DMP step n.
      ``qdd_n = (qd_n - qd_{n-1}) / dt`` with ``qd_{-1} = 0``. A diverging simulation is not an
      error: it shows up as huge or non-finite values for the cost to reject.
    """
    if n_substeps < 1:
        raise ValueError(f"n_substeps must be >= 1, got {n_substeps}")
    data = mjx.make_data(model)
    dtype = data.qpos.dtype  # float64 under jax_enable_x64, else float32
    n_joints = model.nu
    kp, kd = (jnp.broadcast_to(jnp.asarray(gain, dtype), (n_joints,)) for gain in (kp, kd))
    damping = joint_damping(model, dof_index)  # the controller's belief: the file's damping
    nominal = model  # kinematics (the site) depends on neither the gains nor a drawn model
    model, kp, kd, extra = _drawn(_with_gains(model, kp, kd), kp, kd, dynamics)
    q0 = jnp.asarray(q0, dtype)
    u = controls(q0, jnp.asarray(q_ref, dtype), qd_ref, kp, kd, n_substeps, interpolate, damping=damping)
    u = u if dynamics is None else dynamics_lib.commands(u, kp * q0, kp, kd, dynamics, delay_max)
    data = data.replace(qpos=configuration(model, q0, qpos_index), qvel=jnp.zeros_like(data.qvel))
    joints = jnp.asarray(qpos_index) if qpos_index else jnp.arange(n_joints)
    dofs = jnp.asarray(dof_index) if dof_index else jnp.arange(n_joints)

    def substep(d, u_k):
        if extra is not None:  # the drawn gains' change acts through the control (see _drawn)
            u_k = u_k - (extra[0] * d.qpos[joints] + extra[1] * d.qvel[dofs])
        return mjx.step(model, d.replace(ctrl=u_k)), None

    def ref_step(d, u_n):
        d, _ = jax.lax.scan(substep, d, u_n)
        # Keep only what the cost needs, never the whole Data per step.
        return d, (d.qpos, d.qvel)

    _, (qpos, qvel) = jax.lax.scan(ref_step, data, u)
    q, qd = pick(qpos, qpos_index), pick(qvel, dof_index)
    qdd = acceleration(qd, model.opt.timestep * n_substeps)
    # d.site_xpos after a step belongs to the state *before* it, so recompute at the recorded q:
    # one batched kinematics pass over N, cheap next to N * n_substeps dynamics steps.
    return Motion(q=q, qd=qd, qdd=qdd, site=site_positions(nominal, qpos, site))


def _drawn(model: mjx.Model, kp, kd, dynamics: Dynamics | None):
    """(model, kp, kd, extra) of a drawn model (``randomize``): the factors applied to the model
    (:func:`.dynamics.apply`) and to the PD gains (the feedback and the reference term of the PD
    law: force = f_kp kp (q_ref - q) + f_kd kd (qd_ref - qd) + b qd_ref), and ``extra``, the gains'
    change from the file's (None where the gains are not drawn). ``extra`` acts through the
    control, not the actuator's bias: a per-roll-out bias is another XLA program that rounds
    differently (so that share of kd is explicit in the integrator)."""
    if dynamics is None:
        return model, kp, kd, None
    if dynamics.kp is None and dynamics.kd is None:
        return dynamics_lib.apply(model, dynamics), kp, kd, None
    f_kp, f_kd = (1.0 if f is None else f for f in (dynamics.kp, dynamics.kd))
    return dynamics_lib.apply(model, dynamics), kp * f_kp, kd * f_kd, (kp * (f_kp - 1), kd * (f_kd - 1))


def acceleration(qd: Float[Array, "steps joints"], dt) -> Float[Array, "steps joints"]:
    """qdd_n = (qd_n - qd_{n-1}) / dt with qd_{-1} = 0 (the movement starts at rest)."""
    qd_prev = jnp.concatenate([jnp.zeros_like(qd[:1]), qd[:-1]], axis=0)
    return (qd - qd_prev) / dt


def joint_damping(model, dof_index: tuple[int, ...] = ()) -> Float[Array, "joints"]:
    """[J] the driven joints' own viscous damping (``dof_damping`` at ``dof_index``; no addresses:
    the first ``nu`` dofs, the shipped robots), fed forward by :func:`controls`."""
    damping = jnp.asarray(model.dof_damping)
    return damping[jnp.asarray(dof_index)] if dof_index else damping[: model.nu]


def configuration(model: mjx.Model, joints: Float[Array, "... joints"], qpos_index: tuple[int, ...]):
    """The whole qpos [..., nq] for the robot's joint values [..., J]: ``model.qpos0`` with the
    joints at their addresses (no addresses: the joint vector is qpos, as in the shipped robots)."""
    if not qpos_index:
        return joints
    qpos0 = jnp.asarray(model.qpos0, joints.dtype)
    return jnp.broadcast_to(qpos0, joints.shape[:-1] + qpos0.shape).at[..., jnp.asarray(qpos_index)].set(joints)


def pick(values: Float[Array, "steps n"], index: tuple[int, ...]) -> Float[Array, "steps joints"]:
    """The joints' columns of recorded qpos or qvel (no addresses: all of them)."""
    return values[:, jnp.asarray(index)] if index else values


def site_positions(
    model: mjx.Model, q: Float[Array, "steps nq"], site: str = "ee"
) -> Float[Array, "steps 3"]:
    """World position of ``site`` at each configuration qpos (forward kinematics only); zeros
    for no site (``''``: a user's robot without one, in a joint-space task)."""
    if not site:
        return jnp.zeros(q.shape[:-1] + (3,), q.dtype)
    site_id = _site_id(model, site)
    data = mjx.make_data(model)
    q = jnp.asarray(q, data.qpos.dtype)

    def one(qpos):
        return mjx.kinematics(model, data.replace(qpos=qpos)).site_xpos[site_id]

    return jax.vmap(one)(q)


def full_joints(spec: SimSpec, learned: Float[Array, "... dofs"], fill=0.0) -> Float[Array, "... joints"]:
    """Learned-joint values [..., D] -> all robot joints [..., J]; the other joints are held at
    ``fill`` (a number or [J] values, e.g. ``SimParams.hold``)."""
    out = jnp.broadcast_to(jnp.asarray(fill, learned.dtype), learned.shape[:-1] + (spec.n_joints,))
    return out.at[..., jnp.asarray(spec.joint_index)].set(learned)


def references(spec: SimSpec, params: SimParams, trajectory, start):
    """(q0 [J], q_ref [N, J], qd_ref [N, J]) of all robot joints for a ``dmp.Trajectory`` [N, D] of
    the learned ones from rest at ``start`` [D]: the reference clipped to the joint ranges, the
    other joints held at ``params.hold``."""
    lo, hi = (jnp.asarray(r, trajectory.x.dtype) for r in zip(*spec.ranges))
    q_ref = full_joints(spec, jnp.clip(trajectory.x, lo, hi), params.hold)
    qd_ref = full_joints(spec, trajectory.xd, fill=0.0)
    q0 = full_joints(spec, start[None], params.hold)[0]
    return q0, q_ref, qd_ref


def learned(spec: SimSpec, motion: Motion) -> Motion:
    """The learned joints' columns of a motion of all robot joints (the site as it is)."""
    idx = jnp.asarray(spec.joint_index)
    return Motion(motion.q[:, idx], motion.qd[:, idx], motion.qdd[:, idx], motion.site)


def track(spec: SimSpec, params: SimParams, model: mjx.Model, trajectory, start, sites: bool = True) -> Motion:
    """The learned joints' motion when the robot's PD actuators track a ``dmp.Trajectory`` [N, D]
    from rest at ``start`` [D] (:func:`references`); ``params.dynamics`` (a drawn model, or None)
    changes the model. The end-effector site is always recorded (``sites`` is moot)."""
    del sites
    q0, q_ref, qd_ref = references(spec, params, trajectory, start)
    motion = rollout(model, q0, q_ref, qd_ref, params.kp, params.kd, spec.n_substeps,
                     qpos_index=spec.qpos_index, dof_index=spec.dof_index, site=spec.site,
                     dynamics=params.dynamics, delay_max=spec.delay_max)
    return learned(spec, motion)
