"""Spreading a batch of formations over the XLA devices (GPUs, or CPU cores split into devices with
``--xla_force_host_platform_device_count``): the batch is padded to a multiple of the devices and each device
maps over its own share."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def shard_map(fn, **kwargs):
    """``shard_map`` without the replication checks (the loops' carries start replicated and become per-device)."""
    if hasattr(jax, "shard_map"):
        return jax.shard_map(fn, check_vma=False, **kwargs)
    from jax.experimental.shard_map import shard_map  # jax < 0.6

    return shard_map(fn, check_rep=False, **kwargs)


def spread(tables):
    """(tables, mesh, B): the batch padded to a multiple of the devices and placed across them (one device or a
    batch of one: unchanged, mesh None)."""
    count = jax.tree.leaves(tables)[0].shape[0]
    devices = jax.devices()
    n = min(len(devices), count)
    if n < 2:
        return tables, None, count
    mesh = jax.sharding.Mesh(np.array(devices[:n]), ("batch",))
    pad = -count % n
    if pad:
        tables = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), tables)
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    return jax.device_put(tables, sharding), mesh, count
