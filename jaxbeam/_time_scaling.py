"""The wheel-limit chain rule of a speed profile on a path table, the normalised limit rows, the exact
time-scaling and the dense re-check; shared by both backends of :mod:`jaxbeam.optimize` and their starts.

Along the path the wheel rates are α̇ = g(s)·ṡ (:mod:`jaxbeam.path`), so with v = ṡ, a = s̈, j = s⃛

    α̇ = g·v,    α̈ = g′·v² + g·a,    α⃛ = g″·v³ + 3·g′·v·a + g·j         (:func:`wheel_derivatives`)

Slowing a profile by k ≥ 1 (same path, T → k·T) divides v, a, j by k, k², k³, so the least k that makes
every limit hold is max(|α̇|/max_rate, (|α̈|/max_accel)^½, (|α⃛|/max_jerk)^⅓): :func:`time_scale` on a
:class:`~jaxbeam._spline.SplineBasis`, :func:`log_slowdowns` per point on a span-local basis. This module
imports nothing of the optimiser: the backends and :mod:`jaxbeam._phase_plane` import it.
"""

from __future__ import annotations

import functools
from functools import reduce
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _piecewise, _spline
from jaxbeam._compile import array_namespace, batch_jit, device_array, grouped, host_rows, on_host, quick_jit
from jaxbeam._pytree import serializable_namedtuple
from jaxbeam.limits import TracedLimits
from jaxbeam.path import interpolate, linear_cells

__all__ = [
    "CheckPoints",
    "Gains",
    "constraint_rows",
    "local_violation",
    "log_slowdowns",
    "point_violations",
    "profile_violation",
    "time_scale",
    "weighted_rows",
    "wheel_derivatives",
]


def wheel_derivatives(g, dg, ddg, v, a, j=None):
    """THE chain rule: wheel rate, acceleration and (when ``j`` is given) jerk from the gains and the path speed.

    Plain arithmetic (``*``, ``+``), so the same function runs on NumPy/JAX arrays (broadcasting) and on CasADi
    symbols (elementwise on equal shapes).

    Args:
        g, dg, ddg: gains g(s) (rad/m), g′ (rad/m²), g″ (rad/m³) at the points; ``ddg`` is unused (may be
            ``None``) without ``j``. v: path speed ṡ, m/s. a: s̈, m/s². j: s⃛, m/s³, or ``None``.

    Returns:
        ``(rate, accel, jerk)``: α̇ = g·v, α̈ = g′·v² + g·a, α⃛ = g″·v³ + 3·g′·v·a + g·j (``None`` without ``j``).
    """
    v2 = v * v
    rate = g * v
    accel = dg * v2 + g * a
    jerk = None if j is None else ddg * v2 * v + 3 * dg * v * a + g * j
    return rate, accel, jerk


def _kinds(limits) -> int:
    return 2 if limits.max_jerk is None else 3


def constraint_rows(c, duration, table, basis: _spline.SplineBasis, limits):
    """Normalised limit rows h ≤ 0 (JAX): ±rate/max_rate − 1, ±accel/max_accel − 1[, ±jerk/max_jerk − 1].

    Args:
        c: free spline coefficients (M,), m/s. duration: T, s. table: the formation's
            :class:`~jaxbeam.path.PathTable`. basis: the check points, a :class:`~jaxbeam._spline.SplineBasis`
            or its :class:`CheckPoints`. limits: ``WheelLimits`` or ``TracedLimits``.

    Returns:
        Array (K·P·n·2·2,) ordered (kind, point, robot, wheel, sign), K = 2, or 3 under a jerk limit. With every
        input concrete the rows are computed in NumPy on the host (no program compiled per shape) and returned
        as a JAX array.
    """
    rows = _rows(c, duration, table, basis, limits)
    return device_array(rows) if isinstance(rows, np.ndarray) else rows


