"""Fixed-time tracking: when the duration is too short to follow the track exactly within the wheel limits,
command the beam so that M stays as close to the track as the limits allow and ends at rest at the track's end.

The commanded beam motion is a :class:`~jaxbeam.motion.SplineMotion`: (x_M, y_M, φ)(t) a quartic B-spline in
τ = t/T whose first and last four control poses are pinned to the start and end poses, so it starts and ends
at rest with zero acceleration and jerk, and its velocity is C2. The rollout is :func:`jaxbeam.rollout`'s
core (RK4 on β_f in one ``lax.scan``); the wheel rates and accelerations along it are exact (IK and a JVP
along the motion). The optax backend minimises the mean squared distance of M from the track with the limits
in an augmented Lagrangian, differentiating through the scan; the CasADi backend hands the same objective and
limit rows, with their Jacobians from JAX, to IPOPT as callbacks, so the limits hold as hard constraints at
every rollout step.

This module takes the time-optimal profile (and so the minimum time) as an input; :func:`jaxbeam.optimize.fixed_time`
computes it and calls :func:`fixed_time` here.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam import _augmented_lagrangian, _casadi_jax, _spline
from jaxbeam._checks import describe, positive
from jaxbeam._compile import device_array, loop_jit, quick_jit
from jaxbeam._pytree import pytree_dataclass
from jaxbeam._status import Status
from jaxbeam.formation import Formation
from jaxbeam.integrators import RK4
from jaxbeam.limits import TracedLimits, WheelLimits
from jaxbeam.motion import Motion, PathMotion, SplineMotion
from jaxbeam.profile import Profile
from jaxbeam.rollout import count, initial_angles, rollout_steps
from jaxbeam.track import Track

__all__ = ["TrackingResult", "fixed_time"]

DEGREE = 4  # quartic: four pinned controls at each end give rest with zero acceleration and jerk
_BACKENDS = ("optax", "casadi")
_OPTIONS = {"optax": ("outer", "inner", "lr"), "casadi": ("max_iter", "ipopt")}


@dataclasses.dataclass(frozen=True)
class TrackingResult:
    """Outcome of :func:`jaxbeam.optimize.fixed_time`.

    Attributes:
        duration: T, s. status: a :class:`~jaxbeam._status.Status` — ``EXACT`` (the track is followed exactly
            in T), ``CONVERGED``, ``LIMITS_VIOLATED`` or ``FAILED``. message: a plain sentence saying what to do.
        motion: the commanded :class:`~jaxbeam.motion.Motion` (pass it to :func:`jaxbeam.rollout`).
        t (N,), pose (N, 3), twist (N, 3), beta_f (N, n), wheel_rates (N, n, 2), wheel_accel (N, n, 2): the
            commanded motion at N = n_steps + 1 samples. tracking_error (N,): distance of M from the track, m;
            max_error, rms_error: its maximum and RMS. max_violation: largest relative excess over a wheel limit
            (≤ 0 when all hold). minimum_time: the exact-track minimum T*, s. backend: ``"optax"``/``"casadi"``.
    """

    duration: float
    status: Status
    message: str
    motion: Motion
    t: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    beta_f: np.ndarray
    wheel_rates: np.ndarray
    wheel_accel: np.ndarray
    tracking_error: np.ndarray
    max_error: float
    rms_error: float
    max_violation: float
    minimum_time: float
    backend: str = "optax"

    @property
    def success(self) -> bool:
        return self.status.ok


@quick_jit
def _squared_distance(xy, track_xy):
    """Squared distance (N,) of points ``xy`` (N, 2) from the track's dense samples ``track_xy`` (P, 2)."""
    d2 = jnp.sum((xy[:, None, :] - track_xy[None, :, :]) ** 2, -1)
    return jnp.min(d2, axis=1)


@pytree_dataclass(static=("n_steps",))
class _Problem:
    """The fixed-time problem in the free control poses (M − 8, 3) of the commanded spline (a pytree: one
    compilation per shape, whatever the geometry, duration or limit values)."""

    formation: Formation
    start: jax.Array
    end: jax.Array
    duration: jax.Array
    track_xy: jax.Array
    limits: TracedLimits
    n_steps: int

    def motion(self, free) -> SplineMotion:
        return SplineMotion.rest_to_rest(self.start, self.end, free, self.duration, degree=DEGREE)

    def rollout(self, free):
        beta_f0 = initial_angles(self.formation, None)
        dt = self.duration / self.n_steps
        return rollout_steps(self.formation, self.motion(free), beta_f0, dt, self.n_steps, RK4(), order=1)

    def parts(self, free):
        """(objective, signed limit rows in [-1, 1] where the limits hold) of the commanded motion."""
        traj = self.rollout(free)
        err = jnp.mean(_squared_distance(traj.pose[:, :2], self.track_xy))
        rows = [(traj.wheel_rates / self.limits.max_rate).ravel(), (traj.wheel_accel / self.limits.max_accel).ravel()]
        if self.limits.max_speed is not None:
            rows.append(traj.speed / self.limits.max_speed)
        return err / 1e-4, jnp.concatenate(rows)


