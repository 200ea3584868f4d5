"""Speed profiles: C2 speed and beam rate in time, rest to rest over the whole track, a short track lowers the
peak. (Bad arguments: test_bad_input.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb


@pytest.fixture(scope="module")
def track():
    return jb.corner_track()


def _one_sided(fn, x, h):
    return (fn(x) - fn(x - h)) / h, (fn(x + h) - fn(x)) / h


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
    joins = list(np.asarray(prof.knots)) + [float(np.interp(s, s_of_t, ts)) for s in track.piece_starts[1:]]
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
