"""Tracks (C2 curvature) and speed profiles (C2 speed and beam rate), with their bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxbeam as jb


@pytest.fixture(scope="module")
def track():
    return jb.corner_track()


def test_default_course_geometry(track):
    assert math.isclose(float(track.length), 6 + math.pi + 0.8, rel_tol=1e-12)
    xy, heading, kappa = track.at(jnp.array([0.0, float(track.length)]))
    np.testing.assert_allclose(xy[0], [0, 0], atol=1e-15)
    np.testing.assert_allclose(heading, [0, 0], atol=1e-12)  # left then right: back to +x
    np.testing.assert_allclose(kappa, 0, atol=1e-15)


def test_position_matches_ode_integration_of_heading(track):
    heading = jax.jit(track.heading)
    sol = solve_ivp(
        lambda s, y: [math.cos(float(heading(s))), math.sin(float(heading(s)))],
        [0, float(track.length)],
        [0.0, 0.0],
        rtol=1e-11,
        atol=1e-12,
        max_step=0.02,
        dense_output=True,
    )
    s = np.linspace(0, float(track.length), 37)
    np.testing.assert_allclose(np.asarray(track.position(jnp.asarray(s))), sol.sol(s).T, atol=1e-8)


def test_tangent_and_curvature_are_derivatives(track):
    s = jnp.concatenate([jnp.linspace(0, track.length, 41), track.s0])
    tangent = jax.vmap(jax.jacfwd(track.position))(s)
    psi = track.heading(s)
    np.testing.assert_allclose(tangent, jnp.stack([jnp.cos(psi), jnp.sin(psi)], -1), atol=1e-10)
    np.testing.assert_allclose(jax.vmap(jax.grad(track.heading))(s), track.curvature(s), atol=1e-12)


def _one_sided(fn, x, h):
    return (fn(x) - fn(x - h)) / h, (fn(x + h) - fn(x)) / h


def test_curvature_is_c2_at_every_piece_join(track):
    d1 = jax.grad(track.curvature)
    joins = track.s0[1:]
    for fn in (track.curvature, d1, jax.grad(d1)):
        g = jax.jit(jax.vmap(fn))
        np.testing.assert_allclose(g(joins - 1e-9), g(joins + 1e-9), atol=1e-6)


def test_speed_and_beam_rate_are_c2_in_time(track):
    prof = jb.speed_profile(track, 0.2, max_accel=0.1, corner_speed=0.12)

    def speed(t):
        return prof.at(t)[1]

    def beam_rate(t):
        s, v, _ = prof.at(t)
        return track.curvature(s) * v

    # joins: the profile's knots and the times at which M crosses the track's piece joins
    ts = np.linspace(0, float(prof.duration), 20001)
    s_of_t = np.asarray(prof.at(jnp.asarray(ts))[0])
    joins = list(np.asarray(prof.knots)) + [float(np.interp(s, s_of_t, ts)) for s in np.asarray(track.s0[1:])]
    joins = jnp.asarray(joins)
    h = 1e-4
    for fn in (speed, beam_rate):
        d1 = jax.grad(fn)
        funcs = [jax.jit(jax.vmap(g)) for g in (fn, d1, jax.grad(d1))]
        for g in funcs:  # value, first and second derivative continuous (C2), by AD
            np.testing.assert_allclose(g(joins - 1e-7), g(joins + 1e-7), atol=1e-5)
        # finite differences: one-sided first derivatives agree, and so do one-sided second derivatives
        left, right = _one_sided(funcs[0], joins, h)
        np.testing.assert_allclose(left, right, atol=1e-3)
        left2, right2 = _one_sided(funcs[1], joins, h)
        np.testing.assert_allclose(left2, right2, atol=1e-2)


def test_profile_rest_to_rest_and_covers_track(track):
    prof = jb.speed_profile(track, 0.3, max_accel=0.2)
    s, v, a = prof.at(jnp.array([0.0, float(prof.duration), float(prof.duration) + 5]))
    np.testing.assert_allclose(v, 0.0, atol=1e-14)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    np.testing.assert_allclose(s[1:], float(track.length), atol=1e-12)
    tt = jnp.linspace(0, prof.duration, 4001)
    _, v, a = prof.at(tt)
    assert float(jnp.max(v)) == pytest.approx(0.3, rel=1e-9)
    assert float(jnp.max(jnp.abs(a))) <= 0.2 * (1 + 1e-6)
    assert float(jnp.min(v)) >= -1e-12


def test_short_track_lowers_the_peak_with_a_warning():
    short = jb.make_track([jb.Straight(0.2)])
    with pytest.warns(UserWarning, match="lowered"):
        prof = jb.speed_profile(short, 0.5, max_accel=0.1)
    _, v, _ = prof.at(jnp.linspace(0, prof.duration, 1001))
    assert float(jnp.max(v)) < 0.5
    assert float(prof.distance) == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize(
    ("segments", "needle"),
    [
        ([], "empty"),
        ([jb.Straight(0.0)], r"segments\[0\].length"),
        ([jb.Straight(-1.0)], r"segments\[0\].length"),
        ([jb.Straight(float("nan"))], r"segments\[0\].length"),
        ([jb.Straight(1.0), jb.Corner(0.0, 1.0)], r"segments\[1\].radius"),
        ([jb.Corner(-1.0, 1.0)], r"segments\[0\].radius"),
        ([jb.Corner(1.0, 0.0)], r"segments\[0\].angle"),
        ([jb.Corner(1.0, 0.2, transition=0.5)], "overlap"),
        (["straight"], "not a Straight"),
    ],
)
def test_bad_tracks(segments, needle):
    with pytest.raises(ValueError, match=needle):
        jb.make_track(segments)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(peak_speed=0.0), "peak_speed"),
        (dict(peak_speed=-0.2), "peak_speed"),
        (dict(peak_speed=float("nan")), "peak_speed"),
        (dict(max_accel=0.0), "max_accel"),
        (dict(corner_speed=0.5), "corner_speed"),
        (dict(corner_speed=-0.1), "corner_speed"),
    ],
)
def test_bad_profiles(track, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        jb.speed_profile(track, **kwargs)
