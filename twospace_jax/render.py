"""Replay a run's final movement in MuJoCo and write it as an animated GIF (or MP4). Host code.

The final joint trajectory of one seed (``trajectories.npz: final[seed]``, the learned joints
``task.joints``; every other joint of the robot at 0) is set as ``qpos`` frame by frame, MuJoCo's
forward kinematics places the arm, and the offscreen renderer draws it with the end-effector path
and the via-point: a gold sphere at a task-space via-point, or a translucent ghost of the arm at a
joint-space via configuration.

Offscreen OpenGL: ``MUJOCO_GL`` picks the context (``egl``, ``osmesa`` or ``glfw``; ``egl`` when
unset on Linux, the headless choice). The context is made here rather than by ``mujoco.Renderer``
because ``mujoco`` fixes the Renderer's backend when it is first imported, which the rest of the
package does long before a render is asked for. No context means a :class:`ConfigError` with one
line saying what to install, raised before anything is written.
"""

from __future__ import annotations

import importlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from twospace_jax import robot as robot_lib
from twospace_jax import rundir
from twospace_jax.errors import ConfigError
from twospace_jax.gl_backend import BACKENDS, backend

NO_GL_HELP = ("set MUJOCO_GL=egl with an NVIDIA or Mesa EGL driver (apt-get install libegl1), or install "
              "OSMesa (apt-get install libosmesa6) and set MUJOCO_GL=osmesa")
FORMATS = (".gif", ".mp4")
MAX_FPS = 60

VIA_RGBA = np.array([1.0, 0.85, 0.0, 1.0], np.float32)
GHOST_RGBA = np.array([0.35, 0.6, 1.0, 0.3], np.float32)
PATH_RGBA = np.array([1.0, 0.35, 0.2, 1.0], np.float32)
PATH_AHEAD_RGBA = np.array([1.0, 0.55, 0.4, 0.5], np.float32)
FLOOR_RGBA = np.array([0.32, 0.34, 0.38, 1.0], np.float32)


# GL context -------------------------------------------------------------------------------------


def _no_gl(name: str, err: BaseException) -> ConfigError:
    reason = " ".join(str(err).split())[:160] or type(err).__name__
    return ConfigError(f"no OpenGL backend for offscreen rendering (MUJOCO_GL={name}: {reason}): {NO_GL_HELP}")


class Offscreen:
    """A GL context with MuJoCo's offscreen framebuffer for ``model``; close() frees both.

    Any failure to get a context (missing library, no device, no display) is the same problem for
    the user, so every exception on the way becomes one ConfigError.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int):
        self.width, self.height, self.backend = width, height, backend()
        self._gl = self._mjr = None
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        try:
            module = importlib.import_module(BACKENDS[self.backend])
            self._gl = module.GLContext(width, height)
            self._gl.make_current()
            self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        except Exception as err:  # noqa: BLE001 (ImportError, OSError, RuntimeError, FatalError, ...)
            self.close()
            raise _no_gl(self.backend, err) from None
        self.viewport = mujoco.MjrRect(0, 0, width, height)

    def draw(self, scene: mujoco.MjvScene, top: str = "", bottom: str = "") -> np.ndarray:
        """Render ``scene`` with text at the top and bottom left; [height, width, 3] uint8, top row first."""
        mujoco.mjr_render(self.viewport, scene, self._mjr)
        for text, where in ((top, mujoco.mjtGridPos.mjGRID_TOPLEFT), (bottom, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT)):
            if text:
                mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, where, self.viewport, text, "", self._mjr)
        rgb = np.empty((self.height, self.width, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.viewport, self._mjr)
        return np.flipud(rgb)  # OpenGL's first row is the bottom one

    def close(self) -> None:
        # Freed explicitly: left to __del__ at interpreter exit, EGL's teardown raises.
        if self._mjr is not None:
            self._mjr.free()
            self._mjr = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# Scene ----------------------------------------------------------------------------------------


def _add_geom(scene: mujoco.MjvScene, kind, size, pos, rgba, mat=None) -> mujoco.MjvGeom:
    if scene.ngeom >= scene.maxgeom:
        raise RuntimeError("scene geom buffer full")  # sized in frames(); a bug if reached
    geom = scene.geoms[scene.ngeom]
    mat = np.eye(3).ravel() if mat is None else mat
    mujoco.mjv_initGeom(geom, kind, np.asarray(size, float), np.asarray(pos, float), mat, rgba)
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return geom


def _add_segment(scene: mujoco.MjvScene, a, b, width_px: float, rgba) -> None:
    # A GL line, not a capsule: a hundred capsules triple the frame time of a software renderer.
    geom = _add_geom(scene, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), rgba)
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width_px, np.asarray(a, float), np.asarray(b, float))


def _add_ghost(scene: mujoco.MjvScene, model, ghost: mujoco.MjData, option) -> None:
    """The arm at the ghost's pose, translucent (its moving geoms only, not the fixed base)."""
    first = scene.ngeom
    mujoco.mjv_addGeoms(model, ghost, option, mujoco.MjvPerturb(), int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scene)
    for i in range(first, scene.ngeom):
        scene.geoms[i].rgba[:] = GHOST_RGBA
        scene.geoms[i].segid = -1


