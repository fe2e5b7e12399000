"""A job of several processes (hosts): start-up, agreement on the config, and who writes.

Every process runs the same command with ``JAX_COORDINATOR_ADDRESS`` (host:port of process 0),
``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` set (under SLURM: from ``srun``'s SLURM_NTASKS and
SLURM_PROCID, see docs/sweeps-and-clusters.md). Only these start a job: a command inside a SLURM allocation but not
started by ``srun`` for every task stays one process. The devices of every process then
form one mesh (:mod:`twospace_jax.sharding`), every process computes the same host-side results,
and only process 0 writes files (:func:`is_writer`). Each failure to start is one ConfigError
within ``TSJAX_CLUSTER_TIMEOUT`` seconds, never a hang or a crash of the runtime.
"""

import os
import socket
import time

import jax
import numpy as np
from jax.experimental import multihost_utils

from twospace_jax import config
from twospace_jax.errors import ConfigError

COORDINATOR, N_PROCESSES, PROCESS_ID = "JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"
TIMEOUT = "TSJAX_CLUSTER_TIMEOUT"  # seconds to wait for the coordinator (and every process)
DEFAULT_TIMEOUT = 120


def _integer(name: str, low: int, high: int | None = None) -> int:
    """The environment variable ``name`` as an integer in [low, high]; ConfigError naming it."""
    text = os.environ.get(name)
    bound = f"{low}..{high}" if high is not None else f">= {low}"
    if text is None:
        raise ConfigError(f"{name}: not set; expected an integer {bound} (a job started by hand needs "
                          f"{COORDINATOR}, {N_PROCESSES} and {PROCESS_ID})")
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        raise ConfigError(f"{name}: expected an integer {bound}, got {text!r}")
    return value


def _address(text: str) -> tuple[str, int]:
    """host:port of the coordinator; ConfigError naming the variable."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"{COORDINATOR}: expected host:port of process 0, got {text!r}")
    return host.strip("[]"), int(port)


def _wait_for(host: str, port: int, timeout: float) -> None:
    """Until the coordinator accepts a connection. The runtime aborts the whole process with a
    stack trace when it cannot register, so a process other than 0 first checks that it can."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return
        except OSError as err:
            if time.monotonic() > deadline:
                raise ConfigError(f"{COORDINATOR}: no coordinator (process 0) answered at {host}:{port} "
                                  f"within {timeout:g} s ({err.strerror or err}); start process 0 there "
                                  f"or raise {TIMEOUT}") from None
            time.sleep(0.2)


def initialize() -> None:
    """``jax.distributed.initialize`` where a job of several processes was set up, else nothing.

    Must come before any JAX computation; a second call does nothing. On CPU the processes
    exchange results through gloo."""
    given = [name for name in (COORDINATOR, N_PROCESSES, PROCESS_ID) if os.environ.get(name)]
    if not given or jax.distributed.is_initialized():
        return
    if given[0] != COORDINATOR:  # each process would run alone, and every one would write
        raise ConfigError(f"{COORDINATOR}: not set but {given[0]} is; expected host:port of process 0")
    timeout = _integer(TIMEOUT, 1) if os.environ.get(TIMEOUT) else DEFAULT_TIMEOUT
    n = _integer(N_PROCESSES, 1)
    rank = _integer(PROCESS_ID, 0, n - 1)
    host, port = _address(os.environ[COORDINATOR])
    if rank > 0:
        _wait_for(host, port, timeout)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(os.environ[COORDINATOR], n, rank, initialization_timeout=timeout)


def is_writer() -> bool:
    """Does this process write the output folder? Only process 0 (every process has the results)."""
    return jax.process_index() == 0


def agree(digest: str) -> None:
    """Check that every process resolved the same config (``digest``: a hash of it); ConfigError
    on every process if one differs. Nothing to check in a single process."""
    if jax.process_count() == 1:
        return
    mine = np.frombuffer(digest.encode(), np.uint8)
    try:
        every = np.asarray(multihost_utils.process_allgather(mine))
    except jax.errors.JaxRuntimeError:  # gloo's deadline (30 s): another process stopped before it
        raise ConfigError(f"{N_PROCESSES}={jax.process_count()}: another process of the job stopped before "
                          f"the config check; its own output says why") from None
    differ = [p for p in range(every.shape[0]) if not np.array_equal(every[p], every[0])]
    if differ:
        raise ConfigError(f"{PROCESS_ID}={differ[0]}: resolved another config than process 0 (hash "
                          f"{every[differ[0]].tobytes().decode()} vs {every[0].tobytes().decode()}); start every "
                          f"process with the same command, config files and --set")


def agree_configs(cfgs, seeds: int, max_batch: int | None) -> None:
    """:func:`agree` on the resolved configs of a run or sweep and how it is batched."""
    agree(config.fingerprint(cfgs, seeds=seeds, max_batch=max_batch))


def anywhere(flag: bool) -> bool:
    """``flag`` of any process, the same on all (a decision that starts collective work, such as
    gathering the state for a checkpoint, must be taken by every process or none)."""
    if jax.process_count() == 1:
        return flag
    return bool(np.any(multihost_utils.process_allgather(np.asarray(flag))))
