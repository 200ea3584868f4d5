"""Rest-to-rest C2 speed shapes: a clamped cubic B-spline in normalised time τ = t/T ∈ [0, 1].

The speed is v(τ) = Σ_k c_k B_k(τ) on the spline's ``breaks`` 0 = τ_0 < τ_1 < … < τ_spans = 1 (uniform, or
placed by :func:`jaxbeam._phase_plane.adaptive_breaks` where the limits switch). The first three and last
three coefficients are zero, so v, v̇ and v̈ (acceleration and jerk of M) vanish at both ends: the profile joins
rest C2-smoothly. Coefficients c ≥ 0 keep v ≥ 0 (a B-spline lies in the convex hull of its coefficients). With
duration T: s = T·(S c), v = B0 c, s̈ = (B1 c)/T, s⃛ = (B2 c)/T², and the distance T·(w·c).

Everything is built from ONE place, :func:`span_polynomials`: on each span the four cubic B-splines acting
there as polynomials in the span's local u ∈ [0, 1] (Cox–de Boor recursion, plain arithmetic, so the same code
gives NumPy matrices for CasADi and the re-checks and traced JAX arrays for the batched optax solve, whose
breaks differ per formation). SciPy's ``BSpline`` is the tests' independent reference.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import device_array
from jaxbeam._pytree import serializable_namedtuple
from jaxbeam.profile import Profile

DEGREE = 3
_U = np.arange(DEGREE + 1) / DEGREE  # the local points at which span_polynomials samples each piece
_TO_POWERS = np.linalg.inv(np.vander(_U, DEGREE + 1, increasing=True)).T  # values at _U → power coefficients


def uniform_breaks(spans: int) -> np.ndarray:
    """(spans + 1,) equally spaced breaks k/spans (exact rationals: 0 and 1 exactly)."""
    return np.arange(spans + 1) / spans


def as_breaks(breaks) -> np.ndarray:
    """The breaks as float64 NumPy (spans + 1,): an integer is that many uniform spans.

    Raises:
        ValueError: fewer than 6 spans, not 1-D, not from 0 to 1, or not strictly increasing.
    """
    if isinstance(breaks, int | np.integer):
        if breaks < 6:
            raise ValueError(f"spans={breaks} must be >= 6")
        return uniform_breaks(int(breaks))
    b = np.asarray(breaks, float)
    if b.ndim != 1 or b.size < 7 or b[0] != 0.0 or b[-1] != 1.0 or not np.all(np.diff(b) > 0):
        raise ValueError(f"breaks of shape {b.shape} must be 1-D, >= 7 strictly increasing values from 0 to 1")
    return b


def knots(breaks, degree: int = DEGREE):
    """The clamped knot vector (…, spans + 1 + 2·degree): the breaks with their end values repeated ``degree``
    more times (NumPy or JAX, any leading batch axes)."""
    xp = jnp if isinstance(breaks, jax.Array) else np
    breaks = breaks if xp is jnp else as_breaks(breaks) if np.ndim(breaks) < 2 else np.asarray(breaks, float)
    return xp.concatenate([breaks[..., :1]] * degree + [breaks] + [breaks[..., -1:]] * degree, -1)


def greville(breaks):
    """Greville abscissae of the free (interior) functions (…, spans − 3): where each coefficient acts most (where
    to sample a target speed when choosing coefficients). NumPy or JAX, like ``breaks``."""
    t = knots(breaks)
    g = (t[..., 1:-3] + t[..., 2:-2] + t[..., 3:-1]) / DEGREE
    return g[..., DEGREE:-DEGREE]


def span_polynomials(breaks):
    """THE B-spline: on each span j the cubic B-splines j … j+3 acting there (of all spans + 3, the zero
    boundary ones included) as polynomials Σ_p A[j, i, p]·u^p in the span's local u = (τ − τ_j)/(τ_{j+1} − τ_j).

    Cox–de Boor's recursion at four local points, turned into power coefficients: plain arithmetic on the breaks
    (…, spans + 1), NumPy or JAX (traced breaks differentiate and vmap). Returns A (…, spans, 4, 4).
    """
    xp = jnp if isinstance(breaks, jax.Array) else np
    t = knots(breaks)
    spans = t.shape[-1] - 2 * DEGREE - 1
    ell = np.arange(spans) + DEGREE  # span j is [t_ℓ, t_ℓ+1], ℓ = j + 3
    width = (t[..., ell + 1] - t[..., ell])[..., None]
    u, to_powers = (xp.asarray(m, t.dtype) for m in (_U, _TO_POWERS))  # in the breaks' dtype (float32 too)
    local = width * u  # (…, spans, 4): x − τ_ℓ; the recursion's x − t and t − x formed from knot differences,
    # never from x itself (absolute τ near 1 cancels a short span's digits: float32 lost 1-6% of L1, L2 that way)
    values = [local * 0 + 1]
    for k in range(1, DEGREE + 1):
        left = [(t[..., ell, None] - t[..., ell + 1 - r, None]) + local for r in range(k + 1)]
        right = [(t[..., ell + r, None] - t[..., ell, None]) - local for r in range(k + 1)]
        saved, new = 0 * local, []
        for r in range(k):
            temp = values[r] / (right[r + 1] + left[k - r])
            new.append(saved + right[r + 1] * temp)
            saved = left[k - r] * temp
        values = [*new, saved]
    # (…, spans, function, point) → (…, spans, function, power): products summed in a fixed order, not a dot
    # (whose summation order XLA picks by shape), so a formation's basis does not depend on its batch
    stacked = xp.stack(values, -2)
    return sum(stacked[..., q, None] * to_powers[q] for q in range(DEGREE + 1))


_P = np.arange(DEGREE + 1)


def _local(A, width, u):
    """Value, d/dτ, d²/dτ² and ∫ from the span's start of the 4 functions of each span at local points ``u``
    (…, spans, Q): each (…, spans, 4, Q); and each function's integral over the span (…, spans, 4)."""
    xp = jnp if isinstance(A, jax.Array) else np
    h = width[..., None, None]
    u = u[..., None, :]  # (…, spans, 1, Q)

    def poly(coeffs):  # Σ_p coeffs[..., p] u^p, coeffs (…, spans, 4, K)
        return sum(coeffs[..., p, None] * u**p for p in range(coeffs.shape[-1]))

    d1 = A[..., 1:] * _P[1:]
    d2 = A[..., 2:] * (_P[2:] * (_P[2:] - 1))
    integral = xp.concatenate([0 * A[..., :1], A / (_P + 1)], -1)
    return poly(A), poly(d1) / h, poly(d2) / h**2, h * poly(integral), _span_integrals(A, width)


