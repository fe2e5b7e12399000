"""Which contacts of a user's model are simulated (``sim.contacts``). Host code (MuJoCo C, MjSpec).

MJX has no broad phase: it runs every candidate geom pair at every physics step of every roll-out
(1 µs for a capsule against a plane to a second for two meshes of hundreds of hull vertices, on a
2-core CPU: ``sim.mjx.PAIR_US``, ``benchmarks/contact_pairs.py``), so a robot in a furnished scene is
slow to step and, with mesh pairs, to compile (gymnasium-robotics' Franka kitchen: 3,736 pairs; with
all of them, its compile grew past 12 GB). The default, ``task``, keeps the contacts the task can
make and drops the rest:

* the robot's self-collisions go (pairs of two of its bodies: those its PD joints move and its
  fixed base, :func:`robot_bodies`), as with ``robot``;
* a robot body whose colliding geoms include primitives (sphere, capsule, box, ...) stops
  colliding with its meshes: the primitives are its collision model, the meshes its picture;
* a geom of the robot and one of the environment are kept as a pair only where some sampled
  configuration of the task's envelope (:func:`twospace_jax.robot.envelope`: the learned joints
  over the task's points plus a margin, the held joints at ``task.hold``) brings them within
  :data:`MARGIN` of each other (MuJoCo C's own collision detection, all its filters included);
* two environment geoms are kept where they are within :data:`MARGIN` at rest (a kettle on a
  stove, a door in its frame), and every pair of an environment body that can move (has a joint)
  and that the robot may touch (its contacts matter once it is pushed).

An environment body out of the robot's reach with a kept pair that MJX has no collision function
for (a cylinder standing on a box) stops colliding altogether, and it is said: with half its
support missing it would sink into what it stands on (MJX turns such deep penetrations into NaN),
and it cannot touch the robot. Within the robot's reach, the pair is refused before compiling.

What is dropped is dropped in MuJoCo's own terms: a geom in no kept pair stops colliding
(``contype = conaffinity = 0``; it is still drawn), and a body pair left with no kept geom pair is
excluded (``<exclude body1 body2>``), so whatever is kept collides exactly as MuJoCo would collide
it; a body pair with one kept geom pair keeps the others between them. The choice is checked
afterwards: :func:`touched` lists the dropped body pairs that a played-back movement did touch (the
run then warns and says to use ``sim.contacts: robot``).
"""

import copy
import itertools

import mujoco
import numpy as np

from twospace_jax.mjx_modules import collision_driver

MARGIN = 0.05  # m: geom pairs that come this close in the task's envelope (or at rest) are kept
N_SAMPLES = 2048  # configurations sampled from the envelope
PRIMITIVES = tuple(int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                    mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_CYLINDER,
                                    mujoco.mjtGeom.mjGEOM_BOX))


def name_bodies(s: mujoco.MjSpec) -> None:
    """Give every unnamed body and geom a name (an ``<exclude>`` names its bodies)."""
    for i, body in enumerate(list(s.bodies)[1:], 1):
        body.name = body.name or f"tsjax_body{i}"
    for i, geom in enumerate(s.geoms):
        geom.name = geom.name or f"tsjax_geom{i}"


def robot_bodies(s: mujoco.MjSpec, joints) -> list:
    """The robot, as opposed to its environment: its kinematic tree, the bodies moved by one of the
    PD ``joints`` (names) and its fixed base. The base is the world's child on the path to those
    joints when it has no joint of its own, with the jointless bodies below it on that path (a
    mount, a pedestal, the arm's link 0) and every jointless body hanging from them: the parts
    welded to it. A body of the scene off that path (a table the arm stands beside, the floor, a
    drawer) stays the environment's, and so does a body with a joint of its own that no PD joint
    moves."""
    world, driven = s.worldbody.name, set(joints)

    def path(body) -> list:  # the body, its parent, ... up to the world's child
        out = []
        while body.name != world:
            out.append(body)
            body = body.parent
        return out

    bodies = [b for b in s.bodies if b.name != world]
    paths = {b.name: path(b) for b in bodies}
    moved = {b.name for b in bodies if any(j.name in driven for p in paths[b.name] for j in p.joints)}
    base = set()
    for name in moved:
        for p in reversed(paths[name]):  # from the world's child down to the first joint
            if len(p.joints):
                break
            base.add(p.name)
    welded = {b.name for b in bodies if not any(len(p.joints) for p in paths[b.name])
              and any(p.name in base for p in paths[b.name])}
    return [b for b in bodies if b.name in moved | welded]


