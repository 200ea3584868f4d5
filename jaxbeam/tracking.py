"""Fixed-time tracking: when the duration is too short to follow the track exactly within the wheel limits,
command the beam so that M stays as close to the track as the limits allow and ends at rest at the track's end.

The commanded beam motion (x_M, y_M, φ)(t) is a quartic B-spline in τ = t/T whose first and last four
coefficients are pinned to the start and end poses, so it starts and ends at rest with zero acceleration and
jerk, and its velocity is C2. The junction angles follow from the IK ODE, integrated by RK4 in a ``lax.scan``;
wheel rates and accelerations come from the IK (accelerations exactly, by a JVP along the motion). The optax
backend minimises the mean squared distance of M from the track with the limits in an augmented Lagrangian,
differentiating through the scan.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.interpolate import BSpline

from jaxbeam.kinematics import inverse_kinematics

DEGREE = 4


@dataclasses.dataclass(frozen=True)
class TrackingResult:
    """Outcome of :func:`jaxbeam.optimize.fixed_time`.

    Attributes:
        duration: T, s. status: ``"converged"``, ``"limits_violated"`` or ``"exact"`` (the track can be followed
            exactly in T). message: a plain sentence. t (N,), pose (N, 3), twist (N, 3), beta_f (N, n),
            wheel_rates (N, n, 2), wheel_accel (N, n, 2): the commanded motion. tracking_error (N,): distance of
            M from the track, m; max_error, rms_error: its maximum and RMS. max_violation: largest relative
            excess over a wheel limit (≤ 0 when all hold). minimum_time: the exact-track minimum T*, s.
    """

    duration: float
    status: str
    message: str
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


def _basis(spans, samples):
    """Quartic B-spline basis on [0, 1] at ``samples`` (value, 1st, 2nd derivative), all coefficients."""
    inner = np.linspace(0.0, 1.0, spans + 1)
    knots = np.concatenate([[0.0] * DEGREE, inner, [1.0] * DEGREE])
    n = spans + DEGREE
    out = []
    for nu in range(3):
        cols = [
            BSpline(knots, np.eye(n)[k], DEGREE).derivative(nu)(samples)
            if nu
            else BSpline(knots, np.eye(n)[k], DEGREE)(samples)
            for k in range(n)
        ]
        out.append(np.stack(cols, 1))
    return out


def _motion(free, start, end, bases, duration):
    """Pose, twist and twist rate at the basis' samples from the free coefficients (M−4, 3)."""
    coeffs = jnp.concatenate([jnp.broadcast_to(start, (DEGREE, 3)), free, jnp.broadcast_to(end, (DEGREE, 3))])
    b0, b1, b2 = (jnp.asarray(b) for b in bases)
    return b0 @ coeffs, b1 @ coeffs / duration, b2 @ coeffs / duration**2


def _rollout(formation, free, start, end, bases_half, duration, steps):
    """RK4 on β_f with the IK along the commanded motion; returns samples at the N+1 full steps."""
    pose, twist, twist_dot = _motion(free, start, end, bases_half, duration)  # at t = k·dt/2
    dt = duration / steps
    n = formation.n_robots

    def rates(k2, beta_f):
        return inverse_kinematics(formation, pose[k2], beta_f, twist[k2])

    def body(beta_f, k):
        k2 = 2 * k
        w, bd = rates(k2, beta_f)
        _, (w_dot, _) = jax.jvp(
            lambda p, b, tw: inverse_kinematics(formation, p, b, tw),
            (pose[k2], beta_f, twist[k2]),
            (twist[k2], bd, twist_dot[k2]),
        )
        k1 = bd
        k2_ = rates(k2 + 1, beta_f + dt / 2 * k1)[1]
        k3 = rates(k2 + 1, beta_f + dt / 2 * k2_)[1]
        k4 = rates(jnp.minimum(k2 + 2, 2 * steps), beta_f + dt * k3)[1]
        return beta_f + dt / 6 * (k1 + 2 * k2_ + 2 * k3 + k4), (beta_f, w, w_dot)

    _, (beta, w, w_dot) = jax.lax.scan(body, jnp.zeros(n, pose.dtype), jnp.arange(steps + 1))
    return pose[::2], twist[::2], beta, w, w_dot


def _distance(xy, track_xy):
    d2 = jnp.sum((xy[:, None, :] - track_xy[None, :, :]) ** 2, -1)
    return jnp.min(d2, axis=1)


@partial(jax.jit, static_argnames=("steps", "outer", "inner", "limits"))
def _solve(formation, free0, start, end, bases_half, track_xy, duration, *, steps, outer, inner, limits, lr):
    scale = jnp.mean(jnp.abs(free0 - start)) + 1.0

    def parts(free):
        pose, _, _, w, w_dot = _rollout(formation, free, start, end, bases_half, duration, steps)
        err = jnp.mean(_distance(pose[:, :2], track_xy))
        rows = jnp.concatenate(
            [(jnp.abs(w) / limits.max_rate - 1).ravel(), (jnp.abs(w_dot) / limits.max_accel - 1).ravel()]
        )
        return err, rows

    def augmented(free, lam, rho):
        err, rows = parts(free)
        return err / 1e-4 + jnp.sum(jnp.maximum(0.0, lam + rho * rows) ** 2 - lam**2) / (2 * rho)

    grad = jax.grad(augmented)
    opt = optax.adam(lr * scale)

    def inner_step(state, _):
        free, opt_state, lam, rho = state
        updates, opt_state = opt.update(grad(free, lam, rho), opt_state, free)
        return (optax.apply_updates(free, updates), opt_state, lam, rho), None

    def outer_step(state, _):
        free, lam, rho = state
        (free, _, _, _), _ = jax.lax.scan(inner_step, (free, opt.init(free), lam, rho), None, length=inner)
        _, rows = parts(free)
        return (free, jnp.maximum(0.0, lam + rho * rows), jnp.minimum(rho * 3.0, 1e6)), None

    lam0 = jnp.zeros_like(parts(free0)[1])
    (free, _, _), _ = jax.lax.scan(outer_step, (free0, lam0, jnp.asarray(10.0, free0.dtype)), None, length=outer)
    return free
