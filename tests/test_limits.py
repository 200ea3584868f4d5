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
def run(short_course):
    """The shared short course (peak 0.25 m/s: every wheel turns at v/r = 5 rad/s on its straights, r = 0.05 m;
    path acceleration 0.2 m/s²) at dt = 0.05 s, the default formation."""
    track, profile = short_course
    f = jb.Formation()
    return f, track, profile, jb.simulate(f, track, profile, dt=0.05)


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


def test_rate_excess_from_the_cruise_says_why_in_numbers(run):
    f, _, _, traj = run
    report = limit_report(f, traj, jb.WheelLimits(max_rate=4.0))
    assert not report.ok
    rate = report["max_rate"]
    peak, k, robot, wheel = _independent_peak(np.asarray(traj.wheel_rates))
    assert rate.peak == pytest.approx(peak) and rate.ratio == pytest.approx(peak / 4.0)
    assert rate.t == pytest.approx(float(traj.t[k])) and rate.s == pytest.approx(float(traj.s[k]))
    assert (rate.robot, rate.wheel) == (robot, wheel)
    (message,) = report.messages()
    assert f"max_rate = 4 rad/s exceeded by {100 * (peak / 4 - 1):.1f}%" in message
    assert "0.25 m/s, needs v/r = 5 rad/s on every wheel" in message and "max_rate is 4" in message
    assert "at most 0.2 m/s" in message  # the fix, in numbers


def test_accel_jerk_and_speed_excesses_are_reported(run):
    f, _, _, traj = run
    a = float(np.max(np.abs(traj.wheel_accel)))  # 1.875·Δv/d of the smoothstep ramp over r
    j = float(np.max(np.abs(traj.wheel_jerk)))
    report = limit_report(f, traj, jb.WheelLimits(10.0, a / 2, max_jerk=j / 4, max_speed=0.2))
    assert [p.limit for p in report.exceeded] == ["max_accel", "max_jerk", "max_speed"]
    assert report["max_accel"].ratio == pytest.approx(2.0, rel=1e-6)
    assert report["max_jerk"].ratio == pytest.approx(4.0, rel=1e-6)
    assert report["max_speed"].ratio == pytest.approx(0.25 / 0.2, rel=1e-3)
    assert report["max_speed"].robot is None
    messages = report.messages()
    assert "max_accel" in messages[0] and "a/r" in messages[0]  # the path acceleration alone needs more
    assert messages[2].startswith("max_speed = 0.2 m/s exceeded by 25.0%")
    assert limit_report(f, traj, jb.WheelLimits(10.0, a * 1.01, max_jerk=j * 1.01, max_speed=0.26)).ok


def test_corner_excess_names_the_turn(run):
    """5.1 rad/s is enough for the straights (v/r = 5): the excess comes from the corner, and says so."""
    f, _, _, traj = run
    rate = limit_report(f, traj, jb.WheelLimits(5.1))["max_rate"]
    assert rate.exceeded and "the beam turns at" in rate.message() and "widen the turn" in rate.message()
    turn = float(traj.twist[np.argmin(np.abs(np.asarray(traj.t) - rate.t)), 2])
    assert f"the beam turns at {turn:.3g} rad/s" in rate.message()


def test_simulate_and_assess_report_exceeded_limits(run):
    f, track, profile, traj = run
    with pytest.warns(LimitWarning, match="needs v/r = 5 rad/s"):
        again = jb.simulate(f, track, profile, dt=0.05, limits=jb.WheelLimits(4.0))
    np.testing.assert_array_equal(again.wheel_rates, traj.wheel_rates)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jb.simulate(f, track, profile, dt=0.05, limits=jb.WheelLimits(8.0))  # within: silent
    found = jb.assess(f, traj, limits=jb.WheelLimits(4.0))
    assert not bool(found.metrics.within_limits) and not found.limits.ok
    assert any("max_rate = 4 rad/s exceeded" in w for w in found.warnings())
    assert jb.assess(f, traj, limits=jb.WheelLimits(8.0)).limits.ok
    with pytest.raises(ValueError, match="limits= needs concrete values"):
        jax.jit(
            lambda l3: jb.simulate(jb.Formation(hitch_offset=l3), track, profile, 0.05, limits=jb.WheelLimits(4.0))
        )(0.1)


def test_sweep_summary_explains_zero_within_limits(run):
    _, track, profile, _ = run
    fs = jb.stack([jb.Formation(hitch_offset=h) for h in (0.05, 0.1, 0.2)])
    limits = jb.WheelLimits(max_rate=4.0)
    m = jb.sweep(fs, track, profile, dt=0.05, limits=limits)
    np.testing.assert_allclose(m.peak_speed, 0.25, rtol=1e-3)
    worst = float(np.max(m.peak_wheel_rate)) / 4.0 - 1
    summary = limit_summary(fs, m, limits)
    assert summary[0] == "0 of 3 formations keep every limit"
    assert summary[1] == f"3 exceed max_rate = 4 rad/s (by up to {100 * worst:.1f}%)"
    assert "needs v/r = 5 rad/s on every wheel" in summary[2]
    assert limit_summary(fs, m, jb.WheelLimits(10.0)) == ["3 of 3 formations keep every limit"]
