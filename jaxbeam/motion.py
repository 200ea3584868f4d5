"""Beam motions: the pose of the beam and its time derivatives at any time t (what a rollout follows).

A :class:`Motion` commands the beam frame f (paper Fig. 1): the pose (x_M, y_M, φ)(t) of its centre M and
heading, whatever produces it. The rollout (:func:`jaxbeam.rollout`) asks a motion only for its pose and twist
at times t and differentiates them (accelerations and jerks of the wheels come from nested JVPs), so any
motion that is smooth in t works, like diffrax's paths. Two kinds:

* :class:`PathMotion` — M along a :class:`~jaxbeam.track.Track` with a speed :class:`~jaxbeam.profile.Profile`,
  the beam tangent to the track (φ = ψ(s), paper §5). What :func:`jaxbeam.simulate` follows.
* :class:`SplineMotion` — a free C2 motion: (x_M, y_M, φ) as a piecewise polynomial (a uniform B-spline in t/T
  converted to local power bases), at rest before 0 and after T. What fixed-time tracking optimises.

Both are pytrees (``jit``/``vmap``/``grad`` through their arrays). ``duration`` is a Python float read from
concrete leaves without staging, so a motion closed over inside ``jit`` knows how long it lasts.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks, _piecewise, _spline
from jaxbeam._compile import device_array, quick_jit
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.profile import Profile
from jaxbeam.track import Track

__all__ = ["Motion", "PathMotion", "SplineMotion", "beam_motion"]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


class Motion:
    """A commanded beam motion: subclasses give ``pose_twist(t)``, ``progress(t)`` and ``knot_times``.

    ``at(t)`` returns ``(pose, twist, acceleration, jerk)``, each ``t.shape + (3,)``: (x_M, y_M, φ) in m and
    rad and its first three time derivatives, the higher ones by forward-mode AD of the twist.
    """

    def pose_twist(self, t):
        """Pose (…, 3) and twist (ẋ_M, ẏ_M, φ̇) (…, 3) at times ``t`` (any shape), differentiable in t."""
        raise NotImplementedError

    def progress(self, t):
        """``(s, speed)`` at times ``t``: distance along the motion's path (m) and the speed of M (m/s)."""
        raise NotImplementedError

    @property
    def knot_times(self):
        """The times (K+1,) at which the motion's pieces join; the last is its end."""
        raise NotImplementedError

    def derivatives(self, t, order: int = 3):
        """The pose (…, 3) and its first ``order`` time derivatives at times ``t`` (any shape): ``(pose, twist,
        acceleration, jerk)`` for ``order`` 3. Above the twist by forward-mode AD of :meth:`pose_twist` (one
        nested JVP gives them all)."""
        t = device_array(t, jnp.result_type(t, float))

        def up_to(order, t):
            if order == 1:
                return self.pose_twist(t)
            value, rate = jax.jvp(partial(up_to, order - 1), (t,), (jnp.ones_like(t),))
            return (*value, rate[-1])

        return up_to(max(int(order), 1), t)[: int(order) + 1]

    def at(self, t):
        """``(pose, twist, acceleration, jerk)`` at times ``t`` (any shape), each ``t.shape + (3,)``."""
        return self.derivatives(t, 3)

    #: Which way the robots face along the beam's motion: ``"forward"`` (β_f ≈ 0, the robots pull the beam; the
    #: junction angles are stable forwards in time) or ``"backward"`` (β_f ≈ π, the robots push it in reverse).
    facing = "forward"

    @property
    def duration(self) -> float:
        """The time T at which the motion ends, s (a Python float; the longest, for a batch of motions).

        Raises:
            ValueError: the motion is traced (an argument of ``jit``/``vmap``); pass ``n_steps`` instead.
        """
        return _piecewise.end_time(self.knot_times, "motion")

    def n_steps(self, dt: float) -> int:
        """Steps of ``dt`` seconds that cover the duration (a static Python int)."""
        dt = _checks.positive("dt", dt, "the time step in seconds")
        return max(1, math.ceil(self.duration / dt - 1e-9))

    def padded(self) -> Motion:
        """The same motion, its pieces padded to a size bucket (:func:`jaxbeam._piecewise.padded`): equal values
        everywhere, and one compiled top-level rollout for every piece count of the bucket. A motion without
        pieces of its own returns itself."""
        return self


