"""Rest-to-rest C2 speed shapes: a uniform clamped cubic B-spline in normalised time τ = t/T ∈ [0, 1].

The speed is v(τ) = Σ_k c_k B_k(τ). The first three and last three coefficients are zero, so v, v̇ and v̈
(acceleration and jerk of M) vanish at both ends: the profile joins rest C2-smoothly. Coefficients c ≥ 0 keep
v ≥ 0 (a B-spline lies in the convex hull of its coefficients). With duration T:
s = T·(S c), v = B0 c, s̈ = (B1 c)/T, s⃛ = (B2 c)/T², and the distance T·(w·c).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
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

    @functools.cached_property
    def device(self) -> dict:
        """The matrices as JAX arrays, converted once (a 10-per-span basis at 500 spans holds ~80 MB, and the
        re-checks reuse it several times per solve)."""
        with jax.ensure_compile_time_eval():  # concrete even when first used inside a trace
            return {name: jnp.asarray(getattr(self, name)) for name in ("S", "B0", "B1", "B2", "w")}

    @property
    def n_free(self) -> int:
        return self.B0.shape[1]


def knots(spans: int, degree: int = DEGREE) -> np.ndarray:
    """The clamped uniform knot vector on [0, 1] with ``spans`` spans (``degree`` repeats at each end)."""
    inner = np.linspace(0.0, 1.0, spans + 1)
    return np.concatenate([[0.0] * degree, inner, [1.0] * degree])


def greville(spans: int, degree: int = DEGREE) -> np.ndarray:
    """Greville abscissae of the free (interior) functions: where each coefficient acts most (a good place to
    sample a target when choosing coefficients)."""
    t = knots(spans, degree)
    g = np.array([t[i + 1 : i + degree + 1].mean() for i in range(t.size - degree - 1)])
    return g[degree:-degree]


@functools.lru_cache(maxsize=32)
def basis(spans: int, points_per_span: int = 2) -> SplineBasis:
    """Basis on ``points_per_span`` points per span plus τ = 1 (cached: the solver and the re-check reuse it)."""
    if spans < 6:
        raise ValueError(f"intervals={spans} must be >= 6")
    # k / n, not linspace's k·(1/n): the points of a coarser grid are then bitwise points of a finer one (the
    # CasADi check points of the 10-a-span re-check), so unions of grids do not double up by one ulp
    n = spans * points_per_span
    return basis_at(spans, np.concatenate([np.arange(n) / n, [1.0]]))


def _full_matrices(spans: int, tau: np.ndarray, degree: int = DEGREE):
    """(S, B0, B1, B2) at ``tau`` for all spans + degree coefficients (boundary ones included), and the integrals."""
    t, k = knots(spans, degree), degree
    n = t.size - k - 1

    def design(knots, degree):
        return BSpline.design_matrix(tau, knots, degree)  # sparse: (P, elements)

    def diff(knots, degree):  # coefficients of the derivative of a degree-`degree` spline on `knots`
        m = knots.size - degree - 1
        scale = degree / (knots[degree + 1 : degree + m] - knots[1:m])
        return scale[:, None] * (np.eye(m)[1:] - np.eye(m)[:-1])

    d1 = diff(t, k)
    d2 = diff(t[1:-1], k - 1) @ d1
    ext = np.concatenate([[0.0], t, [1.0]])
    w = (t[k + 1 :] - t[:n]) / (k + 1)
    integral = np.tril(np.ones((n + 1, n)), -1) * w[None, :]
    mats = (
        design(ext, k + 1) @ integral,
        design(t, k).toarray(),
        design(t[1:-1], k - 1) @ d1,
        design(t[2:-2], k - 2) @ d2,
    )
    return mats, w


def values(spans: int, tau, degree: int = DEGREE) -> np.ndarray:
    """(P, spans + degree): every B-spline basis function (boundary ones included) at the points ``tau`` (P,)."""
    return BSpline.design_matrix(np.asarray(tau, float), knots(spans, degree), degree).toarray()


@functools.lru_cache(maxsize=16)
def piece_matrix(spans: int, degree: int) -> np.ndarray:
    """(spans, degree + 1, spans + degree): maps all B-spline coefficients (uniform clamped knots on [0, 1]) to the
    power-basis coefficients of each span's polynomial in its local u ∈ [0, 1] (for :mod:`jaxbeam._piecewise`)."""
    if spans < 1 or degree < 1:
        raise ValueError(f"spans={spans!r} and degree={degree!r} must be positive integers")
    u = np.linspace(0.0, 1.0, degree + 1)
    edges = np.linspace(0.0, 1.0, spans + 1)
    tau = np.minimum((edges[:-1, None] + u[None, :] / spans).reshape(-1), 1.0)
    at = values(spans, tau, degree).reshape(spans, degree + 1, -1)
    inverse = np.linalg.inv(np.vander(u, degree + 1, increasing=True))
    return np.einsum("ij,sjm->sim", inverse, at)