def _colliding(geom) -> bool:
    return bool(geom.contype or geom.conaffinity)


def without_self_collisions(s: mujoco.MjSpec, joints) -> None:
    """Exclude every pair of bodies that are both part of the robot (:func:`robot_bodies`: moved by
    one of the PD ``joints``, or its fixed base), and each of its first links with the body it is
    mounted on where that is not the robot's (a free-floating carriage; MuJoCo drops parent–child
    pairs but those of a parent fixed to the world): the robot's self-collisions go; explicit
    ``<pair>``s stay."""
    robot = robot_bodies(s, joints)
    links = [b.name for b in robot if any(_colliding(g) for g in b.geoms)]
    for a, b in itertools.combinations(links, 2):
        s.add_exclude(bodyname1=a, bodyname2=b)
    names = {b.name for b in robot}
    for body in robot:
        mount = body.parent
        if mount.name not in names and mount.name != s.worldbody.name:
            s.add_exclude(bodyname1=mount.name, bodyname2=body.name)


def prefer_primitives(s: mujoco.MjSpec, joints) -> int:
    """On each robot body with colliding primitive geoms, stop its colliding meshes from colliding
    (``contype = conaffinity = 0``; they are still drawn). Returns how many meshes were changed."""
    changed = 0
    for body in robot_bodies(s, joints):
        geoms = [g for g in body.geoms if _colliding(g)]
        if any(int(g.type) in PRIMITIVES for g in geoms):
            for g in geoms:
                if int(g.type) == int(mujoco.mjtGeom.mjGEOM_MESH):
                    g.contype, g.conaffinity = 0, 0
                    changed += 1
    return changed


def candidate_pairs(model: mujoco.MjModel) -> set[tuple[int, int]]:
    """Body pairs (ids, a < b) that MuJoCo may collide: their geoms' contype/conaffinity match, they
    are not excluded, not welded together (both fixed to the world, say), and not parent and child
    (unless filterparent is disabled; a body welded to the world is no one's parent here)."""
    body, contype, conaffinity = model.geom_bodyid, model.geom_contype, model.geom_conaffinity
    compatible = (contype[:, None] & conaffinity[None, :]) | (conaffinity[:, None] & contype[None, :])
    geoms = np.argwhere(compatible)
    pairs = {(int(min(a, b)), int(max(a, b))) for a, b in body[geoms] if a != b}
    excluded = {(min(e), max(e)) for e in ((int(x) >> 16, int(x) & 0xFFFF) for x in model.exclude_signature)}
    weld, parent = model.body_weldid, model.body_parentid
    filter_parent = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT

    def filtered(a: int, b: int) -> bool:  # MuJoCo's own filters: one weld, both static, parent-child
        wa, wb = weld[a], weld[b]
        return wa == wb or (filter_parent and wa != 0 and wb != 0
                            and (wa == weld[parent[wb]] or wb == weld[parent[wa]]))

    return {(a, b) for a, b in pairs if (a, b) not in excluded and not filtered(a, b)}


def near(model: mujoco.MjModel, configurations: np.ndarray, margin: float) -> set[tuple[int, int]]:
    """Geom pairs (ids, a < b) within ``margin`` [m] of each other in any of the ``configurations``
    [S, nq] (MuJoCo C's collision detection, with every geom's margin raised to ``margin``)."""
    model = copy.copy(model)
    model.geom_margin[:] = np.maximum(model.geom_margin, margin)
    data = mujoco.MjData(model)
    seen: set[tuple[int, int]] = set()
    for q in configurations:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        seen.update((int(min(a, b)), int(max(a, b))) for a, b in data.contact.geom[:data.ncon])
    return seen


