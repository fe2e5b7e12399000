"""twospace_jax: robot motor-skill learning in two spaces (DMP + PI² + GMM basis refit) in JAX/MJX."""

from twospace_jax import gmm
from twospace_jax.config import Config, load_config
from twospace_jax.errors import ConfigError
from twospace_jax.runner import Result, run

__all__ = ["Config", "ConfigError", "Result", "gmm", "load_config", "run"]