@dataclasses.dataclass(frozen=True, eq=False)
class SplineBasis:
    """Basis matrices at the constraint points ``tau`` (P,), for the free (interior) coefficients only, on the
    spline's ``breaks`` (spans + 1,)."""

    breaks: np.ndarray
    tau: np.ndarray
    S: np.ndarray
    B0: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    w: np.ndarray

    def __hash__(self):  # static configuration for jit: identified by its breaks and points
        return hash((self.breaks.tobytes(), self.tau.tobytes()))

    def __eq__(self, other):
        return (
            isinstance(other, SplineBasis)
            and np.array_equal(self.breaks, other.breaks)
            and np.array_equal(self.tau, other.tau)
        )

    @property
    def spans(self) -> int:
        return self.breaks.size - 1

    @functools.cached_property
    def device(self) -> dict:
        """The matrices as JAX arrays, converted once (a 10-per-span basis at 500 spans holds ~80 MB, and the
        re-checks reuse it several times per solve)."""
        with jax.ensure_compile_time_eval():  # concrete even when first used inside a trace
            return {name: jnp.asarray(getattr(self, name)) for name in ("S", "B0", "B1", "B2", "w")}

    @property
    def n_free(self) -> int:
        return self.B0.shape[1]


def span_points(breaks, points_per_span: int) -> np.ndarray:
    """``points_per_span`` points a span, τ_j + (q/pps)·(τ_{j+1} − τ_j), then τ = 1: (spans·pps + 1,). The local
    fractions are correctly rounded rationals, so the points of a coarser grid are bitwise points of a finer one
    (the CasADi check points are points of the 10-a-span re-check, and unions of grids do not double up)."""
    b = as_breaks(breaks)
    u = np.arange(points_per_span) / points_per_span
    return np.concatenate([(b[:-1, None] + u[None, :] * np.diff(b)[:, None]).ravel(), [1.0]])


