"""Trace-time argument checks shared by the public functions (shapes and dtypes are static under jit)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import device_array


def as_float(name: str, x) -> jax.Array:
    """``x`` as a real floating array; integers become the default float. Raises ValueError otherwise."""
    try:
        arr = x if isinstance(x, jax.Array) else np.asarray(x)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}={x!r} is not an array of numbers") from err
    if arr.dtype.kind in "OSUVMm":  # objects, strings, dates: JAX has no such arrays
        raise ValueError(f"{name}={x!r} is not an array of numbers")
    if jnp.issubdtype(arr.dtype, jnp.floating):
        return device_array(arr)
    if jnp.issubdtype(arr.dtype, jnp.integer) or arr.dtype == jnp.bool_:
        return device_array(arr, jnp.result_type(float))
    raise ValueError(f"{name} has dtype {arr.dtype}; give real numbers (float32 or float64)")


def shapes(**named) -> tuple[jax.Array, ...]:
    """Converts each ``name=(value, expected_shape)`` and checks its shape, naming the argument on failure."""
    out = []
    for name, (value, shape) in named.items():
        arr = as_float(name, value)
        if tuple(arr.shape) != tuple(shape):
            raise ValueError(
                f"{name} has shape {tuple(arr.shape)}; expected {tuple(shape)} "
                "(write for one formation and use jax.vmap for batches)"
            )
        out.append(arr)
    return tuple(out)


def positive(name: str, value, what: str) -> float:
    """A Python number that must be finite and > 0 (static configuration)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}={value!r} is not a number; give {what}") from err
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}={value!r} is invalid; give {what} (a finite number > 0)")
    return v


def describe(value) -> str:
    """A short description of a wrong argument for an error message: its repr when short, else its type."""
    text = repr(value)
    return text if len(text) <= 60 else f"a {type(value).__name__}"
