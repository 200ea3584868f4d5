"""Per-sample metrics of a rollout and their reductions, shared by :func:`assess` and :func:`jaxbeam.sweep`.

Each metric is defined once, per sample (:func:`sample_metrics`), with the one reduction that turns samples
into a result (:data:`REDUCTIONS`: a maximum, a minimum, or "all"). :func:`assess` reduces a stored
trajectory along its time axis; :func:`jaxbeam.sweep` folds the same per-sample values into running
reductions inside its ``lax.scan`` (:func:`fold`), so the two agree exactly for the same formation.

Reversing and jackknifing: when the beam drags a hitch point backwards relative to its robot (the robot's
axle moves backwards), the junction angle β_f behaves like a trailer pushed in reverse: its dynamics are
unstable and |β_f| grows until the robot folds against the beam (a jackknife). A robot whose forward speed
r·(α̇_B + α̇_C)/2 drops below ``-speed_tol`` is *reversing*; |β_f| (wrapped to (−180°, 180°]) above
``beta_bound`` (default 90°) is a *jackknife*.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import device_array, quick_jit
from jaxbeam._pytree import pytree_dataclass, serializable_namedtuple
from jaxbeam.formation import Formation
from jaxbeam.geometry import Corridor, Footprint, check_space, sample_clearance
from jaxbeam.limits import TOLERANCE, LimitReport, TracedLimits, WheelLimits, cruise_needs, limit_report

__all__ = ["JACKKNIFE_BOUND", "Assessment", "Metrics", "assess", "empty", "fold", "reduce", "sample_metrics"]

JACKKNIFE_BOUND = math.pi / 2  # default: |β_f| above 90° is reported as a jackknife
SPEED_TOL = 1e-9  # m/s: a forward speed below -SPEED_TOL counts as reversing


@pytree_dataclass
class Metrics:
    """Metrics of one rollout (scalars), or of a batch (each (B,)); per sample before reduction.

    Attributes:
        peak_wheel_rate: max |α̇| over wheels and time, rad/s. peak_wheel_accel: max |α̈|, rad/s².
        peak_wheel_jerk: max |α⃛|, rad/s³ (NaN where jerks were not computed).
        peak_speed: max path speed of M, m/s.
        peak_beta_f: max |β_f| wrapped to (−π, π], rad.
        max_drift: max distance of the FK-emulated M from the commanded M, m (NaN without an emulation).
        max_residual: max FK rigidity residual of the commanded wheel rates, m/s (NaN without an emulation).
        min_forward_speed: min over robots and time of the axle's forward speed r·(α̇_B + α̇_C)/2, m/s.
        first_reverse_time: first time a robot drives backwards, s (inf if never).
        jackknife_time: first time |β_f| exceeds the bound (default 90°), s (inf if never).
        within_limits: bool, every wheel limit held at every sample and the rollout stayed finite (True when
            no limits were given, if finite).
        finite: bool, no NaN/inf appeared in the wheel rates, accelerations or junction angles.
        min_clearance: min signed distance of the bodies from the walls of a corridor, m (negative: a body
            overlaps a wall; NaN without a corridor).
    """

    peak_wheel_rate: jax.Array
    peak_wheel_accel: jax.Array
    peak_wheel_jerk: jax.Array
    peak_speed: jax.Array
    peak_beta_f: jax.Array
    max_drift: jax.Array
    max_residual: jax.Array
    min_forward_speed: jax.Array
    first_reverse_time: jax.Array
    jackknife_time: jax.Array
    within_limits: jax.Array
    finite: jax.Array
    min_clearance: jax.Array


#: The reduction of each metric over samples: a maximum, a minimum (first times are the least time at which
#: the event holds), or a logical "all".
REDUCTIONS = {
    "peak_wheel_rate": "max",
    "peak_wheel_accel": "max",
    "peak_wheel_jerk": "max",
    "peak_speed": "max",
    "peak_beta_f": "max",
    "max_drift": "max",
    "max_residual": "max",
    "min_forward_speed": "min",
    "first_reverse_time": "min",
    "jackknife_time": "min",
    "within_limits": "all",
    "finite": "all",
    "min_clearance": "min",
}
_PAIRWISE = {"max": jnp.maximum, "min": jnp.minimum, "all": jnp.logical_and}


def _propagating(reduction):
    """A reduction along an axis that returns NaN where any entry is NaN, as the pairwise fold does
    (``jnp.maximum``/``jnp.minimum``); XLA's CPU max of a long all-NaN constant can return −inf instead."""

    def along(x, axis):
        return jnp.where(jnp.any(jnp.isnan(x), axis=axis), jnp.nan, reduction(x, axis=axis))

    return along


_ALONG = {"max": _propagating(jnp.max), "min": _propagating(jnp.min), "all": jnp.all}


