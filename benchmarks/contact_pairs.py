"""What MJX's contact pairs cost: compile time, peak memory and time per update against the number
of geom pairs, the measurement behind ``sim.mjx.MAX_CONTACT_PAIRS``.

    python benchmarks/contact_pairs.py --out benchmarks/results [--pairs 16 64 256 1024] [--updates 5]

Each row is one ``tsjax run`` in its own process (a fresh compile, the persistent cache off, a
12 GB address-space limit as in ``user_robot.py``) of a one-joint arm whose forearm carries K
capsules and whose world holds B boxes, K x B = the pairs (``sim.contacts: model``: MJX checks
them all, the boxes are in reach), 10 roll-outs x 100 DMP steps x 5 physics steps, ``--updates``
PI² updates, with the bound lifted in the measured process. Recorded: the pairs MJX checks, compile s, ms per update, the process's peak
resident memory (GB) and the exit status (3: killed by the memory limit or failed).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import write_report  # noqa: E402
from user_robot import limit_memory  # noqa: E402  (the same 12 GB address-space limit)

ROOT = Path(__file__).resolve().parents[1]


def model(pairs: int) -> str:
    """An MJCF arm with about ``pairs`` capsule-box pairs: K capsules on the link, B boxes around it."""
    k = max(1, int(math.sqrt(pairs)))
    b = max(1, round(pairs / k))
    capsules = "".join(f'<geom type="capsule" fromto="{0.05 * i:.2f} 0 0 {0.05 * i + 0.04:.2f} 0 0" size="0.01"/>'
                       for i in range(k))
    boxes = "".join(f'<geom type="box" size="0.02 0.02 0.02" pos="{0.6 * math.cos(2 * math.pi * j / b):.3f} '
                    f'{0.6 * math.sin(2 * math.pi * j / b):.3f} 0"/>' for j in range(b))
    return (f'<mujoco model="pairs{pairs}"><option timestep="0.01"/><worldbody>{boxes}'
            f'<body name="link"><joint name="j" axis="0 0 1"/><geom type="capsule" fromto="0 0 0 0.3 0 0" '
            f'size="0.02" contype="0" conaffinity="0"/>{capsules}</body></worldbody>'
            '<actuator><motor joint="j" ctrlrange="-10 10"/></actuator></mujoco>')


def measure(pairs: int, updates: int, folder: Path, timeout: float) -> dict:
    """One run at about ``pairs`` geom pairs: the row."""
    xml = folder / f"pairs{pairs}.xml"
    xml.write_text(model(pairs))
    config = {"robot": {"model": str(xml)}, "sim": {"backend": "mjx", "contacts": "model"},
              "demo": {"kind": "minimum_jerk"},
              "task": {"joints": ["j"], "start": [0.0], "goal": [1.0], "via": {"point": [0.5]}},
              "pi2": {"n_updates": updates}}
    path = folder / f"pairs{pairs}.yaml"
    path.write_text(yaml.safe_dump(config))
    out = folder / f"run{pairs}"
    env = {**os.environ, "JAX_ENABLE_COMPILATION_CACHE": "false", "PYTHONPATH": str(ROOT)}
    code = ("import sys; from twospace_jax.sim import mjx; mjx.MAX_CONTACT_PAIRS = 10**9\n"  # the bound lifted
            "from twospace_jax import cli; sys.exit(cli.main(sys.argv[1:]))")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", code, "run", str(path), "--out", str(out), "--json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=limit_memory)
    timer = threading.Timer(timeout, proc.kill)
    timer.start()
    stderr = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)  # the child's own peak resident memory
    timer.cancel()
    exit_code = os.waitstatus_to_exitcode(status)
    row = {"pairs_asked": pairs, "exit": exit_code, "wall_s": round(time.perf_counter() - t0, 1),
           "peak_rss_gb": round(usage.ru_maxrss / 2**20, 2)}
    if exit_code == -9:
        return {**row, "message": f"killed after {timeout:g} s"}
    if not (out / "summary.json").is_file():
        return {**row, "message": (stderr.strip().splitlines() or ["?"])[-1]}
    s = json.loads((out / "summary.json").read_text())
    return {**row, "pairs": s["robot"]["contact_pairs"]["total"], "compile_s": round(s["compile_time_s"], 1),
            "ms_per_update": round(1e3 * s["run_time_s"] / updates, 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--pairs", type=int, nargs="+", default=[16, 64, 256, 1024])
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=900, help="seconds per run")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for pairs in args.pairs:
            rows.append(measure(pairs, args.updates, Path(tmp), args.timeout))
            print(rows[-1], flush=True)
    meta = {"task": f"one-joint arm, K capsules x B boxes (sim.contacts: model), 10 roll-outs x 100 DMP steps x 5 "
                    f"physics steps, {args.updates} PI² updates; one process per row, compiled cold, 12 GB limit",
            "peak_rss_gb": "the run's peak resident memory"}
    for path in write_report(args.out, "contact_pairs", rows, meta):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
