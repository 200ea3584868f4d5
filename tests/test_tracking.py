"""Fixed-time tracking: exact when the duration allows it, else the corner is cut within the limits, ending at
rest at the track's end; optax (penalised limits) and CasADi (hard limits) agree on the error."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import optimize as opt
from jaxbeam import tracking

LIMITS = jb.WheelLimits(10.0, 20.0)
SPANS, N_STEPS = 16, 60  # small shapes: one compilation each for the optax and the CasADi problem
# 8 x 60 Adam steps instead of the default 8 x 100: the same checks hold (violation 0.7% against the 1% bound,
# maximum error 2% from CasADi's against 5%; measured) in 40% less run time
OPTIONS = {"optax": {"inner": 60}, "casadi": {}}


@pytest.fixture(scope="module")
def corner():
    track = jb.make_track([jb.Straight(1.0), jb.Corner(0.8, np.pi / 2, 0.3), jb.Straight(1.0)])
    best = opt.time_optimal(jb.Formation(), track, LIMITS, backend="optax", spans=64)
    return track, best


@pytest.fixture(scope="module")
def short(corner):
    track, best = corner
    duration = 0.94 * float(best.duration)
    solve = {
        backend: tracking.fixed_time(
            jb.Formation(),
            track,
            LIMITS,
            duration,
            optimal_profile=best.profile,
            backend=backend,
            spans=SPANS,
            n_steps=N_STEPS,
            options=OPTIONS[backend],
        )
        for backend in ("optax", "casadi")
    }
    return duration, solve


def test_long_enough_duration_follows_the_track_exactly(corner):
    track, best = corner
    exact = tracking.fixed_time(jb.Formation(), track, LIMITS, 12.0, optimal_profile=best.profile, n_steps=N_STEPS)
    assert exact.status == jb.optimize.Status.EXACT and exact.success
    assert exact.max_error < 1e-6 and exact.max_violation < 0
    assert exact.minimum_time == pytest.approx(float(best.duration))
    traj = jb.rollout(jb.Formation(), exact.motion, dt=12.0 / N_STEPS)
    np.testing.assert_allclose(traj.wheel_rates, exact.wheel_rates, atol=1e-12)


def test_short_duration_cuts_the_corner_within_limits(corner, short):
    track, _ = corner
    duration, solve = short
    res = solve["optax"]
    assert res.status == "converged", res.message
    assert res.max_violation <= 0.01
    assert 0 < res.max_error < 0.5
    assert res.t[-1] == pytest.approx(duration)
    np.testing.assert_allclose(res.pose[-1, :2], track.position(track.length), atol=1e-9)  # ends at the end
    np.testing.assert_allclose(res.twist[-1], 0.0, atol=1e-9)  # at rest
    again = jb.rollout(jb.Formation(), res.motion, dt=duration / N_STEPS)  # the returned motion is what was scored
    np.testing.assert_allclose(again.wheel_rates, res.wheel_rates, atol=1e-10)
    dist = jnp.min(
        jnp.linalg.norm(res.pose[:, None, :2] - track.position(jnp.linspace(0, track.length, 3000)), axis=-1), 1
    )
    np.testing.assert_allclose(res.tracking_error, dist, atol=2e-3)


def test_casadi_holds_the_limits_hard_and_agrees_on_the_error(corner, short):
    track, _ = corner
    _, solve = short
    hard, soft = solve["casadi"], solve["optax"]
    assert hard.status == "converged" and hard.backend == "casadi", hard.message
    assert hard.max_violation <= 1e-6  # hard limits in IPOPT, penalised ones in optax
    assert hard.max_error == pytest.approx(soft.max_error, rel=0.05)
    np.testing.assert_allclose(hard.pose[-1, :2], track.position(track.length), atol=1e-9)


def test_optimize_fixed_time_solves_the_minimum_first(corner):
    track, best = corner
    res = opt.fixed_time(jb.Formation(), track, LIMITS, 1.5 * float(best.duration), spans=SPANS, n_steps=N_STEPS)
    assert res.status == "exact" and res.minimum_time == pytest.approx(float(best.duration), rel=2e-3)
