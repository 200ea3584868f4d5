"""THE evaluation of piecewise polynomials in local coordinates, shared by speed profiles and beam motions.

A piecewise polynomial is ``knots`` (K+1,) in time and ``coeffs`` (K, D+1, ...) of p(u) = Σ_j c_j u^j on each
piece, in the piece's normalised time u = (t − t_k)/(t_{k+1} − t_k) ∈ [0, 1]. Evaluating in u (never in t)
keeps the arithmetic well scaled on long motions. Before the first knot and after the last the value holds
its end value and every derivative is zero: the thing described is at rest there.

:func:`padded` pads the pieces to a size bucket (powers of two, at least :data:`SHORTEST_PIECES`) by repeating the
end knot and the last piece, so that the top-level rollouts and sweeps compile one program for every piece count of
a bucket (a profile of 100 spans after one of 90 compiles nothing new). Padded pieces have zero length and are never
evaluated: :func:`piece_index` stops at the last piece that starts before the end, so the values are those of the
unpadded pieces (bitwise where tests compare them; a compiled rollout may round differently, ~1e-15).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import array_namespace, bucket, device_array, quick_jit

SHORTEST_PIECES = 8  # the smallest padded piece count (jaxbeam._compile.bucket: powers of two)
COMPARE_ALL_MAX = 1 << 14  # times × knots up to which piece_index compares every time with every knot


def end_time(knots, what: str) -> float:
    """The last knot (the longest, for a batch) as a Python float, read with numpy from concrete knots: no
    operation is staged, so a profile or motion closed over inside ``jit``/``vmap`` still knows when it ends.

    Raises:
        ValueError: the knots are traced (``what`` is an argument of jit/vmap); the fix is to pass ``n_steps``.
    """
    try:
        return float(np.max(np.asarray(knots)[..., -1]))
    except jax.errors.TracerArrayConversionError as err:
        raise ValueError(
            f"the {what} is traced (an argument of jit/vmap), so its duration is unknown at trace time; "
            f"close over a concrete {what} or pass n_steps explicitly"
        ) from err


def piece_index(knots, t):
    """Index (t.shape) of the piece holding each time ``t``, clamped to the first piece and to the last piece that
    starts before the end, so the zero-length pieces of :func:`padded` are never chosen (that last piece is found
    at run time only where the piece count is a bucket size; elsewhere it is the last, known when tracing, so the
    programs of unpadded pieces are what they were: a one-piece profile's index folds to 0). By comparison with
    every knot while times × knots ≤ :data:`COMPARE_ALL_MAX` (a rollout's few times, a few dozen knots: cheaper
    than a binary-search loop, and faster to compile), by binary search beyond (a profile of 200 spans sampled at
    2 001 times: 400 000 comparisons against 8 steps of a search; the same index either way). Concrete knots and
    times take NumPy's binary search on the host (:func:`evaluate`)."""
    xp = array_namespace(knots, t)
    if xp is np:  # concrete: NumPy's binary search, the same index
        knots = np.asarray(knots)
        k = np.searchsorted(knots, np.asarray(t), side="right") - 1
    else:
        comparisons = knots.shape[0] * max(int(np.prod(jnp.shape(t))), 1)
        method = "compare_all" if comparisons <= COMPARE_ALL_MAX else "scan"
        k = jnp.searchsorted(knots, t, side="right", method=method) - 1
    pieces = knots.shape[0] - 1
    last = pieces - 1  # static: only a bucket's size can hold padded pieces, and XLA folds what it can about k
    if pieces == bucket(pieces, SHORTEST_PIECES):
        last = xp.maximum(xp.sum(xp.asarray(knots[:-1] < knots[-1])) - 1, 0)
    return xp.clip(k, 0, last)


def padded(knots, *per_piece):
    """``knots`` (…, K+1) and arrays with one row per piece along the same axis (coefficients (…, K, D+1, …),
    per-knot values (…, K+1, …)) padded to ``bucket(K, SHORTEST_PIECES)`` pieces by repeating the end knot, the
    last piece and the last per-knot value; returned unchanged when K is already a bucket size. Concrete arrays
    are copied through NumPy (no program is compiled per shape), traced ones by ``jax.numpy``."""
    axis = np.ndim(knots) - 1
    pieces = np.shape(knots)[-1] - 1
    extra = bucket(pieces, SHORTEST_PIECES) - pieces
    if extra == 0:
        return (knots, *per_piece)

    def repeat_last(x):
        xp = array_namespace(x)
        x = xp.asarray(x)
        tail = xp.repeat(xp.take(x, xp.asarray([-1]), axis=axis), extra, axis=axis)
        return device_array(xp.concatenate([x, tail], axis=axis))

    return tuple(repeat_last(x) for x in (knots, *per_piece))


def evaluate(knots, coeffs, t, order: int):
    """Value and the first ``order`` time derivatives of the piecewise polynomial at times ``t`` (any shape).

    Args:
        knots: (K+1,) increasing times, s. coeffs: (K, D+1, *trailing) coefficients in local u.
        t: times, any shape, s. order: number of time derivatives (static int ≥ 0).

    Returns:
        A tuple of ``order + 1`` arrays, each ``t.shape + trailing``: p, ṗ, p̈, … (derivatives 0 outside).

    Concrete ``knots``, ``coeffs`` and ``t`` are evaluated in NumPy, in the dtype JAX would promote them to (JAX
    arrays returned): an eager call compiled a program for every shape of ``t`` (~0.1 s each in a first call,
    lowered again in every process), for host arithmetic of microseconds to a few milliseconds. In a trace it is
    ``jax.numpy``.
    """
    if array_namespace(knots, coeffs, t) is np:
        t = np.asarray(t) if isinstance(t, list | tuple) else t  # a Python number stays weakly typed
        dtype = jnp.result_type(knots, coeffs, t)  # canonical: float32 without x64, as jnp.asarray would give
        knots, coeffs, t = (np.asarray(x, dtype) for x in (knots, coeffs, t))
        return tuple(device_array(x) for x in _horner(np, knots, coeffs, t, int(order)))
    return _evaluate(knots, coeffs, jnp.asarray(t), int(order))


@quick_jit(static_argnames=("order",))  # inlined into a caller's trace
def _evaluate(knots, coeffs, t, order):
    return _horner(jnp, knots, coeffs, t, order)


def _horner(xp, knots, coeffs, t, order):
    """:func:`evaluate` in the array namespace ``xp`` (``numpy`` or ``jax.numpy``)."""
    degree = coeffs.shape[1] - 1
    trailing = coeffs.shape[2:]
    k = piece_index(knots, t)
    span = knots[k + 1] - knots[k]
    span = xp.where(span > 0, span, 1.0)
    inside = (t >= knots[0]) & (t <= knots[-1])
    u = xp.where(t < knots[0], 0.0, xp.where(t > knots[-1], 1.0, (t - knots[k]) / span))
    expand = (...,) + (None,) * len(trailing)
    u, span, inside = u[expand], span[expand], inside[expand]
    c = xp.moveaxis(coeffs[k], t.ndim, 0)  # (D+1, *t.shape, *trailing)
    powers = np.arange(degree + 1)
    out = []
    for d in range(order + 1):
        value = 0.0
        for j in range(degree, d - 1, -1):  # Horner on the d-th derivative's coefficients
            factor = float(np.prod(powers[j - d + 1 : j + 1])) if d else 1.0
            value = value * u + factor * c[j]
        value = value / span**d
        out.append(value if d == 0 else xp.where(inside, value, 0.0))
    return tuple(out)