def basis_at(spans: int, tau: np.ndarray) -> SplineBasis:
    """Basis at arbitrary sorted points ``tau`` in [0, 1] (the CasADi backend adds points where a dense
    re-check finds a limit exceeded between the regular ones)."""
    tau = np.asarray(tau, float)
    (S, B0, B1, B2), w = _full_matrices(spans, tau)
    free = slice(DEGREE, w.size - DEGREE)  # drop the 3 + 3 boundary functions (their coefficients are 0)
    return SplineBasis(spans, tau, S=S[:, free], B0=B0[:, free], B1=B1[:, free], B2=B2[:, free], w=w[free])


@dataclasses.dataclass(frozen=True, eq=False)
class LocalBasis:
    """The same spline evaluated span by span: on span j only coefficients j … j+3 (of the full vector with
    the 3 + 3 zero boundary coefficients) act, so a point costs 4 multiply-adds instead of a dense row.

    ``L0``, ``L1``, ``L2`` (spans, 4, pps): value and derivatives of the 4 active functions at
    u = q/pps of each span; ``Lint`` (spans, 4, pps): their integrals from the span's start; ``W`` (spans, 4):
    their integrals over the span. ``w`` (M,): ∫₀¹ of each free function (distance = T·(w·c)).
    """

    spans: int
    pps: int
    L0: np.ndarray
    L1: np.ndarray
    L2: np.ndarray
    Lint: np.ndarray
    W: np.ndarray
    w: np.ndarray

    def __hash__(self):
        return hash(("local", self.spans, self.pps))

    def __eq__(self, other):
        return isinstance(other, LocalBasis) and (self.spans, self.pps) == (other.spans, other.pps)

    def evaluate(self, c):
        """(S, v, v', v'') at the spans·pps points from the free coefficients c (M,) (JAX, vmap-able)."""
        return _evaluate(c, self.L0, self.L1, self.L2, self.Lint, self.W)

    def select(self, index):
        """:class:`LocalPoints`: the same basis at ``index`` (spans, m) of each span's pps points (JAX). One
        gather of contiguous 16-vectors (the 4 functions' value, 2 derivatives and integral at a point)."""
        spans, m = index.shape
        rows = jnp.asarray(self.packed)[(jnp.arange(spans)[:, None] * self.pps + index).reshape(-1)]
        L0, L1, L2, Lint = jnp.moveaxis(rows.reshape(spans, m, 4, DEGREE + 1), (1, 2), (3, 0))
        return LocalPoints(L0, L1, L2, Lint, jnp.asarray(self.W), self.w)

    @functools.cached_property
    def packed(self) -> np.ndarray:
        """(spans·pps, 16): per point, the (L0, L1, L2, Lint) columns of its span's 4 functions, contiguous."""
        stacked = np.stack([self.L0, self.L1, self.L2, self.Lint])  # (4, spans, 4, pps)
        return np.ascontiguousarray(stacked.transpose(1, 3, 0, 2).reshape(self.spans * self.pps, -1))


