"""THE evaluation of piecewise polynomials in local coordinates, shared by speed profiles and beam motions.

A piecewise polynomial is ``knots`` (K+1,) in time and ``coeffs`` (K, D+1, ...) of p(u) = Σ_j c_j u^j on each
piece, in the piece's normalised time u = (t − t_k)/(t_{k+1} − t_k) ∈ [0, 1]. Evaluating in u (never in t)
keeps the arithmetic well scaled on long motions. Before the first knot and after the last the value holds
its end value and every derivative is zero: the thing described is at rest there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import quick_jit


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
    """Index (t.shape) of the piece holding each time ``t``, clamped to the first / last piece. By comparison
    with every knot: a few dozen knots cost less than a binary-search loop, and compile faster."""
    k = jnp.searchsorted(knots, t, side="right", method="compare_all") - 1
    return jnp.clip(k, 0, knots.shape[0] - 2)


def evaluate(knots, coeffs, t, order: int):
    """Value and the first ``order`` time derivatives of the piecewise polynomial at times ``t`` (any shape).

    Args:
        knots: (K+1,) increasing times, s. coeffs: (K, D+1, *trailing) coefficients in local u.
        t: times, any shape, s. order: number of time derivatives (static int ≥ 0).

    Returns:
        A tuple of ``order + 1`` arrays, each ``t.shape + trailing``: p, ṗ, p̈, … (derivatives 0 outside).
    """
    return _evaluate(knots, coeffs, jnp.asarray(t), int(order))


@quick_jit(static_argnames=("order",))  # inlined into a caller's trace; one program per shape when eager
def _evaluate(knots, coeffs, t, order):
    degree = coeffs.shape[1] - 1
    trailing = coeffs.shape[2:]
    k = piece_index(knots, t)
    span = knots[k + 1] - knots[k]
    span = jnp.where(span > 0, span, 1.0)
    inside = (t >= knots[0]) & (t <= knots[-1])
    u = jnp.where(t < knots[0], 0.0, jnp.where(t > knots[-1], 1.0, (t - knots[k]) / span))
    expand = (...,) + (None,) * len(trailing)
    u, span, inside = u[expand], span[expand], inside[expand]
    c = jnp.moveaxis(coeffs[k], t.ndim, 0)  # (D+1, *t.shape, *trailing)
    powers = np.arange(degree + 1)
    out = []
    for d in range(order + 1):
        value = 0.0
        for j in range(degree, d - 1, -1):  # Horner on the d-th derivative's coefficients
            factor = float(np.prod(powers[j - d + 1 : j + 1])) if d else 1.0
            value = value * u + factor * c[j]
        value = value / span**d
        out.append(value if d == 0 else jnp.where(inside, value, 0.0))
    return tuple(out)
