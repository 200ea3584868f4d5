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
        return hash((self.spans, self.tau.size, self.tau.tobytes()))

    def __eq__(self, other):
        return isinstance(other, SplineBasis) and self.spans == other.spans and np.array_equal(self.tau, other.tau)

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
    return basis_at(spans, np.concatenate([np.linspace(0, 1, spans * points_per_span, endpoint=False), [1.0]]))


def basis_at(spans: int, tau: np.ndarray) -> SplineBasis:
    """Basis at arbitrary sorted points ``tau`` in [0, 1] (the CasADi backend adds points where a dense
    re-check finds a limit exceeded between the regular ones)."""
    tau = np.asarray(tau, float)
    t, k = _knots(spans), DEGREE
    n = t.size - k - 1
    free = slice(DEGREE, n - DEGREE)  # drop the 3 + 3 boundary functions (their coefficients are 0)

    def design(knots, degree):
        return BSpline.design_matrix(tau, knots, degree)  # sparse: (P, elements)

    def diff(knots, degree):  # coefficients of the derivative of a degree-`degree` spline on `knots`
        m = knots.size - degree - 1
        scale = degree / (knots[degree + 1 : degree + m] - knots[1:m])
        return scale[:, None] * (np.eye(m)[1:] - np.eye(m)[:-1])

    d1 = diff(t, k)
    d2 = diff(t[1:-1], k - 1) @ d1
    ext = np.concatenate([[0.0], t, [1.0]])
    integral = np.tril(np.ones((n + 1, n)), -1) * ((t[k + 1 :] - t[:n]) / (k + 1))[None, :]
    return SplineBasis(
        spans,
        tau,
        S=(design(ext, k + 1) @ integral)[:, free],
        B0=design(t, k)[:, free].toarray(),
        B1=(design(t[1:-1], k - 1) @ d1)[:, free],
        B2=(design(t[2:-2], k - 2) @ d2)[:, free],
        w=((t[k + 1 :] - t[:n]) / (k + 1))[free],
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
