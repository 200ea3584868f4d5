"""Bodies in the plane and their clearance from walls: footprints, corridors, exact signed distances.

A :class:`Footprint` turns a formation's state into rectangles: each robot a ``body_length`` × ``body_width``
rectangle centred ``body_offset`` ahead of its axle centre A_i along its heading β_i = φ + β_if, and the beam a
``beam_length`` × ``beam_width`` rectangle centred at M along φ. Where A_i is comes from the DH chain
(T_0-f · T_f-Hi · T_Hi-Ai, paper eqs 1–4), not from a transcribed formula.

A :class:`Corridor` is a set of walls, each a polyline. :func:`clearance` gives, per sample of a rollout, the
signed distance from every body to the nearest wall segment: the exact Euclidean distance when they are apart,
minus the penetration depth (the smallest translation that separates them, by the separating-axis theorem on
the rectangle's two axes and the segment's normal) when they overlap. The two agree at contact (both 0), so the
signed distance is continuous; a body can only reach the far side of a wall by crossing it, which a rollout
samples. Everything is jnp (``jit``/``vmap``/``grad``), with NaN-safe gradients where a vertex touches a wall or
a body edge lies parallel to it; ``smooth=τ`` replaces the minimum over bodies and walls by a soft minimum
−τ·log Σ exp(−d/τ) (a lower bound within τ·log(count)) for optimisers.

Defaults (documented choices): AmigoBot body 0.33 m × 0.279 m (Adept MobileRobots data sheet), centred on the
axle (``body_offset`` 0), and a 0.04 m wide beam (our choice; the paper gives none).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks
from jaxbeam._compile import device_array, quick_jit
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.dh import axle_poses
from jaxbeam.formation import Formation
from jaxbeam.track import Track

__all__ = [
    "Clearance",
    "Corridor",
    "Footprint",
    "check_space",
    "clearance",
    "corridor",
    "footprint_polygons",
    "hallway",
    "sample_clearance",
]


@pytree_dataclass
class Footprint:
    """The planar bodies of a formation (metres).

    Attributes:
        body_length: robot length along its heading (AmigoBot 0.33). body_width: across it (0.279).
        body_offset: how far the rectangle's centre lies ahead of the axle centre A_i (0: centred on the axle).
        beam_width: width of the beam rectangle (0.04, our choice); its length is the formation's beam_length.
    """

    body_length: float = 0.33
    body_width: float = 0.279
    body_offset: float = 0.0
    beam_width: float = 0.04

    def __post_init__(self):
        for name in ("body_length", "body_width", "beam_width"):
            value = getattr(self, name)
            if not isinstance(value, jax.core.Tracer):
                _checks.positive(name, value, "a size in metres")
        if not isinstance(self.body_offset, jax.core.Tracer):
            offset = float(self.body_offset)
            if not math.isfinite(offset):
                raise ValueError(f"body_offset={self.body_offset!r} is invalid; give a finite distance in metres")


def _rectangle(centre, along, length, width):
    """Corners (…, 4, 2) of a rectangle centred at ``centre`` (…, 2) with unit axis ``along`` (…, 2),
    counter-clockwise from the rear right."""
    across = jnp.stack([-along[..., 1], along[..., 0]], -1)
    half_l, half_w = length / 2, width / 2
    corners = [(-half_l, -half_w), (half_l, -half_w), (half_l, half_w), (-half_l, half_w)]
    return jnp.stack([centre + u * along + v * across for u, v in corners], -2)


def _polygons_one(formation: Formation, pose, beta_f, footprint: Footprint):
    axle, along = axle_poses(formation, pose, beta_f)  # A_i and the heading β_i of every robot (eqs 1–4)
    robots = _rectangle(axle + footprint.body_offset * along, along, footprint.body_length, footprint.body_width)
    beam_axis = jnp.stack([jnp.cos(pose[2]), jnp.sin(pose[2])])
    beam = _rectangle(pose[:2], beam_axis, formation.beam_length, footprint.beam_width)
    return jnp.concatenate([robots, beam[None]], 0)


def footprint_polygons(formation: Formation, pose, beta_f, footprint: Footprint | None = None) -> jax.Array:
    """Corner points of every body: robots 1 … n, then the beam.

    Args:
        formation: one formation. pose: (…, 3) beam poses (x_M, y_M, φ). beta_f: (…, n) junction angles, rad.
        footprint: the bodies (default :class:`Footprint`, AmigoBot).

    Returns:
        Array (…, n + 1, 4, 2): each body's four corners counter-clockwise, metres.
    """
    return _polygons(formation, *_checked_states(formation, pose, beta_f, footprint))


def _checked_states(formation, pose, beta_f, footprint):
    """``(pose, beta_f, footprint)`` checked (ValueError naming the argument), the footprint defaulted."""
    footprint = Footprint() if footprint is None else footprint
    if not isinstance(footprint, Footprint):
        raise ValueError(f"footprint={_checks.describe(footprint)} must be a jaxbeam Footprint")
    if not isinstance(formation, Formation) or jnp.ndim(formation.beam_length) != 0:
        raise ValueError("formation must be one jaxbeam Formation (jax.vmap over a batch)")
    pose, beta_f = _checks.as_float("pose", pose), _checks.as_float("beta_f", beta_f)
    n = formation.n_robots
    if pose.shape[-1:] != (3,) or beta_f.shape[-1:] != (n,) or pose.shape[:-1] != beta_f.shape[:-1]:
        raise ValueError(
            f"pose has shape {pose.shape} and beta_f {beta_f.shape}; expected (..., 3) and (..., {n}) with the "
            "same leading shape"
        )
    return pose, beta_f, footprint


@quick_jit
def _polygons(formation, pose, beta_f, footprint):
    """:func:`footprint_polygons` unchecked, one program (eagerly, each of its operations compiled one of its own)."""
    n = beta_f.shape[-1]
    flat = jax.vmap(_polygons_one, in_axes=(None, 0, 0, None))(
        formation, pose.reshape(-1, 3), beta_f.reshape(-1, n), footprint
    )
    return flat.reshape(pose.shape[:-1] + (n + 1, 4, 2))


@pytree_dataclass
class Corridor:
    """Walls as polylines: ``segments`` (S, 2, 2) — each wall's consecutive point pairs — and ``wall`` (S,), the
    index of the wall each segment belongs to. Build it from a list of (K_j, 2) arrays (K_j ≥ 2 points, metres)
    with ``Corridor(walls)``, or with :func:`corridor` / :func:`hallway` / :meth:`from_file`."""

    segments: jax.Array
    wall: jax.Array

    def __init__(self, walls: Sequence | None = None, wall=None, *, segments=None):
        if segments is not None or wall is not None:  # the field form (segments, wall), as copies give it
            object.__setattr__(self, "segments", device_array(walls if segments is None else segments))
            object.__setattr__(self, "wall", device_array(wall))
            return
        if isinstance(walls, np.ndarray) and walls.ndim == 2:
            walls = [walls]
        walls = list(walls) if isinstance(walls, Sequence | np.ndarray) else None
        if not walls:
            raise ValueError("walls must be a non-empty list of polylines, each an array (K, 2) of points in metres")
        segments, owner = [], []
        for j, points in enumerate(walls):
            try:
                p = np.asarray(points, dtype=float)
            except (TypeError, ValueError) as err:
                raise ValueError(f"walls[{j}] is not an array of numbers; give (K, 2) points in metres") from err
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
                raise ValueError(f"walls[{j}] has shape {p.shape}; give (K, 2) points with K >= 2")
            if not np.all(np.isfinite(p)):
                raise ValueError(f"walls[{j}] has a non-finite point; every point must be finite")
            lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
            if np.any(lengths == 0):
                k = int(np.argmax(lengths == 0))
                raise ValueError(f"walls[{j}] repeats point {k} ({p[k].tolist()}); drop the duplicate")
            segments.append(np.stack([p[:-1], p[1:]], 1))
            owner.append(np.full(p.shape[0] - 1, j))
        object.__setattr__(self, "segments", device_array(np.concatenate(segments)))
        object.__setattr__(self, "wall", device_array(np.concatenate(owner)))

    @property
    def walls(self) -> list[np.ndarray]:
        """The walls as (K_j, 2) numpy polylines."""
        seg, owner = np.asarray(self.segments), np.asarray(self.wall)
        return [np.concatenate([seg[owner == j, 0], seg[owner == j][-1:, 1]]) for j in np.unique(owner)]

    @classmethod
    def from_file(cls, path) -> Corridor:
        """Walls from a CSV (columns ``wall, x, y``: one row per point, walls numbered), a JSON list of point lists,
        or GeoJSON (LineString / MultiLineString geometries, Features or a FeatureCollection)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"walls file {str(path)!r} does not exist")
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() == ".csv":
            return cls(_walls_from_csv(text, path))
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(
                f"{path}: not valid JSON ({err.msg} at line {err.lineno}); give CSV, JSON or GeoJSON"
            ) from err
        return cls(_walls_from_json(data, path))