FACINGS = ("forward", "backward")


@pytree_dataclass(static=("facing",))
class PathMotion(Motion):
    """M along ``track`` at the speed of ``profile``, the beam tangent to the track (paper §5).

    Args:
        track: the path of M (:class:`~jaxbeam.track.Track`). profile: the path coordinate s(t)
            (:class:`~jaxbeam.profile.Profile`), m.
        facing: ``"forward"`` (default): the robots face the way the beam moves and pull it (β_f ≈ 0).
            ``"backward"``: they face the other way and push it, driving in reverse like a trailer backing up
            (β_f ≈ π). The beam's motion is the same; only the junction angles differ. Those are unstable forwards
            in time when facing backward, so :func:`jaxbeam.rollout` integrates them from the motion's end (where
            β_f = π) backwards in time, where they are stable; :mod:`jaxbeam.control` keeps a real formation on
            them with feedback. Static (part of the pytree's structure).

    Example:
        >>> import jaxbeam as jb
        >>> track = jb.corner_track()
        >>> m = jb.PathMotion(track, jb.speed_profile(track))
        >>> round(m.duration, 3)
        53.458
    """

    track: Track
    profile: Profile
    facing: str = "forward"

    def __post_init__(self):
        if self.facing not in FACINGS:
            raise ValueError(
                f"facing={self.facing!r} is invalid; give 'forward' (robots pull the beam, β_f ≈ 0) or 'backward' "
                "(robots push it in reverse, β_f ≈ π)"
            )
        if not isinstance(self.track, Track):
            raise ValueError(f"track={_checks.describe(self.track)} must be a jaxbeam Track (see jaxbeam.make_track)")
        if not isinstance(self.profile, Profile):
            raise ValueError(
                f"profile={_checks.describe(self.profile)} must be a jaxbeam Profile (see jaxbeam.speed_profile)"
            )

    @property
    def knot_times(self):
        return self.profile.knots

    def padded(self) -> PathMotion:
        return PathMotion(self.track, self.profile.padded(), self.facing)  # the track is padded when built

    def pose_twist(self, t):
        s, speed = self.profile.derivatives(t, 1)
        xy, psi, kappa = self.track.at(s)
        pose = jnp.concatenate([xy, psi[..., None]], -1)
        twist = jnp.stack([jnp.cos(psi) * speed, jnp.sin(psi) * speed, kappa * speed], -1)
        return pose, twist

    def progress(self, t):
        return self.profile.derivatives(t, 1)


