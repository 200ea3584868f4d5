"""Planar tracks for the beam centre M with curvature C2 in arc length (paper §5, Fig. 3).

A track is a chain of straights and corners. A corner of radius R and signed turn angle θ enters and leaves
its constant curvature 1/R through transitions of length L_t whose curvature follows the quintic smoothstep
6u⁵ − 15u⁴ + 10u³ (zero first and second derivatives at both ends), so κ(s) is C2 everywhere. Each transition
turns through half as much as an arc of the same length would, so the corner's constant-curvature part is
|θ|R − L_t long and the whole corner |θ|R + L_t; ``L_t > |θ|R`` is rejected (the transitions would overlap).

Internally the track is a list of *pieces* on each of which κ goes from κ_a to κ_b by the smoothstep (κ_a = κ_b
on straights and arcs). Heading is integrated in closed form; position by 8-point Gauss–Legendre quadrature
from tabulated nodes every ≤ 5 cm, accurate to ~1e-13 m.

A built track's arrays are padded to a size bucket (:func:`jaxbeam._compile.bucket`: pieces to a power of two ≥ 8,
nodes to a power of two ≥ 64; padded pieces and nodes start at +∞ and are never evaluated), so tracks of similar
size have the same shapes and share every compiled program that takes them: in a notebook, a new corner radius or
straight length compiles nothing new. :attr:`Track.n_pieces` and :attr:`Track.piece_starts` give the real pieces.

Default corner course (our choice; the paper's figures give no dimensions): start at the origin heading +x,
2 m straight, 90° left corner of radius 1 m, 2 m straight, 90° right corner of radius 1 m, 2 m straight, with
0.4 m transitions.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._checks import positive
from jaxbeam._compile import array_namespace, bucket, device_array, quick_jit
from jaxbeam._pytree import pytree_dataclass, serializable_namedtuple

__all__ = [
    "Corner",
    "Straight",
    "Track",
    "TrackFit",
    "corner_track",
    "make_track",
    "track_from_file",
    "track_from_samples",
    "track_from_waypoints",
]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_NODE_SPACING = 0.05
SHORTEST_PIECES, SHORTEST_NODES = 8, 64  # the smallest padded sizes (jaxbeam._compile.bucket: powers of two)


@dataclasses.dataclass(frozen=True)
class Straight:
    """A straight of ``length`` metres (> 0)."""

    length: float


@dataclasses.dataclass(frozen=True)
class Corner:
    """A corner of ``radius`` metres turning by ``angle`` rad (> 0 left, < 0 right), with C2 transitions.

    ``transition`` is the length in metres of each curvature ramp (entry and exit); it must not exceed
    |angle|·radius.
    """

    radius: float
    angle: float
    transition: float = 0.4


def _clamp(x, lo, hi, xp=jnp):
    """Clamps with gradient 1 at the bounds (jnp.clip splits it to 1/2 there)."""
    return xp.where(x < lo, lo, xp.where(x > hi, hi, x))


def _smoothstep(u):
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _smoothstep_integral(u):
    return u**4 * (2.5 + u * (-3.0 + u))


@pytree_dataclass
class Track:
    """A track: pieces with start arc length ``s0`` (P,), ``length`` (P,), curvature ends ``kappa_a``/``kappa_b``
    (P,) in 1/m, start heading ``psi0`` (P,) in rad, and position nodes ``node_s`` (K,), ``node_xy`` (K, 2).

    Build one with :func:`make_track` or :func:`corner_track`; it is a pytree of arrays (jit/vmap friendly).
    Its evaluations are written once over the array namespace: an eager call on a concrete track runs in NumPy
    (nothing compiled), one inside a trace through one jitted function (inlined into the caller's program). The
    builders pad P and K to powers of two (≥ 8, ≥ 64): a padded piece has ``s0`` = +∞ and length 0, a padded node
    ``node_s`` = +∞ (evaluations never reach them), so every track with as many pieces and nodes in its bucket
    shares one compiled program.
    """

    s0: jax.Array
    piece_length: jax.Array
    kappa_a: jax.Array
    kappa_b: jax.Array
    psi0: jax.Array
    node_s: jax.Array
    node_xy: jax.Array

    @property
    def length(self):
        """Total arc length in metres: where the last real piece ends."""
        xp = array_namespace(self.s0, self.piece_length)  # concrete: NumPy, no program compiled
        s0, length = xp.asarray(self.s0), xp.asarray(self.piece_length)
        return device_array(xp.max(xp.where(xp.isfinite(s0), s0 + length, 0.0), axis=-1))

    @property
    def n_pieces(self) -> int:
        """The number of real (not padded) pieces, a Python int read from the concrete ``s0``: they come first,
        and the padded ones after them start at +inf."""
        return int(np.sum(np.isfinite(np.asarray(self.s0))))

    @property
    def piece_starts(self) -> np.ndarray:
        """Arc lengths (n_pieces,) at which the real pieces start, m (numpy, from the concrete ``s0``)."""
        return np.asarray(self.s0)[: self.n_pieces]

    def _piece(self, s, xp):
        if xp is np:
            idx = np.searchsorted(self.s0, s, side="right") - 1
        else:
            idx = jnp.searchsorted(self.s0, s, side="right", method="compare_all") - 1  # a few dozen pieces at most
        last = xp.sum(xp.isfinite(self.s0), axis=-1) - 1  # the padded pieces after it start at +inf
        idx = xp.clip(idx, 0, last)
        return idx, _clamp((s - self.s0[idx]) / self.piece_length[idx], 0.0, 1.0, xp)

    def curvature(self, s):
        """κ(s) in 1/m, vectorised over ``s`` (clipped to [0, length])."""
        return _evaluate(self, s, "curvature")

    def _curvature(self, s, xp=jnp):
        idx, u = self._piece(s, xp)
        return self.kappa_a[idx] + (self.kappa_b[idx] - self.kappa_a[idx]) * _smoothstep(u)

    def heading(self, s):
        """Path heading ψ(s) in rad (= the beam angle φ when M moves along the beam axis)."""
        return _evaluate(self, s, "heading")

    def _heading(self, s, xp=jnp):
        idx, u = self._piece(s, xp)
        ka, kb, ln = self.kappa_a[idx], self.kappa_b[idx], self.piece_length[idx]
        return self.psi0[idx] + ln * (ka * u + (kb - ka) * _smoothstep_integral(u))

    def position(self, s):
        """Position of M, shape (..., 2), metres."""
        return _evaluate(self, s, "position")

    def _position(self, s, xp=jnp):
        s = _clamp(s, 0.0, xp.asarray(self.length), xp)
        k = xp.clip(xp.searchsorted(self.node_s, s, side="right") - 1, 0, self.node_s.shape[0] - 1)
        a = self.node_s[k]
        half = (s - a) / 2
        nodes = a[..., None] + half[..., None] * (1.0 + xp.asarray(_GL_X))
        psi = self._heading(nodes, xp)
        w = xp.asarray(_GL_W) * half[..., None]
        return self.node_xy[k] + xp.stack([xp.sum(w * xp.cos(psi), -1), xp.sum(w * xp.sin(psi), -1)], -1)

    def at(self, s):
        """``(xy (..., 2), heading (...), curvature (...))`` at arc length ``s`` (any shape), vectorised."""
        return _evaluate(self, s, "at")

    def _at(self, s, xp=jnp):
        return self._position(s, xp), self._heading(s, xp), self._curvature(s, xp)


def _evaluate(track: Track, s, what: str):
    """``track._{what}(s)``: in NumPy on the host when the track and ``s`` are concrete (in the dtype JAX would
    promote them to, returned as JAX arrays), else by :func:`_traced`. An eager call had compiled a program for
    every shape of ``s`` (0.07–0.15 s a first call: building a track evaluates its headings, a figure its
    positions)."""
    if array_namespace(s, *jax.tree.leaves(track)) is np:
        s = np.asarray(s) if isinstance(s, list | tuple) else s  # a Python number stays weakly typed
        dtype = jnp.result_type(s, *jax.tree.leaves(track))  # canonical: float32 without x64
        host = jax.tree.map(lambda x: np.asarray(x, dtype), track)
        return jax.tree.map(device_array, getattr(host, f"_{what}")(np.asarray(s, dtype), np))
    return _traced(track, device_array(s), what)


@quick_jit(static_argnames=("what",))
def _traced(track: Track, s, what: str):
    return getattr(track, f"_{what}")(s)


def _pieces(segments: Sequence[Straight | Corner]):
    pieces = []  # (length, kappa_a, kappa_b)
    for i, seg in enumerate(segments):
        if isinstance(seg, Straight):
            pieces.append((positive(f"segments[{i}].length", seg.length, "a straight length in metres"), 0.0, 0.0))
        elif isinstance(seg, Corner):
            r = positive(f"segments[{i}].radius", seg.radius, "a corner radius in metres")
            lt = positive(f"segments[{i}].transition", seg.transition, "a transition length in metres")
            angle = float(seg.angle)
            if not np.isfinite(angle) or angle == 0:
                raise ValueError(f"segments[{i}].angle={seg.angle!r} is invalid; give a non-zero finite turn in rad")
            arc = abs(angle) * r - lt
            if arc < 0:
                raise ValueError(
                    f"segments[{i}]: transition={lt:g} m is longer than |angle|·radius = {abs(angle) * r:g} m, so "
                    "the entry and exit transitions overlap; shorten the transition or raise the radius"
                )
            k = np.sign(angle) / r
            pieces.append((lt, 0.0, k))
            if arc > 0:
                pieces.append((arc, k, k))
            pieces.append((lt, k, 0.0))
        else:
            raise ValueError(f"segments[{i}]={seg!r} is not a Straight or a Corner")
    return pieces


def make_track(segments: Sequence[Straight | Corner], start=(0.0, 0.0, 0.0)) -> Track:
    """Builds a :class:`Track` from segments, starting at ``start = (x, y, heading)``.

    Raises:
        ValueError: empty segments, non-positive lengths or radii, zero turns, overlapping transitions.
    """
    segments = list(segments)
    if not segments:
        raise ValueError("segments is empty; give at least one Straight or Corner")
    start = np.asarray(start, dtype=float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise ValueError(f"start={start.tolist()} must be three finite numbers (x m, y m, heading rad)")
    lengths, ka, kb = (np.array(c, dtype=float) for c in zip(*_pieces(segments), strict=True))
    return _assemble(lengths, ka, kb, start)


def _assemble(lengths, ka, kb, start) -> Track:
    """The track of pieces (lengths, curvature ends ka → kb) from ``start = (x, y, heading)``: piece headings in
    closed form, position nodes every ≤ 5 cm by Gauss–Legendre quadrature."""
    lengths, ka, kb, start = (np.asarray(v, dtype=float) for v in (lengths, ka, kb, start))
    s0 = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    psi0 = start[2] + np.concatenate([[0.0], np.cumsum(lengths * (ka + kb) / 2)[:-1]])
    total = float(np.sum(lengths))
    node_s = np.linspace(0.0, total, int(np.ceil(total / _NODE_SPACING)) + 1)
    partial = Track(*(device_array(v) for v in (s0, lengths, ka, kb, psi0, node_s, np.zeros((node_s.size, 2)))))
    node_xy = start[:2] + np.concatenate([[[0.0, 0.0]], np.cumsum(_cell_integrals(partial, node_s), 0)])
    pieces, nodes = bucket(s0.size, SHORTEST_PIECES), bucket(node_s.size, SHORTEST_NODES)

    def pad(values, size, fill):
        return device_array(np.concatenate([values, np.full((size - len(values), *values.shape[1:]), fill)]))

    return Track(
        pad(s0, pieces, np.inf),
        pad(lengths, pieces, 0.0),
        pad(ka, pieces, 0.0),
        pad(kb, pieces, 0.0),
        pad(psi0, pieces, 0.0),
        pad(node_s, nodes, np.inf),
        pad(node_xy, nodes, 0.0),
    )


def _cell_integrals(track: Track, node_s: np.ndarray) -> np.ndarray:
    a, b = node_s[:-1], node_s[1:]
    half = (b - a) / 2
    nodes = a[:, None] + half[:, None] * (1.0 + _GL_X)
    psi = np.asarray(track.heading(nodes))
    w = _GL_W * half[:, None]
    return np.stack([np.sum(w * np.cos(psi), -1), np.sum(w * np.sin(psi), -1)], -1)


def corner_track(segments: Sequence[Straight | Corner] | None = None, start=(0.0, 0.0, 0.0)) -> Track:
    """The default corner course (see module docstring), or a track from ``segments``.

    Example:
        >>> import jaxbeam as jb
        >>> round(float(jb.corner_track().length), 4)
        9.9416
    """
    if segments is None:
        segments = [
            Straight(2.0),
            Corner(1.0, np.pi / 2),
            Straight(2.0),
            Corner(1.0, -np.pi / 2),
            Straight(2.0),
        ]
    return make_track(segments, start)


def _corner_reach(radius: float, angle: float, transition: float) -> float:
    """Distance from a corner's vertex back to where it starts (and on to where it ends): the tangent length of a
    C2 corner of ``radius``, signed ``angle`` and ``transition`` (the corner alone, integrated like any track)."""
    corner = make_track([Corner(radius, abs(angle), transition)])
    end = np.asarray(corner.position(corner.length))
    return float(end[1] / math.sin(abs(angle)))  # the exit line meets the entry line (the x axis) at the vertex


def track_from_waypoints(points, radius, *, transition=None) -> Track:
    """A track through a polyline's end points, each interior vertex rounded by a C2 corner.

    Every interior vertex j becomes a :class:`Corner` of ``radius`` turning by the polyline's angle there, placed
    so that it leaves and rejoins the two legs tangentially (straight legs in between); collinear vertices are
    passed straight. The track starts at ``points[0]`` heading along the first leg and ends at ``points[-1]``.

    Args:
        points: (K, 2) waypoints, m (K ≥ 2; consecutive points distinct; no U-turns).
        radius: corner radius, m: one number or one per interior vertex (K − 2,).
        transition: curvature ramp length of each corner, m: one number, one per interior vertex, or None for
            min(0.4 m, |θ|·R/2) at each (our default: at most the default course's ramp, half the corner's turn).

    Raises:
        ValueError: a radius that does not fit between its neighbours (the error names the leg, its length and
            the room its corners need), a U-turn, bad points, radii or transitions.
    """
    p = np.asarray(points, dtype=float) if not isinstance(points, str) else np.zeros((0,))
    if p.ndim != 2 or p.shape[1:] != (2,) or p.shape[0] < 2 or not np.all(np.isfinite(p)):
        raise ValueError(f"points has shape {p.shape}; give (K, 2) finite waypoints in metres with K >= 2")
    legs = np.diff(p, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    if np.any(lengths == 0):
        raise ValueError(f"points[{int(np.argmax(lengths == 0)) + 1}] repeats the point before it; drop the duplicate")
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    turns = (np.diff(heading) + np.pi) % (2 * np.pi) - np.pi  # signed turn at each interior vertex
    m = turns.size
    radii = np.broadcast_to(np.asarray(radius, dtype=float), (m,)) if np.ndim(radius) == 0 else np.asarray(radius)
    if radii.shape != (m,) or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError(
            f"radius={radius!r} is invalid; give one radius > 0 in metres or one per interior vertex ({m})"
        )
    if transition is None:
        ramps = np.minimum(0.4, np.abs(turns) * radii / 2)
    else:
        ramps = np.broadcast_to(np.asarray(transition, dtype=float), (m,)).copy()
        if not np.all(np.isfinite(ramps)) or np.any(ramps <= 0):
            raise ValueError(f"transition={transition!r} is invalid; give ramp lengths > 0 in metres, or None")
    if np.any(np.abs(turns) > np.pi - 1e-6):
        j = int(np.argmax(np.abs(turns) > np.pi - 1e-6)) + 1
        raise ValueError(f"points[{j}] reverses the path (a U-turn); a corner cannot round it, add a waypoint")
    corners = np.abs(turns) > 1e-12
    reach = np.zeros(m)
    for j in np.nonzero(corners)[0]:
        if ramps[j] > abs(turns[j]) * radii[j]:
            raise ValueError(
                f"transition={ramps[j]:g} m at points[{j + 1}] is longer than |angle|·radius = "
                f"{abs(turns[j]) * radii[j]:g} m; shorten it or raise the radius"
            )
        reach[j] = _corner_reach(radii[j], turns[j], ramps[j])
    before = np.concatenate([[0.0], reach])  # room taken at the start of each leg
    after = np.concatenate([reach, [0.0]])  # and at its end
    straight = lengths - before - after
    for i in np.nonzero(straight < -1e-12)[0]:
        raise ValueError(
            f"radius does not fit: the leg points[{i}] -> points[{i + 1}] is {lengths[i]:.4g} m long but its corners "
            f"need {before[i] + after[i]:.4g} m; lower the radius (or the transition) there or move the points apart"
        )
    segments = []
    for i in range(lengths.size):
        if straight[i] > 1e-12:
            segments.append(Straight(float(straight[i])))
        if i < m and corners[i]:
            segments.append(Corner(float(radii[i]), float(turns[i]), float(ramps[i])))
    return make_track(segments, start=(p[0, 0], p[0, 1], heading[0]))


@serializable_namedtuple
class TrackFit(NamedTuple):
    """How well :func:`track_from_samples` fits: ``distance`` (K,) of each sample from the fitted track, its
    ``max_error`` and ``rms_error`` (m), and the fit's ``pieces`` (curvature knots − 1)."""

    distance: np.ndarray
    max_error: float
    rms_error: float
    pieces: int


def _fit_track(params, pieces: int, start_xy):
    """The track of fit parameters (ψ0, log L, κ_0 … κ_P) as arrays, positions on a fixed node grid in jnp."""
    psi_start, length, kappa = params[0], jnp.exp(params[1]), params[2:]
    piece = length / pieces
    ka, kb = kappa[:-1], kappa[1:]
    psi0 = psi_start + jnp.concatenate([jnp.zeros(1), jnp.cumsum(piece * (ka + kb) / 2)[:-1]])
    s0 = jnp.arange(pieces) * piece
    node_s = jnp.linspace(0.0, 1.0, 8 * pieces + 1) * length
    partial_track = Track(s0, jnp.full(pieces, piece), ka, kb, psi0, node_s, jnp.zeros((node_s.size, 2)))
    a, b = node_s[:-1], node_s[1:]
    half = (b - a) / 2
    nodes = a[:, None] + half[:, None] * (1.0 + jnp.asarray(_GL_X))
    psi = partial_track._heading(nodes)
    w = jnp.asarray(_GL_W) * half[:, None]
    cells = jnp.stack([jnp.sum(w * jnp.cos(psi), -1), jnp.sum(w * jnp.sin(psi), -1)], -1)
    node_xy = start_xy + jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(cells, 0)])
    return dataclasses.replace(partial_track, node_xy=node_xy)


