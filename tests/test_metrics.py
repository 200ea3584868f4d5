"""One definition per metric: the running fold equals the reduction of stored samples; reversing, jackknife
and limit findings of assess."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import metrics


def _random_samples(rng, n=50):
    values = {k: jnp.asarray(rng.normal(size=n)) for k, r in metrics.REDUCTIONS.items() if r != "all"}
    values.update({k: jnp.asarray(rng.uniform(size=n) > 0.1) for k, r in metrics.REDUCTIONS.items() if r == "all"})
    return metrics.Metrics(**values)


def test_fold_from_empty_equals_reduce_along_time():
    stacked = _random_samples(np.random.default_rng(0))
    reduced = metrics.reduce(stacked)
    acc = metrics.empty(jnp.float64)
    for k in range(50):
        acc = metrics.fold(acc, jax.tree.map(lambda x, k=k: x[k], stacked))
    for name in metrics.REDUCTIONS:
        np.testing.assert_array_equal(getattr(acc, name), getattr(reduced, name), err_msg=name)
    assert float(reduced.peak_wheel_rate) == float(jnp.max(stacked.peak_wheel_rate))
    assert float(reduced.first_reverse_time) == float(jnp.min(stacked.first_reverse_time))
    assert bool(reduced.finite) == bool(jnp.all(stacked.finite))


def test_assess_clean_run(paper_run):
    f, traj, emu = paper_run
    report = jb.assess(f, traj, emu, limits=jb.WheelLimits(10.0, 20.0))
    assert not report.reversing and not report.jackknife and report.finite
    assert report.first_reverse_time is None and report.jackknife_time is None and report.warnings() == []
    m = report.metrics
    assert float(m.peak_wheel_rate) == float(jnp.max(jnp.abs(traj.wheel_rates)))
    assert float(m.peak_wheel_jerk) == float(jnp.max(jnp.abs(traj.wheel_jerk)))
    assert float(m.max_drift) == float(emu.max_drift)
    assert bool(m.within_limits)
    assert not bool(jb.assess(f, traj, limits=jb.WheelLimits(1.0, 20.0)).metrics.within_limits)  # rate 4 > 1
    assert not bool(jb.assess(f, traj, limits=jb.WheelLimits(10.0, 20.0, max_jerk=0.1)).metrics.within_limits)
    assert np.isnan(float(jb.assess(f, traj).metrics.max_drift))  # no emulation given


def test_reversing_robot_is_found_with_its_times(short_course):
    track, prof = short_course
    f = jb.Formation()
    traj = jb.simulate(f, track, prof, dt=0.05, beta_f0=jnp.array([0.0, 3.0]))  # robot 2 faces backwards
    report = jb.assess(f, traj)
    assert report.reversing and report.jackknife
    forward = f.wheel_radius * (traj.wheel_rates[..., 0] + traj.wheel_rates[..., 1]) / 2
    first = float(traj.t[np.argmax(np.any(np.asarray(forward) < -1e-9, axis=1))])
    assert report.first_reverse_time == pytest.approx(first)
    assert report.min_forward_speed == pytest.approx(float(jnp.min(forward)))
    assert any("backwards" in w for w in report.warnings()) and any("jackknife" in w for w in report.warnings())
    assert report.as_dict()["reversing"] is True and "metrics" not in report.as_dict()