def _walls_from_csv(text: str, path) -> list[np.ndarray]:
    rows = [line.split(",") for line in text.splitlines() if line.strip()]
    if not rows or [c.strip().lower() for c in rows[0]] != ["wall", "x", "y"]:
        raise ValueError(f"{path}: the first line must be the header 'wall,x,y' (one row per point)")
    walls: dict[str, list] = {}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != 3:
            raise ValueError(f"{path}: line {i} has {len(row)} fields; give wall,x,y")
        try:
            walls.setdefault(row[0].strip(), []).append([float(row[1]), float(row[2])])
        except ValueError as err:
            raise ValueError(f"{path}: line {i}: x and y must be numbers (got {row[1]!r}, {row[2]!r})") from err
    return [np.asarray(p) for p in walls.values()]


def _walls_from_json(data, path) -> list:
    if isinstance(data, list):
        return data
    if isinstance(data, dict):
        kind = data.get("type")
        if kind == "FeatureCollection":
            return [w for feature in data.get("features", []) for w in _walls_from_json(feature, path)]
        if kind == "Feature":
            return _walls_from_json(data.get("geometry") or {}, path)
        if kind == "LineString":
            return [data.get("coordinates", [])]
        if kind == "MultiLineString":
            return list(data.get("coordinates", []))
    raise ValueError(
        f"{path}: expected a list of point lists or GeoJSON LineString/MultiLineString geometry; got "
        f"{type(data).__name__}{' ' + repr(data.get('type')) if isinstance(data, dict) else ''}"
    )