def basis(breaks, points_per_span: int = 2) -> SplineBasis:
    """Basis on ``points_per_span`` points a span plus τ = 1 (:func:`span_points`; cached: the solver and the
    re-check reuse it). ``breaks``: (spans + 1,), or an integer for that many uniform spans."""
    b = as_breaks(breaks)
    return _basis(b.tobytes(), int(points_per_span))


# a solve reuses its own few bases; adaptive breaks differ per formation, and a 10-a-span basis at 500 spans
# holds ~80 MB: a short cache
@functools.lru_cache(maxsize=6)
def _basis(breaks_bytes: bytes, points_per_span: int) -> SplineBasis:
    breaks = np.frombuffer(breaks_bytes)
    return basis_at(breaks, span_points(breaks, points_per_span))


def basis_at(breaks, tau: np.ndarray) -> SplineBasis:
    """Basis at arbitrary sorted points ``tau`` in [0, 1] (the CasADi backend adds points where a dense
    re-check finds a limit exceeded between the regular ones)."""
    b, tau = as_breaks(breaks), np.asarray(tau, float)
    spans, n = b.size - 1, b.size + DEGREE - 1
    width = np.diff(b)
    j = np.clip(np.searchsorted(b, tau, side="right") - 1, 0, spans - 1)
    u = (tau - b[j]) / width[j]
    A = span_polynomials(b)
    value, d1, d2, integral, W = _local(A[j][:, None], width[j][:, None], u[:, None, None])
    cols = j[:, None] + _P[None, :]  # (P, 4): the full indices of the functions acting at each point
    rows = np.arange(tau.size)[:, None]

    def dense(local):
        out = np.zeros((tau.size, n))
        out[rows, cols] = local[:, 0, :, 0]
        return out

    per_span = np.zeros((spans, n))
    per_span[np.arange(spans)[:, None], np.arange(spans)[:, None] + _P] = _local(A, width, np.zeros((spans, 1)))[4]
    start = np.concatenate([np.zeros((1, n)), np.cumsum(per_span, 0)])[j]  # ∫ over the whole spans before
    S = start + dense(integral)
    free = slice(DEGREE, n - DEGREE)  # drop the 3 + 3 boundary functions (their coefficients are 0)
    w = (knots(b)[DEGREE + 1 :] - knots(b)[: -DEGREE - 1]) / (DEGREE + 1)
    return SplineBasis(
        b, tau, S=S[:, free], B0=dense(value)[:, free], B1=dense(d1)[:, free], B2=dense(d2)[:, free], w=w[free]
    )


def _span_integrals(A, width):
    """(…, spans, 4): the integral over span j of each of its 4 functions."""
    return width[..., None] * sum(A[..., p] / (p + 1) for p in range(DEGREE + 1))  # a fixed order, like the dot


def free_integrals(breaks):
    """w (…, spans − 3): ∫₀¹ of each free function, (τ_{i+4} − τ_i)/4 on the clamped knots (distance = T·(w·c))."""
    t = knots(breaks)
    return ((t[..., DEGREE + 1 :] - t[..., : -DEGREE - 1]) / (DEGREE + 1))[..., DEGREE:-DEGREE]