def sample_metrics(
    formation: Formation,
    sample,
    emulated=None,
    *,
    limits: TracedLimits | None = None,
    beta_bound=JACKKNIFE_BOUND,
    speed_tol=SPEED_TOL,
    corridor: Corridor | None = None,
    footprint: Footprint | None = None,
) -> Metrics:
    """The metrics at one sample (a :class:`~jaxbeam.rollout.Trajectory` row and, optionally, the emulator's
    state there: anything with ``residual`` and ``drift``); with a ``corridor``, the bodies' clearance from its
    walls (:func:`jaxbeam.geometry.sample_clearance`; ``footprint`` default AmigoBot)."""
    w, acc, jerk, beta = sample.wheel_rates, sample.wheel_accel, sample.wheel_jerk, sample.beta_f
    peak_rate, peak_accel, peak_jerk = (jnp.max(jnp.abs(x)) for x in (w, acc, jerk))
    wrapped = jnp.max(jnp.abs(jnp.arctan2(jnp.sin(beta), jnp.cos(beta))))  # a robot that swung round is aligned
    forward = jnp.min(formation.wheel_radius * (w[:, 0] + w[:, 1]) / 2)
    finite = jnp.all(jnp.isfinite(w)) & jnp.all(jnp.isfinite(acc)) & jnp.all(jnp.isfinite(beta))
    within = finite
    if limits is not None:
        # each limit that is set, with the report's tolerance (a profile touching its limit is within it)
        for peak, bound in (
            (peak_rate, limits.max_rate),
            (peak_accel, limits.max_accel),
            (peak_jerk, limits.max_jerk),
            (jnp.abs(sample.speed), limits.max_speed),
        ):
            if bound is not None:
                within = within & (peak <= bound * (1 + TOLERANCE))
    inf = jnp.full((), jnp.inf, peak_rate.dtype)
    nan = jnp.full((), jnp.nan, peak_rate.dtype)
    return Metrics(
        peak_wheel_rate=peak_rate,
        peak_wheel_accel=peak_accel,
        peak_wheel_jerk=peak_jerk,
        peak_speed=jnp.abs(sample.speed),
        peak_beta_f=wrapped,
        max_drift=nan if emulated is None else emulated.drift,
        max_residual=nan if emulated is None else emulated.residual,
        min_forward_speed=forward,
        first_reverse_time=jnp.where(forward < -speed_tol, sample.t, inf),
        jackknife_time=jnp.where(wrapped > beta_bound, sample.t, inf),
        within_limits=within,
        finite=finite,
        min_clearance=nan
        if corridor is None
        else sample_clearance(formation, sample.pose, beta, corridor, Footprint() if footprint is None else footprint),
    )


def empty(dtype) -> Metrics:
    """The identity of the reductions (−inf for maxima, +inf for minima, True for "all"): where a fold starts."""
    start = {"max": -jnp.inf, "min": jnp.inf}
    return Metrics(
        **{k: jnp.asarray(True) if r == "all" else jnp.full((), start[r], dtype) for k, r in REDUCTIONS.items()}
    )


def fold(acc: Metrics, new: Metrics) -> Metrics:
    """Running reduction: ``acc`` combined with one more sample's metrics (start from :func:`empty`)."""
    return Metrics(**{k: _PAIRWISE[REDUCTIONS[k]](getattr(acc, k), getattr(new, k)) for k in REDUCTIONS})


def reduce(per_sample: Metrics, axis: int = 0) -> Metrics:
    """Reduction of stacked per-sample metrics along ``axis`` (time)."""
    return Metrics(**{k: _ALONG[REDUCTIONS[k]](getattr(per_sample, k), axis=axis) for k in REDUCTIONS})


@dataclasses.dataclass(frozen=True)
class Assessment:
    """Findings on one trajectory; times in s (``None`` when it never happens).

    ``metrics`` holds every reduced :class:`Metrics` value (as computed by :func:`jaxbeam.sweep` too).
    """

    reversing: bool
    first_reverse_time: float | None
    min_forward_speed: float
    jackknife: bool
    jackknife_time: float | None
    beta_bound: float
    finite: bool
    metrics: Metrics = dataclasses.field(repr=False, compare=False, default=None)
    limits: LimitReport | None = dataclasses.field(repr=False, compare=False, default=None)

    def as_dict(self) -> dict:
        """The findings (without ``metrics``) as plain Python values."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("metrics", "limits")}

    def warnings(self) -> list[str]:
        """One sentence per problem found (empty when none)."""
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
        if self.limits is not None:
            out.extend(self.limits.messages())
        return out


@serializable_namedtuple
class _Emulated(NamedTuple):
    residual: jax.Array
    drift: jax.Array


def _time(x) -> float | None:
    x = float(x)
    return None if math.isinf(x) else x


@quick_jit(persist=True)
def _reduced(formation, traj, emulation, limits, beta_bound, speed_tol, corridor, footprint) -> Metrics:
    """:func:`assess`'s metrics as one program (eagerly, each of their ~30 operations compiled one of its own)."""
    per_sample = jax.vmap(
        lambda row, emu: sample_metrics(
            formation,
            row,
            emu,
            limits=limits,
            beta_bound=beta_bound,
            speed_tol=speed_tol,
            corridor=corridor,
            footprint=footprint,
        )
    )(traj, emulation)
    return reduce(per_sample)


