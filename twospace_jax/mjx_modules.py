"""MuJoCo MJX's modules, imported on their first use and silently.

MJX costs ~2 s of imports (its mesh collision code, trimesh) that a run on MuJoCo C or the
kinematic backend never needs, and on import it says "Failed to import warp" (the optional
MuJoCo-Warp backend, which we do not use; stderr, in this MuJoCo) where ``tsjax run --json`` keeps
its output clean. :data:`mjx` and :data:`collision_driver` stand for the modules and import them,
with both streams muted, on their first attribute access: every user of MJX in the package goes
through them (``sim.mjx``, ``contacts``).
"""

import contextlib
import importlib
import io


class _Lazy:
    """The module ``name``, imported on its first attribute access."""

    def __init__(self, name: str):
        self._name, self._module = name, None

    def __getattr__(self, attribute: str):
        if self._module is None:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                self._module = importlib.import_module(self._name)
        return getattr(self._module, attribute)


mjx = _Lazy("mujoco.mjx")
collision_driver = _Lazy("mujoco.mjx._src.collision_driver")  # which geom pairs MJX collides