@serializable_namedtuple
class LocalBasis(NamedTuple):
    """The spline evaluated span by span: on span j only coefficients j … j+3 (of the full vector with the 3 + 3
    zero boundary coefficients) act, so a point costs 4 multiply-adds instead of a dense row. A pytree of arrays
    (built by :func:`local_basis` from breaks that may be traced: each formation of a batch has its own).

    ``L0``, ``L1``, ``L2`` (spans, 4, pps): value and τ-derivatives of the 4 active functions at pps points of
    each span (u = q/pps from :func:`local_basis`; any of them after :meth:`select`); ``Lint`` (spans, 4, pps):
    their integrals from the span's start; ``W`` (spans, 4): their integrals over the span. ``w`` (M,): ∫₀¹ of
    each free function (distance = T·(w·c)).
    """

    L0: jax.Array
    L1: jax.Array
    L2: jax.Array
    Lint: jax.Array
    W: jax.Array
    w: jax.Array

    @property
    def spans(self) -> int:
        return self.L0.shape[-3]

    @property
    def pps(self) -> int:
        return self.L0.shape[-1]

    def evaluate(self, c):
        """(S, v, v', v'') at the spans·pps points from the free coefficients c (M,) (JAX, vmap-able)."""
        return _evaluate(c, self.L0, self.L1, self.L2, self.Lint, self.W)

    def select(self, index):
        """The same basis at ``index`` (spans, m) of each span's pps points (JAX): a :class:`LocalBasis` of m points
        a span. One gather of contiguous 16-vectors (the 4 functions' value, 2 derivatives and integral a point)."""
        spans, m = index.shape
        packed = jnp.stack([self.L0, self.L1, self.L2, self.Lint]).transpose(1, 3, 0, 2).reshape(spans * self.pps, -1)
        rows = packed[(jnp.arange(spans)[:, None] * self.pps + index).reshape(-1)]
        L0, L1, L2, Lint = jnp.moveaxis(rows.reshape(spans, m, 4, DEGREE + 1), (1, 2), (3, 0))
        return LocalBasis(L0, L1, L2, Lint, self.W, self.w)


def _evaluate(c, L0, L1, L2, Lint, W):
    """(S, v, v', v'') (spans·q,) from the free coefficients c (M,): span j's window of 4 coefficients times its
    basis columns L0, L1, L2, Lint (spans, 4, q), plus S's running integral over whole spans (W (spans, 4))."""
    spans = W.shape[0]
    zeros = jnp.zeros(DEGREE, c.dtype)
    full = jnp.concatenate([zeros, c, zeros])
    windows = jnp.stack([full[i : i + spans] for i in range(DEGREE + 1)], 1)  # (spans, 4)
    local = [jnp.einsum("ji,jiq->jq", windows, m).reshape(-1) for m in (L0, L1, L2)]
    span_integral = jnp.sum(windows * W, 1)
    start = jnp.cumsum(span_integral) - span_integral
    S = (start[:, None] + jnp.einsum("ji,jiq->jq", windows, Lint)).reshape(-1)
    return (S, *local)


def local_basis(breaks, pps: int, polynomials=None) -> LocalBasis:
    """:class:`LocalBasis` with ``pps`` points a span on ``breaks`` (spans + 1,) — a JAX array (traced is fine)
    or NumPy — or on that many uniform spans for an integer; ``polynomials``: their :func:`span_polynomials`
    when already computed."""
    if isinstance(breaks, int | np.integer) or not isinstance(breaks, jax.Array):
        breaks = as_breaks(breaks)
    breaks = jnp.asarray(breaks)
    A = span_polynomials(breaks) if polynomials is None else polynomials
    width = breaks[1:] - breaks[:-1]
    u = jnp.broadcast_to(jnp.arange(pps, dtype=breaks.dtype) / pps, (width.shape[0], pps))
    L0, L1, L2, Lint, _ = _local(A, width, u)
    return LocalBasis(L0, L1, L2, Lint, _span_integrals(A, width), free_integrals(breaks))