def _geom_boxes(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Corners (min and max) of the world-aligned bounding box of every geom but planes (a floor's
    extent is nominal, often 1e10): [2 G, 3]."""
    keep = model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    rot = data.geom_xmat.reshape(-1, 3, 3)[keep]
    centre = data.geom_xpos[keep] + np.einsum("gij,gj->gi", rot, model.geom_aabb[keep, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), model.geom_aabb[keep, 3:])
    return np.concatenate([centre - half, centre + half])


def _camera(points: np.ndarray, model, width: int, height: int) -> mujoco.MjvCamera:
    """A free camera looking at the bounding box of ``points`` [P, 3] from the front-right, above
    (robot frames here have x forward and z up; the arms are right arms or centred)."""
    lo, hi = points.min(0), points.max(0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
    fovy = math.radians(float(model.vis.global_.fovy))
    fov = min(fovy, 2 * math.atan(math.tan(fovy / 2) * width / height))  # the narrower direction
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre
    cam.distance = 0.95 * radius / math.sin(fov / 2)
    cam.azimuth, cam.elevation = 140.0, -40.0
    return cam


def _frame_times(t_end: float, fps: int) -> np.ndarray:
    n = max(int(math.floor(t_end * fps + 1e-9)), 1)
    times = np.arange(n + 1) / fps
    return times if math.isclose(times[-1], t_end) else np.append(times, t_end)


class Movement(NamedTuple):
    """What a replay needs from a run directory (one seed)."""

    robot: robot_lib.RobotSpec
    model: mujoco.MjModel
    joints: list[int]  # qpos indices of the learned joints
    time: np.ndarray  # [N + 1] s
    q: np.ndarray  # [N + 1, D] final joint trajectory of the seed
    qpos: np.ndarray | None  # [N + 1, nq] every joint as simulated (a user's robot), else None
    via: np.ndarray  # [V, P] via-points: joint values (P = D) or task-space xyz (P = 3)
    task_space: bool
    title: str


def movement(run_dir: Path, seed: int = 0) -> Movement:
    """Read seed ``seed``'s final movement (ConfigError for a bad folder, seed or config)."""
    run_dir = rundir.require_run_dir(run_dir, results=(rundir.TRAJECTORIES,))
    tr = rundir.read_npz(run_dir / rundir.TRAJECTORIES)
    cfg = rundir.read_config(run_dir / rundir.CONFIG)
    try:
        spec = robot_lib.spec(cfg["robot"])
        model = robot_lib.mj_model(spec, timestep=0.01, contacts="off")  # drawn, not simulated
        joints = list(robot_lib.qpos_indices(spec, cfg["task"]["joints"]))
    except (ValueError, KeyError, TypeError, AttributeError) as err:  # e.g. no robot, an unknown joint
        raise ConfigError(f"{run_dir}: unreadable run directory ({err})") from None
    task_space = cfg["task"].get("via", {}).get("space", "joint") == "task"
    shapes = {"time": ("T",), "final": ("S", "T", "D"), "via_times": ("V",), "via_points": ("V", "P")}
    rundir.check_shapes(run_dir / rundir.TRAJECTORIES, tr, shapes, {"D": len(joints), "P": 3 if task_space else len(joints)})
    time, final, via, via_times = (tr[k] for k in ("time", "final", "via_points", "via_times"))
    n_seeds = final.shape[0]
    if not (isinstance(seed, (int, np.integer)) and 0 <= seed < n_seeds):
        raise ConfigError(f"seed {seed}: {run_dir} has {n_seeds} seed(s), expected 0..{n_seeds - 1}")
    if not np.all(np.isfinite(final[seed])):
        raise ConfigError(f"seed {seed}: the final movement in {run_dir} is not finite (the run diverged)")
    seed_id = int(cfg.get("seed") or 0) + seed  # the run's seeds are config seed + 0, 1, ...
    title = f"{spec.name}: final movement" + (f" (seed {seed_id})" if n_seeds > 1 else "")
    qpos = tr["final_qpos"][seed] if "final_qpos" in tr and tr["final_qpos"].shape[-1] == model.nq else None
    return Movement(spec, model, joints, time, final[seed], qpos, np.asarray(via, float).reshape(len(via_times), -1),
                    task_space, title)


def frames(run_dir: Path, *, seed: int = 0, fps: int = 20, width: int = 480, height: int = 360) -> list[np.ndarray]:
    """RGB frames [height, width, 3] of seed ``seed``'s final movement, one every 1/fps s and one at T."""
    mv = movement(run_dir, seed)
    model, idx, spec, via = mv.model, mv.joints, mv.robot, mv.via
    t_frames = _frame_times(float(mv.time[-1]), fps)
    q_frames = np.stack([np.interp(t_frames, mv.time, mv.q[:, j]) for j in range(mv.q.shape[1])], axis=-1)

    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site) if spec.site else -1
    seen, path = [], []
    for k, qf in enumerate(q_frames):  # forward kinematics of every frame: the path and what the camera must see
        _pose(data, mv, t_frames[k], qf)
        mujoco.mj_kinematics(model, data)
        seen.append(_geom_boxes(model, data))
        if site >= 0:
            path.append(data.site_xpos[site].copy())
    path = np.array(path)

    ghosts = []
    if not mv.task_space:
        for point in via:
            ghost = mujoco.MjData(model)
            ghost.qpos[idx] = point
            mujoco.mj_kinematics(model, ghost)
            ghosts.append(ghost)
            seen.append(_geom_boxes(model, ghost))
        legend = "blue ghost: via-point pose   red: hand path"
    else:
        seen.append(via)
        legend = "gold: via-point   red: hand path"
    seen = np.concatenate(seen)
    camera = _camera(seen, model, width, height)  # a free camera; the file's own where it has one
    if model.ncam:
        camera.type, camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, 0
    floor = seen[:, 2].min()  # a floor under everything, for depth
    floor_size = 2.0 * float(np.ptp(seen[:, :2], axis=0).max()) + 0.1
    own_floor = bool(np.any(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE))

    option = mujoco.MjvOption()
    scene = mujoco.MjvScene(model, maxgeom=(1 + len(ghosts)) * model.ngeom + len(via) + len(path) + 16)
    via_radius = 0.015 * camera.distance
    images = []
    with Offscreen(model, width, height) as gl:
        for k, qf in enumerate(q_frames):
            _pose(data, mv, t_frames[k], qf)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)  # lights follow their bodies; kinematics alone leaves them at 0
            mujoco.mjv_updateScene(model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
            # Shadow maps cost two thirds of a frame on a software renderer (llvmpipe, OSMesa).
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            if not own_floor:  # a floor of the model's own would fight with ours for depth
                _add_geom(scene, mujoco.mjtGeom.mjGEOM_PLANE, [floor_size, floor_size, 0.05],
                          [*camera.lookat[:2], floor], FLOOR_RGBA)
            for ghost in ghosts:
                _add_ghost(scene, model, ghost, option)
            if mv.task_space:
                for point in via:
                    sphere = _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [via_radius] * 3, point, VIA_RGBA)
                    sphere.emission = 0.6  # glows a little, to be seen against the arm
            for i in range(len(path) - 1):  # the path travelled so far, bright; the rest faint
                done = i < k
                _add_segment(scene, path[i], path[i + 1], 3.0 if done else 1.5, PATH_RGBA if done else PATH_AHEAD_RGBA)
            images.append(gl.draw(scene, f"{mv.title}   t = {t_frames[k]:.2f} s", legend))
    if any(_one_colour(image) for image in images):
        raise RenderError(f"{run_dir}: a rendered frame is all one colour (the camera sees nothing); not written")
    return images


