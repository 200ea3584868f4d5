"""Jackknife and reverse-driving detection on a rollout.

When the beam drags a hitch point backwards relative to its robot (the robot's axle moves backwards), the
junction angle β_f behaves like a trailer pushed in reverse: its dynamics are unstable and |β_f| grows until
the robot folds against the beam (a jackknife). :func:`assess` reports both: a robot whose forward speed
r·(α̇_B + α̇_C)/2 drops below ``-speed_tol`` is *reversing*; |β_f| (wrapped to (−180°, 180°]) above
``beta_bound`` (default 90°) is a *jackknife*.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

__all__ = ["JACKKNIFE_BOUND", "Assessment", "assess"]

JACKKNIFE_BOUND = math.pi / 2  # default: |β_f| above 90° is reported as a jackknife


@dataclasses.dataclass(frozen=True)
class Assessment:
    """Findings on one trajectory; times in s (``None`` when it never happens)."""

    reversing: bool
    first_reverse_time: float | None
    min_forward_speed: float
    jackknife: bool
    jackknife_time: float | None
    beta_bound: float
    finite: bool

    def as_dict(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items()}

    def warnings(self) -> list[str]:
        out = []
        if not self.finite:
            out.append("the rollout produced NaN or inf values")
        if self.reversing:
            out.append(
                f"a robot drives backwards from t = {self.first_reverse_time:.2f} s (min forward speed "
                f"{self.min_forward_speed:.3f} m/s): its junction angle is unstable there"
            )
        if self.jackknife:
            out.append(
                f"|β_f| exceeds {math.degrees(self.beta_bound):.0f}° at t = {self.jackknife_time:.2f} s (jackknife)"
            )
        return out


def _first(mask, t):
    mask = np.asarray(mask)
    return float(np.asarray(t)[np.argmax(mask)]) if mask.any() else None


def assess(formation, traj, *, beta_bound: float = JACKKNIFE_BOUND, speed_tol: float = 1e-9) -> Assessment:
    """Checks a :class:`~jaxbeam.rollout.Trajectory` for reversing robots, jackknifing and non-finite values."""
    r = formation.wheel_radius
    forward = r * (traj.wheel_rates[..., 0] + traj.wheel_rates[..., 1]) / 2  # (N, n)
    reverse = jnp.any(forward < -speed_tol, axis=-1)
    wrapped = jnp.arctan2(jnp.sin(traj.beta_f), jnp.cos(traj.beta_f))  # a robot that swung round is aligned again
    folded = jnp.any(jnp.abs(wrapped) > beta_bound, axis=-1)
    finite = bool(jnp.all(jnp.isfinite(traj.wheel_rates)) & jnp.all(jnp.isfinite(traj.beta_f)))
    return Assessment(
        reversing=bool(jnp.any(reverse)),
        first_reverse_time=_first(reverse, traj.t),
        min_forward_speed=float(jnp.min(forward)),
        jackknife=bool(jnp.any(folded)),
        jackknife_time=_first(folded, traj.t),
        beta_bound=float(beta_bound),
        finite=finite,
    )
