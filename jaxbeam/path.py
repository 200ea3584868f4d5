"""The path table of a formation on a track: wheel rates per unit path speed, and their s-derivatives.

For forward motion (ṡ > 0) every velocity of the formation is linear in the path speed ṡ, because the inverse
kinematics is linear in the twist and the twist is ṡ·(cos ψ, sin ψ, κ). Hence dβ_f/ds = β̇_f/ṡ depends on s and
β_f only: the junction angles along the track, β_f(s), do not depend on the speed profile, and the wheel rates
are α̇ = g(s)·ṡ with

    α̈ = g'(s)·ṡ² + g(s)·s̈,        α⃛ = g''(s)·ṡ³ + 3·g'(s)·ṡ·s̈ + g(s)·s⃛.

:func:`path_table` obtains β_f(s), g, g', g'' on a uniform s-grid by the rollout (:func:`jaxbeam.rollout`) of a
:class:`~jaxbeam.motion.PathMotion` with a unit-speed "profile" s(t) = t, so g' and g'' are its wheel
accelerations and jerks: exact total derivatives by nested JVPs (no finite differences).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import array_namespace, device_array, quick_jit
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.integrators import resolve
from jaxbeam.motion import PathMotion
from jaxbeam.profile import Profile
from jaxbeam.rollout import initial_angles, rollout_steps

__all__ = ["PathTable", "path_table", "toppra_lower_bound", "unit_speed_profile"]


@pytree_dataclass
class PathTable:
    """``s`` (K,) m; ``g``, ``dg``, ``ddg`` (K, n, 2): α̇/ṡ in rad/m and its first two s-derivatives (``ddg``
    NaN in a table built with ``jerk=False``); ``beta_f`` (K, n) rad."""

    s: jax.Array
    g: jax.Array
    dg: jax.Array
    ddg: jax.Array
    beta_f: jax.Array

    def at(self, s):
        """Linear interpolation of (g, g', g'') at path positions ``s`` (P,): each (P, n, 2) (JAX arrays; computed
        in NumPy when the table and ``s`` are concrete)."""
        stations = array_namespace(self.s, s).asarray(self.s)
        values = interpolate(tuple(linear_cells(v) for v in (self.g, self.dg, self.ddg)), stations[1] - stations[0], s)
        return tuple(device_array(v) if isinstance(v, np.ndarray) else v for v in values)


def cell(s, ds, n):
    """Station index k (P,) and fraction u ∈ [0, 1] of path positions ``s`` (P,) on ``n`` uniform stations
    ``ds`` apart, clamped to the table (linear interpolation is v[k]·(1 - u) + v[k + 1]·u). NumPy when ``s`` and
    ``ds`` are concrete (see :func:`interpolate`)."""
    xp = array_namespace(s, ds)
    x = xp.clip(xp.asarray(s) / xp.asarray(ds), 0.0, n - 1.0)
    if xp is np:  # NaN (a diverged profile) takes some cell and stays NaN in u, as in JAX: no cast warning
        k = np.clip(np.floor(np.nan_to_num(x)).astype(np.int32), 0, n - 2)
    else:
        k = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, n - 2)
    return k, x - k.astype(x.dtype)


def linear_cells(values):
    """Per-cell (value, slope) of stations ``values`` (K, ...): an array (K - 1, 2, ...) for :func:`interpolate`
    (one gather of a contiguous pair per point); NumPy for concrete ``values``."""
    xp = array_namespace(values)
    values = xp.asarray(values)
    return xp.stack([values[:-1], values[1:] - values[:-1]], 1)


def interpolate(cells, ds, s):
    """THE path-table interpolation: linear in s between uniform stations ``ds`` apart, clamped to the table.

    Args:
        cells: (K - 1, 2, ...) from :func:`linear_cells`, or a pytree of such arrays on the same stations (the
            cell of each point is then found once for all of them). ds: station step, m. s: path positions (P,), m.

    Returns:
        Values at ``s``, (P, ...) (a pytree of them for a pytree of cells). (The CasADi backend's
        ``_gain_lookup`` is the same function on symbols; tests/test_optimize.py checks the two agree.)

    With ``cells``, ``ds`` and ``s`` all concrete the lookup runs in NumPy (the CasADi backend's re-checks, which
    would otherwise compile programs of their own), in a trace in ``jax.numpy``: the same arithmetic.
    """
    cells = jax.tree.map(array_namespace(ds, s, *jax.tree.leaves(cells)).asarray, cells)
    k, u = cell(s, ds, jax.tree.leaves(cells)[0].shape[0] + 1)

    def at(cells):  # value and slope as two gathers: 1.3x faster on XLA CPU than one of the (2, ...) pair
        value = cells[k, 0]  # (P, ...)
        return value + cells[k, 1] * u.reshape(u.shape + (1,) * (value.ndim - 1))

    return jax.tree.map(at, cells)


def unit_speed_profile(length) -> Profile:
    """s(t) = t on [0, length]: a profile whose 'time' is arc length (speed 1 m/s).

    The end is padded by 16 ulp of the dtype so that the last station, n·ds, lies inside despite rounding (a
    fixed 1e-9 is below float32's resolution: the last station then fell after the end, where the formation rests).
    """
    length = jnp.asarray(length, jnp.result_type(length, float))
    length = length * (1 + 16 * jnp.finfo(length.dtype).eps)
    zero = jnp.zeros_like(length)
    coeffs = jnp.stack([zero, length, zero, zero, zero, zero, zero])[None]
    return Profile(jnp.stack([zero, length]), coeffs)


def path_table(formation, track, *, points: int = 2001, beta_f0=None, jerk: bool = True) -> PathTable:
    """β_f(s) and the wheel-rate gains g(s) = α̇/ṡ with g', g'' on ``points`` uniform stations along ``track``.

    Differentiable in the formation (e.g. w.r.t. ``hitch_offset``) and ``vmap``-able over formations; a batch
    of formations (leading axis B on every field) gives a batch of tables. ``jerk=False`` leaves g'' NaN (only a
    jerk limit needs it): the rollout then takes one derivative fewer, so it compiles in about half the time (a
    500-step rollout: 0.8 s against 1.6 s) and its gradient traces in under half (1.4 s against 3.3-3.5 s).
    """
    if int(points) != points or points < 3:
        raise ValueError(f"points={points!r} must be an integer >= 3")
    if not isinstance(jerk, bool | np.bool_):
        raise ValueError(f"jerk={jerk!r} must be True (g, g', g'') or False (g, g'; g'' NaN)")
    last = track.n_pieces - 1  # concrete even under jit: where the last real piece ends
    length = float(track.piece_starts[last] + np.asarray(track.piece_length)[last])
    batched = jnp.ndim(formation.beam_length) == 1
    beta_f0 = initial_angles(formation, beta_f0)
    build = _tables if batched else _table
    return build(formation, track, beta_f0, device_array(length, beta_f0.dtype), int(points) - 1, 2 if jerk else 1)


@quick_jit(persist=True, static_argnames=("n_steps", "order"))
def _table(formation, track, beta_f0, length, n_steps, order):
    """One compiled table builder per (shapes, n_steps, order), shared by every call (the optimiser's repeats,
    design loops); batches go through :func:`_tables`, the same function vmapped. ``order`` 1 skips the jerks."""
    motion = PathMotion(track, unit_speed_profile(length))
    traj = rollout_steps(formation, motion, beta_f0, length / n_steps, n_steps, resolve("rk4"), order=order)
    return PathTable(traj.s, traj.wheel_rates, traj.wheel_accel, traj.wheel_jerk, traj.beta_f)


_tables = jax.jit(
    jax.vmap(_table.__wrapped__, in_axes=(0, None, None, None, None, None)), static_argnames=("n_steps", "order")
)


def toppra_lower_bound(table: PathTable, limits, *, grid: int = 500) -> float:
    """toppra's minimum time for the same path and rate/acceleration limits (it bounds no jerk, so it is a lower
    bound for any C2 profile). The wheel angles α(s) = ∫g ds are the 'joints'. Needs ``toppra`` (test extra)."""
    try:
        import toppra as ta
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError as err:  # pragma: no cover - toppra is a test/benchmark dependency
        raise ImportError("toppra_lower_bound needs toppra: pip install 'jaxbeam[test]'") from err
    ss = np.asarray(table.s, float)
    g = np.asarray(table.g, float).reshape(ss.size, -1)
    alpha = np.concatenate([np.zeros((1, g.shape[1])), np.cumsum((g[1:] + g[:-1]) / 2 * np.diff(ss)[:, None], 0)])
    path = ta.SplineInterpolator(ss, alpha)  # the wheel angles α(s) = ∫g ds by the trapezoid rule
    dof = g.shape[1]
    cons = [
        constraint.JointVelocityConstraint(np.tile([-limits.max_rate, limits.max_rate], (dof, 1))),
        constraint.JointAccelerationConstraint(np.tile([-limits.max_accel, limits.max_accel], (dof, 1))),
    ]
    inst = algo.TOPPRA(cons, path, gridpoints=np.linspace(0, ss[-1], grid + 1), parametrizer="ParametrizeConstAccel")
    return float(inst.compute_trajectory(0, 0).duration)