def _one_colour(image: np.ndarray) -> bool:
    """Whether the picture between the captions (the middle 70 % of the rows) is one colour."""
    rows = image.shape[0]
    middle = image[int(0.15 * rows): int(0.85 * rows)].reshape(-1, image.shape[-1])
    return bool(np.ptp(middle, axis=0).max() == 0)


class RenderError(RuntimeError):
    """Frames that show nothing (all one colour): refused, nothing written."""


def _pose(data: mujoco.MjData, mv: Movement, t: float, q: np.ndarray) -> None:
    """The configuration at time ``t``: every joint as simulated (a user's robot: its DMP step
    nearest ``t``), else the model's qpos0 (a free joint's unit quaternion) with the learned
    joints at ``q``."""
    if mv.qpos is not None and np.all(np.isfinite(mv.qpos)):
        data.qpos[:] = mv.qpos[int(np.argmin(np.abs(mv.time - t)))]
    else:
        data.qpos[:] = mv.model.qpos0
    data.qpos[mv.joints] = q


# Writing --------------------------------------------------------------------------------------


def _check_out(out: Path) -> Path:
    if out.suffix.lower() not in FORMATS:
        raise ConfigError(f"--out {out}: expected a {' or '.join(FORMATS)} file")
    if out.is_dir():
        raise ConfigError(f"--out {out}: is a directory")
    parent = out.parent
    if not parent.is_dir():
        raise ConfigError(f"--out {out}: no directory {parent}")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ConfigError(f"--out {out}: not writable")
    if out.suffix.lower() == ".mp4":
        try:
            import imageio.v2  # noqa: F401 - lazy: an optional MP4 writer, asked for by the file name
            import imageio_ffmpeg  # noqa: F401 - lazy: its ffmpeg binary
        except ImportError:
            raise ConfigError(f"--out {out}: MP4 needs imageio and imageio-ffmpeg "
                              "(pip install imageio imageio-ffmpeg); a .gif needs nothing more") from None
    return out


