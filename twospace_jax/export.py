"""``tsjax export``: a learned policy and its joint trajectory as files another program can load.

JSON (``--format json``, default): one object, every field documented in docs/api.md ("Replay and
export"): the format and the version of the DMP formulas, the joints, the DMP's settings on the
exported time grid, start, goal, basis and weights, and the trajectory (time, q, q', q'') at the
controller's rate. CSV (``--format csv``): the trajectory as a table (``time``, then ``q:<joint>``,
``qd:<joint>``, ``qdd:<joint>`` per joint) and the rest beside it in ``<name>.policy.json``.
Host code; every file is complete or absent, and nothing that exists is overwritten.
"""

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import policy as policy_lib
from twospace_jax import rundir
from twospace_jax.errors import ConfigError

FORMAT = "tsjax-policy"
VERSION = 1
FORMATS = ("json", "csv")
DMP_FIELDS = ("n_steps", "dt", "n_substeps", "forcing", "n_basis", "alpha_x", "phase", "alpha_s", "gating",
              "alpha_h")


def document(policy: policy_lib.Policy, rate: float | None, seed: int = 0, source: str = "") -> dict:
    """The exported object of seed index ``seed`` at ``rate`` Hz (default: the learned grid, 1 / dmp.dt)."""
    spec = policy.spec if rate is None else policy_lib.at_rate(policy.spec, rate, "--rate")
    motion = policy.rollout(seed=seed, rate=rate)
    return {
        "format": FORMAT,
        "version": VERSION,
        "formulas": policy_lib.FORMULAS,
        "source": {"run": source, "seed_index": seed},
        "joints": list(policy.joints),
        "dmp": {"duration": spec.duration, **{name: getattr(spec, name) for name in DMP_FIELDS},
                "amplitude_floor": list(spec.amplitude_floor)},
        "start": policy.start.tolist(),
        "goal": policy.goal.tolist(),
        "basis": {name: np.asarray(getattr(policy.basis, name)[seed]).tolist() for name in policy.basis._fields},
        "weights": policy.weights[seed].tolist(),
        "trajectory": {"rate": 1.0 / spec.dt, **{name: getattr(motion, name).tolist() for name in motion._fields}},
    }


def csv_text(doc: dict) -> str:
    """The trajectory of an exported object as CSV: time, then q, qd, qdd of every joint."""
    trajectory, joints = doc["trajectory"], doc["joints"]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["time", *(f"{kind}:{j}" for kind in ("q", "qd", "qdd") for j in joints)])
    for n, t in enumerate(trajectory["time"]):
        writer.writerow([repr(t), *(repr(v) for kind in ("q", "qd", "qdd") for v in trajectory[kind][n])])
    return out.getvalue()


def targets(run_dir: Path, out: str | None, fmt: str) -> dict[str, Path]:
    """What ``tsjax export`` writes: {"json": path} or {"csv": path, "json": <name>.policy.json};
    ConfigError for an unknown format, an existing file or a missing folder."""
    if fmt not in FORMATS:
        raise ConfigError(f"--format: expected one of {list(FORMATS)}, got {fmt!r}")
    main = Path(out) if out else run_dir / f"export.{fmt}"
    paths = {"json": main} if fmt == "json" else {"csv": main, "json": main.with_suffix(".policy.json")}
    for path in paths.values():
        if path.exists() or path.is_symlink():
            raise ConfigError(f"--out {path}: exists (tsjax export never replaces a file; choose another --out)")
        if not path.parent.is_dir():
            raise ConfigError(f"--out {path}: no folder {path.parent}")
        if not os.access(path.parent, os.W_OK):
            raise ConfigError(f"--out {path}: {path.parent} is not writable")
    return paths


def write(paths: dict[str, Path], doc: dict) -> list[Path]:
    """Write the exported object (and its CSV table); each file complete or absent."""
    texts = {}
    if "csv" in paths:
        texts[paths["csv"]] = csv_text(doc)
        doc = {**doc, "trajectory": {"rate": doc["trajectory"]["rate"], "file": paths["csv"].name}}
    texts[paths["json"]] = json.dumps(doc, indent=1) + "\n"
    written = []
    try:
        for path, text in texts.items():
            rundir._atomic(path, lambda p, t=text: p.write_text(t))
            written.append(path)
    except OSError as err:  # a full disk: none of them stays
        for path in written:
            path.unlink(missing_ok=True)
        raise ConfigError(f"--out {paths['json']}: not written ({err.strerror or err})") from None
    return list(texts)


def read(path: Path) -> policy_lib.Policy:
    """The policy of an exported JSON file (the trajectory's grid is its time grid); ConfigError
    naming the file if it is not one this version wrote."""
    try:
        doc = json.loads(Path(path).read_text())
        if doc.get("format") != FORMAT or doc.get("version") != VERSION or doc.get("formulas") != policy_lib.FORMULAS:
            raise ValueError(f"not a {FORMAT} file of version {VERSION} with formulas {policy_lib.FORMULAS}")
        spec = dmp_lib.DMPSpec(**{name: doc["dmp"][name] for name in DMP_FIELDS},
                               amplitude_floor=tuple(float(v) for v in doc["dmp"].get("amplitude_floor", ())))
        if spec.phase not in dmp_lib.PHASES or spec.gating not in dmp_lib.GATINGS:
            raise ValueError(f"dmp.phase {spec.phase!r} or dmp.gating {spec.gating!r} unknown")
        basis = basis_lib.Basis(*(np.asarray(doc["basis"][name], float)[None] for name in basis_lib.Basis._fields))
        policy = policy_lib.Policy(spec, tuple(doc["joints"]), basis, np.asarray(doc["weights"], float)[None],
                                   np.asarray(doc["start"], float), np.asarray(doc["goal"], float))
        shapes = {"weights": ("S", "D", "M"), **{name: ("S", "D", "K") for name in basis_lib.Basis._fields}}
        rundir.check_shapes(Path(path), {"weights": policy.weights, **policy.basis._asdict()}, shapes,
                           {"D": len(policy.joints), "M": spec.n_weights, "K": spec.n_basis})
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError(f"{path}: not an exported policy ({err})") from None
    return policy


def main(run_dir: str, out: str | None, fmt: str, rate: float | None, which: str = "final") -> list[Path]:
    """``tsjax export RUN_DIR [--policy best]``: check everything, then write; returns the files written."""
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise ConfigError(f"--rate: expected a positive finite number of samples per second, got {rate!r}")
    policy = policy_lib.load(run_dir, which)
    paths = targets(Path(run_dir), out, fmt)
    doc = document(policy, rate, source=str(run_dir))
    doc["source"]["policy"] = which
    return write(paths, doc)
