"""What MJX's contact pairs cost, by the kind of pair: the table behind ``sim.mjx.PAIR_US``,
``MESH_PAIR_US`` and ``STEP_US`` (the price of a run's pairs, its header and its refusal).

    python benchmarks/contact_pairs.py --out benchmarks/results [--steps 50] [--repeats 2]

MJX has no broad phase: every geom pair is collided at every physics step of every roll-out, and
its cost depends on the pair's geom types (a mesh's on its convex hull's vertices: MJX's
mesh-mesh test checks every edge of one hull against every edge of the other). Each row is one
jitted program of ``jax.vmap`` over 10 roll-outs of ``--steps`` ``mjx.step``s (the PD roll-out's
batch; float32, the CPU options of ``sim.mjx.compiler_options``) of a one-hinge link carrying two
geoms of one type beside two world geoms of another (4 pairs, 5 mm apart), the model's own
physics in MJX's JAX implementation. Recorded: compile s, and µs per pair, physics step and
roll-out: (the program's time - the same program with contacts disabled) / (4 x steps x 10), the
fastest of ``--repeats`` calls (a mesh-mesh row of more than 16 vertices runs fewer steps, at
least 5, in proportion). Meshes are convex point clouds (a Fibonacci sphere of radius
5 cm) of 8 ... 128 hull vertices. The pair-free rows time a chain of n hinges (capsule links,
contacts disabled): the step a run's pairs are weighed against (``STEP_US``, by degrees of freedom).
"""

import argparse
import math
import sys
import time
from pathlib import Path

import jax
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

from twospace_jax.sim import mjx as mjx_sim  # noqa: E402

N_ROLLOUTS = 10
PRIMITIVE_PAIRS = [  # (on the link, in the world): every primitive pair MJX can collide
    ("sphere", "plane"), ("capsule", "plane"), ("box", "plane"), ("ellipsoid", "plane"), ("cylinder", "plane"),
    ("sphere", "sphere"), ("sphere", "capsule"), ("sphere", "cylinder"), ("sphere", "ellipsoid"), ("sphere", "box"),
    ("capsule", "capsule"), ("capsule", "box"), ("capsule", "ellipsoid"), ("capsule", "cylinder"),
    ("ellipsoid", "ellipsoid"), ("ellipsoid", "cylinder"), ("cylinder", "cylinder"), ("box", "box"),
]
PRIMITIVE_MESH = ["plane", "sphere", "capsule", "box"]  # against a mesh, at each hull size
HULLS = [8, 16, 32, 64, 128]  # hull vertices of the meshes, mesh-mesh
PRIMITIVE_HULLS = [16, 128]  # and against a primitive (linear in the hull)
CHAINS = [1, 6, 12]  # hinges of the pair-free rows
SIZES = {"sphere": "0.03", "capsule": "0.02 0.03", "box": "0.03 0.03 0.03", "ellipsoid": "0.03 0.025 0.02",
         "cylinder": "0.03 0.03", "plane": "1 1 0.1"}


def hull(n: int) -> str:
    """``n`` points on a sphere of radius 5 cm (a Fibonacci lattice): a convex mesh of n hull vertices."""
    i = np.arange(n) + 0.5
    z, phi = 1 - 2 * i / n, math.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z ** 2)
    return " ".join(f"{x:.5f}" for x in (0.05 * np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)).ravel())


def _geom(kind: str, pos: str, mesh: str = "") -> str:
    if kind == "mesh":
        return f'<geom type="mesh" mesh="{mesh}" pos="{pos}"/>'
    return f'<geom type="{kind}" size="{SIZES[kind]}" pos="{pos}"/>'


def pair_model(link: str, world: str, vertices: int = 0) -> str:
    """The link's two geoms of type ``link`` beside the world's two of type ``world`` (a plane below
    them), 4 pairs, each 5 mm from its partner; meshes of ``vertices`` hull vertices."""
    asset = f'<asset><mesh name="hull" vertex="{hull(vertices)}"/></asset>' if vertices else ""
    if world == "plane":
        fixed = _geom("plane", "0 0 -0.06") + _geom("plane", "0 0 -0.07")
    else:
        fixed = "".join(_geom(world, f"0.3 {0.3 * j} 0.105", "hull") for j in range(2))
    moving = "".join(_geom(link, f"0.3 {0.3 * i} 0", "hull") for i in range(2))
    return (f'<mujoco><option timestep="0.002"/>{asset}<worldbody>{fixed}<body name="link"><joint axis="0 0 1"/>'
            f'{moving}</body></worldbody><actuator><motor joint="joint" ctrlrange="-1 1"/></actuator></mujoco>'
            ).replace('<joint axis', '<joint name="joint" axis')


