"""Your own robot, as its file has it: third-party MJCF models learned through MJX on defaults.

    python benchmarks/user_robot.py --out benchmarks/results [--updates 50] [--only reacher] [--set K=V]

Each model gets a config that names only the model, the task's joints, start, goal and via-point
(and the site, for a task-space via-point), plus ``sim.backend: mjx`` and a minimum-jerk
demonstration (the library's defaults are the kinematic backend and a demonstration file):
everything else (physics step, actuated joints, force limits, gains, contacts) is the default.
Each runs as ``tsjax run CONFIG --set pi2.n_updates=U --json`` in its own process (a fresh
compile, the persistent cache off, 12 GB address-space limit, ``--timeout`` s), and the row records: DoF
(learned / driven / all), the physics step chosen, the contact pairs MJX checks, compile s, ms per
update, the cost drop after U updates, the peak force / limit of each learned joint in the final
policy, and the exit status (0 ok, 2 refused, 3 failed; with the message).

Models: gymnasium's reacher (task-space via of the fingertip), pusher (7-DoF arm),
inverted_double_pendulum (cart learned, poles passive) and swimmer, as the installed package
ships them, and the 7-DoF Franka arm with mesh collision geometry of gymnasium-robotics' kitchen
(``kitchen_env_model.xml``, a bench-only dependency: ``pip install gymnasium-robotics``), on
defaults (``sim.contacts: task``), with ``sim.contacts: robot`` (every pair but the arm's
self-collisions: refused) and with ``sim.contacts: off``; and three all-mesh arms on a mesh base,
on defaults and with ``sim.contacts: off``: robosuite's UR5e (6-DoF) and xArm7 (7-DoF), and
dm_control's Kinova Jaco (6-DoF, no actuators: ``robot.actuate``; bench-only dependencies too).
"""

import argparse
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MEMORY = 12 * 2**30  # bytes of address space per run
FRANKA = [f"robot:panda0_joint{i}" for i in range(1, 8)]
JACO = [f"joint_{i}" for i in range(1, 7)]  # dm_control's Jaco has no actuators: robot.actuate


def _asset(package: str, *parts: str) -> Path | None:
    spec = importlib.util.find_spec(package)
    return None if spec is None else Path(spec.submodule_search_locations[0]).joinpath(*parts)


def models() -> dict[str, tuple[Path | None, dict, tuple[str, ...]]]:
    """name -> (MJCF file or None if its package is missing, task, extra --set overrides)."""
    gym = lambda name: _asset("gymnasium", "envs", "mujoco", "assets", f"{name}.xml")  # noqa: E731
    kitchen = _asset("gymnasium_robotics", "envs", "assets", "kitchen_franka", "kitchen_assets",
                     "kitchen_env_model.xml")
    # A movement in front of the counter that touches nothing (the earlier task's via pose put the
    # arm 5 cm into the slide cabinet, hidden while the kitchen's contacts were off).
    franka_task = {"joints": FRANKA, "start": [0.0, -1.2, 0.0, -2.6, 0.0, 1.4, 0.0],
                   "goal": [0.6, -1.1, 0.2, -2.5, 0.4, 1.5, 0.6],
                   "via": {"point": [0.3, -0.9, -0.2, -2.2, 0.2, 1.6, 0.4]}}
    robots = lambda name: _asset("robosuite", "models", "assets", "robots", name, "robot.xml")  # noqa: E731
    ur5e, xarm7 = robots("ur5e"), robots("xarm7")
    jaco = _asset("dm_control", "third_party", "kinova", "jaco_arm.xml")
    ur5e_task = {"joints": ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                            "wrist_3_joint"], "start": [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
                 "goal": [0.8, -1.2, 1.2, -1.2, -1.2, 0.5], "via": {"point": [0.4, -1.9, 1.9, -1.0, -1.9, 0.3]}}
    xarm7_task = {"joints": [f"joint{i}" for i in range(1, 8)], "start": [0.0, 0.0, 0.0, 0.766, 0.0, 0.0, 0.0],
                  "goal": [0.6, 0.415, 0.6, 1.085, 0.6, 0.469, 0.6],
                  "via": {"point": [-0.3, -0.208, -0.3, 0.606, -0.3, -0.235, -0.3]}}
    jaco_task = {"joints": JACO, "start": [0.0, 3.14, 3.14, 0.0, 0.0, 0.0], "goal": [0.8, 2.6, 3.6, 0.5, 0.5, 0.5],
                 "via": {"point": [0.4, 2.2, 4.0, -0.5, 1.0, 0.3]}}
    return {
        "reacher": (gym("reacher"), {"joints": ["joint0", "joint1"], "start": [0.0, 0.5], "goal": [1.5, 1.5],
                                     "via": {"point": [0.0, 0.12, 0.01], "space": "task"}}, ()),
        "pusher": (gym("pusher"), {"joints": ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint",
                                              "r_elbow_flex_joint", "r_forearm_roll_joint", "r_wrist_flex_joint",
                                              "r_wrist_roll_joint"],
                                   "start": [0.0, 0.0, 0.0, -0.5, 0.0, -0.5, 0.0],
                                   "goal": [0.8, 0.6, 0.5, -1.2, 0.5, -0.3, 0.5],
                                   "via": {"point": [0.2, 0.9, -0.3, -1.6, -0.4, -0.8, 0.2]}}, ()),
        "inverted_double_pendulum": (gym("inverted_double_pendulum"),
                                     {"joints": ["slider"], "start": [0.0], "goal": [0.5],
                                      "via": {"point": [-0.3]}}, ()),
        "swimmer": (gym("swimmer"), {"joints": ["motor1_rot", "motor2_rot"], "start": [0.0, 0.0], "goal": [0.8, -0.8],
                                     "via": {"point": [-0.6, 0.6]}}, ()),
        "franka_kitchen": (kitchen, franka_task, ()),
        "franka_kitchen (contacts robot)": (kitchen, franka_task, ("sim.contacts=robot",)),
        "franka_kitchen (contacts off)": (kitchen, franka_task, ("sim.contacts=off",)),
        # All-mesh arms on a mesh base, as their packages ship them (issue 37; bench-only dependencies:
        # pip install dm_control; robosuite with --no-deps, only its model files are read).
        "ur5e": (ur5e, ur5e_task, ()),
        "ur5e (contacts off)": (ur5e, ur5e_task, ("sim.contacts=off",)),
        "xarm7": (xarm7, xarm7_task, ()),
        "xarm7 (contacts off)": (xarm7, xarm7_task, ("sim.contacts=off",)),
        "jaco": (jaco, jaco_task, (f"robot.actuate={JACO}",)),
        "jaco (contacts off)": (jaco, jaco_task, (f"robot.actuate={JACO}", "sim.contacts=off")),
    }


