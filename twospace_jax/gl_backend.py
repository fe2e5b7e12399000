"""The offscreen OpenGL backend that ``MUJOCO_GL`` names, read without importing mujoco.

``import mujoco`` raises on a MUJOCO_GL value it does not know, which would break every command and
not only ``tsjax render``; so the command line checks the variable here, before anything imports
mujoco (see ``cli.main``), and :mod:`twospace_jax.render` picks its GL context from here.
"""

import os
import platform

from twospace_jax.errors import ConfigError

# MUJOCO_GL value -> module with a GLContext(max_width, max_height) (as mujoco's own gl_context).
BACKENDS = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw", "glx": "mujoco.glfw",
            "cgl": "mujoco.cgl"}
# Those mujoco accepts on each system (mujoco/rendering/classic/gl_context.py), the default first.
ON_SYSTEM = {"Linux": ("egl", "osmesa", "glfw", "glx"), "Darwin": ("cgl", "glfw")}


def choices() -> tuple[str, ...]:
    """The MUJOCO_GL values for offscreen rendering on this system, the default (when unset) first."""
    return ON_SYSTEM.get(platform.system(), ("glfw",))


def backend() -> str:
    """The backend MUJOCO_GL asks for (unset or empty: the system's default); ConfigError naming
    the valid values for any other value."""
    name = os.environ.get("MUJOCO_GL", "").strip().lower()  # as mujoco reads it
    if not name:
        return choices()[0]
    if name not in choices():
        raise ConfigError(f"MUJOCO_GL={name}: expected one of {', '.join(choices())} "
                          "for offscreen rendering (or unset)")
    return name


def drop_invalid() -> None:
    """Remove from the environment a MUJOCO_GL that :func:`backend` refuses, before mujoco is
    imported: a command that draws nothing then works whatever the variable says."""
    try:
        backend()
    except ConfigError:
        del os.environ["MUJOCO_GL"]
