"""Rollouts with ``lax.scan``: IK-driven along a track (paper Figs 3–7) and the FK-driven emulator (Fig 8).

:func:`simulate` moves M along the track with the profile's speed, the beam along the path (φ = heading,
the velocity of M tangent to the beam), and integrates the junction angles β_f and wheel angles α whose rates
the inverse kinematics gives. :func:`emulate` is the paper's emulator: from wheel rates alone it integrates
pose, β_f and α by the forward kinematics and reports the drift from the commanded path of M.
Both write for one formation; ``jax.vmap`` them (or use :func:`jaxbeam.sweep`) for batches.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.formation import Formation
from jaxbeam.integrators import resolve
from jaxbeam.kinematics import forward_kinematics, inverse_kinematics
from jaxbeam.profile import Profile
from jaxbeam.track import Track

__all__ = ["Emulation", "State", "Trajectory", "beam_motion", "emulate", "n_steps_for", "simulate"]


@pytree_dataclass
class State:
    """Formation state: beam ``pose`` (3,), junction angles ``beta_f`` (n,), ``wheel_angles`` α (n, 2), rad."""

    pose: jax.Array
    beta_f: jax.Array
    wheel_angles: jax.Array


@pytree_dataclass
class Trajectory:
    """An IK-driven rollout sampled at ``t = k·dt``; N samples.

    Attributes:
        t (N,) s; s (N,) m; speed (N,) m/s of M; pose (N, 3); twist (N, 3); beta_f, beta_f_dot (N, n);
        wheel_angles (N, n, 2) rad; wheel_rates (N, n, 2) rad/s; wheel_accel (N, n, 2) rad/s²;
        wheel_jerk (N, n, 2) rad/s³ (exact total time derivatives along the motion, by nested JVPs).
    """

    t: jax.Array
    s: jax.Array
    speed: jax.Array
    pose: jax.Array
    twist: jax.Array
    beta_f: jax.Array
    beta_f_dot: jax.Array
    wheel_angles: jax.Array
    wheel_rates: jax.Array
    wheel_accel: jax.Array
    wheel_jerk: jax.Array


@pytree_dataclass
class Emulation:
    """An FK-driven rollout: ``pose``, ``beta_f``, ``wheel_angles`` like :class:`Trajectory`; ``residual`` (N,)
    the FK rigidity residual (m/s); ``drift`` (N,) distance of the emulated M from the commanded M (m);
    ``max_drift`` its maximum."""

    t: jax.Array
    pose: jax.Array
    beta_f: jax.Array
    wheel_angles: jax.Array
    residual: jax.Array
    drift: jax.Array
    max_drift: jax.Array


def beam_motion(track: Track, profile: Profile, t):
    """Commanded pose (3,) and twist (3,) of the beam at time ``t``: M on the track, φ = path heading ψ(s)."""
    s, speed, _ = profile.at(t)
    xy, psi, kappa = track.at(s)
    pose = jnp.concatenate([xy, psi[None]])
    twist = jnp.stack([jnp.cos(psi) * speed, jnp.sin(psi) * speed, kappa * speed])
    return pose, twist


def _flow(formation, track, profile):
    """IK along the commanded motion as a function of (t, β_f), and its exact total time derivatives.

    Returns ``rates(t, β_f) -> (α̇, β̇_f)`` and ``derivatives(t, β_f, order) -> (α̇, α̈[, α⃛])``, the latter by
    nested JVPs along the flow (1, β̇_f) — no finite differences.
    """

    def rates(t, beta_f):
        pose, twist = beam_motion(track, profile, t)
        return inverse_kinematics(formation, pose, beta_f, twist)

    def first(t, beta_f):
        (w, bd), (w_dot, bd_dot) = jax.jvp(rates, (t, beta_f), (jnp.ones_like(t), rates(t, beta_f)[1]))
        return (w, bd, w_dot), (w_dot, bd_dot)

    def derivatives(t, beta_f, order=2):
        if order == 1:
            w, _, w_dot = first(t, beta_f)[0]
            return w, w_dot
        bd = rates(t, beta_f)[1]
        ((w, _, w_dot), _), ((_, _, w_ddot), _) = jax.jvp(first, (t, beta_f), (jnp.ones_like(t), bd))
        return w, w_dot, w_ddot

    return rates, derivatives


def n_steps_for(profile: Profile, dt: float) -> int:
    """Steps of ``dt`` that cover the profile's duration (a static Python int; needs a concrete profile)."""
    try:
        duration = float(np.max(np.asarray(profile.duration)))
    except jax.errors.TracerArrayConversionError as err:
        raise ValueError("profile is traced (vmapped or jitted); pass n_steps explicitly") from err
    return max(1, math.ceil(duration / dt - 1e-9))


def _dt(dt) -> float:
    return _checks.positive("dt", dt, "the time step in seconds")