def values(spans: int, tau, degree: int = DEGREE) -> np.ndarray:
    """(P, spans + degree): every B-spline basis function (boundary ones included) at the points ``tau`` (P,) in
    [0, 1] of a uniform clamped spline of any ``degree`` (the beam motions of :mod:`jaxbeam.motion`).

    The Cox–de Boor recursion on the span of each point (τ = 1 belongs to the last span), in NumPy: SciPy's
    ``BSpline.design_matrix`` (the tests' reference) costs ~1 s of ``import scipy.interpolate`` on every import.
    """
    tau = np.asarray(tau, float)
    if tau.ndim != 1 or not np.all((tau >= 0.0) & (tau <= 1.0)):
        seen = f"range [{tau.min():g}, {tau.max():g}]" if tau.size else "no points"
        raise ValueError(f"tau must be points (P,) in [0, 1] (τ = t/T); got shape {tau.shape}, {seen}")
    t = np.concatenate([[0.0] * degree, np.linspace(0.0, 1.0, spans + 1), [1.0] * degree])
    j = np.clip(np.searchsorted(t, tau, side="right") - 1, degree, spans + degree - 1)  # t[j] <= τ < t[j + 1]
    rows = np.arange(tau.size)
    local = np.ones((tau.size, 1))  # B_{j-k..j} of degree k at τ, k = 0 … degree
    for k in range(1, degree + 1):
        left = tau[:, None] - t[j[:, None] + 1 - np.arange(k, 0, -1)]  # τ − t[j+1-k+r], r = 0 … k−1
        right = t[j[:, None] + 1 + np.arange(k)] - tau[:, None]  # t[j+1+r] − τ
        weight = local / (left + right)
        local = np.concatenate([weight * right, np.zeros((tau.size, 1))], 1)
        local[:, 1:] += weight * left
    out = np.zeros((tau.size, spans + degree))
    out[rows[:, None], j[:, None] - degree + np.arange(degree + 1)] = local
    return out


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


def to_profile(breaks, coeffs: np.ndarray, duration) -> Profile:
    """The exact piecewise-quartic s(t) of the spline speed as a :class:`~jaxbeam.profile.Profile`.

    ``breaks`` (spans + 1,) and ``coeffs`` (M,) with a scalar ``duration``, or a batch: breaks (B, spans + 1) (or
    one (spans + 1,) for all), coeffs (B, M), durations (B,) (a batched profile).
    """
    coeffs = np.asarray(coeffs, float)
    batch = coeffs.reshape(-1, coeffs.shape[-1])
    b = np.asarray(breaks, float) if np.ndim(breaks) == 2 else as_breaks(breaks)
    b = np.broadcast_to(b, (batch.shape[0], batch.shape[1] + 4))
    durations = np.broadcast_to(np.asarray(duration, float), batch.shape[:1])
    A, width = span_polynomials(b), np.diff(b, axis=-1)  # (B, spans, 4, 4), (B, spans)
    spans = width.shape[-1]
    pad = np.zeros((batch.shape[0], DEGREE))
    full = np.concatenate([pad, batch, pad], 1)
    windows = np.stack([full[:, i : i + spans] for i in range(DEGREE + 1)], -1)  # (B, spans, 4)
    span_integral = np.sum(windows * _span_integrals(A, width), -1)
    coef = np.zeros((batch.shape[0], spans, 7))
    coef[..., 0] = np.cumsum(span_integral, -1) - span_integral
    coef[..., 1 : DEGREE + 2] = width[..., None] * np.einsum("bji,bjip->bjp", windows, A) / (_P + 1)
    coef *= durations[:, None, None]
    times = b * durations[:, None]
    coef, times = _on_stored_knots(coef, times)
    if coeffs.ndim == 1:
        return Profile(device_array(times[0]), device_array(coef[0]))
    return Profile(device_array(times), device_array(coef))


def _on_stored_knots(coef, times):
    """The pieces re-expanded on the knot times as the :class:`~jaxbeam.profile.Profile` will store them (rounded
    to JAX's default float dtype): a piece's coefficients are in its local u, so a knot width rounded to float32
    would scale s̈ by the squared width error — 0.14% on the shortest adaptive spans at 200 spans. Each piece's
    polynomial is sampled at 5 points of its stored interval (it extends exactly past its own ends) and refitted.
    Identity in float64."""
    stored = np.asarray(np.asarray(times).astype(jnp.result_type(float)), float)
    if np.array_equal(stored, times):
        return coef, times
    u = np.linspace(0.0, 1.0, DEGREE + 2)
    width, stored_width = np.diff(times, axis=-1), np.diff(stored, axis=-1)
    at = (stored[..., :-1, None] + u * stored_width[..., None] - times[..., :-1, None]) / width[..., None]
    values = sum(coef[..., p, None] * at**p for p in range(DEGREE + 2))  # (B, spans, 5)
    refit = np.zeros_like(coef)
    refit[..., : DEGREE + 2] = values @ np.linalg.inv(np.vander(u, DEGREE + 2, increasing=True)).T
    return refit, stored