@loop_jit
def _solve_optax(problem, free0, outer, inner, lr):
    """Augmented Lagrangian: ``outer`` multiplier updates, each after ``inner`` Adam steps (counts and rate are
    traced: one compilation whatever the options). It runs for seconds, so LLVM optimises it as usual
    (:func:`~jaxbeam._compile.loop_jit`; measured: the default 800 steps in 14.3 s against 19.8 s at level 0)."""
    scale = jnp.mean(jnp.abs(free0 - problem.start)) + 1.0

    def parts(free):
        err, rows = problem.parts(free)
        return err, jnp.abs(rows) - 1

    opt = optax.adam(lr * scale)
    return _augmented_lagrangian.minimise(parts, free0, outer, inner, opt, growth=3.0, rho_max=1e6)


def _stacked(x, problem):
    """The objective and the limit rows of the flat free control poses x (3·(M − 8),), stacked for IPOPT."""
    err, rows = problem.parts(x.reshape(-1, 3))
    return jnp.concatenate([err[None], rows])


def _solve_casadi(problem, free0, options):
    """IPOPT with the wheel limits as hard constraints; the JAX rollout enters through CasADi callbacks that
    evaluate it and its Jacobian (forward-mode AD, one JVP per coefficient), with a limited-memory Hessian."""
    shape = free0.shape
    m = int(jax.eval_shape(_stacked, jnp.asarray(free0).ravel(), problem).shape[0]) - 1
    ipopt = {"max_iter": int(options.get("max_iter", 150)), **dict(options.get("ipopt", {}))}
    x, status, _ = _casadi_jax.ipopt(
        "tracking", _stacked, np.asarray(free0).ravel(), -np.ones(m), np.ones(m), args=(problem,), options=ipopt,
        one_program=True,
    )  # fmt: skip
    return x.reshape(shape), status


def _validate(formation, track, limits, optimal_profile, backend, options):
    if not isinstance(formation, Formation) or jnp.ndim(formation.beam_length) != 0:
        raise ValueError("formation must be one jaxbeam Formation (fixed_time solves one formation at a time)")
    if not isinstance(track, Track):
        raise ValueError(f"track={describe(track)} must be a jaxbeam Track (see jaxbeam.make_track)")
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={describe(limits)} must be a jaxbeam.WheelLimits")
    limits.require("max_accel", needed_by="fixed_time")
    if limits.max_jerk is not None:
        raise ValueError(
            f"limits.max_jerk={limits.max_jerk:g}: fixed_time bounds wheel rates and accelerations only; give "
            "jb.WheelLimits(max_rate, max_accel) (the commanded spline is C2, so its jerks stay finite)"
        )
    if not isinstance(optimal_profile, Profile) or np.ndim(optimal_profile.knots) != 1:
        raise ValueError(
            "optimal_profile must be one time-optimal jaxbeam Profile (jb.optimize.time_optimal(...).profile)"
        )
    if backend not in _BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown; choose one of {_BACKENDS}")
    unknown = sorted(set(options) - set(_OPTIONS[backend]))
    if unknown:
        valid = list(_OPTIONS[backend])
        raise ValueError(f"options={unknown} are not {backend} options for fixed_time; choose from {valid}")


