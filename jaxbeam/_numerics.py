"""Numerical primitives: NaN-safe roots and norms, and values XLA must compute once."""

from __future__ import annotations

import jax.numpy as jnp


def safe_sqrt(sq):
    """sqrt with a zero (not NaN/inf) gradient at 0 — the double-where trick."""
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def safe_norm(x, axis=-1):
    """Euclidean norm whose gradient is 0 (not NaN) where x = 0 (e.g. zero drift at the start)."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))


def computed_once(*arrays):
    """The arrays unchanged (bit for bit where finite, but for the sign of a zero), each computed once.

    XLA's CPU compiler fuses a producer into every loop that reads it and, inside a loop, evaluates it once per
    output element: a cos φ read by eight (batch, robot, wheel) loops was evaluated 32 times per sample. A product
    with the identity matrix is exact (x·1 + y·0 = x) but not elementwise, so its inputs are computed in one loop
    and its result is read from memory. (An optimisation barrier would say this more plainly, but the CPU
    compiler removes barriers before it fuses.) It costs a small matrix product, so use it where the copies
    would cost more (:func:`jaxbeam.dh.chain_cos_sin`).

    Args:
        *arrays: k ≥ 1 arrays of one shape and dtype.

    Returns:
        A tuple of the k arrays.
    """
    stacked = jnp.stack(arrays, -1)
    stacked = stacked @ jnp.eye(len(arrays), dtype=stacked.dtype)
    return tuple(stacked[..., k] for k in range(len(arrays)))
