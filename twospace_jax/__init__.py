"""twospace_jax: robot motor-skill learning in two spaces (DMP + PI² + GMM basis refit) in JAX/MJX."""

import importlib

__version__ = "0.1.0"  # pyproject.toml reads it from here

# Public name -> the module that defines it. Imported on first use, not with the package: the command
# line must see the environment (MUJOCO_GL) before anything imports mujoco, and `tsjax --version`
# or a usage error should not wait for JAX.
_EXPORTS = {"Config": "config", "ConfigError": "errors", "Motion": "policy", "Policy": "policy", "Result": "api",
            "gmm": None, "load_config": "api", "load_policy": "api", "run": "api", "sweep": "api"}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = _EXPORTS[name]
    if module is None:
        return importlib.import_module(f"{__name__}.{name}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