def fixed_time(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    duration: float,
    *,
    optimal_profile: Profile,
    backend: str = "optax",
    spans: int = 24,
    n_steps: int = 200,
    options: dict | None = None,
) -> TrackingResult:
    """Commands the beam for a fixed ``duration``: exactly along the track when the limits allow it (the
    time-optimal profile slowed down), else as close to the track as the limits allow, ending at rest at the
    track's end.

    Args:
        formation: one formation. track, limits: as for :func:`jaxbeam.optimize.time_optimal`.
        duration: T, s (> 0). optimal_profile: the time-optimal profile on this track under these limits (its
            duration is the minimum time T*). backend: ``"optax"`` (augmented Lagrangian through the rollout,
            limits penalised) or ``"casadi"`` (IPOPT, limits hard at every rollout step). spans: B-spline spans
            of the commanded motion (≥ 1). n_steps: RK4 steps of the rollout (≥ 1). options: optax ``outer``,
            ``inner``, ``lr``; casadi ``max_iter``, ``ipopt`` (unknown keys are an error).

    Returns:
        A :class:`TrackingResult` with the tracking error.
    """
    duration = positive("duration", duration, "a duration in seconds")
    options = dict(options or {})
    _validate(formation, track, limits, optimal_profile, backend, options)
    spans, n_steps = count("spans", spans), count("n_steps", n_steps)
    t_min = optimal_profile.duration
    beta_f0 = initial_angles(formation, None)
    track_xy = track.position(np.linspace(0.0, float(track.length), 1500))
    if duration >= t_min:  # follow the track itself with the slowed time-optimal profile: zero tracking error
        motion = PathMotion(track, optimal_profile.retimed(duration))
        traj = rollout_steps(formation, motion, beta_f0, duration / n_steps, n_steps, RK4())
        err = np.linalg.norm(np.asarray(traj.pose)[:, :2] - np.asarray(track.position(traj.s)), axis=-1)
        raw = None
    else:
        tau = np.linspace(0.0, 1.0, 2 * n_steps + 1)
        s = np.asarray(optimal_profile.at(device_array(tau * t_min))[0])  # the time-optimal path, squeezed into T
        xy, psi, _ = track.at(s)
        target = np.concatenate([np.asarray(xy), np.unwrap(np.asarray(psi))[:, None]], 1)
        start, end = target[0], target[-1]
        basis = _spline.values(spans, tau, DEGREE)
        rhs = target - basis[:, :DEGREE] @ np.tile(start, (DEGREE, 1)) - basis[:, -DEGREE:] @ np.tile(end, (DEGREE, 1))
        free0 = np.linalg.lstsq(basis[:, DEGREE:-DEGREE], rhs, rcond=None)[0]
        ends = (device_array(x) for x in (start, end, duration))
        problem = _Problem(formation, *ends, track_xy, limits.traced(), n_steps)
        if backend == "casadi":
            free, raw = _solve_casadi(problem, free0, options)
        else:
            opts = {"outer": 8, "inner": 100, "lr": 0.003, **options}  # 8 x 150 measured no better
            outer, inner, lr = int(opts["outer"]), int(opts["inner"]), float(opts["lr"])
            free = _solve_optax(problem, device_array(free0), outer, inner, lr)
            raw = None
        motion = problem.motion(device_array(free))
        traj = problem.rollout(device_array(free))
        err = np.sqrt(np.asarray(_squared_distance(np.asarray(traj.pose)[:, :2], track_xy)))
    w, w_dot = np.asarray(traj.wheel_rates), np.asarray(traj.wheel_accel)
    ratios = [np.max(np.abs(w)) / limits.max_rate, np.max(np.abs(w_dot)) / limits.max_accel]
    if limits.max_speed is not None:
        ratios.append(np.max(np.abs(np.asarray(traj.speed))) / limits.max_speed)
    viol = float(max(ratios) - 1)
    status, message = _outcome(duration, t_min, raw, viol, float(err.max()))
    return TrackingResult(
        duration=duration,
        status=status,
        message=message,
        motion=motion,
        t=np.asarray(traj.t),
        pose=np.asarray(traj.pose),
        twist=np.asarray(traj.twist),
        beta_f=np.asarray(traj.beta_f),
        wheel_rates=w,
        wheel_accel=w_dot,
        tracking_error=err,
        max_error=float(err.max()),
        rms_error=float(np.sqrt(np.mean(err**2))),
        max_violation=viol,
        minimum_time=t_min,
        backend=backend,
    )


def _outcome(duration, t_min, raw, viol, max_error):
    if duration >= t_min:
        return Status.EXACT, f"T = {duration:g} s >= minimum {t_min:.3f} s: the track is followed exactly"
    if raw is not None and raw not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        return Status.FAILED, (
            f"IPOPT did not converge ({raw}; max limit excess {100 * max(viol, 0):.2f}%): raise options['max_iter'] "
            "or lengthen the duration"
        )
    if viol <= 0.01:
        return Status.CONVERGED, f"limits hold (max excess {100 * max(viol, 0):.2f}%); max error {max_error:.3f} m"
    return Status.LIMITS_VIOLATED, (
        f"the motion still exceeds a limit by {100 * viol:.1f}%: use backend='casadi' for hard limits, raise "
        "options['outer'], or lengthen the duration"
    )