@quick_jit(static_argnames="pieces")
def _fit_residuals(params, u, samples, start, weight, pieces: int):
    """Residuals of the fit (sample misfit, weighted curvature steps) and their Jacobian by forward-mode AD: one
    compilation per (samples, pieces) shape, whatever the values."""

    def residuals(params):
        track = _fit_track(params, pieces, start)
        fit = (track._position(u * jnp.exp(params[1])) - samples).ravel()
        smooth = weight * jnp.sqrt(jnp.exp(params[1])) * jnp.diff(params[2:])
        return jnp.concatenate([fit, smooth])

    return residuals(params), jax.jacfwd(residuals)(params)


def _nearest_arc_length(track: Track, xy: np.ndarray, dense: int = 4000):
    """Arc length of the nearest point of ``track`` to each of ``xy`` (K, 2), and the distance, refined by a
    few Newton steps on |p(s) − x|² from the nearest of ``dense`` samples."""
    s = np.linspace(0.0, float(track.length), dense)
    pts = np.asarray(track.position(jnp.asarray(s)))
    best = np.argmin(((xy[:, None, :] - pts[None]) ** 2).sum(-1), 1)
    si = s[best]
    for _ in range(3):  # Newton on d/ds |p − x|² = 2 t·(p − x) = 0, with dt/ds = κ n
        p, psi, kappa = (np.asarray(v) for v in track.at(jnp.asarray(si)))
        t = np.stack([np.cos(psi), np.sin(psi)], 1)
        n = np.stack([-np.sin(psi), np.cos(psi)], 1)
        g = ((p - xy) * t).sum(1)
        h = 1.0 + kappa * ((p - xy) * n).sum(1)
        si = np.clip(si - g / np.where(np.abs(h) > 1e-6, h, 1.0), 0.0, float(track.length))
    return si, np.linalg.norm(np.asarray(track.position(jnp.asarray(si))) - xy, axis=1)


