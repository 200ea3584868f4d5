"""Wheel-speed limits shared by rollouts, sweeps and the optimiser, and their traced view for ``jit``.

:class:`WheelLimits` is what users build: Python floats, validated at once. Inside compiled code the limits
travel as :class:`TracedLimits`, a pytree of arrays, so that changing a limit's *value* never recompiles; only
whether a jerk limit is present is static (it decides whether jerks are computed at all).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxbeam._checks import describe, positive

__all__ = ["TracedLimits", "WheelLimits"]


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

    def traced(self, dtype=None) -> TracedLimits:
        """The limits as arrays (:class:`TracedLimits`), to pass into jitted code without recompiling per value."""
        return TracedLimits.of(self, dtype)


class TracedLimits(NamedTuple):
    """The limits as arrays, a pytree: ``jit`` compiles once per jerk / no jerk limit, not once per value.

    Attributes:
        max_rate: rad/s, shape (). max_accel: rad/s², shape (). max_jerk: rad/s³, shape (), or ``None`` (static:
            no jerk limit).
    """

    max_rate: jax.Array
    max_accel: jax.Array
    max_jerk: jax.Array | None

    @classmethod
    def of(cls, limits: WheelLimits | TracedLimits, dtype=None) -> TracedLimits:
        """From :class:`WheelLimits` (or unchanged from a :class:`TracedLimits`), in ``dtype`` (default float)."""
        if isinstance(limits, TracedLimits):
            return limits
        if not isinstance(limits, WheelLimits):
            raise ValueError(f"limits={describe(limits)} must be a jaxbeam.WheelLimits")
        dtype = jnp.result_type(float) if dtype is None else dtype
        jerk = None if limits.max_jerk is None else jnp.asarray(limits.max_jerk, dtype)
        return cls(jnp.asarray(limits.max_rate, dtype), jnp.asarray(limits.max_accel, dtype), jerk)