def _offset_polyline(points, normals, distance):
    """A polyline offset by ``distance`` along the per-point ``normals``, with sharp inner corners where the offset
    folds back on itself (a corner tighter than the offset): each loop is cut at its self-intersection."""
    offset = points + distance * normals
    a, b = offset[:-1], offset[1:]
    keep, i = [offset[0]], 0
    while i < len(a):
        later = np.arange(i + 2, len(a))
        hit = _crossings(a[i], b[i], a[later], b[later])
        if hit.any():  # jump to the farthest later segment that crosses this one
            k = int(later[np.nonzero(hit)[0][-1]])
            keep.append(_intersection(a[i], b[i], a[k], b[k]))
            i = k
            keep.append(b[i])
        else:
            keep.append(b[i])
        i += 1
    return np.asarray(keep)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _crossings(a, b, c, d):
    """Whether segment a–b properly crosses each segment c–d (arrays (K, 2))."""
    r, q = b - a, d - c
    den = _cross(r, q)
    safe = np.where(np.abs(den) > 1e-15, den, 1.0)
    t, u = _cross(c - a, q) / safe, _cross(c - a, r) / safe
    return (np.abs(den) > 1e-15) & (t > 1e-12) & (t < 1 - 1e-12) & (u > 1e-12) & (u < 1 - 1e-12)


def _intersection(a, b, c, d):
    r, q = b - a, d - c
    return a + _cross(c - a, q) / _cross(r, q) * r


def corridor(track: Track, width: float, *, spacing: float = 0.02) -> Corridor:
    """Two walls at ±``width``/2 around a track's centreline.

    The walls are the centreline offset along its normal, sampled every ``spacing`` metres; where width/2 exceeds
    a corner's radius the inner offset folds back, and it is cut at its self-intersection, leaving the sharp inner
    corner a real hallway has.

    Args:
        track: the centreline. width: corridor width, m (> 0). spacing: wall sample spacing, m (> 0).

    Returns:
        A :class:`Corridor` with wall 0 on the left of the direction of travel and wall 1 on the right.
    """
    if not isinstance(track, Track):
        raise ValueError(f"track={_checks.describe(track)} must be a jaxbeam Track (see jaxbeam.make_track)")
    width = _checks.positive("width", width, "the corridor width in metres")
    spacing = _checks.positive("spacing", spacing, "the wall sample spacing in metres")
    length = float(track.length)
    s = np.linspace(0.0, length, max(2, math.ceil(length / spacing) + 1))
    xy, psi, _ = (np.asarray(a, float) for a in track.at(jnp.asarray(s)))
    normal = np.stack([-np.sin(psi), np.cos(psi)], 1)
    return Corridor([_offset_polyline(xy, normal, width / 2), _offset_polyline(xy, normal, -width / 2)])