def track_from_samples(xy, smoothing: float = 1e-6, *, spacing: float = 0.1, rounds: int = 4):
    """A track whose curvature is C2 in arc length, fitted to a sampled path (e.g. a planner's path from CSV).

    The curvature is held at knots every ~``spacing`` metres and blended between them by the quintic smoothstep
    (zero slope and second derivative at each knot, so κ(s) is C2); the start point is the first sample, and the
    start heading, the length and the knot curvatures minimise Σ|p(s_i) − x_i|² + smoothing·L·Σ(Δκ)² by
    Levenberg–Marquardt (Jacobians by forward-mode AD), with each sample's arc length s_i re-projected onto the
    fitted track ``rounds`` times.

    Args:
        xy: (K, 2) samples in path order, m (K ≥ 3). smoothing: weight of the curvature variation (≥ 0; larger is
            smoother, less faithful; the default 1e-6 fits exact samples of the default course to 0.2 mm, for noisy
            samples raise it towards 1e-3). spacing: knot spacing, m (default 0.1). rounds: re-projection rounds.

    Returns:
        ``(track, fit)``: the :class:`Track` and a :class:`TrackFit` with each sample's distance from it.
    """
    try:
        pts = np.asarray(xy, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"xy={xy!r:.60} is not an array of numbers; give (K, 2) samples in metres") from err
    if pts.ndim != 2 or pts.shape[1:] != (2,) or pts.shape[0] < 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"xy has shape {pts.shape}; give (K, 2) finite samples in metres with K >= 3")
    smoothing = float(smoothing)
    if not math.isfinite(smoothing) or smoothing < 0:
        raise ValueError(f"smoothing={smoothing!r} is invalid; give a weight >= 0")
    spacing = positive("spacing", spacing, "the curvature knot spacing in metres")
    if isinstance(rounds, bool) or int(rounds) != rounds or rounds < 1:
        raise ValueError(f"rounds={rounds!r} is invalid; give a whole number >= 1")
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    pts = pts[np.concatenate([[True], step > 1e-12])]  # repeated samples carry no direction
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if pts.shape[0] < 3 or chord[-1] <= 0:
        raise ValueError("xy has fewer than 3 distinct samples; give a path of at least 3 distinct points")
    pieces = max(1, math.ceil(chord[-1] / spacing))
    start = jnp.asarray(pts[0])
    d0 = pts[1] - pts[0]
    params = np.concatenate([[math.atan2(d0[1], d0[0]), math.log(chord[-1])], np.zeros(pieces + 1)])
    weight, samples = jnp.asarray(math.sqrt(smoothing)), jnp.asarray(pts)

    def value_and_jac(params, u):
        return _fit_residuals(params, u, samples, start, weight, pieces)

    u = chord / chord[-1]
    for _ in range(int(rounds)):
        params = _levenberg_marquardt(value_and_jac, params, jnp.asarray(u))
        track = _fit_track(jnp.asarray(params), pieces, start)
        s, _ = _nearest_arc_length(track, pts)
        s[0], s[-1] = 0.0, float(track.length)  # the ends stay at the ends
        u = s / float(track.length)
    kappa = params[2:]
    lengths = np.full(pieces, math.exp(params[1]) / pieces)
    track = _assemble(lengths, kappa[:-1], kappa[1:], (pts[0, 0], pts[0, 1], float(params[0])))
    _, distance = _nearest_arc_length(track, np.asarray(xy, dtype=float))
    return track, TrackFit(distance, float(distance.max()), float(np.sqrt(np.mean(distance**2))), pieces)


