"""NaN-safe primitives: values and gradients stay finite at the singular points the model meets."""

from __future__ import annotations

import jax.numpy as jnp


def safe_sqrt(sq):
    """sqrt with a zero (not NaN/inf) gradient at 0 — the double-where trick."""
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def safe_norm(x, axis=-1):
    """Euclidean norm whose gradient is 0 (not NaN) where x = 0 (e.g. zero drift at the start)."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))