def hallway(
    width: float,
    second_width: float | None = None,
    *,
    leg: float = 3.0,
    angle: float = math.pi / 2,
    corner=(0.0, 0.0),
) -> Corridor:
    """An L-shaped hallway with sharp corners: a leg along +x that turns left by ``angle`` into a second leg.

    The first leg's centreline runs along y = corner_y from ``leg`` metres before the ``corner`` point; the second
    leg's centreline leaves that point at ``angle``. Wall 0 is the inner (left) wall, wall 1 the outer one.

    Args:
        width: first leg's width a, m. second_width: second leg's width b (default a). leg: each leg's length
            beyond the corner, m. angle: the turn, rad, in (0, π). corner: where the centrelines meet, (x, y) m.

    Returns:
        A :class:`Corridor`. A rigid segment of length L passes a right-angled one only if
        L ≤ (a^(2/3) + b^(2/3))^(3/2) (the ladder bound).
    """
    a = _checks.positive("width", width, "the first leg's width in metres")
    b = a if second_width is None else _checks.positive("second_width", second_width, "the second leg's width in m")
    leg = _checks.positive("leg", leg, "each leg's length in metres")
    angle = _checks.positive("angle", angle, "the turn in rad, between 0 and pi")
    if angle >= math.pi:
        raise ValueError(f"angle={angle!r} is invalid; give a left turn between 0 and pi rad")
    origin = np.asarray(corner, float)
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"corner={corner!r} is invalid; give the point (x, y) in metres where the legs meet")
    d = np.array([math.cos(angle), math.sin(angle)])  # the second leg's direction; its left normal (-sin, cos)

    def meet(half_a, half_b):  # the first leg's wall y = half_a meets the second's, p · (-sin, cos) = half_b
        return np.array([(half_a * d[0] - half_b) / d[1], half_a])

    inner, outer = meet(a / 2, b / 2), meet(-a / 2, -b / 2)
    start = np.array([-leg, 0.0])
    walls = [
        np.array([start + (0, a / 2), inner, inner + leg * d]),
        np.array([start - (0, a / 2), outer, outer + leg * d]),
    ]
    return Corridor([origin + w for w in walls])


@pytree_dataclass
class Clearance:
    """Signed distance of the bodies from the walls along a rollout (m; negative = penetration).

    Attributes:
        distance: (N,) the nearest body–wall distance per sample. by_body: (N, n + 1) per body (robots, then the
            beam). min: the minimum over the rollout. time: when, s. body: which body (0 … n − 1 robots, n the
            beam). wall: which wall (its index in the corridor). index: the sample index.
    """

    distance: jax.Array
    by_body: jax.Array
    min: jax.Array
    time: jax.Array
    body: jax.Array
    wall: jax.Array
    index: jax.Array