def _rows(c, duration, table, basis, limits):
    """:func:`constraint_rows` in NumPy when ``c``, ``duration``, the table, the basis and the limits are all
    concrete (CasADi's re-checks and time-scalings: no program to compile, nor one for each count of points),
    in ``jax.numpy`` inside a trace (the JAX backends' gradients): one chain of arithmetic for both."""
    bounds = (limits.max_rate, limits.max_accel, limits.max_jerk)
    xp = array_namespace(c, duration, table, [getattr(basis, name) for name in ("S", "B0", "B1", "B2")], bounds)
    if xp is np:  # JAX arrays in NumPy arithmetic would stage eager programs (a table's slice, a limit's divide)

        def host(x):
            return np.asarray(x) if isinstance(x, jax.Array) else x  # a Python number stays weakly typed

        table, bounds, duration = jax.tree.map(host, (table, bounds, duration))
    max_rate, max_accel, max_jerk = bounds
    c = xp.asarray(c)

    def times(name):  # dense products: one GEMM when vmapped over formations (gathers/scatters are slow)
        return (xp.asarray(getattr(basis, name)) if xp is np else basis.device[name]) @ c

    v = times("B0")[:, None, None]
    a = (times("B1") / duration)[:, None, None]
    j = None if max_jerk is None else (times("B2") / duration**2)[:, None, None]
    kinds = (table.g, table.dg) if j is None else (table.g, table.dg, table.ddg)  # g'' only where it is used: a
    # gradient through the path table then never differentiates its third-order jets (~25% less to compile)
    g, dg, *ddg = interpolate(tuple(linear_cells(k) for k in kinds), table.s[1] - table.s[0], duration * times("S"))
    rate, accel, jerk = wheel_derivatives(g, dg, ddg[0] if ddg else None, v, a, j)
    rows = [rate / max_rate, accel / max_accel]
    if jerk is not None:
        rows.append(jerk / max_jerk)
    x = xp.stack(rows)
    return xp.stack([x - 1.0, -x - 1.0], -1).reshape(-1)


@serializable_namedtuple
class CheckPoints(NamedTuple):
    """A :class:`~jaxbeam._spline.SplineBasis`' matrices at its check points as arrays, padded to a multiple of
    PAD rows by repeating the last point (a repeated row changes no maximum, and gets a zero multiplier): a
    pytree, so a jitted function of the rows (:func:`weighted_rows`' gradient) compiles once per padded size
    rather than once per set of points (the CasADi refinement makes a new set every solve). ``device`` is the
    interface :func:`constraint_rows` reads in a trace."""

    S: jax.Array
    B0: jax.Array
    B1: jax.Array
    B2: jax.Array

    @property
    def device(self) -> dict:
        return self._asdict()


PAD = 64


@functools.lru_cache(maxsize=4)
def check_points(basis: _spline.SplineBasis) -> CheckPoints:
    """:class:`CheckPoints` of ``basis`` (cached: a gradient is often taken on the same points again)."""
    p = basis.tau.size
    index = np.minimum(np.arange(p + (-p % PAD)), p - 1)
    return CheckPoints(*(device_array(getattr(basis, name)[index]) for name in CheckPoints._fields))


def _checked(c, duration, table, basis: _spline.SplineBasis, limits):
    """Per kind the largest |rate|/max_rate etc. over points and wheels (K,); per point the largest excess (P,):
    the rows in NumPy and float64 (:func:`_rows`) on ``basis``' own points. A jitted version compiled one program
    for each padded count of points, ~0.1 s apiece in a CasADi solve's first call (the start's points and the
    re-check's at least), for host arithmetic of a few milliseconds."""
    table = jax.tree.map(lambda x: np.asarray(x, float), table)
    rows = _rows(np.asarray(c, float), float(duration), table, basis, limits)
    rows = rows.reshape(_kinds(limits), basis.tau.size, -1)
    return np.max(rows, (1, 2)) + 1.0, np.max(rows, (0, 2))


def _speed_ratio(c, basis, limits) -> np.ndarray:
    """|ṡ| / max_speed at ``basis``' check points (P,); zeros without a path-speed limit."""
    if limits.max_speed is None:
        return np.zeros(basis.tau.size)
    return np.abs(basis.B0 @ np.asarray(c, float)) / float(limits.max_speed)


def point_violations(c, duration, table, basis: _spline.SplineBasis, limits) -> np.ndarray:
    """The largest excess |row| − 1 at each check point τ of ``basis`` (P,), > 0 where a limit is exceeded
    (the path-speed limit included)."""
    wheels = _checked(c, duration, table, basis, limits)[1]
    return np.maximum(wheels, _speed_ratio(c, basis, limits) - 1.0)


def time_scale(c, duration, table, basis: _spline.SplineBasis, limits, *, speed_up: bool = False):
    """Slows a profile by the least factor k ≥ 1 that makes every limit hold at ``basis``' points (v/k, a/k²,
    j/k³); with ``speed_up`` k may also be < 1, so that a limit is reached. Returns ``(c / k, duration · k, k)``."""
    ratios = _checked(c, duration, table, basis, limits)[0]
    k = max(float(r) ** (1.0 / (i + 1)) for i, r in enumerate(ratios))
    k = max(k, float(np.max(_speed_ratio(c, basis, limits))))  # speeds scale by 1/k
    k = k if speed_up else max(1.0, k)
    return c / k, duration * k, k


