"""Footprints, corridors and clearance: polygons from the DH chain, walls from tracks, hallways and files, signed
distances equal to shapely's where apart and to a brute-force penetration depth where overlapping, finite
gradients at contact, soft minimum bounds. (Bad input: tests/test_bad_input.py.)"""

import json
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely

import jaxbeam as jb

F = jb.Formation(hitch_offset=0.12)
FP = jb.Footprint(body_offset=0.03)


def _rect(centre, heading, length, width):
    c, s = math.cos(heading), math.sin(heading)
    pts = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2), (-length / 2, width / 2)]
    return np.array([[centre[0] + c * u - s * v, centre[1] + s * u + c * v] for u, v in pts])


def test_polygons_are_the_bodies_where_the_chain_puts_them():
    pose, beta_f = np.array([0.4, -0.2, 0.7]), np.array([0.3, -0.5])
    got = np.asarray(jb.footprint_polygons(F, pose, beta_f, FP))
    assert got.shape == (3, 4, 2)
    for i, attach in enumerate((0.5, -0.5)):  # hitch on the beam, axle l3 behind it along the robot's heading
        heading = pose[2] + beta_f[i]
        axle = pose[:2] + attach * np.array([math.cos(pose[2]), math.sin(pose[2])])
        axle -= 0.12 * np.array([math.cos(heading), math.sin(heading)])
        centre = axle + 0.03 * np.array([math.cos(heading), math.sin(heading)])
        np.testing.assert_allclose(got[i], _rect(centre, heading, 0.33, 0.279), atol=1e-12)
    np.testing.assert_allclose(got[2], _rect(pose[:2], pose[2], 1.0, 0.04), atol=1e-12)
    batch = jb.footprint_polygons(F, np.tile(pose, (5, 1)), np.tile(beta_f, (5, 1)), FP)
    assert batch.shape == (5, 3, 4, 2)


@pytest.fixture(scope="module")
def rollout(short_course):
    """The default formation on the short course in a corridor narrow enough that some samples touch a wall."""
    track, prof = short_course
    traj = jb.simulate(F, track, prof, dt=0.05)
    return track, traj, jb.corridor(track, 0.62)


def test_clearance_equals_shapely_where_apart_and_the_penetration_depth_where_not(rollout):
    track, traj, cor = rollout
    c = jb.clearance(F, traj, cor, FP)
    polys = np.asarray(jb.footprint_polygons(F, traj.pose, traj.beta_f, FP))
    walls = [shapely.LineString(w) for w in cor.walls]
    by_body = np.asarray(c.by_body)
    assert by_body.shape == (traj.t.shape[0], 3) and c.distance.shape == traj.t.shape
    assert (by_body > 0).any() and (by_body < 0).any()  # the corridor is tight: both cases occur
    for k in range(0, polys.shape[0], 3):
        for b in range(3):
            body = shapely.Polygon(polys[k, b])
            if by_body[k, b] > 0:
                assert by_body[k, b] == pytest.approx(min(body.distance(w) for w in walls), abs=1e-9)
            else:
                assert any(body.intersects(w) for w in walls)
                assert -by_body[k, b] == pytest.approx(_depth(polys[k, b], cor), abs=2e-4)
    k = int(np.argmin(np.asarray(c.distance)))
    assert float(c.min) == pytest.approx(float(np.min(by_body))) and int(c.index) == k
    assert float(c.time) == pytest.approx(float(traj.t[k])) and int(c.body) == int(np.argmin(by_body[k]))
    assert 0 <= int(c.wall) < 2


def _depth(poly, cor):
    """Penetration depth of a polygon into the walls by brute force: per wall segment it overlaps, the shortest
    translation that separates their projections, least over 7200 directions (within ~1e-4 m here); the deepest
    over those segments (the walls' clearance is the least over segments of the signed distance)."""
    angles = np.linspace(0, np.pi, 7200, endpoint=False)
    axes = np.stack([np.cos(angles), np.sin(angles)], 1)
    deepest = 0.0
    for seg in np.asarray(cor.segments):
        p, s = poly @ axes.T, seg @ axes.T
        push = np.minimum(p.max(0) - s.min(0), s.max(0) - p.min(0))  # the shorter translation apart, per direction
        if push.min() > 0:
            deepest = max(deepest, push.min())
    return deepest


