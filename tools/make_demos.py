"""Regenerate the demonstrations shipped in twospace_jax/data (deterministic).

    python tools/make_demos.py [--out FOLDER]

NAO: the paper's task (start and goal in joint space, 100 samples at 0.05 s); the joints are
(RShoulderRoll, RElbowYaw, RElbowRoll). SCARA: the start and goal of configs/scara.yaml.
"""

import argparse
from pathlib import Path

import numpy as np

from twospace_jax import demonstration as demo

DATA = Path(__file__).resolve().parents[1] / "twospace_jax" / "data"

DEMOS = {
    "nao_demo.csv": (("RShoulderRoll", "RElbowYaw", "RElbowRoll"), (0.0705, -0.8054, 1.1137), (-0.15, 0.70, 1.46), 0),
    "scara_demo.csv": (("j1", "j2", "j3", "j4"), (-0.8, 1.2, 0.05, 0.0), (0.9, -0.6, 0.15, 1.0), 1),
}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DATA, help="folder to write into (default: the package's data)")
    out = parser.parse_args(argv).out
    out.mkdir(parents=True, exist_ok=True)
    for name, (joints, start, goal, seed) in DEMOS.items():
        t, x = demo.human_like(start, goal, n_samples=100, dt=0.05, seed=seed)
        table = np.column_stack([t, x])
        header = ",".join(("t",) + joints)
        np.savetxt(out / name, table, delimiter=",", header=header, comments="", fmt="%.6f")
        print(f"wrote {out / name}: {table.shape[0]} samples, joints {joints}")


if __name__ == "__main__":
    main()
