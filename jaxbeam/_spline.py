"""Rest-to-rest C2 speed shapes: a uniform clamped cubic B-spline in normalised time τ = t/T ∈ [0, 1].

The speed is v(τ) = Σ_k c_k B_k(τ). The first three and last three coefficients are zero, so v, v̇ and v̈
(acceleration and jerk of M) vanish at both ends: the profile joins rest C2-smoothly. Coefficients c ≥ 0 keep
v ≥ 0 (a B-spline lies in the convex hull of its coefficients). With duration T:
s = T·(S c), v = B0 c, s̈ = (B1 c)/T, s⃛ = (B2 c)/T², and the distance T·(w·c).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from scipy.interpolate import BSpline

from jaxbeam.profile import Profile

DEGREE = 3


@dataclasses.dataclass(frozen=True, eq=False)
class SplineBasis:
    """Basis matrices at the constraint points ``tau`` (P,), for the free (interior) coefficients only."""

    spans: int
    tau: np.ndarray
    S: np.ndarray
    B0: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    w: np.ndarray

    def __hash__(self):  # static configuration for jit: identified by its grid
        return hash((self.spans, self.tau.size))

    def __eq__(self, other):
        return isinstance(other, SplineBasis) and (self.spans, self.tau.size) == (other.spans, other.tau.size)

    @property
    def n_free(self) -> int:
        return self.B0.shape[1]


def _knots(spans):
    inner = np.linspace(0.0, 1.0, spans + 1)
    return np.concatenate([[0.0] * DEGREE, inner, [1.0] * DEGREE])


def _elements(spans):
    t = _knots(spans)
    n = spans + DEGREE
    return [BSpline(t, np.eye(n)[k], DEGREE, extrapolate=False) for k in range(n)]


@functools.lru_cache(maxsize=32)
def basis(spans: int, points_per_span: int = 2) -> SplineBasis:
    """Basis on ``points_per_span`` points per span plus τ = 1 (cached: the solver and the re-check reuse it)."""
    if spans < 6:
        raise ValueError(f"intervals={spans} must be >= 6")
    tau = np.concatenate([np.linspace(0, 1, spans * points_per_span, endpoint=False), [1.0]])
    elems = _elements(spans)[DEGREE:-DEGREE]  # drop the 3 + 3 boundary functions (their coefficients are 0)

    def ev(fn):
        return np.nan_to_num(np.stack([fn(e) for e in elems], 1))

    return SplineBasis(
        spans,
        tau,
        S=ev(lambda e: e.antiderivative()(tau)),
        B0=ev(lambda e: e(tau)),
        B1=ev(lambda e: e.derivative(1)(tau)),
        B2=ev(lambda e: e.derivative(2)(tau)),
        w=np.array([float(e.antiderivative()(1.0)) for e in elems]),
    )


def to_profile(spans: int, coeffs: np.ndarray, duration: float) -> Profile:
    """The exact piecewise-quartic s(t) of the spline speed as a :class:`~jaxbeam.profile.Profile`."""
    import jax.numpy as jnp

    full = np.concatenate([np.zeros(DEGREE), np.asarray(coeffs, float), np.zeros(DEGREE)])
    speed = BSpline(_knots(spans), full, DEGREE)
    position = speed.antiderivative()
    edges = np.linspace(0, 1, spans + 1)
    u = np.linspace(0, 1, DEGREE + 2)
    vander = np.vander(u, DEGREE + 2, increasing=True)
    rows = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        values = duration * position(a + (b - a) * u)
        rows.append(np.linalg.solve(vander, values))
    coef = np.zeros((spans, 7))
    coef[:, : DEGREE + 2] = np.stack(rows)
    return Profile(jnp.asarray(edges * duration), jnp.asarray(coef))
