"""A user's MJCF model copied into its run folder, so that the folder can be moved or shared and
``tsjax eval/render/export`` (and ``--resume``) still find the robot. Host code.

The copy is ``robot/NAME.xml``, the model as MuJoCo reads it (includes inlined, written by
``mujoco.MjSpec.to_xml``), with the meshes, textures and height fields it names copied under
``robot/assets/``. It is kept only if it compiles to the same model (sizes, qpos0 and the mass
matrix there, to to_xml's rounding); otherwise, or when an asset cannot be found, the run folder names the original file
by its absolute path, as before.
"""

import shutil
from pathlib import Path

import mujoco
import numpy as np

FOLDER = "robot"


def copy(path: str, out: Path) -> str | None:
    """Copy the model file ``path`` and its assets into ``out/robot``; the copy's path relative
    to ``out``, or None (nothing left behind) when it cannot be copied faithfully."""
    folder = Path(out) / FOLDER
    try:
        relative = _write(Path(path), folder)
    except (OSError, ValueError):  # an asset missing or unreadable, a model MuJoCo cannot write back
        relative = None
    if relative is None:
        shutil.rmtree(folder, ignore_errors=True)
    return relative


def _write(path: Path, folder: Path) -> str | None:
    spec = mujoco.MjSpec.from_file(str(path))
    base = Path(spec.modelfiledir or path.parent)
    assets = folder / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    for kind, items, directory in (("mesh", spec.meshes, spec.meshdir), ("texture", spec.textures, spec.texturedir),
                                   ("hfield", spec.hfields, "")):
        for i, item in enumerate(items):
            if not item.file:
                continue
            source = next((p for p in (base / directory / item.file, base / item.file) if p.is_file()), None)
            if source is None:
                return None
            name = f"{kind}{i}_{source.name}"
            shutil.copyfile(source, assets / name)
            item.file = f"assets/{name}"
    spec.meshdir, spec.texturedir, spec.modelfiledir = "", "", str(folder)
    spec.compile()  # to_xml writes a compiled spec
    target = folder / path.name
    target.write_text(spec.to_xml())
    if not _same(mujoco.MjModel.from_xml_path(str(path)), mujoco.MjModel.from_xml_path(str(target))):
        return None
    return f"{FOLDER}/{path.name}"


def _same(a: mujoco.MjModel, b: mujoco.MjModel) -> bool:
    """Whether two models have the same sizes, qpos0 and mass matrix at qpos0."""
    sizes = ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nsite", "nmesh")
    if any(getattr(a, n) != getattr(b, n) for n in sizes) or not np.allclose(a.qpos0, b.qpos0):
        return False
    inertia = []
    for model in (a, b):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        inertia.append(full)
    return bool(np.allclose(*inertia, rtol=1e-5, atol=1e-6 * np.abs(inertia[0]).max()))  # to_xml rounds