def assess(
    formation: Formation,
    traj,
    emulation=None,
    *,
    limits: WheelLimits | None = None,
    beta_bound: float = JACKKNIFE_BOUND,
    speed_tol: float = SPEED_TOL,
    corridor: Corridor | None = None,
    footprint: Footprint | None = None,
) -> Assessment:
    """Checks a :class:`~jaxbeam.rollout.Trajectory` for reversing robots, jackknifing and non-finite values.

    Args:
        formation: the geometry. traj: the trajectory. emulation: optional :class:`~jaxbeam.rollout.Emulation`
            of it (fills ``max_drift`` / ``max_residual``). limits: optional :class:`WheelLimits`: fills
            ``metrics.within_limits`` and ``limits`` (a :class:`~jaxbeam.limits.LimitReport`: which limit is
            exceeded, where, by how much and why; its messages join ``warnings()``). beta_bound: |β_f| bound
            of a jackknife, rad. speed_tol: m/s. corridor, footprint: optional walls and bodies: fill
            ``metrics.min_clearance`` (see :func:`jaxbeam.clearance` for where and which body).

    Returns:
        An :class:`Assessment`; its ``metrics`` equal :func:`jaxbeam.sweep`'s for the same formation.
    """
    check_space(corridor, footprint)
    traced = None if limits is None else TracedLimits.of(limits, traj.t.dtype)
    emulation = None if emulation is None else _Emulated(emulation.residual, emulation.drift)
    bounds = tuple(device_array(x, traj.t.dtype) for x in (beta_bound, speed_tol))
    m = _reduced(formation, traj, emulation, traced, *bounds, corridor, footprint)
    return Assessment(
        reversing=bool(np.isfinite(m.first_reverse_time)),
        first_reverse_time=_time(m.first_reverse_time),
        min_forward_speed=float(m.min_forward_speed),
        jackknife=bool(np.isfinite(m.jackknife_time)),
        jackknife_time=_time(m.jackknife_time),
        beta_bound=float(beta_bound),
        finite=bool(m.finite),
        metrics=m,
        limits=None if limits is None else limit_report(formation, traj, limits),
    )


def limit_summary(formations: Formation, metrics: Metrics, limits: WheelLimits) -> list[str]:
    """Why the formations of a sweep do or do not keep ``limits``, in numbers: how many are within, and per limit
    how many exceed it and the largest excess; when the speed of M alone needs more than ``max_rate`` on a
    straight (every wheel turns at v/r there), that reason.

    Args:
        formations: the batch swept (leading axis B) or one formation. metrics: :func:`jaxbeam.sweep`'s result
            for it (or an :class:`Assessment`'s ``metrics``). limits: the :class:`WheelLimits` swept against.

    Returns:
        Sentences, the first the count within limits (e.g. "0 of 66 formations keep every limit").
    """
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={limits!r} must be a jaxbeam.WheelLimits")
    finite = np.atleast_1d(np.asarray(metrics.finite, bool))
    radius = np.broadcast_to(np.asarray(formations.wheel_radius, float), finite.shape)
    peaks = {
        "max_rate": metrics.peak_wheel_rate,
        "max_accel": metrics.peak_wheel_accel,
        "max_jerk": metrics.peak_wheel_jerk,
        "max_speed": metrics.peak_speed,
    }
    units = {"max_rate": "rad/s", "max_accel": "rad/s²", "max_jerk": "rad/s³", "max_speed": "m/s"}
    within, lines = finite.copy(), []
    for name, value in limits.items():  # from the peaks: ``limits`` need not be the ones the sweep checked
        ratio = np.atleast_1d(np.asarray(peaks[name], float)) / value
        over = ~(ratio <= 1 + TOLERANCE)
        within &= ~over
        if over.any():
            worst = float(np.nanmax(ratio)) if np.isfinite(ratio).any() else math.nan
            excess = f"by up to {100 * (worst - 1):.1f}%"
            lines.append(f"{int(over.sum())} exceed {name} = {value:g} {units[name]} ({excess})")
    out = [f"{int(within.sum())} of {within.size} formations keep every limit", *lines]
    speed = np.atleast_1d(np.asarray(metrics.peak_speed, float))
    reasons = [cruise_needs(v, r, limits.max_rate) for v, r in zip(speed, radius, strict=True)]
    explained = [r for r in reasons if r is not None]
    if explained:
        out.append(f"for {len(explained)} of them {explained[0]}")
    return out