def test_clearance_jits_vmaps_and_has_finite_gradients_at_contact_and_parallel():
    wall = jb.Corridor([np.array([[-2.0, 0.5], [2.0, 0.5]])])
    beam_only = jb.Footprint(body_length=0.2, body_width=0.1)

    @partial(jax.jit, static_argnames="smooth")  # one compilation per transform, not one per operation
    def gap(y, phi, smooth=None):
        pose = jnp.stack([0.0, y, phi])[None]
        traj = _Samples(jnp.zeros(1), pose, jnp.zeros((1, 2)))
        return jb.clearance(F, traj, wall, beam_only, smooth=smooth).min

    touching = 0.5 - 0.1 / 2  # robot bodies' top edges touch the wall, parallel to it
    assert float(gap(touching, 0.0)) == pytest.approx(0.0, abs=1e-12)
    grad = jax.jit(jax.grad(gap, argnums=(0, 1)))
    for y, phi in ((touching, 0.0), (touching - 0.01, 0.0), (touching + 0.01, 0.0), (touching, 1e-9)):
        grads = grad(y, phi)
        assert all(np.isfinite(float(g)) for g in grads), (y, phi, grads)
    assert float(grad(touching - 0.01, 0.0)[0]) == pytest.approx(-1.0)  # moving away opens the gap 1:1
    ys = jnp.linspace(0.0, 0.6, 7)
    np.testing.assert_allclose(jax.jit(jax.vmap(gap, (0, None)))(ys, 0.0), [gap(y, 0.0) for y in ys], atol=1e-12)
    exact, soft = float(gap(0.2, 0.3)), float(gap(0.2, 0.3, smooth=0.01))
    assert exact - 0.01 * math.log(3) <= soft <= exact  # 3 bodies × 1 segment


class _Samples:
    def __init__(self, t, pose, beta_f):
        self.t, self.pose, self.beta_f = t, pose, beta_f


def test_corridor_walls_keep_half_the_width_and_have_sharp_inner_corners():
    track = jb.corner_track()
    centre = shapely.LineString(np.asarray(track.position(jnp.linspace(0, track.length, 3000))))
    for width in (0.8, 2.6):  # 2.6: width/2 = 1.3 m exceeds the 1 m corner radius
        cor = jb.corridor(track, width)
        for w in cor.walls:
            d = np.array([centre.distance(shapely.Point(p)) for p in w])
            assert d.min() >= width / 2 - 2e-3  # never folds back towards the centreline
            assert shapely.LineString(w).is_simple  # no loops left
        assert np.median(d) == pytest.approx(width / 2, abs=1e-3)
    inner = jb.corridor(track, 2.6).walls[0]  # left wall: inner at the first (left) corner
    turns = np.abs(np.diff(np.unwrap(np.arctan2(*np.diff(inner, axis=0).T[::-1]))))
    assert turns.max() > 0.5  # a sharp corner, not a smooth offset


def test_hallway_legs_and_corners():
    cor = jb.hallway(0.6, 0.8, leg=2.0, corner=(3.0, 0.0))
    inner, outer = cor.walls
    np.testing.assert_allclose(inner, [[1.0, 0.3], [2.6, 0.3], [2.6, 2.3]], atol=1e-12)
    np.testing.assert_allclose(outer, [[1.0, -0.3], [3.4, -0.3], [3.4, 1.7]], atol=1e-12)
    skew = jb.hallway(0.6, angle=np.pi / 3).walls[0]
    d = skew[2] - skew[1]
    assert math.atan2(d[1], d[0]) == pytest.approx(np.pi / 3)


def test_walls_from_csv_json_and_geojson(tmp_path):
    walls = [np.array([[-5, 0.3], [2.7, 0.3], [2.7, 5]]), np.array([[-5, -0.3], [3.3, -0.3], [3.3, 5]])]
    csv = tmp_path / "walls.csv"
    csv.write_text("wall,x,y\n" + "".join(f"{j},{x},{y}\n" for j, w in enumerate(walls) for x, y in w))
    plain = tmp_path / "walls.json"
    plain.write_text(json.dumps([w.tolist() for w in walls]))
    geo = tmp_path / "walls.geojson"
    features = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": w.tolist()}} for w in walls]
    geo.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    for path in (csv, plain, geo):
        got = jb.Corridor.from_file(path).walls
        assert len(got) == 2 and all(np.array_equal(a, b) for a, b in zip(got, walls, strict=True)), path
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n")
    with pytest.raises(ValueError, match="header 'wall,x,y'"):
        jb.Corridor.from_file(bad)
    with pytest.raises(ValueError, match="does not exist"):
        jb.Corridor.from_file(tmp_path / "missing.json")