def chain_model(n: int) -> str:
    """A chain of ``n`` hinges with capsule links (contacts disabled by the caller)."""
    body = ""
    for i in reversed(range(n)):
        axis = "0 0 1" if i % 2 == 0 else "0 1 0"
        body = (f'<body pos="{0.1 if i else 0} 0 0"><joint name="j{i}" axis="{axis}"/>'
                f'<geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"/>{body}</body>')
    motors = "".join(f'<motor joint="j{i}" ctrlrange="-1 1"/>' for i in range(n))
    return f'<mujoco><option timestep="0.002"/><worldbody>{body}</worldbody><actuator>{motors}</actuator></mujoco>'


def timed(xml: str, steps: int, repeats: int, contacts: bool = True) -> tuple[float, float, int]:
    """(compile s, µs per physics step and roll-out, pairs MJX checks) of ``xml``'s batched program
    of ``steps`` physics steps."""
    model = mujoco.MjModel.from_xml_string(xml)
    if not contacts:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    pairs = mjx_sim.contact_pairs(model)["total"] if contacts else 0
    mx = mjx_sim.mjx.put_model(model, impl="jax")
    ctrl = 0.1 * np.ones((N_ROLLOUTS, steps, model.nu), np.float32)

    def rollout(u):
        def step(d, u_k):
            return mjx_sim.mjx.step(mx, d.replace(ctrl=u_k)), None
        d, _ = jax.lax.scan(step, mjx_sim.mjx.make_data(mx), u)
        return d.qpos

    t0 = time.perf_counter()
    run = jax.jit(jax.vmap(rollout), compiler_options=mjx_sim.compiler_options()).lower(ctrl).compile()
    compile_s = time.perf_counter() - t0
    run(ctrl).block_until_ready()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(ctrl).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return compile_s, 1e6 * best / (steps * N_ROLLOUTS), pairs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--hulls", type=int, nargs="+", default=HULLS, help="mesh-mesh hull vertices")
    parser.add_argument("--primitive-hulls", type=int, nargs="+", default=PRIMITIVE_HULLS)
    parser.add_argument("--quick", action="store_true",
                        help="the suite's size: one chain, one primitive, one primitive-mesh and one mesh-mesh kind, 2 steps")
    args = parser.parse_args(argv)
    chains, primitive_pairs, primitive_mesh = CHAINS, PRIMITIVE_PAIRS, PRIMITIVE_MESH
    if args.quick:
        chains, primitive_pairs, primitive_mesh = CHAINS[:1], PRIMITIVE_PAIRS[:1], PRIMITIVE_MESH[:1]
        args.steps, args.repeats, args.hulls, args.primitive_hulls = 2, 1, [8], [8]
    rows = []

    def add(row: dict) -> None:
        rows.append(row)
        print(row, flush=True)

    free = timed(pair_model("sphere", "sphere"), args.steps, args.repeats, contacts=False)[1]
    for n in chains:
        compile_s, us, _ = timed(chain_model(n), args.steps, args.repeats, contacts=False)
        add({"kind": "pair-free", "dofs": n, "hull": None, "pairs": 0, "steps": args.steps, "compile_s": round(compile_s, 1), "step_us": round(us, 2)})
    cases = [(a, b, 0) for a, b in primitive_pairs]
    cases += [("mesh", b, v) for b in primitive_mesh for v in args.primitive_hulls]
    cases += [("mesh", "mesh", v) for v in args.hulls]
    for link, world, vertices in cases:
        # mesh-mesh grows faster than the hull's square: fewer steps keep a row within seconds
        steps = max(5, args.steps * 16 // vertices) if world == "mesh" and vertices > 16 else args.steps
        compile_s, us, pairs = timed(pair_model(link, world, vertices), steps, args.repeats)
        kind = "-".join(sorted((link, world)))
        add({"kind": kind, "dofs": 1, "hull": vertices or None, "pairs": pairs, "steps": steps,
             "compile_s": round(compile_s, 1),
             "step_us": round(us, 2), "pair_us": round((us - free) / pairs, 2)})
    meta = {"task": f"a one-hinge link's 2 geoms beside 2 world geoms (4 pairs), {N_ROLLOUTS} roll-outs x "
                    f"{args.steps} mjx.step, jitted once; the fastest of {args.repeats} calls",
            "pair_us": "µs per pair, physics step and roll-out: (step_us - the pair-free step "
                       f"{free:.2f} µs) / pairs", "hull": "hull vertices of each mesh",
            "pair-free": "a chain of `dofs` hinges, contacts disabled: step_us per physics step and roll-out",
            "device": jax.devices()[0].device_kind}
    for path in write_report(args.out, "contact_pairs", rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
