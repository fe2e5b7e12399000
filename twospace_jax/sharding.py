"""Spreading the batch axis of a study over every visible device (DESIGN §5).

Runs are independent, so the leading batch axis of (hyper, state) is sharded over a 1-D device
mesh and the model is replicated; XLA then runs each device's share with no communication. A
batch that does not divide the device count is padded by repeating its last run (padding is
computed and thrown away). Multi-host: call ``cluster.initialize`` first; ``jax.devices()`` then
lists every process's devices and the same code shards across all of them: :func:`place` puts
host copies (every process holds the whole batch), :func:`gather` brings results back to each.
"""

import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DEVICES_ENV = "TSJAX_DEVICES"  # use only the first N devices (benchmarks: 1 device vs all)


def mesh(n_devices: int | None = None) -> Mesh:
    """1-D mesh over every visible device, or the first ``n_devices`` (default: the environment
    variable TSJAX_DEVICES if set, else all)."""
    devices = jax.devices()
    if n_devices is None and os.environ.get(DEVICES_ENV):
        n_devices = int(os.environ[DEVICES_ENV])
    if n_devices is not None:
        if not 1 <= n_devices <= len(devices):
            raise ValueError(f"{DEVICES_ENV}/n_devices: expected 1..{len(devices)}, got {n_devices}")
        devices = devices[:n_devices]
    return Mesh(np.array(devices), ("batch",))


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
    return tuple(jax.tree.map(lambda x: _put(x, split), pad(tree, n, size)) for tree in batched)


def _put(x, split: NamedSharding):
    """``x`` with its leading axis sharded. Across processes only host arrays can be put (each
    process passes the same whole array and keeps its rows), so a device array goes via the host,
    a typed PRNG key as its raw key data."""
    if jax.process_count() == 1:
        return jax.device_put(x, split)
    if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(_put(jax.random.key_data(x), split), impl=jax.random.key_impl(x))
    return jax.device_put(np.asarray(x), split)


def gather(tree):
    """A pytree of (batched) results as host NumPy arrays, whole, in every process. Across
    processes a result that spans other processes' devices is all-gathered (every process must
    call this); typed PRNG keys come back as typed keys on the default device."""
    return jax.tree.map(_gather, tree)


def _gather(x):
    if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(_gather(jax.random.key_data(x)), impl=jax.random.key_impl(x))
    if not isinstance(x, jax.Array) or x.is_fully_addressable:
        return np.asarray(jax.device_get(x))
    if x.is_fully_replicated:  # every process holds all of it
        return np.asarray(x.addressable_data(0))
    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def one_by_one(f: Callable) -> Callable:
    """``f`` (of one problem) batched as a loop, not as one batched call, where several CPU
    devices run at once: jaxlib's batched LAPACK kernels (eigh, lstsq) wait on the thread pool
    that the devices' executions fill, and hang when each device holds two or more problems (seen
    in gdb: ``ParallelBatchMap`` in ``lapack_ssyevd_ffi``). Elsewhere ``f`` itself (GPUs, one CPU
    device: the same numbers, batched). Decided when traced."""
    if jax.default_backend() == "cpu" and jax.local_device_count() > 1:
        return jax.custom_batching.sequential_vmap(f)
    return f


def reshard(device_mesh: Mesh, tree):
    """Re-assert the batch sharding of a program's output before it goes back in.

    XLA returns zero-size leaves (an empty re-use or elite buffer: ``[B, 0, ...]``) replicated,
    and a program lowered with them batch-sharded refuses them on the next call. Leaves that are
    already batch-sharded are not copied. Across processes a leaf cannot be put to another
    sharding on the devices: it goes via the host (:func:`gather`).
    """
    split = NamedSharding(device_mesh, PartitionSpec("batch"))
    if jax.process_count() == 1:
        return jax.device_put(tree, split)
    return jax.tree.map(lambda x: x if x.sharding == split else _put(_gather(x), split), tree)