class LocalPoints(NamedTuple):
    """A :class:`LocalBasis` restricted to m of each span's points (arrays (spans, 4, m); a pytree)."""

    L0: object
    L1: object
    L2: object
    Lint: object
    W: object
    w: np.ndarray

    def evaluate(self, c):
        """(S, v, v', v'') at the selected spans·m points (span-major)."""
        return _evaluate(c, self.L0, self.L1, self.L2, self.Lint, self.W)


def _evaluate(c, L0, L1, L2, Lint, W):
    """(S, v, v', v'') (spans·q,) from the free coefficients c (M,): span j's window of 4 coefficients times its
    basis columns L0, L1, L2, Lint (spans, 4, q), plus S's running integral over whole spans (W (spans, 4))."""
    spans = W.shape[0]
    zeros = jnp.zeros(DEGREE, c.dtype)
    full = jnp.concatenate([zeros, c, zeros])
    windows = jnp.stack([full[i : i + spans] for i in range(DEGREE + 1)], 1)  # (spans, 4)
    local = [jnp.einsum("ji,jiq->jq", windows, jnp.asarray(m)).reshape(-1) for m in (L0, L1, L2)]
    span_integral = jnp.sum(windows * jnp.asarray(W), 1)
    start = jnp.cumsum(span_integral) - span_integral
    S = (start[:, None] + jnp.einsum("ji,jiq->jq", windows, jnp.asarray(Lint))).reshape(-1)
    return (S, *local)


@functools.lru_cache(maxsize=16)
def local_basis(spans: int, pps: int) -> LocalBasis:
    """:class:`LocalBasis` with ``pps`` points per span (cached)."""
    if spans < 6:
        raise ValueError(f"intervals={spans} must be >= 6")
    u = np.arange(pps) / pps
    edges = np.linspace(0.0, 1.0, spans + 1)
    tau = (edges[:-1, None] + u[None, :] / spans).reshape(-1)
    (S, B0, B1, B2), w = _full_matrices(spans, tau)
    S_edges = _full_matrices(spans, edges)[0][0]  # (spans + 1, n): antiderivatives at the knots
    j = np.arange(spans)[:, None]
    active = j + np.arange(DEGREE + 1)[None, :]  # (spans, 4): the functions acting on span j
    rows = j[:, :, None] * pps + np.arange(pps)[None, None, :]

    def pick(m):
        return m[rows, active[:, :, None]]

    lint = pick(S) - S_edges[j, active][:, :, None]
    W = S_edges[j + 1, active] - S_edges[j, active]
    free = slice(DEGREE, w.size - DEGREE)
    return LocalBasis(spans, pps, pick(B0), pick(B1), pick(B2), lint, W, w[free])


def to_profile(spans: int, coeffs: np.ndarray, duration) -> Profile:
    """The exact piecewise-quartic s(t) of the spline speed as a :class:`~jaxbeam.profile.Profile`.

    ``coeffs`` (M,) with a scalar ``duration``, or a batch (B, M) with durations (B,) (a batched profile).
    """
    coeffs = np.asarray(coeffs, float)
    batch = coeffs.reshape(-1, coeffs.shape[-1])
    durations = np.broadcast_to(np.asarray(duration, float), batch.shape[:1])
    pad = np.zeros((batch.shape[0], DEGREE))
    position = BSpline(knots(spans), np.concatenate([pad, batch, pad], 1).T, DEGREE).antiderivative()
    edges = np.linspace(0, 1, spans + 1)
    u = np.linspace(0, 1, DEGREE + 2)
    inverse = np.linalg.inv(np.vander(u, DEGREE + 2, increasing=True))
    values = position((edges[:-1, None] + u[None, :] / spans).reshape(-1)).reshape(spans, u.size, -1)
    coef = np.zeros((batch.shape[0], spans, 7))
    coef[..., : DEGREE + 2] = np.einsum("ij,sjb->bsi", inverse, values) * durations[:, None, None]
    times = edges[None, :] * durations[:, None]
    if coeffs.ndim == 1:
        return Profile(jnp.asarray(times[0]), jnp.asarray(coef[0]))
    return Profile(jnp.asarray(times), jnp.asarray(coef))
