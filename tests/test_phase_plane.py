"""The phase-plane start of the time-optimal solvers: TOPP-RA-style passes that honour forced accelerations, and
the initial guesses built from them."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _spline
from jaxbeam._phase_plane import ADAPT_SHARE, adaptive_breaks, breaks_for, casadi_start, initial_guess, phase_plane
from jaxbeam._time_scaling import constraint_rows
from jaxbeam.path import path_table, toppra_lower_bound

TIGHT = jb.make_track(  # tight corners; the long last straight gives it the main track's node count (one compile)
    [jb.Straight(0.5), jb.Corner(0.4, np.pi / 2, 0.2), jb.Straight(0.3), jb.Corner(0.5, -np.pi / 2, 0.2)]
    + [jb.Straight(1.75)]
)
HIGH = jb.WheelLimits(100.0, 400.0)


@pytest.fixture(scope="module")
def table():
    return path_table(jb.Formation(), TIGHT)


def test_phase_plane_meets_every_limit_where_acceleration_is_forced(table):
    """High limits on a tight track: at the curvature ramps some wheel forces s̈ > 0 (its lower bound is
    positive). The TOPP-RA-style passes honour it at every station and match toppra's time; a start that
    clipped that bound at 0 was 32% slow after time-scaling, and the optax solve then stayed 1% above CasADi."""
    b = np.asarray(phase_plane(table, HIGH.traced()))
    ss, g, dg = np.asarray(table.s), np.asarray(table.g), np.asarray(table.dg)
    g, dg = g.reshape(ss.size, -1), dg.reshape(ss.size, -1)
    accel = dg[:-1] * b[:-1, None] + g[:-1] * (np.diff(b) / (2 * (ss[1] - ss[0])))[:, None]
    assert np.max(np.abs(accel)) <= HIGH.max_accel * (1 + 1e-9)
    assert np.max(np.abs(g) * np.sqrt(b)[:, None]) <= HIGH.max_rate * (1 + 1e-9)
    t = np.sum(2 * np.diff(ss) / np.maximum(np.sqrt(b[1:]) + np.sqrt(b[:-1]), 1e-12))
    assert abs(t / toppra_lower_bound(table, HIGH, grid=800) - 1) < 0.01


@pytest.mark.parametrize("limits", [jb.WheelLimits(10.0, 20.0), HIGH])
def test_initial_guess_reaches_a_limit_and_is_near_toppra(table, limits):
    """The CasADi start: on its check points every limit holds and one is reached (time-scaled either way: at
    high limits the mean-1 shape is too slow) and it is within 10% of toppra."""
    breaks, shape = casadi_start(table, limits, 120, "uniform")  # CasADi's start on 120 spans
    np.testing.assert_array_equal(breaks, _spline.uniform_breaks(120))
    basis = _spline.basis(breaks, 1)
    c, duration = initial_guess(table, basis, float(TIGHT.length), limits, shape)
    rows = np.asarray(constraint_rows(jnp.asarray(c), duration, table, basis, limits))
    assert -1e-9 < rows.max() <= 1e-12
    assert duration * float(basis.w @ c) == pytest.approx(float(TIGHT.length), rel=1e-12)
    assert 1.0 <= duration / toppra_lower_bound(table, limits, grid=800) < 1.1


def test_adaptive_breaks_gather_where_the_acceleration_jumps(table):
    """The breaks: strictly increasing from 0 to 1; the spans are shortest where the phase-plane profile's s̈
    jumps (the rests at both ends included) and no span is longer than the uniform share allows."""
    limits, spans = jb.WheelLimits(10.0, 20.0), 60
    breaks = np.asarray(adaptive_breaks(table, limits.traced(), spans))
    width = np.diff(breaks)
    assert breaks.shape == (spans + 1,) and breaks[0] == 0.0 and breaks[-1] == 1.0 and np.all(width > 0)
    assert width.max() <= 1 / ((1 - ADAPT_SHARE) * spans) * (1 + 1e-9)
    assert width[0] < 0.5 / spans and width[-1] < 0.5 / spans  # leaving and reaching rest
    b = np.asarray(phase_plane(table, limits.traced()))
    ss = np.asarray(table.s)
    t = np.concatenate([[0], np.cumsum(2 * np.diff(ss) / np.maximum(np.sqrt(b[1:]) + np.sqrt(b[:-1]), 1e-12))])
    jumps = np.abs(np.diff(np.concatenate([[0], np.diff(b) / (2 * (ss[1] - ss[0])), [0]])))
    big = t[jumps > 0.2 * jumps.max()] / t[-1]  # where the plan switches hard
    at = np.clip(np.searchsorted(breaks, big) - 1, 0, spans - 1)
    assert np.median(width[at]) < 0.3 / spans  # short spans there


def test_adaptive_breaks_are_uniform_under_a_jerk_limit_or_a_broken_plan(table):
    uniform = _spline.uniform_breaks(24)
    jerk = jb.WheelLimits(10.0, 20.0, max_jerk=60.0).traced()
    np.testing.assert_array_equal(breaks_for(table, jerk, 24, True), uniform)
    limits = jb.WheelLimits(10.0, 20.0).traced()
    np.testing.assert_array_equal(adaptive_breaks(table, limits._replace(max_accel=jnp.nan), 24), uniform)
    one_nan = np.asarray(adaptive_breaks(dataclasses.replace(table, g=table.g.at[5].set(jnp.nan)), limits, 24))
    assert one_nan[0] == 0.0 and one_nan[-1] == 1.0 and np.all(np.diff(one_nan) > 0)  # still valid breaks


def test_initial_guess_on_adaptive_breaks_holds_and_is_near_toppra(table):
    limits = jb.WheelLimits(10.0, 20.0)
    breaks, shape = casadi_start(table, limits, 120, "adaptive")  # breaks and start in one program
    np.testing.assert_allclose(breaks, np.asarray(adaptive_breaks(table, limits.traced(), 120)), rtol=0, atol=1e-12)
    basis = _spline.basis(breaks, 2)
    c, duration = initial_guess(table, basis, float(TIGHT.length), limits, shape)
    rows = np.asarray(constraint_rows(jnp.asarray(c), duration, table, basis, limits))
    assert -1e-9 < rows.max() <= 1e-12
    assert 1.0 <= duration / toppra_lower_bound(table, limits, grid=800) < 1.1
