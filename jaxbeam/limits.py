"""Wheel-speed limits shared by sweeps and the optimiser."""

from __future__ import annotations

import dataclasses

from jaxbeam._checks import positive

__all__ = ["WheelLimits"]


@dataclasses.dataclass(frozen=True)
class WheelLimits:
    """Bounds on every wheel's |α̇| (rad/s), |α̈| (rad/s²) and optionally |α⃛| (rad/s³).

    AmigoBot reference: 0.5 m/s (simulator) to 1.0 m/s (firmware) top speed over r = 0.05 m gives
    10–20 rad/s. Static configuration (Python floats), validated when built.

    Example:
        >>> import jaxbeam as jb
        >>> jb.WheelLimits(max_rate=10.0, max_accel=20.0)
        WheelLimits(max_rate=10.0, max_accel=20.0, max_jerk=None)
    """

    max_rate: float
    max_accel: float
    max_jerk: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "max_rate", positive("max_rate", self.max_rate, "a wheel-rate limit in rad/s"))
        object.__setattr__(
            self, "max_accel", positive("max_accel", self.max_accel, "a wheel-acceleration limit in rad/s²")
        )
        if self.max_jerk is not None:
            object.__setattr__(self, "max_jerk", positive("max_jerk", self.max_jerk, "a wheel-jerk limit in rad/s³"))