def _write(out: Path, images: list[np.ndarray], fps: int) -> None:
    tmp = out.with_name(f".{out.name}.tmp{out.suffix}")  # complete or absent, as the run files
    try:
        if out.suffix.lower() == ".mp4":
            import imageio.v2 as imageio  # lazy: the optional MP4 writer

            imageio.mimwrite(tmp, images, fps=fps, macro_block_size=2)
        else:
            from PIL import Image  # lazy: the GIF writer (matplotlib's Pillow)

            pictures = [Image.fromarray(img) for img in images]
            pictures[0].save(tmp, format="GIF", save_all=True, append_images=pictures[1:],
                             duration=round(1000 / fps), loop=0)
        os.replace(tmp, out)
    except OSError as err:  # a full disk, a folder gone: one line, and no half-written file
        raise ConfigError(f"--out {out}: cannot write it ({err.strerror or err})") from None
    finally:
        tmp.unlink(missing_ok=True)


def render(run_dir: Path, out: Path | None = None, *, seed: int = 0, fps: int = 20,
           width: int = 480, height: int = 360) -> Path:
    """Write the final movement of ``seed`` (an index 0..n_seeds-1) as a GIF/MP4; its path.

    Default ``out``: ``run_dir/render.gif``. ConfigError, before anything is written, for a folder
    that is not a run directory, a seed out of range, a bad fps/size, an unwritable ``out`` or no
    OpenGL backend.
    """
    run_dir = rundir.require_run_dir(run_dir, results=(rundir.TRAJECTORIES,))
    if not (isinstance(fps, (int, np.integer)) and 1 <= fps <= MAX_FPS):
        raise ConfigError(f"fps {fps}: expected an integer in 1..{MAX_FPS}")
    for name, value in (("width", width), ("height", height)):
        if not (isinstance(value, (int, np.integer)) and 16 <= value <= 4096):
            raise ConfigError(f"{name} {value}: expected an integer number of pixels in 16..4096")
    out = _check_out(Path(out) if out is not None else run_dir / "render.gif")
    _write(out, frames(run_dir, seed=seed, fps=fps, width=width, height=height), fps)
    return out


def main(run_dir: str, out: str | None, seed: int, fps: int) -> Path:
    """``tsjax render RUN_DIR [--out FILE] [--seed I] [--fps N]``."""
    return render(Path(run_dir), None if out is None else Path(out), seed=seed, fps=fps)
