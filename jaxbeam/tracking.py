"""Fixed-time tracking: when the duration is too short to follow the track exactly within the wheel limits,
command the beam so that M stays as close to the track as the limits allow and ends at rest at the track's end.

The commanded beam motion (x_M, y_M, φ)(t) is a quartic B-spline in τ = t/T whose first and last four
coefficients are pinned to the start and end poses, so it starts and ends at rest with zero acceleration and
jerk, and its velocity is C2. The junction angles follow from the IK ODE, integrated by RK4 in a ``lax.scan``;
wheel rates and accelerations come from the IK (accelerations exactly, by a JVP along the motion). The optax
backend minimises the mean squared distance of M from the track with the limits in an augmented Lagrangian,
differentiating through the scan; the CasADi backend hands the same objective and limit rows, with their
Jacobians from JAX, to IPOPT as callbacks, so the limits hold as hard constraints at every rollout step.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.interpolate import BSpline

from jaxbeam._checks import positive
from jaxbeam.formation import Formation
from jaxbeam.kinematics import inverse_kinematics
from jaxbeam.limits import WheelLimits
from jaxbeam.track import Track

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

    signed = _parts(formation, start, end, bases_half, track_xy, duration, steps, limits)

    def parts(free):
        err, rows = signed(free)
        return err, jnp.abs(rows) - 1

    def augmented(free, lam, rho):
        err, rows = parts(free)
        return err + jnp.sum(jnp.maximum(0.0, lam + rho * rows) ** 2 - lam**2) / (2 * rho)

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


def _parts(formation, start, end, bases_half, track_xy, duration, steps, limits):
    """(objective(free), signed limit rows(free) in [-1, 1]) of the commanded motion, for both backends."""

    def parts(free):
        pose, _, _, w, w_dot = _rollout(formation, free, start, end, bases_half, duration, steps)
        err = jnp.mean(_distance(pose[:, :2], track_xy))
        rows = jnp.concatenate([(w / limits.max_rate).ravel(), (w_dot / limits.max_accel).ravel()])
        return err / 1e-4, rows

    return parts


def _casadi_solve(formation, free0, start, end, bases_half, track_xy, duration, *, steps, limits, options):
    """IPOPT with the wheel limits as hard constraints; the JAX rollout enters through CasADi callbacks that
    evaluate it and its Jacobian (forward-mode AD, one JVP per coefficient), with a limited-memory Hessian."""
    import casadi as ca

    parts = _parts(formation, start, end, bases_half, track_xy, duration, steps, limits)
    shape = free0.shape

    def flat(fn):
        return jax.jit(lambda z: fn(z.reshape(shape)))

    fns = {
        "f": flat(lambda x: parts(x)[0][None]),
        "g": flat(lambda x: parts(x)[1]),
    }
    fns["df"] = flat(lambda x: jax.grad(lambda y: parts(y)[0])(x).reshape(1, -1))
    fns["dg"] = flat(lambda x: jax.jacfwd(lambda y: parts(y)[1])(x).reshape(-1, free0.size))
    n = free0.size
    m = int(fns["g"](jnp.asarray(free0).ravel()).shape[0])
    sizes = {"f": 1, "g": m}
    keep = []

    class _Jax(ca.Callback):
        def __init__(self, name, rows, cols, fn, jac=None):
            ca.Callback.__init__(self)
            self.rows, self.cols, self.fn, self.jac = rows, cols, fn, jac
            self.construct(name, {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(self.rows, self.cols)

        def eval(self, arg):
            return [np.asarray(self.fn(jnp.asarray(np.asarray(arg[0]).ravel())), float)]

        def has_jacobian(self):
            return self.jac is not None

        def get_jacobian(self, name, inames, onames, opts):
            x, out = ca.MX.sym("x", n), ca.MX.sym("out", self.rows, self.cols)
            return ca.Function(name, [x, out], [self.jac(x)], inames, onames)

    for key in ("f", "g"):
        jac = _Jax(f"d{key}", sizes[key], n, fns["d" + key])
        keep += [jac, _Jax(key, sizes[key], 1, fns[key], jac)]
    x = ca.MX.sym("x", n)
    ipopt = {
        "hessian_approximation": "limited-memory",
        "print_level": 0,
        "sb": "yes",
        "tol": 1e-6,
        "max_iter": int(options.get("max_iter", 150)),
        **dict(options.get("ipopt", {})),
    }
    solver = ca.nlpsol(
        "tracking", "ipopt", {"x": x, "f": keep[1](x), "g": keep[3](x)}, {"ipopt": ipopt, "print_time": False}
    )
    sol = solver(x0=np.asarray(free0).ravel(), lbg=-np.ones(m), ubg=np.ones(m))
    raw = solver.stats().get("return_status", "unknown")
    return np.asarray(sol["x"]).reshape(shape), raw


def fixed_time(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    duration: float,
    backend: str = "optax",
    *,
    spans: int = 24,
    steps: int = 200,
    options: dict | None = None,
):
    """Commands the beam for a fixed ``duration``: exactly along the track when the limits allow it, else as
    close to the track as the (penalised) limits allow, ending at rest at the track's end.

    Args:
        formation: one formation. track, limits: as for :func:`time_optimal`. duration: T, s (> 0).
        backend: ``"optax"`` (augmented Lagrangian through the ``lax.scan`` rollout, limits penalised) or
            ``"casadi"`` (IPOPT, limits hard at every rollout step; the JAX rollout and its Jacobian enter as
            CasADi callbacks). spans: B-spline spans of the commanded motion. steps: RK4 steps of the rollout.
            options: optax ``outer``, ``inner``, ``lr``; casadi ``max_iter``, ``ipopt``.

    Returns:
        A :class:`TrackingResult` with the tracking error.
    """
    from jaxbeam.optimize import stretch, time_optimal

    duration = positive("duration", duration, "a duration in seconds")
    if backend not in ("optax", "casadi"):
        raise ValueError(f"backend={backend!r} is unknown; choose 'optax' or 'casadi'")
    best = time_optimal(formation, track, limits, backend="optax", intervals=max(4 * spans, 60))
    t_min = float(best.duration)
    exact = duration >= t_min
    tau_half = np.linspace(0.0, 1.0, 2 * steps + 1)
    bases = _basis(spans, tau_half)
    profile = stretch(best, duration) if exact else best.profile
    s = np.asarray(profile.at(jnp.asarray(tau_half * (duration if exact else t_min)))[0])
    xy, psi, _ = track.at(jnp.asarray(s))
    target = np.concatenate([np.asarray(xy), np.unwrap(np.asarray(psi))[:, None]], 1)
    start, end = target[0], target[-1]
    b0 = bases[0]
    rhs = target - b0[:, :4] @ np.tile(start, (4, 1)) - b0[:, -4:] @ np.tile(end, (4, 1))
    free0 = np.linalg.lstsq(b0[:, 4:-4], rhs, rcond=None)[0]
    track_xy = jnp.asarray(track.position(jnp.linspace(0.0, float(track.length), 1500)))
    args = (formation, jnp.asarray(free0), jnp.asarray(start), jnp.asarray(end), bases, track_xy, duration)
    opts = options or {}
    raw = None
    if exact:
        free = None
    elif backend == "casadi":
        free, raw = _casadi_solve(*args, steps=steps, limits=limits, options=opts)
    else:
        free = _solve(
            *args,
            steps=steps,
            outer=int(opts.get("outer", 8)),
            inner=int(opts.get("inner", 150)),
            limits=limits,
            lr=float(opts.get("lr", 0.003)),
        )
    if exact:  # follow the track itself with the slowed time-optimal profile: zero tracking error
        from jaxbeam.rollout import simulate

        traj = simulate(formation, track, profile, duration / steps, n_steps=steps)
        pose, twist, beta, w, w_dot = (
            np.asarray(x) for x in (traj.pose, traj.twist, traj.beta_f, traj.wheel_rates, traj.wheel_accel)
        )
        err = np.asarray(jnp.linalg.norm(traj.pose[:, :2] - track.position(traj.s), axis=-1))
    else:
        pose, twist, beta, w, w_dot = (
            np.asarray(x)
            for x in _rollout(
                formation, jnp.asarray(free), jnp.asarray(start), jnp.asarray(end), bases, duration, steps
            )
        )
        err = np.sqrt(np.asarray(_distance(jnp.asarray(pose[:, :2]), track_xy)))
    viol = float(max(np.max(np.abs(w)) / limits.max_rate, np.max(np.abs(w_dot)) / limits.max_accel) - 1)
    if exact:
        status, msg = "exact", f"T = {duration:g} s >= minimum {t_min:.3f} s: the track is followed exactly"
    elif raw is not None and raw not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        status, msg = "failed", f"IPOPT did not converge: {raw} (max limit excess {100 * max(viol, 0):.2f}%)"
    elif viol <= 0.01:
        status, msg = "converged", f"limits hold (max excess {100 * max(viol, 0):.2f}%); max error {err.max():.3f} m"
    else:
        status, msg = "limits_violated", f"the solution still exceeds a limit by {100 * viol:.1f}%"
    t = np.linspace(0.0, duration, steps + 1)
    return TrackingResult(
        duration,
        status,
        msg,
        t,
        pose,
        twist,
        beta,
        w,
        w_dot,
        err,
        float(err.max()),
        float(np.sqrt(np.mean(err**2))),
        viol,
        t_min,
        backend,
    )