def _levenberg_marquardt(value_and_jac, params, u, iterations: int = 60):
    params, damping = np.asarray(params, float), 1e-3
    r, jac = (np.asarray(v) for v in value_and_jac(jnp.asarray(params), u))
    cost = r @ r
    for _ in range(iterations):
        jtj, g = jac.T @ jac, jac.T @ r
        step = np.linalg.solve(jtj + damping * np.diag(np.diag(jtj) + 1e-12), -g)
        trial = params + step
        r_new, jac_new = (np.asarray(v) for v in value_and_jac(jnp.asarray(trial), u))
        if np.all(np.isfinite(r_new)) and r_new @ r_new < cost:
            params, r, jac, cost = trial, r_new, jac_new, r_new @ r_new
            damping = max(damping / 3, 1e-9)
            if np.linalg.norm(step) < 1e-12 * (1 + np.linalg.norm(params)):
                break
        else:
            damping *= 4
            if damping > 1e8:
                break
    return params


def track_from_file(path, *, smoothing: float = 1e-6) -> tuple[Track, TrackFit | None]:
    """A track from a path file: sampled points are fitted (:func:`track_from_samples`), waypoints filleted
    (:func:`track_from_waypoints`).

    Formats: CSV with the header ``x,y`` (one sample per row, metres); JSON, either a list of ``[x, y]`` samples,
    a GeoJSON LineString (or a Feature holding one), or ``{"waypoints": [[x, y], …], "radius": R}`` (optionally
    ``"transition"``).

    Returns:
        ``(track, fit)``: ``fit`` is the :class:`TrackFit` of sampled points, ``None`` for waypoints.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path file {str(path)!r} does not exist; give a CSV (x,y) or JSON path file")
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".csv":
        rows = [line.split(",") for line in text.splitlines() if line.strip()]
        if not rows or [c.strip().lower() for c in rows[0]] != ["x", "y"]:
            raise ValueError(f"{path}: the first line must be the header 'x,y' (one sample per row, metres)")
        try:
            xy = np.array([[float(v) for v in row] for row in rows[1:]])
        except ValueError as err:
            raise ValueError(f"{path}: every row after the header must be two numbers x,y ({err})") from err
        return track_from_samples(xy, smoothing)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err.msg} at line {err.lineno})") from err
    if isinstance(data, dict) and data.get("type") == "Feature":
        data = data.get("geometry") or {}
    if isinstance(data, dict) and data.get("type") == "LineString":
        data = data.get("coordinates")
    if isinstance(data, dict) and "waypoints" in data:
        if "radius" not in data:
            raise ValueError(f'{path}: waypoints need a corner radius: add "radius": R (metres)')
        return track_from_waypoints(data["waypoints"], data["radius"], transition=data.get("transition")), None
    if isinstance(data, list):
        return track_from_samples(data, smoothing)
    raise ValueError(f'{path}: expected a list of [x, y] samples, a GeoJSON LineString or {{"waypoints": …}}')
