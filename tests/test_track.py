"""Tracks: the default course's geometry, positions against an ODE integration of the heading, tangent and
curvature as derivatives, C2 curvature at every piece join. (Bad segments: test_bad_input.py.)"""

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


def test_curvature_is_c2_at_every_piece_join(track):
    d1 = jax.grad(track.curvature)
    joins = track.s0[1:]
    for fn in (track.curvature, d1, jax.grad(d1)):
        g = jax.jit(jax.vmap(fn))
        np.testing.assert_allclose(g(joins - 1e-9), g(joins + 1e-9), atol=1e-6)