@pytree_dataclass(static=("degree",))
class SplineMotion(Motion):
    """A free C2 beam motion (x_M, y_M, φ)(t): a uniform B-spline in τ = t/T held as local polynomials.

    Build one with :meth:`from_controls` or :meth:`rest_to_rest`. Before ``knots[0]`` and after the end the beam
    rests at the end poses. ``distance`` (K+1,) holds the arc length of M travelled at each knot (16-point
    Gauss–Legendre per piece), from which ``progress`` interpolates.

    Attributes:
        knots: (K+1,) piece times, s. coeffs: (K, degree+1, 3) per piece, in the piece's normalised time.
        distance: (K+1,) m. degree: polynomial degree (static).
    """

    knots: jax.Array
    coeffs: jax.Array
    distance: jax.Array
    degree: int = 4

    @classmethod
    def from_controls(cls, controls, duration, *, degree: int = 4) -> SplineMotion:
        """The B-spline with control poses ``controls`` (M, 3) on uniform clamped knots over [0, ``duration``].

        ``M = spans + degree``. Differentiable in ``controls`` and ``duration`` (a linear map to local
        coefficients). Equal first (last) ``degree`` controls make it start (end) at rest with zero acceleration
        and jerk for degree 4 (rest to rest, velocity C2 throughout).
        """
        controls = _checks.as_float("controls", controls)
        if controls.ndim != 2 or controls.shape[1] != 3 or controls.shape[0] <= degree:
            raise ValueError(
                f"controls has shape {tuple(controls.shape)}; expected (spans + degree, 3) with spans >= 1 "
                f"(degree={degree}): one (x_M, y_M, φ) control pose per row"
            )
        matrix = device_array(_spline.piece_matrix(controls.shape[0] - degree, degree), controls.dtype)
        return cls(*_spline_pieces(matrix, controls, duration), degree)

    @classmethod
    def rest_to_rest(cls, start, end, interior, duration, *, degree: int = 4) -> SplineMotion:
        """From pose ``start`` (3,) at rest to ``end`` (3,) at rest through ``interior`` control poses (M, 3).

        The first and last ``degree`` controls are pinned to ``start`` / ``end``; ``interior`` are the free ones.
        """
        start, end = _checks.as_float("start", start), _checks.as_float("end", end)
        interior = _checks.as_float("interior", interior)
        if start.shape != (3,) or end.shape != (3,):
            raise ValueError(f"start and end must be poses (x_M, y_M, φ) of shape (3,); got {start.shape}, {end.shape}")
        return cls.from_controls(_rest_controls(start, end, interior, degree=degree), duration, degree=degree)

    @property
    def knot_times(self):
        return self.knots

    def padded(self) -> SplineMotion:
        return SplineMotion(*_piecewise.padded(self.knots, self.coeffs, self.distance), self.degree)

    def pose_twist(self, t):
        pose, twist = _piecewise.evaluate(self.knots, self.coeffs, t, 1)
        return pose, twist

    def derivatives(self, t, order: int = 3):
        return _piecewise.evaluate(self.knots, self.coeffs, t, int(order))

    def progress(self, t):
        t = jnp.asarray(t)
        k = _piecewise.piece_index(self.knots, t)
        a = self.knots[k]
        b = jnp.clip(t, self.knots[0], self.knots[-1])
        return self.distance[k] + _distance(self.knots, self.coeffs, a, b), self.speed(t)

    def speed(self, t):
        """|v_M| at times ``t``, m/s."""
        return safe_norm(self.pose_twist(t)[1][..., :2])


@quick_jit
def _spline_pieces(matrix, controls, duration):
    """Knots (K+1,), local coefficients (K, degree+1, 3) and knot distances (K+1,) of the uniform B-spline with
    ``controls`` (K + degree, 3) over [0, ``duration``], from :func:`jaxbeam._spline.piece_matrix` (K, degree+1,
    K + degree) (an argument: a constant of that size would be folded into the program): one program (eagerly,
    one per operation)."""
    spans = matrix.shape[0]
    coeffs = jnp.einsum("kdm,mc->kdc", matrix, controls)
    knots = jnp.linspace(0.0, 1.0, spans + 1, dtype=controls.dtype) * duration
    return knots, coeffs, _piece_distances(knots, coeffs)


@quick_jit(static_argnames=("degree",))
def _rest_controls(start, end, interior, *, degree):
    """The controls of a rest-to-rest spline: ``degree`` copies of ``start``, ``interior``, ``degree`` of ``end``."""
    return jnp.concatenate([jnp.broadcast_to(start, (degree, 3)), interior, jnp.broadcast_to(end, (degree, 3))])


def _distance(knots, coeffs, a, b):
    """∫_a^b |v_M| dt by 16-point Gauss–Legendre (a, b in one piece, any shape; ~1e-6 where |v| varies sharply)."""
    half = (b - a) / 2
    nodes = a[..., None] + half[..., None] * (1.0 + jnp.asarray(_GL_X))
    _, twist = _piecewise.evaluate(knots, coeffs, nodes, 1)
    return jnp.sum(jnp.asarray(_GL_W) * half[..., None] * safe_norm(twist[..., :2]), -1)


def _piece_distances(knots, coeffs):
    lengths = _distance(knots, coeffs, knots[:-1], knots[1:])
    return jnp.concatenate([jnp.zeros((1,), lengths.dtype), jnp.cumsum(lengths)])


def beam_motion(track: Track, profile: Profile, t):
    """Commanded pose (…, 3) and twist (…, 3) at time ``t`` along ``track``: ``PathMotion(track, profile)``."""
    return PathMotion(track, profile).pose_twist(t)
