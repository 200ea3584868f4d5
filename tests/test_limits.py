"""Limits that explain themselves: optional limits, the path-speed limit, and reports that name the limit, the
excess, where (t, s, robot, wheel) and why, on cases built to violate each limit."""

import warnings

import jax
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.limits import LimitWarning, TracedLimits, limit_report
from jaxbeam.metrics import limit_summary


@pytest.fixture(scope="module")
def straight_run():
    """0.3 m/s along a straight: every wheel turns at v/r = 6 rad/s (r = 0.05 m), accelerating at a/r."""
    track = jb.make_track([jb.Straight(3.0)])
    f = jb.Formation()
    traj = jb.simulate(f, track, jb.speed_profile(track, 0.3, max_accel=0.1), dt=0.05)
    return f, traj


@pytest.fixture(scope="module")
def corner_run():
    """A 0.1 m corner at 0.2 m/s: the wheels spin far faster than on the straights (the paper's tight turn)."""
    track = jb.make_track([jb.Straight(0.3), jb.Corner(0.1, 1.5, 0.05), jb.Straight(0.3)])
    f = jb.Formation()
    return f, jb.simulate(f, track, jb.speed_profile(track, 0.2), dt=0.05)


def test_only_max_rate_is_required_and_absent_limits_are_static():
    lim = jb.WheelLimits(max_rate=4.0)
    assert (lim.max_accel, lim.max_jerk, lim.max_speed) == (None, None, None)
    assert lim.items() == [("max_rate", 4.0)]
    traced = lim.traced()
    assert traced.max_accel is None and traced.max_speed is None and len(jax.tree.leaves(traced)) == 1
    assert len(jax.tree.leaves(TracedLimits.of(jb.WheelLimits(4.0, 8.0, max_speed=0.3)))) == 3
    with pytest.raises(ValueError, match="time_optimal.*max_accel"):
        jb.optimize.time_optimal(jb.Formation(), jb.corner_track(), lim)
    with pytest.raises(ValueError, match="max_speed=-1"):
        jb.WheelLimits(4.0, max_speed=-1)


def _independent_peak(x):
    """(peak, sample, robot (1-based), wheel letter) of |x| (N, n, 2) by a plain loop."""
    best = (-1.0, 0, 0, 0)
    for k in range(x.shape[0]):
        for i in range(x.shape[1]):
            for j in range(2):
                if abs(x[k, i, j]) > best[0]:
                    best = (abs(x[k, i, j]), k, i + 1, "BC"[j])
    return best


def test_rate_excess_from_the_cruise_says_why_in_numbers(straight_run):
    f, traj = straight_run
    report = limit_report(f, traj, jb.WheelLimits(max_rate=4.0))
    assert not report.ok
    rate = report["max_rate"]
    peak, k, robot, wheel = _independent_peak(np.asarray(traj.wheel_rates))
    assert rate.peak == pytest.approx(peak) and rate.peak == pytest.approx(6.0, rel=1e-3)
    assert rate.ratio == pytest.approx(1.5, rel=1e-3)
    assert rate.t == pytest.approx(float(traj.t[k])) and rate.s == pytest.approx(float(traj.s[k]))
    assert rate.robot in (1, 2) and rate.wheel in "BC"
    (message,) = report.messages()
    assert "max_rate = 4 rad/s exceeded by 50.0%" in message
    assert "0.3 m/s, needs v/r = 6 rad/s on every wheel" in message and "max_rate is 4" in message
    assert "at most 0.2 m/s" in message  # the fix, in numbers


def test_accel_jerk_and_speed_excesses_are_reported(straight_run):
    f, traj = straight_run
    a = float(np.max(np.abs(traj.wheel_accel)))  # 1.875·Δv/d of the smoothstep ramp over r
    j = float(np.max(np.abs(traj.wheel_jerk)))
    report = limit_report(f, traj, jb.WheelLimits(10.0, a / 2, max_jerk=j / 4, max_speed=0.25))
    assert [p.limit for p in report.exceeded] == ["max_accel", "max_jerk", "max_speed"]
    assert report["max_accel"].ratio == pytest.approx(2.0, rel=1e-6)
    assert report["max_jerk"].ratio == pytest.approx(4.0, rel=1e-6)
    assert report["max_speed"].ratio == pytest.approx(0.3 / 0.25, rel=1e-3)
    assert report["max_speed"].robot is None
    messages = report.messages()
    assert "max_accel" in messages[0] and "a/r" in messages[0]  # the path acceleration alone needs more
    assert messages[2].startswith("max_speed = 0.25 m/s exceeded by 20.0%")
    assert limit_report(f, traj, jb.WheelLimits(10.0, a * 1.01, max_jerk=j * 1.01, max_speed=0.31)).ok


def test_corner_excess_names_the_turn(corner_run):
    f, traj = corner_run
    report = limit_report(f, traj, jb.WheelLimits(10.0, 20.0))
    rate = report["max_rate"]
    assert rate.peak > 20.0 and "the beam turns at" in rate.message() and "widen the turn" in rate.message()


def test_simulate_and_assess_report_exceeded_limits(straight_run):
    f, traj = straight_run
    track = jb.make_track([jb.Straight(3.0)])
    profile = jb.speed_profile(track, 0.3, max_accel=0.1)
    with pytest.warns(LimitWarning, match="needs v/r = 6 rad/s"):
        again = jb.simulate(f, track, profile, dt=0.05, limits=jb.WheelLimits(4.0))
    np.testing.assert_array_equal(again.wheel_rates, traj.wheel_rates)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jb.simulate(f, track, profile, dt=0.05, limits=jb.WheelLimits(6.1))  # within: silent
    found = jb.assess(f, traj, limits=jb.WheelLimits(4.0))
    assert not bool(found.metrics.within_limits) and not found.limits.ok
    assert any("max_rate = 4 rad/s exceeded" in w for w in found.warnings())
    assert jb.assess(f, traj, limits=jb.WheelLimits(6.1)).limits.ok
    with pytest.raises(ValueError, match="limits= needs concrete values"):
        jax.jit(
            lambda l3: jb.simulate(jb.Formation(hitch_offset=l3), track, profile, 0.05, limits=jb.WheelLimits(4.0))
        )(0.1)


def test_sweep_summary_explains_zero_within_limits():
    track = jb.make_track([jb.Straight(1.5)])
    fs = jb.stack([jb.Formation(hitch_offset=h) for h in (0.05, 0.1, 0.2)])
    limits = jb.WheelLimits(max_rate=4.0)
    m = jb.sweep(fs, track, jb.speed_profile(track, 0.3, max_accel=0.2), dt=0.1, limits=limits)
    np.testing.assert_allclose(m.peak_speed, 0.3, rtol=1e-3)
    summary = limit_summary(fs, m, limits)
    assert summary[0] == "0 of 3 formations keep every limit"
    assert summary[1].startswith("3 exceed max_rate = 4 rad/s (by up to 50.0%)")
    assert "needs v/r = 6 rad/s on every wheel" in summary[2]
    assert limit_summary(fs, m, jb.WheelLimits(6.1)) == ["3 of 3 formations keep every limit"]
