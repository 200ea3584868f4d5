"""Limits on the wheels (rate, acceleration, jerk) and on the path speed of M, their traced view for ``jit``,
and the report that says which limit a trajectory exceeds, where, by how much and why.

:class:`WheelLimits` is what users build: Python floats, validated at once; only ``max_rate`` is required.
Inside compiled code the limits travel as :class:`TracedLimits`, a pytree of arrays, so that changing a limit's
*value* never recompiles; only which limits are present is static. :func:`limit_report` reads a stored
trajectory (anything with the fields of :class:`jaxbeam.Trajectory`) and returns a :class:`LimitReport` whose
``messages()`` name the limit, the excess, the time, path position, robot and wheel, and — when the speed of M
alone already needs more than a limit allows on a straight (every wheel turns at v/r there) — that reason in
numbers.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._checks import describe, positive
from jaxbeam._compile import device_array
from jaxbeam._pytree import serializable_namedtuple

__all__ = ["LimitExcess", "LimitReport", "LimitWarning", "TracedLimits", "WheelLimits", "limit_report"]


class LimitWarning(UserWarning):
    """A trajectory exceeds a limit it was checked against (the message says which, where, by how much, why)."""


#: A limit counts as exceeded when the peak is above it by more than this fraction (round-off of a profile that
#: touches its limit, e.g. a time-optimal one, is not an excess).
TOLERANCE = 1e-3


@dataclasses.dataclass(frozen=True)
class WheelLimits:
    """Bounds on every wheel's |α̇| (rad/s), optionally |α̈| (rad/s²) and |α⃛| (rad/s³), and on the speed of M.

    AmigoBot reference: 0.5 m/s (simulator) to 1.0 m/s (firmware) top speed over r = 0.05 m gives
    10–20 rad/s. Static configuration (Python floats), validated when built.

    Attributes:
        max_rate: wheel-rate limit, rad/s (required). max_accel: wheel-acceleration limit, rad/s², or ``None``
            (unbounded; the time-optimal solvers need it, since without it the fastest profile would jump to
            full speed). max_jerk: wheel-jerk limit, rad/s³, or ``None``. max_speed: limit on the path speed ṡ of
            M (the beam's centre), m/s, or ``None``; honoured by both optimiser backends and checked by
            :func:`limit_report`, ``jb.assess`` and ``jb.sweep``.

    Example:
        >>> import jaxbeam as jb
        >>> jb.WheelLimits(max_rate=4.0)
        WheelLimits(max_rate=4.0, max_accel=None, max_jerk=None, max_speed=None)
    """

    max_rate: float
    max_accel: float | None = None
    max_jerk: float | None = None
    max_speed: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "max_rate", positive("max_rate", self.max_rate, "a wheel-rate limit in rad/s"))
        units = {"max_accel": "a wheel-acceleration limit in rad/s²", "max_jerk": "a wheel-jerk limit in rad/s³"}
        units["max_speed"] = "a path-speed limit of M in m/s"
        for name, what in units.items():
            if getattr(self, name) is not None:
                object.__setattr__(self, name, positive(name, getattr(self, name), what))

    def traced(self, dtype=None) -> TracedLimits:
        """The limits as arrays (:class:`TracedLimits`), to pass into jitted code without recompiling per value."""
        return TracedLimits.of(self, dtype)

    def require(self, *names: str, needed_by: str) -> WheelLimits:
        """``self``, after checking that each limit in ``names`` is set (ValueError naming it otherwise)."""
        for name in names:
            if getattr(self, name) is None:
                raise ValueError(
                    f"limits.{name} is None but {needed_by} needs it: give jb.WheelLimits(..., {name}=...) "
                    "(AmigoBot: max_accel ~20 rad/s²)"
                )
        return self

    def items(self) -> list[tuple[str, float]]:
        """``(name, value)`` of the limits that are set, in the order rate, accel, jerk, speed."""
        return [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self) if getattr(self, f.name) is not None]


@serializable_namedtuple
class TracedLimits(NamedTuple):
    """The limits as arrays, a pytree: ``jit`` compiles once per set of limits present, not once per value.

    Attributes:
        max_rate: rad/s, shape (). max_accel: rad/s², max_jerk: rad/s³, max_speed: m/s, each shape () or ``None``
            (static: no such limit).
    """

    max_rate: jax.Array
    max_accel: jax.Array | None
    max_jerk: jax.Array | None
    max_speed: jax.Array | None = None

    @classmethod
    def of(cls, limits: WheelLimits | TracedLimits, dtype=None) -> TracedLimits:
        """From :class:`WheelLimits` (or unchanged from a :class:`TracedLimits`), in ``dtype`` (default float)."""
        if isinstance(limits, TracedLimits):
            return limits
        if not isinstance(limits, WheelLimits):
            raise ValueError(f"limits={describe(limits)} must be a jaxbeam.WheelLimits")
        dtype = jnp.result_type(float) if dtype is None else dtype

        def array(x):
            return None if x is None else device_array(x, dtype)

        return cls(*(array(getattr(limits, f.name)) for f in dataclasses.fields(limits)))


_UNITS = {"max_rate": "rad/s", "max_accel": "rad/s²", "max_jerk": "rad/s³", "max_speed": "m/s"}
_FIELDS = {"max_rate": "wheel_rates", "max_accel": "wheel_accel", "max_jerk": "wheel_jerk", "max_speed": "speed"}


@dataclasses.dataclass(frozen=True)
class LimitExcess:
    """The peak of one limited quantity along a trajectory, and where it occurs.

    Attributes:
        limit: ``"max_rate"``, ``"max_accel"``, ``"max_jerk"`` or ``"max_speed"``. value: the limit (units of
            :attr:`unit`). peak: the largest |quantity| reached. ratio: peak / value. t: time of the peak, s. s:
            path position there, m. robot: 1-based robot index (``None`` for the speed of M). wheel: ``"B"`` or
            ``"C"`` (``None`` for the speed of M). reason: the cause in numbers when the speed or acceleration of M
            alone needs more (``None`` otherwise).
    """

    limit: str
    value: float
    peak: float
    ratio: float
    t: float
    s: float
    robot: int | None = None
    wheel: str | None = None
    reason: str | None = None

    @property
    def unit(self) -> str:
        return _UNITS[self.limit]

    @property
    def exceeded(self) -> bool:
        """True when the peak is above the limit by more than :data:`TOLERANCE` (or is not finite)."""
        return not self.ratio <= 1 + TOLERANCE

    def message(self) -> str:
        """One sentence: which limit, by how much, where, and why when the cause is known."""
        where = f"t = {self.t:.3f} s, s = {self.s:.3f} m"
        if self.robot is not None:
            where += f", robot {self.robot} wheel {self.wheel}"
        text = (
            f"{self.limit} = {self.value:g} {self.unit} exceeded by {100 * (self.ratio - 1):.1f}% "
            f"(peak {self.peak:.4g} {self.unit} at {where})"
        )
        return text if self.reason is None else f"{text}: {self.reason}"


@dataclasses.dataclass(frozen=True)
class LimitReport:
    """Per limit that is set, its :class:`LimitExcess` (the peak and where); ``ok`` when none is exceeded."""

    limits: WheelLimits
    peaks: tuple[LimitExcess, ...]

    @property
    def ok(self) -> bool:
        return not self.exceeded

    @property
    def exceeded(self) -> tuple[LimitExcess, ...]:
        return tuple(p for p in self.peaks if p.exceeded)

    def messages(self) -> list[str]:
        """One sentence per exceeded limit (empty when every limit holds)."""
        return [p.message() for p in self.exceeded]

    def __getitem__(self, limit: str) -> LimitExcess:
        for p in self.peaks:
            if p.limit == limit:
                return p
        raise KeyError(f"{limit!r} is not set in these limits; set ones: {[p.limit for p in self.peaks]}")


def cruise_needs(speed: float, radius: float, max_rate: float) -> str | None:
    """THE straight-line reason a rate limit cannot hold: on a straight every wheel turns at v/r, so a speed of M
    with v/r above ``max_rate`` exceeds it whatever the geometry. The sentence in numbers, or ``None``."""
    if not speed / radius > max_rate * (1 + TOLERANCE):
        return None
    return (
        f"the speed of M alone, {speed:.3g} m/s, needs v/r = {speed / radius:.3g} rad/s on every wheel on a "
        f"straight (r = {radius:g} m); max_rate is {max_rate:g}: lower the speed to at most {max_rate * radius:.3g} "
        "m/s or raise max_rate"
    )


def _reason(limit, value, peak_speed, peak_accel, radius, speed_there, turn_there):
    """Why a wheel limit cannot hold: when the motion of M alone needs more than it allows on a straight (there
    every wheel turns at v/r and accelerates at a/r), that in numbers; else, for a rate or acceleration, the
    motion at the peak (speed of M and turn rate of the beam). ``None`` for the jerk and speed limits."""
    if limit == "max_rate" and cruise_needs(peak_speed, radius, value) is not None:
        return cruise_needs(peak_speed, radius, value)
    if limit == "max_accel" and peak_accel / radius > value * (1 + TOLERANCE):
        return (
            f"the path acceleration of M alone, {peak_accel:.3g} m/s², needs a/r = {peak_accel / radius:.3g} rad/s² "
            f"on every wheel on a straight (r = {radius:g} m); max_accel is {value:g}: lower the acceleration to at "
            f"most {value * radius:.3g} m/s² or raise max_accel"
        )
    if limit in ("max_rate", "max_accel") and abs(turn_there) > 1e-9:
        return (
            f"there M moves at {speed_there:.3g} m/s while the beam turns at {turn_there:.3g} rad/s (a turn of radius "
            f"{abs(speed_there / turn_there):.3g} m): slow down there or widen the turn"
        )
    return None


def limit_report(formation, traj, limits: WheelLimits) -> LimitReport:
    """Which of ``limits`` a stored trajectory exceeds, where (t, s, robot, wheel), by how much and why.

    Args:
        formation: the :class:`~jaxbeam.formation.Formation` (its wheel radius r explains rate excesses).
        traj: a :class:`~jaxbeam.rollout.Trajectory` (one formation: t (N,), s (N,), speed (N,), twist (N, 3),
            wheel_rates, wheel_accel, wheel_jerk (N, n, 2)); concrete values (not inside ``jit``).
        limits: :class:`WheelLimits`. A jerk limit on a trajectory without jerks (NaN) reports a NaN peak.

    Returns:
        A :class:`LimitReport`; ``report.messages()`` has one sentence per exceeded limit.
    """
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={describe(limits)} must be a jaxbeam.WheelLimits")
    if np.ndim(formation.wheel_radius) != 0 or np.ndim(traj.t) != 1:
        raise ValueError("limit_report takes one formation and its trajectory; index a batch one at a time")
    t, s = np.asarray(traj.t, float), np.asarray(traj.s, float)
    speed = np.asarray(traj.speed, float)
    radius = float(formation.wheel_radius)
    path_accel = np.abs(np.gradient(speed, t)) if t.size > 1 else np.zeros_like(speed)
    peaks = []
    for name, value in limits.items():
        x = np.abs(np.asarray(getattr(traj, _FIELDS[name]), float))
        flat = x.reshape(x.shape[0], -1)
        if np.isnan(flat).any():
            k = int(np.argmax(np.isnan(flat).any(1)))
            peak = math.nan
        else:
            k = int(np.argmax(flat.max(1)))
            peak = float(flat[k].max())
        robot = wheel = None
        if name != "max_speed":
            j = int(np.nanargmax(flat[k])) if np.isfinite(flat[k]).any() else 0
            robot, wheel = j // 2 + 1, "BC"[j % 2]
        ratio = peak / value
        reason = None
        if not ratio <= 1 + TOLERANCE:
            turn = float(np.asarray(traj.twist)[k, 2])
            reason = _reason(name, value, float(np.max(speed)), float(np.max(path_accel)), radius, speed[k], turn)
        peaks.append(LimitExcess(name, value, peak, ratio, float(t[k]), float(s[k]), robot, wheel, reason))
    return LimitReport(limits, tuple(peaks))
