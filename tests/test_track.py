"""Tracks: the default course's geometry, positions against an ODE integration of the heading, tangent and
curvature as derivatives, C2 curvature at every piece join, padding to size buckets that changes no value. (Bad
segments: test_bad_input.py.)"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxbeam as jb
from jaxbeam import track as track_module
from jaxbeam._compile import bucket
from tests.helpers import lowered_programs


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
    s = jnp.concatenate([jnp.linspace(0, track.length, 41), jnp.asarray(track.piece_starts)])
    tangent = jax.vmap(jax.jacfwd(track.position))(s)
    psi = track.heading(s)
    np.testing.assert_allclose(tangent, jnp.stack([jnp.cos(psi), jnp.sin(psi)], -1), atol=1e-10)
    np.testing.assert_allclose(jax.vmap(jax.grad(track.heading))(s), track.curvature(s), atol=1e-12)


def test_curvature_is_c2_at_every_piece_join(track):
    d1 = jax.grad(track.curvature)
    joins = jnp.asarray(track.piece_starts[1:])
    for fn in (track.curvature, d1, jax.grad(d1)):
        g = jax.jit(jax.vmap(fn))
        np.testing.assert_allclose(g(joins - 1e-9), g(joins + 1e-9), atol=1e-6)


def test_waypoint_track_ends_on_the_last_point_along_the_last_leg():
    points = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [4.0, 2.5], [4.0, 0.5]])
    track = jb.track_from_waypoints(points, radius=[0.5, 0.7, 0.3])
    np.testing.assert_allclose(track.position(track.length), points[-1], atol=1e-9)
    assert math.remainder(float(track.heading(track.length)) + np.pi / 2, 2 * np.pi) == pytest.approx(0.0, abs=1e-9)
    s = np.linspace(0.0, float(track.length), 4001)  # on its straights M lies on the polyline itself
    xy = np.asarray(track.position(jnp.asarray(s)))
    straight = np.abs(np.asarray(track.curvature(jnp.asarray(s)))) == 0
    d = np.min([_point_to_segment(xy[straight], a, b) for a, b in zip(points[:-1], points[1:], strict=True)], 0)
    assert straight.sum() > 1000 and d.max() < 1e-9


def _point_to_segment(p, a, b):
    t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def test_waypoint_track_length_is_the_fillet_length_and_its_corners_are_c2():
    points = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.5, 4.0]]
    legs = np.linalg.norm(np.diff(points, axis=0), axis=1)
    d = np.diff(points, axis=0)
    turns = [abs(math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)) for a, b in zip(d[:-1], d[1:], strict=True)]
    radius = 0.6
    thin = jb.track_from_waypoints(points, radius=radius, transition=1e-6)  # nearly circular arcs
    fillet = legs.sum() - sum(2 * radius * math.tan(t / 2) - radius * t for t in turns)
    assert float(thin.length) == pytest.approx(fillet, abs=1e-6)
    track = jb.track_from_waypoints(points, radius=radius)  # C2 ramps of min(0.4, |θ|R/2)
    joins = track.piece_starts[1:]
    eps = 1e-7
    for s in joins:  # κ continuous, and κ' = κ'' = 0 from both sides (the smoothstep's flat ends)
        k = [float(track.curvature(s + d)) for d in (-2 * eps, -eps, eps, 2 * eps)]
        assert max(k) - min(k) < 1e-5
    kappa = jax.vmap(jax.grad(track.curvature))(jnp.asarray(joins))
    np.testing.assert_allclose(kappa, 0.0, atol=1e-6)
    assert float(jnp.max(jnp.abs(track.curvature(jnp.linspace(0, track.length, 2000))))) == pytest.approx(1 / radius)


def test_collinear_waypoints_pass_straight():
    track = jb.track_from_waypoints([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], radius=0.5)
    assert float(track.length) == pytest.approx(2 * math.sqrt(2))
    assert float(jnp.max(jnp.abs(track.curvature(jnp.linspace(0, track.length, 100))))) == 0.0


def test_track_fitted_to_samples_reports_its_error_and_is_c2(short_course):
    track, _ = short_course
    s = np.linspace(0.0, float(track.length), 60)
    xy = np.asarray(track.position(jnp.asarray(s)))
    fitted, fit = jb.track_from_samples(xy)
    assert fit.max_error < 1e-3 and float(fitted.length) == pytest.approx(float(track.length), abs=1e-3)
    dense = np.asarray(fitted.position(jnp.linspace(0.0, fitted.length, 20001)))  # an independent distance:
    brute = np.min([_point_to_segment(xy, a, b) for a, b in zip(dense[:-1], dense[1:], strict=True)], 0)  # polyline
    np.testing.assert_allclose(fit.distance, brute, atol=1e-8)
    assert fit.rms_error == pytest.approx(float(np.sqrt(np.mean(fit.distance**2))))
    np.testing.assert_allclose(fitted.position(0.0), xy[0], atol=1e-12)  # starts at the first sample
    joins = fitted.piece_starts[1:]
    np.testing.assert_allclose(jax.vmap(jax.grad(fitted.curvature))(jnp.asarray(joins)), 0.0, atol=1e-6)  # C2 knots
    rng = np.random.default_rng(4)
    noisy, noisy_fit = jb.track_from_samples(xy + rng.normal(0.0, 0.003, xy.shape), smoothing=1e-3)
    truth = np.asarray(noisy.position(jnp.asarray(s * float(noisy.length) / float(track.length))))
    assert 0.001 < noisy_fit.rms_error < 0.005 and np.max(np.linalg.norm(truth - xy, axis=1)) < 0.01


def test_path_files_name_what_is_wrong(tmp_path):
    header = tmp_path / "p.csv"
    header.write_text("a,b\n0,0\n")
    radius = tmp_path / "w.json"
    radius.write_text('{"waypoints": [[0, 0], [1, 0], [1, 1]]}')
    text = tmp_path / "t.json"
    text.write_text("{not json")
    geo = tmp_path / "g.json"
    geo.write_text('{"type": "LineString", "coordinates": [[0, 0], [0.5, 0.1], [1, 0.3], [1.5, 0.6]]}')
    for path, message in ((header, "header 'x,y'"), (radius, "need a corner radius"), (text, "not valid JSON")):
        with pytest.raises(ValueError, match=message):
            jb.track_from_file(path)
    track, fit = jb.track_from_file(geo)
    assert fit.distance.shape == (4,) and fit.max_error < 1e-3


def test_padding_to_size_buckets_changes_no_value_and_shares_programs():
    """A built track's arrays are padded (here 9 pieces to 16, 185 nodes to 256); the same track unpadded gives
    the same values and derivatives everywhere, before the start, at every join, at the end and beyond (where it
    keeps its last heading, here 3π/4); another track of the same bucket evaluates in the same compiled program."""
    track = jb.corner_track(
        [jb.Straight(2.0), jb.Corner(1.0, math.pi / 2), jb.Straight(2.0), jb.Corner(1.0, math.pi / 4), jb.Straight(2.0)]
    )
    assert track.s0.shape == (16,) and track.node_s.shape == (256,) and track.n_pieces == 9
    nodes = int(np.sum(np.isfinite(np.asarray(track.node_s))))
    real = jb.Track(
        *(a[: track.n_pieces] for a in (track.s0, track.piece_length, track.kappa_a, track.kappa_b, track.psi0)),
        track.node_s[:nodes],
        track.node_xy[:nodes],
    )
    assert float(real.length) == float(track.length) and nodes == 185
    s = jnp.concatenate(
        [
            jnp.linspace(-0.5, track.length + 0.5, 301),
            jnp.asarray(track.piece_starts),
            track.length[None],
            jnp.array([jnp.inf]),
        ]
    )
    for name in ("position", "heading", "curvature"):
        padded_fn, real_fn = getattr(track, name), getattr(real, name)
        np.testing.assert_array_equal(padded_fn(s), real_fn(s), err_msg=name)
        np.testing.assert_array_equal(
            jax.vmap(jax.jacfwd(padded_fn))(s), jax.vmap(jax.jacfwd(real_fn))(s), err_msg=name
        )
    other = jb.corner_track(
        [jb.Straight(3.0), jb.Corner(0.8, 1.2), jb.Straight(1.5), jb.Corner(1.2, -0.9), jb.Straight(1.0)]
    )
    assert jax.tree.map(jnp.shape, other) == jax.tree.map(jnp.shape, track)
    position = jax.jit(lambda t, s: t.position(s))
    np.testing.assert_allclose(position(track, s), track.position(s), rtol=0, atol=1e-14)  # compiled: ±1 ulp
    np.testing.assert_allclose(position(other, s), other.position(s), rtol=0, atol=1e-14)
    assert position._cache_size() == 1  # one program for both tracks


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_concrete_evaluation_on_the_host_equals_the_traced_one(track, dtype):
    """A concrete track at concrete arc lengths is evaluated in NumPy (nothing compiled), in the traced dtype, as
    JAX arrays: the traced evaluation's values, before the start, inside, at the joins and past the end."""
    track = jax.tree.map(lambda x: jnp.asarray(x, dtype), track)
    s = np.concatenate([np.linspace(-0.5, float(track.length) + 0.5, 257), track.piece_starts, [np.inf]])
    s = s.astype(dtype)
    for name in ("position", "heading", "curvature", "at"):
        programs = lowered_programs()
        host = getattr(track, name)(s)
        assert lowered_programs() == programs, name  # on the host
        traced = jax.jit(lambda s, name=name: getattr(track, name)(s))(jnp.asarray(s, dtype))
        for a, b in zip(jax.tree.leaves(host), jax.tree.leaves(traced), strict=True):
            assert isinstance(a, jax.Array) and a.dtype == b.dtype and a.shape == b.shape, name
            np.testing.assert_allclose(a, b, rtol=0, atol=200 * float(jnp.finfo(dtype).eps), err_msg=name)
    listed = jax.jit(lambda x: track.heading([x, s[5]]))(s[3])  # a tracer in a list: the traced path
    np.testing.assert_allclose(listed, track.heading(s[np.array([3, 5])]), rtol=0, atol=8 * float(jnp.finfo(dtype).eps))
    assert [bucket(n, track_module.SHORTEST_PIECES) for n in (1, 8, 9, 16, 17)] == [8, 8, 16, 16, 32]
