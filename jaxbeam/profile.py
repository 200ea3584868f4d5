"""Rest-to-rest C2 speed profiles along a track: the path coordinate s(t) as a piecewise polynomial.

A :class:`Profile` is data (a pytree): knot times and, per piece, the coefficients of s in the piece's
normalised time u = (t − t_k)/(t_{k+1} − t_k) ∈ [0, 1]. :func:`speed_profile` builds the paper's phases —
accelerate, cruise, (slow down for corners,) brake — with speed changes along the quintic smoothstep, whose
first and second derivatives vanish at both ends, so the speed ṡ is C2 in time (continuous acceleration and
jerk) and so is φ̇ = κ(s)·ṡ because κ is C2 in s. The optimiser builds other profiles of the same type.

Default (our choice, documented): peak speed 0.2 m/s (the paper gives none; AmigoBot's simulator limit is
0.5 m/s), peak path acceleration 0.1 m/s².
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _piecewise
from jaxbeam._checks import positive
from jaxbeam._compile import device_array
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.track import Track

__all__ = ["Profile", "speed_profile"]

_DEGREE = 6
_RAMP_PEAK = 1.875  # max of the smoothstep's derivative: a ramp of Δv over d seconds peaks at 1.875·Δv/d


@pytree_dataclass
class Profile:
    """Path coordinate s(t) of M: ``knots`` (K+1,) in s; ``coeffs`` (K, 7) of s(u) = Σ_j c_j u^j per piece, m.

    Before ``knots[0] = 0`` and after ``duration = knots[-1]`` the formation is at rest.
    """

    knots: jax.Array
    coeffs: jax.Array

    @property
    def duration(self) -> float:
        """Total time T in seconds, a Python float (the longest, for a batch of profiles).

        Read from the concrete knots without staging any operation, so a profile closed over inside ``jit`` or
        ``vmap`` still knows its duration. Raises ``ValueError`` for a traced profile (pass ``n_steps`` instead).
        """
        return _piecewise.end_time(self.knots, "profile")

    @property
    def distance(self):
        """Arc length travelled, metres."""
        return jnp.sum(self.coeffs[..., -1, :], -1)

    def derivatives(self, t, order: int = 2):
        """``(s, ṡ, s̈, …)`` up to ``order`` time derivatives at times ``t`` (any shape); m, m/s, m/s², …"""
        return _piecewise.evaluate(self.knots, self.coeffs, t, order)

    def retimed(self, duration: float) -> Profile:
        """The same positions reached proportionally later (or sooner): s_new(t) = s(t·T/``duration``).

        Speeds scale by T/duration, accelerations by its square, jerks by its cube. Exact (the coefficients are
        in each piece's normalised time, so only the knots change).
        """
        duration = positive("duration", duration, "the new duration in seconds")
        return Profile(self.knots * (duration / self.duration), self.coeffs)

    def at(self, t):
        """``(s, speed, acceleration)`` at times ``t``."""
        return self.derivatives(t, 2)

    def padded(self) -> Profile:
        """The same profile, its pieces padded to a size bucket (:func:`jaxbeam._piecewise.padded`: the end knot
        and the last piece repeated, never evaluated): equal values everywhere, and profiles of one bucket share
        the compiled rollouts and sweeps. Keep the unpadded profile for anything that reads its knots."""
        return Profile(*_piecewise.padded(self.knots, self.coeffs))


def _ramp(v_a, v_b, accel):
    """Duration, distance and normalised coefficients of a smoothstep change of speed from v_a to v_b."""
    dv = v_b - v_a
    d = _RAMP_PEAK * abs(dv) / accel
    return d, d * (v_a + v_b) / 2, np.array([0.0, v_a * d, 0.0, 0.0, 2.5 * dv * d, -3.0 * dv * d, dv * d])


def _cruise(v, length):
    t = length / v if v > 0 else 0.0
    return t, length, np.array([0.0, length, 0, 0, 0, 0, 0], dtype=float)


def _intervals(track: Track, curved: bool):
    """Runs of straight / curved pieces as (is_curve, s_start, s_end)."""
    real = track.n_pieces  # the padded pieces after them are not part of the track
    s0 = track.piece_starts
    ln = np.asarray(track.piece_length)[:real]
    kind = (np.abs(np.asarray(track.kappa_a)[:real]) + np.abs(np.asarray(track.kappa_b)[:real]) > 0) & curved
    runs = []
    for a, b, c in zip(s0, s0 + ln, kind, strict=True):
        if runs and runs[-1][0] == c:
            runs[-1][2] = b
        else:
            runs.append([bool(c), a, b])
    return runs


def speed_profile(
    track: Track, peak_speed: float = 0.2, *, max_accel: float = 0.1, corner_speed: float | None = None
) -> Profile:
    """A rest-to-rest C2 profile: accelerate, cruise at ``peak_speed``, optionally hold ``corner_speed`` on
    curved parts, brake to rest exactly at the track's end.

    Args:
        track: the path. peak_speed: cruise speed of M, m/s (> 0). max_accel: peak |s̈| of every speed
            change, m/s² (> 0). corner_speed: speed on curved parts (transitions included), m/s, ≤ peak_speed;
            ``None`` keeps ``peak_speed`` throughout.

    Returns:
        A :class:`Profile`. If a straight is too short to reach ``peak_speed``, its top speed is lowered to
        what fits (a ``UserWarning`` says so).

    Raises:
        ValueError: non-positive or non-finite speeds or acceleration; a corner speed above the peak; a
            track too short for the corner speed's ramps.
    """
    v = positive("peak_speed", peak_speed, "the cruise speed of M in m/s")
    a = positive("max_accel", max_accel, "the peak path acceleration in m/s²")
    vc = v if corner_speed is None else positive("corner_speed", corner_speed, "the corner speed in m/s")
    if vc > v:
        raise ValueError(f"corner_speed={vc:g} m/s exceeds peak_speed={v:g} m/s; give corner_speed <= peak_speed")
    runs = _intervals(track, curved=corner_speed is not None and vc < v)
    pieces = []  # (duration, coeffs)
    s_at = 0.0
    for i, (is_curve, lo, hi) in enumerate(runs):
        length = hi - lo
        v_in = 0.0 if i == 0 else vc
        v_out = 0.0 if i == len(runs) - 1 else vc
        top = vc if is_curve else v
        need = _ramp(v_in, top, a)[1] + _ramp(top, v_out, a)[1]
        if need > length:
            lowered = np.sqrt((2 * a * length / _RAMP_PEAK + v_in**2 + v_out**2) / 2)
            if lowered < max(v_in, v_out) - 1e-12:
                raise ValueError(
                    f"track interval [{lo:.3f}, {hi:.3f}] m is too short to change speed between {v_in:g} and "
                    f"{v_out:g} m/s with max_accel={a:g} m/s²; raise max_accel or corner_speed"
                )
            warnings.warn(
                f"speed_profile: interval [{lo:.3f}, {hi:.3f}] m is too short to reach {top:g} m/s with "
                f"max_accel={a:g} m/s²; its top speed is lowered to {lowered:.4f} m/s",
                UserWarning,
                stacklevel=2,
            )
            top = float(lowered)
        up, down = _ramp(v_in, top, a), _ramp(top, v_out, a)
        for piece in (up, _cruise(top, max(length - up[1] - down[1], 0.0)), down):
            pieces.append((piece[0], piece[2] + np.eye(_DEGREE + 1)[0] * s_at))
            s_at += piece[1]
    durations = np.array([p[0] for p in pieces])
    knots = np.concatenate([[0.0], np.cumsum(durations)])
    return Profile(device_array(knots), device_array(np.stack([p[1] for p in pieces])))
