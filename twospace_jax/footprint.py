"""How much memory a run will need, estimated from its shapes before anything is built or written.

The estimate counts the program's main arrays (bytes, per run of the batch): the R + 1 roll-outs'
per-step features, projected noise and trajectories, the robot's recorded motion, PI²'s covariance,
the elite buffer and its mixture refit, and, on the host, the per-update metrics of every run. It
is checked against what is available — a GPU's ``bytes_limit``, else the host's ``MemAvailable`` —
so a shape that cannot fit is refused (exit 2) with the estimate instead of failing mid-run with
RESOURCE_EXHAUSTED after a half-made run folder. ``tests/test_bad_input.py`` compares it with XLA's
own ``compiled.memory_analysis()``.

With ``randomize`` (K models per update, every roll-out on each), a roll-out keeps
:data:`MJX_STEP_VALUES` numbers per model and step. Measured as the peak resident memory
(``ru_maxrss``) of ``tsjax run configs/nao.yaml`` (MJX, delay randomised, 10 roll-outs, one update)
above that of K = 1, on the 2-core CPU: K = 1024, 100 steps: 0.565 GB, estimated 0.623 GB (measured
/ estimate 0.91); K = 2048: 1.186 GB, estimated 1.246 GB (0.95); K = 1024, 50 steps: 0.331 GB,
estimated 0.334 GB (0.99). XLA's own analysis of that program (20 steps, K = 64) is 0.7x the estimate.
The issue's K = 10000 (100 steps) is ~6.1 GB; the range of ``randomize.per_update`` ends at 1000.
"""

import math
import os
from typing import NamedTuple

import jax
import numpy as np

from twospace_jax import sim, types
from twospace_jax.config import Config
from twospace_jax.errors import ConfigError

MJX_DATA_VALUES = 1024  # numbers of one MJX data pytree of the shipped robots live per roll-out
MJX_STEP_VALUES = 128  # with K > 1 models: numbers a roll-out keeps per model and step (module docstring)
HOST_BYTES_PER_ROW = 1024  # one (run, update) metrics row on the host: arrays + its metrics.jsonl line
HEADROOM = 0.8  # use at most this share of the memory available


class Estimate(NamedTuple):
    """Bytes per run of the batch (device), and per run on the host; the largest device term's keys."""

    device: int
    host: int
    keys: str  # the config keys that make the largest term


def estimate(cfg: Config) -> Estimate:
    """The memory one run of ``cfg`` needs: device bytes (per compiled call), host bytes (metrics)."""
    d, p = cfg.dmp, cfg.pi2
    n_dofs = len(cfg.task.joints)
    weights = d.n_basis * (2 if d.forcing == "ilwr" else 1)
    rollouts = p.n_rollouts + 1  # and the noise-free mean
    models = cfg.randomize.per_update if cfg.randomize and cfg.randomize.randomized() else 1  # each roll-out on K
    # Measured against XLA on CPU (float32): kinematic ~(M + 12..22) values per roll-out, step and
    # joint; MJX (NAO, 10 and 40 roll-outs) ~8 more per roll-out and step plus its data pytree.
    terms = {
        "pi2.n_rollouts x dmp.n_steps x dmp.n_basis": rollouts * d.n_steps * n_dofs * (weights + 16),
        "dmp.n_basis": 3 * n_dofs * weights * weights,  # covariance in the state, its update and output
    }
    if sim.needs_model(cfg.sim.backend, cfg.task.via.space == "task"):
        key = "pi2.n_rollouts x dmp.n_steps" + (" x randomize.per_update" if models > 1 else "")
        terms[key] = rollouts * models * (d.n_steps * (MJX_STEP_VALUES if models > 1 else 8) + MJX_DATA_VALUES)
    if cfg.twospace.n_phases > 1:  # the elites' points s_t, y_t and their responsibilities
        terms["twospace.n_elites x dmp.n_steps"] = cfg.twospace.n_elites * (d.n_steps * n_dofs * (d.n_basis + 8)
                                                                              + n_dofs * weights)
    keys = max(terms, key=terms.get)
    host = cfg.n_updates * HOST_BYTES_PER_ROW + (d.n_steps + 1) * n_dofs * 8 * 8
    itemsize = np.dtype(types.float_dtype()).itemsize  # float32, or float64 under x64
    return Estimate(itemsize * sum(terms.values()), host, keys)


def host_available() -> int:
    """Bytes of host memory available now (``MemAvailable``; elsewhere the physical pages free)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def device_available() -> int:
    """Bytes one device may hold: a GPU's ``bytes_limit``; a CPU device shares the host's memory."""
    device = jax.local_devices()[0]
    stats = device.memory_stats() if device.platform != "cpu" else None
    return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else host_available()


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_run(cfg: Config, device_limit: int | None = None) -> Estimate:
    """Refuse a config of which even ONE run cannot fit (ConfigError naming the shape keys)."""
    need = estimate(cfg)
    limit = device_available() if device_limit is None else device_limit
    if need.device > HEADROOM * limit:
        raise ConfigError(f"{need.keys}: one run needs about {_gb(need.device)} of device memory, "
                          f"{_gb(limit)} available; lower these")
    return need


def check_batch(configs: list[Config], seeds: int, max_batch: int | None, n_devices: int | None = None,
                device_limit: int | None = None, host_limit: int | None = None) -> None:
    """Refuse a batch (settings x seeds) that cannot fit, before anything is written.

    The seeds must stay int32 keys; the host keeps every run's metrics; a device holds one chunk
    of ``max_batch`` runs (default: all) spread over ``n_devices``. Where the chunk is the cause, the
    error names a ``--max-batch`` that fits. Every config passed :func:`check_run` (one run fits).
    """
    n_devices = n_devices or jax.device_count()
    top = max(c.seed for c in configs) + seeds - 1
    if top >= types.SEED_LIMIT:
        raise ConfigError(f"--seeds: seed + N - 1 = {top} must stay below 2^31 (the seeds are int32 keys); "
                          f"expected at most {types.SEED_LIMIT - max(c.seed for c in configs)} seeds")
    per_run = max((estimate(c) for c in configs), key=lambda e: e.device)
    n_runs = len(configs) * seeds
    host_limit = host_available() if host_limit is None else host_limit
    host = n_runs * max(estimate(c).host for c in configs)
    if host > HEADROOM * host_limit:
        raise ConfigError(f"--seeds: {n_runs} runs x {configs[0].n_updates} updates need about {_gb(host)} "
                          f"of host memory for their metrics, {_gb(host_limit)} available; run fewer")
    limit = device_available() if device_limit is None else device_limit
    chunk = min(n_runs, max_batch or n_runs)
    need = math.ceil(chunk / n_devices) * per_run.device
    if need > HEADROOM * limit:  # check_run (in prepare) made sure one run fits: fits >= n_devices
        fits = int(HEADROOM * limit // per_run.device) * n_devices
        raise ConfigError(f"--max-batch: {chunk} runs at once need about {_gb(need)} of device memory, "
                          f"{_gb(limit)} available; use --max-batch {fits} (or fewer --seeds)")