@partial(jax.jit, static_argnames=("n_steps", "integrator"))
def _simulate(formation, track, profile, beta_f0, dt, n_steps, integrator):
    rates, derivatives = _flow(formation, track, profile)

    def deriv(t, y):
        w, bd = rates(t, y[0])
        return bd, w

    def body(y, k):
        t = k * dt
        beta_f, alpha = y
        s, speed, _ = profile.at(t)
        pose, twist = beam_motion(track, profile, t)
        w, bd = rates(t, beta_f)
        _, w_dot, w_ddot = derivatives(t, beta_f)
        record = Trajectory(t, s, speed, pose, twist, beta_f, bd, alpha, w, w_dot, w_ddot)
        return integrator.step(deriv, t, y, dt), record

    alpha0 = jnp.zeros((formation.n_robots, 2), beta_f0.dtype)
    _, traj = jax.lax.scan(body, (beta_f0, alpha0), jnp.arange(n_steps + 1, dtype=beta_f0.dtype))
    return traj


def simulate(
    formation: Formation,
    track: Track,
    profile: Profile,
    dt: float = 0.01,
    *,
    beta_f0=None,
    n_steps: int | None = None,
    integrator="rk4",
) -> Trajectory:
    """IK-driven rollout of one formation along ``track`` with ``profile`` (jit/vmap-able over ``formation``).

    Args:
        formation: the geometry (one formation). track, profile: the commanded path and speed.
        dt: step in seconds (> 0). beta_f0: initial junction angles (n,), default 0 (robots along the beam).
        n_steps: number of steps; default covers ``profile.duration`` (needs a concrete profile).
        integrator: ``"rk4"`` (default), ``"heun"``, ``"euler"`` or an integrator object.

    Returns:
        A :class:`Trajectory` with N = n_steps + 1 samples at t = 0, dt, …, n_steps·dt.
    """
    dt = _dt(dt)
    integrator = resolve(integrator)
    n = formation.n_robots
    if jnp.ndim(formation.beam_length) != 0:
        raise ValueError("formation is a batch; simulate takes one formation (use jax.vmap or jb.sweep)")
    n_steps = n_steps_for(profile, dt) if n_steps is None else int(_checks.positive("n_steps", n_steps, "a count"))
    dtype = jnp.result_type(formation.beam_length, float)
    beta_f0 = jnp.zeros((n,), dtype) if beta_f0 is None else _checks.shapes(beta_f0=(beta_f0, (n,)))[0]
    return _simulate(formation, track, profile, beta_f0, jnp.asarray(dt, beta_f0.dtype), n_steps, integrator)


def _interpolate(samples, dt, t):
    """4-point cubic Lagrange interpolation of uniformly sampled ``samples`` (N, ...) at time ``t`` (O(dt⁴))."""
    n = samples.shape[0]
    x = t / dt
    k = jnp.clip(jnp.floor(x).astype(jnp.int32) - 1, 0, max(n - 4, 0))
    u = x - k
    idx = k + jnp.arange(min(4, n))
    nodes = jnp.arange(min(4, n), dtype=u.dtype)
    weights = jnp.stack(
        [
            jnp.prod(jnp.where(nodes != j, (u - nodes) / jnp.where(nodes != j, j - nodes, 1.0), 1.0))
            for j in range(min(4, n))
        ]
    )
    return jnp.tensordot(weights, samples[idx], axes=1)


@partial(jax.jit, static_argnames=("integrator",))
def _emulate(formation, traj, integrator):
    dt = traj.t[1] - traj.t[0]

    def deriv(t, y):
        w = _interpolate(traj.wheel_rates, dt, t)
        twist, bd, _ = forward_kinematics(formation, y.pose, y.beta_f, w)
        return State(twist, bd, w)

    def body(y, k):
        t = traj.t[k]
        _, _, res = forward_kinematics(formation, y.pose, y.beta_f, traj.wheel_rates[k])
        return integrator.step(deriv, t, y, dt), (y, res)

    y0 = State(traj.pose[0], traj.beta_f[0], traj.wheel_angles[0])
    _, (states, residual) = jax.lax.scan(body, y0, jnp.arange(traj.t.shape[0]))
    drift = safe_norm(states.pose[:, :2] - traj.pose[:, :2])
    return Emulation(traj.t, states.pose, states.beta_f, states.wheel_angles, residual, drift, jnp.max(drift))


def emulate(formation: Formation, traj: Trajectory, *, integrator="rk4") -> Emulation:
    """The paper's emulator: integrates pose, β_f and α from ``traj.wheel_rates`` by forward kinematics.

    Wheel rates between samples (RK stages) come from 4-point cubic interpolation, so the emulated path
    converges to the commanded one at the integrator's order (up to 4) as dt shrinks.

    Args:
        formation: the geometry. traj: a :class:`Trajectory` (uniform ``t``, at least 2 samples); its first
            pose, β_f and wheel angles are the initial state and its poses the commanded path.

    Returns:
        An :class:`Emulation`.
    """
    if traj.t.shape[0] < 2:
        raise ValueError(f"traj has {traj.t.shape[0]} sample(s); the emulator needs at least 2")
    return _emulate(formation, traj, resolve(integrator))
