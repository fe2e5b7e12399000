"""Replaying a run in MuJoCo: a GIF with moving frames of the asked size, and every bad input
(folder, seed, fps, output file, no OpenGL) refused with one line before anything is written."""

import sys
import types
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from twospace_jax import cli, render
from twospace_jax.errors import ConfigError

NAO = Path(__file__).parents[1] / "configs" / "nao.yaml"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "run"
    assert cli.main(["run", str(NAO), "--set", "pi2.n_updates=6", "--set", "sim.backend=kinematic",
                     "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def gl(run_dir):
    """Skip (with the reason) only where this machine has no offscreen OpenGL backend."""
    model = render.movement(run_dir).model
    try:
        render.Offscreen(model, 32, 32).close()
    except ConfigError as err:
        # Drawing pixels needs a real GL library (libEGL or OSMesa); what a user without one gets
        # (one clear line) is tested with fakes by test_no_opengl_is_one_line_naming_what_to_install.
        pytest.skip(f"no offscreen OpenGL backend here (install libEGL or OSMesa to test drawing): {err}")


def gif_frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as img:
        assert img.format == "GIF"
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(img)]


def test_gif_has_moving_frames_of_the_asked_size(run_dir, gl, tmp_path):
    out = render.render(run_dir, tmp_path / "arm.gif", fps=4, width=96, height=72)
    assert out == tmp_path / "arm.gif"
    frames = gif_frames(out)
    assert len(frames) >= 2
    assert all(f.shape == (72, 96, 3) for f in frames)
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])  # the arm moves
    assert frames[0].std() > 5  # a picture, not a blank frame
    with Image.open(out) as img:
        assert img.info.get("duration") == 250  # ms per frame at 4 fps


def test_frames_cover_the_movement(run_dir, gl):
    frames = render.frames(run_dir, fps=2, width=64, height=48)
    assert len(frames) == 11  # t = 0, 0.5, ..., 5 s
    assert frames[0].shape == (48, 64, 3) and frames[0].dtype == np.uint8


def test_main_writes_render_gif_into_the_run(run_dir, gl):
    out = render.main(str(run_dir), None, 0, 2)
    assert out == run_dir / "render.gif"
    assert gif_frames(out)[0].shape == (360, 480, 3)
    out.unlink()


def _fake_gl(monkeypatch, module):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setitem(render.BACKENDS, "egl", module)


@pytest.mark.parametrize("broken", ["missing module", "context fails"])
def test_no_opengl_is_one_line_naming_what_to_install(run_dir, tmp_path, monkeypatch, broken):
    if broken == "missing module":  # as when PyOpenGL cannot load libEGL
        _fake_gl(monkeypatch, "twospace_jax._no_such_gl_backend")
    else:  # as when the library loads but no display/device can be opened

        class GLContext:
            def __init__(self, width, height):
                raise RuntimeError("Cannot initialize a EGL device display.\nsecond line")

        monkeypatch.setitem(sys.modules, "fake_gl", types.SimpleNamespace(GLContext=GLContext))
        _fake_gl(monkeypatch, "fake_gl")
    out = tmp_path / "arm.gif"
    with pytest.raises(ConfigError) as err:
        render.render(run_dir, out, fps=2, width=64, height=48)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("no OpenGL backend for offscreen rendering (MUJOCO_GL=egl")
    assert "MUJOCO_GL=osmesa" in message and "libosmesa6" in message
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_unknown_mujoco_gl_value(run_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(ConfigError, match=r"MUJOCO_GL=vulkan: expected one of egl, osmesa"):
        render.render(run_dir, tmp_path / "arm.gif")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": 1}, r"seed 1: .* has 1 seed\(s\), expected 0\.\.0"),
        ({"seed": -1}, r"seed -1"),
        ({"fps": 0}, r"fps 0: expected an integer in 1\.\.60"),
        ({"width": 4}, r"width 4"),
        ({"out": "arm.png"}, r"arm\.png: expected a \.gif or \.mp4 file"),
        ({"out": "nowhere/arm.gif"}, r"no directory .*nowhere"),
    ],
)
def test_bad_input_fails_before_writing(run_dir, tmp_path, kwargs, match):
    if "out" in kwargs:
        kwargs["out"] = tmp_path / kwargs["out"]
    with pytest.raises(ConfigError, match=match):
        render.render(run_dir, kwargs.pop("out", tmp_path / "arm.gif"), **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_not_a_run_directory(tmp_path):
    with pytest.raises(ConfigError, match=r"not a run directory"):
        render.main(str(tmp_path), None, 0, 20)
    with pytest.raises(ConfigError, match=r"not a run directory"):
        render.main(str(tmp_path / "nowhere"), None, 0, 20)
    assert list(tmp_path.iterdir()) == []


def test_mp4_needs_imageio_ffmpeg(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails, installed or not
    with pytest.raises(ConfigError, match=r"MP4 needs imageio and imageio-ffmpeg"):
        render.main(str(run_dir), str(tmp_path / "arm.mp4"), 0, 20)
    assert list(tmp_path.iterdir()) == []


def test_diverged_movement_is_refused(run_dir, tmp_path):
    import shutil

    bad = tmp_path / "diverged"
    shutil.copytree(run_dir, bad, ignore=shutil.ignore_patterns("checkpoints"))
    tr = dict(np.load(bad / "trajectories.npz"))
    tr["final"][0, 40:] = np.nan
    np.savez(bad / "trajectories.npz", **tr)
    with pytest.raises(ConfigError, match=r"seed 0: the final movement .* is not finite"):
        render.render(bad)
    assert not (bad / "render.gif").exists()
