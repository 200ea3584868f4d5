"""The phase-plane start of the time-optimal solvers: TOPP-RA-style passes that honour forced accelerations, and
the initial guesses built from them."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _spline
from jaxbeam._phase_plane import initial_guess, phase_plane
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
    basis = _spline.basis(120, 1)  # CasADi's start on 120 spans
    c, duration = initial_guess(table, basis, float(TIGHT.length), limits)
    rows = np.asarray(constraint_rows(jnp.asarray(c), duration, table, basis, limits))
    assert -1e-9 < rows.max() <= 1e-12
    assert duration * float(basis.w @ c) == pytest.approx(float(TIGHT.length), rel=1e-12)
    assert 1.0 <= duration / toppra_lower_bound(table, limits, grid=800) < 1.1
