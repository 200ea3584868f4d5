"""Batch evaluation: per-formation metrics of a rollout, reduced inside the scan (no trajectories stored).

:func:`sweep` vmaps one formation's metric rollout over a batch of formations (and, optionally, of initial
junction angles and of profiles, e.g. different peak speeds), jit-compiles it once per shape, and shards the
batch axis over all JAX devices with a 1-D ``NamedSharding`` — the same code on one CPU, several GPUs or
several hosts after ``jax.distributed.initialize()``.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxbeam import _checks
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.formation import Formation
from jaxbeam.integrators import resolve
from jaxbeam.kinematics import forward_kinematics
from jaxbeam.limits import WheelLimits
from jaxbeam.profile import Profile
from jaxbeam.rollout import _flow, beam_motion, n_steps_for
from jaxbeam.safety import JACKKNIFE_BOUND
from jaxbeam.track import Track

__all__ = ["SweepMetrics", "sweep"]


@pytree_dataclass
class SweepMetrics:
    """Per-formation results, each (B,).

    Attributes:
        peak_wheel_rate: max |α̇| over wheels and time, rad/s. peak_wheel_accel: max |α̈|, rad/s².
        peak_wheel_jerk: max |α⃛|, rad/s³ (NaN unless the limits bound jerk or ``jerk=True``).
        peak_beta_f: max |β_f| wrapped to (−π, π], rad.
        max_drift: max distance of the FK-emulated M from the commanded M, m.
        max_residual: max FK rigidity residual of the commanded wheel rates, m/s.
        min_forward_speed: min over robots and time of the axle's forward speed, m/s (< 0: a robot reverses).
        jackknife_time: first time |β_f| exceeds 90°, s (inf if never).
        within_limits: bool, all wheel limits held (True when no limits were given).
        finite: bool, no NaN/inf appeared in the rollout.
    """

    peak_wheel_rate: jax.Array
    peak_wheel_accel: jax.Array
    peak_wheel_jerk: jax.Array
    peak_beta_f: jax.Array
    max_drift: jax.Array
    max_residual: jax.Array
    min_forward_speed: jax.Array
    jackknife_time: jax.Array
    within_limits: jax.Array
    finite: jax.Array


def _metrics_one(formation, track, profile, beta_f0, dt, limits, n_steps, integrator, jerk):
    rates, derivatives = _flow(formation, track, profile)
    r = formation.wheel_radius

    def deriv(t, y):
        beta_c, pose_e, beta_e = y
        w, bd = rates(t, beta_c)
        twist_e, bd_e, _ = forward_kinematics(formation, pose_e, beta_e, w)
        return bd, twist_e, bd_e

    def body(carry, k):
        y, m = carry
        t = k * dt
        if jerk:
            w, acc, jrk = derivatives(t, y[0], 2)
            jrk = jnp.max(jnp.abs(jrk))
        else:
            (w, acc), jrk = derivatives(t, y[0], 1), jnp.nan
        pose_cmd, _ = beam_motion(track, profile, t)
        _, _, res = forward_kinematics(formation, y[1], y[2], w)
        peak_beta = jnp.max(jnp.abs(jnp.arctan2(jnp.sin(y[0]), jnp.cos(y[0]))))  # wrapped to (-π, π]
        new = SweepMetrics(
            jnp.maximum(m.peak_wheel_rate, jnp.max(jnp.abs(w))),
            jnp.maximum(m.peak_wheel_accel, jnp.max(jnp.abs(acc))),
            jnp.maximum(m.peak_wheel_jerk, jrk) if jerk else m.peak_wheel_jerk,
            jnp.maximum(m.peak_beta_f, peak_beta),
            jnp.maximum(m.max_drift, safe_norm(y[1][:2] - pose_cmd[:2])),
            jnp.maximum(m.max_residual, res),
            jnp.minimum(m.min_forward_speed, jnp.min(r * (w[:, 0] + w[:, 1]) / 2)),
            jnp.where(jnp.isinf(m.jackknife_time) & (peak_beta > JACKKNIFE_BOUND), t, m.jackknife_time),
            m.within_limits,
            m.finite & jnp.all(jnp.isfinite(w)) & jnp.all(jnp.isfinite(acc)),
        )
        return (integrator.step(deriv, t, y, dt), new), None

    dtype = beta_f0.dtype
    zero, inf = jnp.zeros((), dtype), jnp.full((), jnp.inf, dtype)
    m0 = SweepMetrics(
        zero,
        zero,
        zero if jerk else jnp.full((), jnp.nan, dtype),
        zero,
        zero,
        zero,
        inf,
        inf,
        jnp.array(True),
        jnp.array(True),
    )
    pose0, _ = beam_motion(track, profile, zero)
    (_, m), _ = jax.lax.scan(body, ((beta_f0, pose0, beta_f0), m0), jnp.arange(n_steps + 1, dtype=dtype))
    if limits is not None:
        ok = (m.peak_wheel_rate <= limits.max_rate) & (m.peak_wheel_accel <= limits.max_accel)
        if limits.max_jerk is not None:
            ok = ok & (m.peak_wheel_jerk <= limits.max_jerk)
        m = SweepMetrics(**{**m.__dict__, "within_limits": ok & m.finite})
    return m


@partial(jax.jit, static_argnames=("n_steps", "integrator", "limits", "jerk", "profile_batched"))
def _sweep_batch(formations, track, profile, beta_f0, dt, *, limits, n_steps, integrator, jerk, profile_batched):
    fn = partial(_metrics_one, limits=limits, n_steps=n_steps, integrator=integrator, jerk=jerk)
    in_axes = (0, None, 0 if profile_batched else None, 0, None)
    return jax.vmap(fn, in_axes=in_axes)(formations, track, profile, beta_f0, dt)


def _shard(tree, mesh):
    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)


def sweep(
    formations: Formation,
    track: Track,
    profile: Profile,
    dt: float = 0.01,
    limits: WheelLimits | None = None,
    *,
    beta_f0=None,
    n_steps: int | None = None,
    integrator="rk4",
    jerk: bool | None = None,
    devices=None,
    chunk_size: int | None = None,
    progress=None,
) -> SweepMetrics:
    """Metrics of the IK-driven rollout and its FK emulation for every formation of a batch.

    Args:
        formations: a batched :class:`Formation` (leading axis B; see :func:`jaxbeam.stack`).
        track: the path. profile: one profile, or a batch of B profiles with the same number of pieces
            (e.g. from ``jax.tree.map(lambda *x: jnp.stack(x), *profiles)``).
        dt: step, s. limits: optional :class:`WheelLimits` to check. beta_f0: (n,) or (B, n) initial β_f.
        n_steps: default covers the longest profile. integrator: ``"rk4"`` (default), ``"heun"``, ``"euler"``.
        jerk: compute the peak wheel jerk (default: when ``limits.max_jerk`` is set).
        devices: devices to shard the batch over (default all ``jax.devices()``).
        chunk_size: evaluate the batch in chunks of this many formations (bounds memory; drives progress).
        progress: optional callable ``progress(done, total)`` called after each chunk.

    Returns:
        :class:`SweepMetrics` with (B,) arrays, equal to per-formation rollouts (see tests).
    """
    dt = _checks.positive("dt", dt, "the time step in seconds")
    if not isinstance(formations, Formation) or jnp.ndim(formations.beam_length) != 1:
        raise ValueError("formations must be a batched Formation with leading axis B (use jaxbeam.stack)")
    if limits is not None and not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={limits!r} must be a jaxbeam.WheelLimits or None")
    b, n = formations.beam_length.shape[0], formations.n_robots
    profile_batched = jnp.ndim(profile.knots) == 2
    if profile_batched and profile.knots.shape[0] != b:
        raise ValueError(f"profile batch has {profile.knots.shape[0]} entries but formations has {b}")
    n_steps = n_steps_for(profile, dt) if n_steps is None else int(n_steps)
    dtype = formations.beam_length.dtype
    beta_f0 = jnp.zeros((n,), dtype) if beta_f0 is None else _checks.as_float("beta_f0", beta_f0)
    if beta_f0.shape == (n,):
        beta_f0 = jnp.broadcast_to(beta_f0, (b, n))
    if beta_f0.shape != (b, n):
        raise ValueError(f"beta_f0 has shape {beta_f0.shape}; expected ({n},) or ({b}, {n})")
    jerk = bool(limits is not None and limits.max_jerk is not None) if jerk is None else bool(jerk)
    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.array(devices), ("batch",))
    chunk = b if chunk_size is None else max(1, int(chunk_size))
    chunk = math.ceil(chunk / len(devices)) * len(devices)
    run = partial(
        _sweep_batch,
        limits=limits,
        n_steps=n_steps,
        integrator=resolve(integrator),
        jerk=jerk,
        profile_batched=profile_batched,
    )
    outputs = []
    for start in range(0, b, chunk):
        stop = min(start + chunk, b)
        take = np.arange(start, start + chunk).clip(max=b - 1)  # pad the last chunk by repeating its end
        part = jax.tree.map(lambda x, take=take: x[take], (formations, beta_f0))
        prof = jax.tree.map(lambda x, take=take: x[take], profile) if profile_batched else profile
        if len(devices) > 1:
            part = _shard(part, mesh)
            prof = _shard(prof, mesh) if profile_batched else prof
        out = run(part[0], track, prof, part[1], jnp.asarray(dt, dtype))
        outputs.append(jax.tree.map(lambda x, m=stop - start: np.asarray(x)[:m], out))
        if progress is not None:
            progress(stop, b)
    return jax.tree.map(lambda *xs: jnp.asarray(np.concatenate(xs)), *outputs)