def _point_segment(p, a, b):
    """Distance from points p (…, 2) to segments a–b (…, 2)."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.sum(ab * ab, -1), 0.0, 1.0)
    return safe_norm(p - (a + t[..., None] * ab))


def _polygon_segment(poly, seg):
    """Signed distance between a convex quadrilateral (4, 2) and a segment (2, 2): Euclidean when apart, minus the
    separating-axis penetration depth when they overlap."""
    edges_a, edges_b = poly, jnp.roll(poly, -1, 0)
    apart = jnp.minimum(
        jnp.min(_point_segment(poly, seg[0], seg[1])),  # each corner to the segment
        jnp.min(_point_segment(seg[:, None, :], edges_a[None], edges_b[None])),  # each end to each edge
    )
    axes = jnp.concatenate([edges_b - edges_a, (seg[1] - seg[0])[None]], 0)  # the polygon's edges, the segment
    axes = jnp.stack([-axes[:, 1], axes[:, 0]], -1) / safe_norm(axes)[:, None]  # their unit normals (5, 2)
    on_poly, on_seg = poly @ axes.T, seg @ axes.T  # projections (4, 5), (2, 5)
    # the shorter push along each axis that separates the two projections (the overlap's length, except where one
    # projection contains the other, as the segment's own normal always sees a straddled wall)
    overlap = jnp.minimum(on_poly.max(0) - on_seg.min(0), on_seg.max(0) - on_poly.min(0))
    separated = jnp.any(overlap < 0)
    return jnp.where(separated, apart, -jnp.min(overlap))


def _soft_min(d, smooth, axis):
    if smooth is None:
        return jnp.min(d, axis)
    return -smooth * jax.nn.logsumexp(-d / smooth, axis=axis)


def body_wall_distances(polygons, corridor_: Corridor):
    """Signed distances (…, bodies, S) of polygons (…, bodies, 4, 2) from every wall segment."""
    per_segment = jax.vmap(_polygon_segment, in_axes=(None, 0))
    flat = polygons.reshape(-1, 4, 2)
    d = jax.vmap(per_segment, in_axes=(0, None))(flat, corridor_.segments)
    return d.reshape(polygons.shape[:-2] + (corridor_.segments.shape[0],))


def check_space(corridor, footprint) -> None:
    """Clear errors for a wrong ``corridor`` / ``footprint`` (of :func:`jaxbeam.assess` and :func:`jaxbeam.sweep`)."""
    if corridor is not None and not isinstance(corridor, Corridor):
        raise ValueError(f"corridor={corridor!r:.60} must be a jaxbeam Corridor (see jaxbeam.corridor) or None")
    if footprint is not None and not isinstance(footprint, Footprint):
        raise ValueError(f"footprint={footprint!r:.60} must be a jaxbeam Footprint or None")
    if footprint is not None and corridor is None:
        raise ValueError("footprint= was given without corridor=: give the walls to measure the clearance from")


def sample_clearance(formation: Formation, pose, beta_f, corridor_: Corridor, footprint: Footprint):
    """The exact signed clearance (scalar, m) of every body from the walls at one state: the per-sample value that
    :func:`jaxbeam.sweep` folds into ``min_clearance``."""
    return jnp.min(body_wall_distances(_polygons_one(formation, pose, beta_f, footprint), corridor_))


def clearance(
    formation: Formation, traj, corridor: Corridor, footprint: Footprint | None = None, *, smooth: float | None = None
) -> Clearance:
    """Signed distance of every body from the walls at every sample of a rollout.

    Args:
        formation: one formation. traj: a :class:`~jaxbeam.rollout.Trajectory` (or anything with ``t`` (N,),
            ``pose`` (N, 3), ``beta_f`` (N, n), e.g. an :class:`~jaxbeam.rollout.Emulation`).
        corridor: the walls. footprint: the bodies (default AmigoBot).
        smooth: None for the exact minimum over bodies and walls; a length τ > 0 (m) for the soft minimum
            −τ·log Σ exp(−d/τ), smooth for optimisers (at most τ·log(bodies × segments) below the exact one).

    Returns:
        A :class:`Clearance` (``distance`` (N,), ``by_body`` (N, n + 1); ``min``, ``time``, ``body``, ``wall``,
        ``index`` at the exact minimum).
    """
    if not isinstance(corridor, Corridor):
        raise ValueError(f"corridor={_checks.describe(corridor)} must be a jaxbeam Corridor (see jaxbeam.corridor)")
    for name in ("t", "pose", "beta_f"):
        if not hasattr(traj, name):
            raise ValueError(
                f"traj={_checks.describe(traj)} has no {name}; give a Trajectory from jb.rollout/jb.simulate"
            )
    if smooth is not None:
        smooth = _checks.positive("smooth", smooth, "a soft-minimum length in metres, or None")
    pose, beta_f, footprint = _checked_states(formation, traj.pose, traj.beta_f, footprint)
    return _clearance(formation, device_array(traj.t), pose, beta_f, corridor, footprint, smooth=smooth)


@quick_jit(static_argnames=("smooth",))
def _clearance(formation, t, pose, beta_f, corridor, footprint, *, smooth):
    """:func:`clearance` unchecked, one program."""
    polygons = _polygons(formation, pose, beta_f, footprint)  # (N, B, 4, 2)
    d = body_wall_distances(polygons, corridor)  # (N, B, S)
    by_body = _soft_min(d, smooth, -1)
    distance = _soft_min(by_body, smooth, -1)
    flat = jnp.argmin(d.reshape(-1))
    index, body, segment = jnp.unravel_index(flat, d.shape)
    return Clearance(distance, by_body, d.reshape(-1)[flat], t[index], body, corridor.wall[segment], index)
