"""The one wheel-limit chain rule (on arrays and on CasADi symbols), the limit rows, the exact time-scaling and
the span-local slow-downs of the optax objective agree with each other (on an analytic path table; the chain rule
against the model's rollout: tests/test_optimize.py)."""

import casadi as ca
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _spline
from jaxbeam._compile import QUICK_BATCH
from jaxbeam._time_scaling import (
    Gains,
    check_points,
    constraint_rows,
    log_slowdowns,
    profile_violation,
    time_scale,
    wheel_derivatives,
)
from jaxbeam.path import PathTable
from tests.helpers import lowered_programs

LIMITS = jb.WheelLimits(8.0, 12.0, max_jerk=40.0)


def _path(t):
    """An analytic s(t) and gains g(s) with their derivatives (v, a, j; g′, g″)."""
    s, v, a, j = t + 0.3 * np.sin(t), 1 + 0.3 * np.cos(t), -0.3 * np.sin(t), -0.3 * np.cos(t)
    g, dg, ddg = 2 + np.sin(2 * s), 2 * np.cos(2 * s), -4 * np.sin(2 * s)
    return (g, dg, ddg), (v, a, j)


def test_chain_rule_is_the_time_derivative_of_the_wheel_rate():
    """α̈ and α⃛ from the chain rule equal central differences in t of α̇ = g(s(t))·ṡ(t) (and of α̈)."""
    t, h = np.linspace(0.0, 3.0, 31), 1e-4
    rate, accel, jerk = wheel_derivatives(*_path(t)[0], *_path(t)[1])
    for f, df in ((0, accel), (1, jerk)):
        plus, minus = (wheel_derivatives(*_path(t + d)[0], *_path(t + d)[1])[f] for d in (h, -h))
        np.testing.assert_allclose(df, (plus - minus) / (2 * h), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(rate, _path(t)[0][0] * _path(t)[1][0])
    assert wheel_derivatives(*_path(t)[0], *_path(t)[1][:2])[2] is None  # no jerk asked, none computed


def test_chain_rule_on_casadi_symbols_equals_jax():
    """The CasADi NLP calls the same function on symbols: it evaluates to the jnp numbers."""
    (g, dg, ddg), (v, a, j) = _path(np.linspace(0.0, 3.0, 7))
    syms = [ca.SX.sym(name, 7) for name in ("g", "dg", "ddg", "v", "a", "j")]
    fn = ca.Function("chain", syms, list(wheel_derivatives(*syms)))
    jnp_out = wheel_derivatives(*(jnp.asarray(x) for x in (g, dg, ddg, v, a, j)))
    for sym, ref in zip(fn(g, dg, ddg, v, a, j), jnp_out, strict=True):
        np.testing.assert_allclose(np.asarray(sym).ravel(), np.asarray(ref), rtol=1e-14, atol=1e-14)


@pytest.fixture(scope="module")
def case():
    """An analytic path table (2 robots x 2 wheels, g = a + b·sin(k·s)) and a spline speed shape covering it."""
    s = np.linspace(0.0, 3.0, 601)
    a, b, k = (np.array(x).reshape(1, 2, 2) for x in ([[3, 4], [2.5, 5]], [[1, -2], [1.5, 2]], [[2, 3], [1, 4]]))
    arg = k * s[:, None, None]
    table = PathTable(
        jnp.asarray(s),
        jnp.asarray(a + b * np.sin(arg)),
        jnp.asarray(b * k * np.cos(arg)),
        jnp.asarray(-b * k**2 * np.sin(arg)),
        jnp.zeros((s.size, 2)),
    )
    spans = 12
    c = np.random.default_rng(0).uniform(0.3, 1.0, spans - 3)
    return table, spans, c, float(s[-1]) / float(_spline.basis(spans, 10).w @ c)


def test_time_scale_makes_the_rows_hold_with_one_active(case):
    table, spans, c, duration = case
    basis = _spline.basis(spans, 10)
    fast = (c, duration / 3)  # 3x too fast: every kind needs slowing
    c2, d2, k = time_scale(*fast, table, basis, LIMITS)
    assert k > 1 and d2 == pytest.approx(duration / 3 * k)
    rows = np.asarray(constraint_rows(jnp.asarray(c2), d2, table, basis, LIMITS))
    assert rows.max() <= 1e-12 and rows.max() > -1e-9  # feasible, one limit active
    assert time_scale(c2, d2, table, basis, LIMITS)[2] == pytest.approx(1.0, abs=1e-14)  # feasible: unchanged


def test_span_local_slowdowns_equal_the_dense_rows(case):
    """The optax objective's per-point slow-downs (span-local basis, Gains) and the dense rows (SplineBasis,
    PathTable.at) are the same numbers: exp(max log k) is the time-scaling factor."""
    table, spans, c, duration = case
    length = duration * float(_spline.basis(spans, 10).w @ c)
    local = _spline.local_basis(spans, 10)
    dense = _spline.basis_at(spans, np.linspace(0, 1, spans * 10, endpoint=False))  # the same τ
    fast = jnp.asarray(c) * 3.0
    d_local, logs = log_slowdowns(fast, Gains.of(table, True), local, LIMITS.traced(), length)
    assert float(d_local) == pytest.approx(duration / 3, rel=1e-12)
    rows = np.asarray(constraint_rows(fast, d_local, table, dense, LIMITS)).reshape(3, dense.tau.size, -1) + 1
    per_point = np.max([np.max(rows[i], 1) ** (1 / (i + 1)) for i in range(3)], 0)
    np.testing.assert_allclose(np.exp(np.asarray(logs))[1:], per_point[1:], rtol=1e-10)  # τ = 0: at rest, no limit


def test_gains_interpolate_like_the_path_table(case):
    table, *_ = case
    s = jnp.linspace(-0.1, float(table.s[-1]) + 0.1, 37)  # clamped outside the table
    per_wheel = Gains.of(table, True).at(s)
    for kind, ref in zip(per_wheel, table.at(s), strict=True):
        np.testing.assert_allclose(np.stack(kind, -1), np.asarray(ref).reshape(s.size, -1), rtol=1e-14, atol=1e-14)


def test_concrete_rows_are_computed_on_the_host_as_in_a_trace(case):
    """Concrete inputs: the rows in NumPy, returned as a JAX array, equal to the traced (jitted) rows."""
    table, spans, c, duration = case
    basis = _spline.basis(spans, 7)  # a count of points no other test uses: eager programs would be new ones
    c, limits = jnp.asarray(c), LIMITS.traced()  # JAX arrays in, as a user's (the table's are too)
    programs = lowered_programs()
    host = constraint_rows(c, duration, table, basis, limits)
    assert lowered_programs() == programs  # on the host: nothing compiled
    traced = jax.jit(lambda c, d: constraint_rows(c, d, table, basis, limits))(c, duration)
    assert isinstance(host, jax.Array) and host.shape == traced.shape
    np.testing.assert_allclose(host, traced, rtol=1e-13, atol=1e-13)
    points = check_points(basis)  # traced check points with everything else concrete: the traced path
    padded = jax.jit(lambda p: constraint_rows(c, duration, table, p, limits))(points).reshape(3, -1, 2, 2, 2)
    np.testing.assert_allclose(padded[:, : basis.tau.size].reshape(-1), host, rtol=1e-13, atol=1e-13)


def test_profile_violation_is_the_same_on_the_host_and_by_the_batch_program(case):
    """One profile and a batch of at most QUICK_BATCH are re-checked in NumPy, a larger batch by one compiled
    program: the same excess for every profile, and an exceeded limit reads > 0."""
    table, spans, c, duration = case
    rng = np.random.default_rng(1)
    count = QUICK_BATCH + 1
    shapes = c * rng.uniform(0.8, 1.2, (count, c.size))
    breaks = _spline.uniform_breaks(spans)
    durations = duration * rng.uniform(0.5, 2.0, count)  # some too fast for the limits, some slow enough
    shapes[2, 3] = np.nan  # a diverged profile: no limit holds, on either path
    batch = _spline.to_profile(np.broadcast_to(breaks, (count, spans + 1)), shapes, durations)
    tables = jax.tree.map(lambda x: jnp.broadcast_to(x, (count, *x.shape)), table)
    profiles = [_spline.to_profile(breaks, x, d) for x, d in zip(shapes, durations, strict=True)]
    one = [profile_violation(p, table, LIMITS) for p in profiles]
    few_profiles, few_tables = jax.tree.map(lambda x: x[:QUICK_BATCH], (batch, tables))
    programs = lowered_programs()
    few = profile_violation(few_profiles, few_tables, LIMITS)  # on the host: nothing compiled
    assert lowered_programs() == programs
    many = profile_violation(batch, tables, LIMITS)  # the program
    np.testing.assert_allclose(few, one[:QUICK_BATCH], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(many, one, rtol=1e-12, atol=1e-12)
    assert one[2] == np.inf and min(one) < 0 < max(np.delete(one, 2)) < np.inf