def limit_memory() -> None:
    """The 12 GB address-space limit of every measured process (``preexec_fn``)."""
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def measure(name: str, model: Path, task: dict, overrides: tuple[str, ...], updates: int, folder: Path,
            timeout: float) -> dict:
    """One ``tsjax run`` of the model's default config: the row."""
    config = {"robot": {"model": str(model), **({"site": "fingertip"} if task["via"].get("space") == "task" else {})},
              "sim": {"backend": "mjx"}, "demo": {"kind": "minimum_jerk"}, "task": task}
    path = folder / f"{name.split()[0]}.yaml"
    path.write_text(yaml.safe_dump(config))
    out = folder / name.replace(" ", "_").replace("(", "").replace(")", "")
    sets = [a for text in (f"pi2.n_updates={updates}", *overrides) for a in ("--set", text)]
    env = {**os.environ, "JAX_ENABLE_COMPILATION_CACHE": "false", "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "twospace_jax.cli", "run", str(path), "--out", str(out), "--json",
                               *sets], capture_output=True, text=True, env=env, timeout=timeout,
                              preexec_fn=limit_memory)
    except subprocess.TimeoutExpired:
        return {"model": name, "exit": None, "wall_s": round(time.perf_counter() - t0, 1),
                "message": f"timed out after {timeout:g} s"}
    row = {"model": name, "exit": proc.returncode, "wall_s": round(time.perf_counter() - t0, 1)}
    if proc.returncode == 2 or not (out / "summary.json").is_file():
        return {**row, "message": (proc.stderr.strip().splitlines() or ["?"])[-1]}
    s = json.loads((out / "summary.json").read_text())
    robot = s["robot"]
    roles = list(robot["joints"].values())
    forces = "; ".join(f"{a['peak_force']:.3g}/{a['limit']:.3g}" if a["limit"] else f"{a['peak_force']:.3g}/-"
                       for j, a in s["actuators"].items() if robot["joints"][j] == "learned")
    return {
        **row,
        "dof": f"{roles.count('learned')}/{len(s['actuators'])}/{len(roles)}",
        "physics_step_s": robot["physics_step_s"],
        "n_substeps": robot["n_substeps"],
        "contact_pairs": robot["contact_pairs"]["total"],
        "compile_s": round(s["compile_time_s"], 1),
        "ms_per_update": round(1e3 * s["run_time_s"] / updates, 1),
        "cost_drop": round(s["initial_cost"] / s["final_cost"], 2) if s["initial_cost"] and s["final_cost"] else None,
        "peak_force_per_limit": forces,
        "saturated": max(a["saturated_fraction"] for a in s["actuators"].values()),
        "status": s["status"],
        "message": (proc.stderr.strip().splitlines() or [""])[-1] if proc.returncode else "",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--updates", type=int, default=50)
    parser.add_argument("--only", action="append", default=[], help="a model's name (repeatable)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every model (repeatable), e.g. pi2.noise=60: not the defaults")
    parser.add_argument("--name", default="user_robot", help="the report's file name")
    parser.add_argument("--timeout", type=float, default=900, help="seconds per model")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (model, task, overrides) in models().items():
            if args.only and name.split()[0] not in args.only:
                continue
            if model is None or not model.is_file():
                rows.append({"model": name, "exit": None, "message": "its package is not installed"})
            else:
                rows.append(measure(name, model, task, (*overrides, *args.overrides), args.updates, Path(tmp),
                                    args.timeout))
            print(rows[-1], flush=True)
    meta = {
        "task": f"each model's default config (see the docstring), {args.updates} PI² updates x 10 roll-outs, "
                "100 DMP steps of 0.05 s, MJX; one process per model, compiled cold",
        "dof": "learned / driven by PD (the file's actuators) / all joints of the file",
        "peak_force_per_limit": "per learned joint: peak |force| of the final policy (MuJoCo C play-back) / "
                                "the file's limit (N m or N)",
        "goal": "cost drop >= 10x on each arm after 50 updates; everything within the memory check on 2 CPU cores",
        "overrides": args.overrides or "none: every model on its defaults",
    }
    for path in write_report(args.out, args.name, rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
