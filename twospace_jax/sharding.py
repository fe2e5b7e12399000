"""Spreading the batch axis of a study over every visible device (DESIGN §5).

Runs are independent, so the leading batch axis of (hyper, state) is sharded over a 1-D device
mesh and the model is replicated; XLA then runs each device's share with no communication. A
batch that does not divide the device count is padded by repeating its last run (padding is
computed and thrown away). Multi-host: call :func:`initialize` first; ``jax.devices()`` then
lists every host's devices and the same code shards across all of them.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def initialize() -> None:
    """``jax.distributed.initialize()`` when a cluster launcher set the coordinator address.

    JAX reads JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID (or detects SLURM,
    Open MPI and Cloud TPU environments itself).
    """
    if os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("SLURM_JOB_ID"):
        jax.distributed.initialize()


def mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("batch",))


def padded_size(n: int, n_devices: int) -> int:
    return -(-n // n_devices) * n_devices


def pad(tree, n: int, size: int):
    """Pad the leading axis from n to size by repeating the last entry."""
    if size == n:
        return tree
    index = jnp.minimum(jnp.arange(size), n - 1)
    return jax.tree.map(lambda x: x[index], tree)


def take(tree, rows: range, size: int):
    """Rows [start, stop) of the leading axis, padded to ``size`` (a chunk of a large study)."""
    part = jax.tree.map(lambda x: x[rows.start : rows.stop], tree)
    return pad(part, len(rows), size)


def unpad(tree, n: int):
    return jax.tree.map(lambda x: x[:n], tree)


def place(device_mesh: Mesh, *batched):
    """Pad batched pytrees to a multiple of the device count and shard their leading axis.

    Models are not placed: jit replicates them, and MJX keeps some fields as NumPy arrays on
    purpose (static sizes), which ``device_put`` would turn into traced arrays.
    """
    n = jax.tree.leaves(batched[0])[0].shape[0]
    size = padded_size(n, device_mesh.size)
    split = NamedSharding(device_mesh, PartitionSpec("batch"))
    return tuple(jax.device_put(pad(tree, n, size), split) for tree in batched)