def weighted_rows(lam, c, duration, table, basis: _spline.SplineBasis, limits):
    """λ·h: multipliers ``lam`` (in :func:`constraint_rows` order on ``basis``) times the rows; differentiable in
    ``table`` (the envelope theorem's ∂(λ·h)/∂geometry), jitted once per padded size of the basis."""
    points, p = check_points(basis), basis.tau.size
    lam = np.asarray(lam, float).reshape(_kinds(limits), p, -1)
    lam = np.pad(lam, ((0, 0), (0, points.S.shape[0] - p), (0, 0))).reshape(-1)
    return _weighted(device_array(lam), device_array(c), duration, table, points, TracedLimits.of(limits))


@quick_jit
def _weighted(lam, c, duration, table, points, limits):
    return lam @ constraint_rows(c, duration, table, points, limits)


RECHECK_POINTS = 2000  # the final re-check sees at least this many points along the profile


def recheck_per_span(spans: int) -> int:
    """Points a span of the final re-check and time-scaling: 10, or more on coarse grids so that at least
    RECHECK_POINTS are checked (a 12-span profile checked on 10 points a span exceeded a jerk limit by 2%
    between them)."""
    return max(10, -(-RECHECK_POINTS // int(spans)))


def recheck_basis(breaks) -> _spline.SplineBasis:
    """The final re-check's points as a :class:`~jaxbeam._spline.SplineBasis` (:func:`recheck_per_span` a span)
    on the spline's ``breaks`` (spans + 1,) (an integer: that many uniform spans)."""
    breaks = _spline.as_breaks(breaks)
    return _spline.basis(breaks, recheck_per_span(breaks.size - 1))


@serializable_namedtuple
class Gains(NamedTuple):
    """The path table's g, g′ (and g″ under a jerk limit) as one vector per wheel, in the cells of
    :func:`jaxbeam.path.linear_cells` on the uniform station step ``ds``: ``cells[kind][wheel]`` (stations − 1, 2).

    Each wheel's gain is its own vector and the maxima over wheels are elementwise: XLA on CPU runs (and
    differentiates) that about 1.6× faster than maxima over the table's small (n, 2) trailing axes (measured 135
    against 223 µs a gradient at 2 000 points)."""

    ds: jax.Array
    cells: tuple

    @classmethod
    def of(cls, table, jerk: bool) -> Gains:
        n = table.s.shape[0]
        kinds = (table.g, table.dg, table.ddg)[: 3 if jerk else 2]
        cells = tuple(tuple(linear_cells(col) for col in k.reshape(n, -1).T) for k in kinds)
        return cls(table.s[1] - table.s[0], cells)

    def at(self, s):
        """:func:`jaxbeam.path.interpolate` at path positions ``s`` (P,): per kind, the per-wheel gains (P,)."""
        return interpolate(self.cells, self.ds, s)


def limit_ratios(c, gains: Gains, local, limits, length):
    """T(c) = L/(w·c) and, per kind, the largest |rate|/max_rate, |accel|/max_accel (, |jerk|/max_jerk, and
    |ṡ|/max_speed when those limits are set) over the wheels at each point of a span-local basis: a list of (P,).

    Args:
        c: free coefficients (M,). gains: the table's :class:`Gains`. local: a
            :class:`~jaxbeam._spline.LocalBasis` (all its points or a selection). limits:
            ``TracedLimits``. length: track length L, m.
    """
    duration = length / (jnp.asarray(local.w) @ c)
    S, v, dv, ddv = local.evaluate(c)
    g, dg, *higher = gains.at(duration * S)
    a = dv / duration
    j = None if limits.max_jerk is None else ddv / duration**2
    ddg = higher[0] if higher else (None,) * len(g)
    wheels = [wheel_derivatives(*gains_w, v, a, j) for gains_w in zip(g, dg, ddg, strict=True)]

    def worst(kind):
        return reduce(jnp.maximum, [jnp.abs(w[kind]) for w in wheels])

    ratios = [worst(0) / limits.max_rate, worst(1) / limits.max_accel]
    if j is not None:
        ratios.append(worst(2) / limits.max_jerk)
    if limits.max_speed is not None:
        ratios.append(jnp.abs(v) / limits.max_speed)
    return duration, ratios


@jax.jit
def log_slowdowns(c, gains: Gains, local, limits, length):
    """T(c) = L/(w·c) and log k_p (P,) at the points of a span-local basis: the slow-down each point needs,
    k_p = max over wheels and kinds of (|rate|/max_rate, (|accel|/max_accel)^½, (|jerk|/max_jerk)^⅓, |ṡ|/max_speed).

    The max over a point's wheels is exact (the optax objective smooths only the one over points), which keeps
    transcendentals to a few per point. Arguments as for :func:`limit_ratios`. Jitted, so that the optax solve's
    several calls on the same grid (start, checks, final scaling) trace it once (the solver's trace 0.84 → 0.78 s,
    its lowering 0.26 → 0.22 s).
    """
    duration, ratios = limit_ratios(c, gains, local, limits, length)
    powers = [1, 2, 3][: 2 if limits.max_jerk is None else 3] + ([1] if limits.max_speed is not None else [])

    def log(x):  # finite at rest (x = 0), where no limit is near
        return jnp.log(x + 1e-30)

    return duration, reduce(jnp.maximum, [log(r) / p for r, p in zip(ratios, powers, strict=True)])


def local_violation(c, gains: Gains, local, limits, length):
    """The largest relative excess over a limit, max |row|/limit − 1, at the points of a span-local basis (≤ 0
    when every limit holds there): the re-check of :func:`limit_ratios`."""
    return jnp.max(jnp.stack([jnp.max(r) for r in limit_ratios(c, gains, local, limits, length)[1]])) - 1.0


def _profile_excess(knots, coeffs, table, limits, tau):
    """One profile's largest relative excess at the times ``tau`` (fractions of its duration): in NumPy for
    concrete arguments, in ``jax.numpy`` in a trace (the batch program); the arrays' own dtype either way."""
    xp = array_namespace(knots, coeffs, tau, *jax.tree.leaves(table), *jax.tree.leaves(limits))
    knots, coeffs, tau, table, limits = jax.tree.map(xp.asarray, (knots, coeffs, tau, table, limits))
    duration = knots[-1]
    s, v, a, j = _piecewise.evaluate(knots, coeffs, tau * duration, 3)
    s, v, a, j = (xp.asarray(x) for x in (s, v, a, j))  # evaluate hands concrete results back as JAX arrays
    kinds = (table.g, table.dg) if limits.max_jerk is None else (table.g, table.dg, table.ddg)
    g, dg, *ddg = interpolate(tuple(linear_cells(k) for k in kinds), table.s[1] - table.s[0], s)
    expand = (slice(None), None, None)
    jerk_s = None if limits.max_jerk is None else j[expand]
    rate, accel, jerk = wheel_derivatives(g, dg, ddg[0] if ddg else None, v[expand], a[expand], jerk_s)
    worst = xp.maximum(xp.max(xp.abs(rate)) / limits.max_rate, xp.max(xp.abs(accel)) / limits.max_accel)
    if jerk is not None:
        worst = xp.maximum(worst, xp.max(xp.abs(jerk)) / limits.max_jerk)
    if limits.max_speed is not None:
        worst = xp.maximum(worst, xp.max(xp.abs(v)) / limits.max_speed)
    # a diverged profile holds no limit: +inf on both paths (XLA's max may skip a NaN that NumPy's propagates)
    finite = xp.all(xp.isfinite(xp.stack([s, v, a, j])))
    return xp.where(finite, worst - 1.0, xp.inf)


@batch_jit  # a batch of more than QUICK_BATCH profiles, one program: XLA's defaults; fewer run on the host
def _profile_excesses(knots, coeffs, tables, limits, tau):
    return grouped(lambda k, c, t, x: _profile_excess(k, c, t, limits, x))(knots, coeffs, tables, tau)


def profile_violation(profile, table, limits):
    """Largest relative limit excess of a returned :class:`~jaxbeam.profile.Profile` *as stored* — its own knots
    and coefficients, in its own dtype — on :func:`recheck_per_span` points a span of its own knots, through the
    chain rule on ``table`` (in the same dtype): the re-check that a float32 result holds in float32. A batched
    profile (and tables) gives (B,).

    One profile, or a batch of at most ``QUICK_BATCH``, is re-checked in NumPy (arithmetic of a few milliseconds a
    profile, where its first call had compiled a program for 0.15 s); a larger batch by one compiled program."""
    dtype = np.dtype(profile.knots.dtype)
    knots = np.asarray(profile.knots, float)
    breaks = knots / knots[..., -1:]
    per_span = recheck_per_span(breaks.shape[-1] - 1)
    u = np.arange(per_span) / per_span
    inner = breaks[..., :-1, None] + u * np.diff(breaks, axis=-1)[..., None]
    tau = np.concatenate([inner.reshape(*breaks.shape[:-1], -1), np.ones((*breaks.shape[:-1], 1))], -1)
    tau = np.minimum(tau, 1.0).astype(dtype)
    host = TracedLimits(*(None if x is None else np.asarray(x, dtype) for x in TracedLimits.of(limits)))
    if profile.knots.ndim == 1:
        return float(_profile_excess(profile.knots, profile.coeffs, table, host, tau))
    if on_host(tau.shape[0], profile, table):
        rows = (profile.knots, profile.coeffs, table, tau)
        return host_rows(lambda k, c, t, x: _profile_excess(k, c, t, host, x), rows)
    traced = TracedLimits.of(limits, profile.knots.dtype)
    return np.asarray(_profile_excesses(profile.knots, profile.coeffs, table, traced, device_array(tau)))