def task_choice(model: mujoco.MjModel, robot: set[int], lo: np.ndarray, hi: np.ndarray,
                rng: np.random.Generator) -> tuple[list[str], list[tuple[str, str]], list[str]]:
    """What ``task`` drops of ``model`` (self-collisions already excluded, every body and geom
    named): (geoms that collide with nothing the task can reach, body pairs left with no geom pair
    it can reach, the environment's bodies out of the robot's reach that stop colliding because MJX
    has no collision function for a pair of theirs that is kept, as ``"'body' (its type-type pair
    'geom'-'geom')"``). ``robot``: the robot's body ids;
    ``lo``/``hi`` [nq]: the envelope's qpos bounds (equal where a coordinate stays put)."""
    samples = rng.uniform(lo, hi, (N_SAMPLES, model.nq))
    samples[0], samples[1] = lo, hi  # the ends are sampled too
    body = model.geom_bodyid
    ours = lambda g: int(body[g]) in robot  # noqa: E731
    reached = {p for p in near(model, samples, MARGIN) if ours(p[0]) != ours(p[1])}
    movable = {b for b in range(model.nbody) if model.body_weldid[b] != 0 and b not in robot}
    touchable = {int(body[g]) for p in reached for g in p if int(body[g]) in movable}
    rest = {p for p in near(model, model.qpos0[None], MARGIN) if not (ours(p[0]) or ours(p[1]))}
    kept = reached | rest
    fixed = lambda h: int(body[h]) not in robot or model.body_weldid[body[h]] == 0  # noqa: E731  (the base too)
    for b in touchable:  # a body the robot may push: every contact of it may come, the robot's base's too
        geoms = [g for g in range(model.ngeom) if body[g] == b]
        kept |= {(min(g, h), max(g, h)) for g in geoms for h in range(model.ngeom) if fixed(h)}
    pair_of = lambda a, b: (min(body[a], body[b]), max(body[a], body[b]))  # noqa: E731
    movable_geom = lambda a, b: b if model.body_weldid[body[b]] != 0 else a  # noqa: E731
    lost = {movable_geom(a, b): (a, b) for a, b in sorted(kept) if not (ours(a) or ours(b))
            and int(body[movable_geom(a, b)]) not in touchable
            and not collision_driver.has_collision_fn(*sorted(model.geom_type[[a, b]]))}
    loose = {int(body[g]) for g in lost}  # bodies that collide with nothing: half their support would be missing
    kept = {(a, b) for a, b in kept if int(body[a]) not in loose and int(body[b]) not in loose}
    needed = {g for p in kept for g in p}
    dropped = [model.geom(g).name for g in range(model.ngeom)
               if g not in needed and (model.geom_contype[g] or model.geom_conaffinity[g])]
    kept_bodies = {pair_of(a, b) for a, b in kept}
    pairs = [(model.body(a).name, model.body(b).name) for a, b in sorted(candidate_pairs(model) - kept_bodies)]
    unsupported = [f"{model.body(int(body[g])).name!r} (its {_types(model, *pair)} pair "
                   f"{model.geom(pair[0]).name!r}-{model.geom(pair[1]).name!r})" for g, pair in sorted(lost.items())]
    return dropped, pairs, unsupported


def _types(model: mujoco.MjModel, a: int, b: int) -> str:
    return "-".join(sorted(mujoco.mjtGeom(t).name[len("mjGEOM_"):].lower() for t in model.geom_type[[a, b]]))


def touched(everything: mujoco.MjModel, simulated: mujoco.MjModel, configurations: np.ndarray) -> list[str]:
    """The body pairs (``"a–b"``) whose geoms touch (penetrate) in ``everything`` (the model
    without dropped contacts) but not in ``simulated`` at some of the ``configurations`` [S, nq]
    (NaN rows skipped): contacts the choice dropped that a movement did reach."""
    rows = configurations[np.all(np.isfinite(configurations), axis=1)]
    lost = near(everything, rows, 0.0) - near(simulated, rows, 0.0)
    body = everything.geom_bodyid
    return sorted({f"{everything.body(int(body[a])).name}–{everything.body(int(body[b])).name}" for a, b in lost})
