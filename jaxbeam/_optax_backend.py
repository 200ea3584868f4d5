"""optax backend of :func:`jaxbeam.optimize.time_optimal`: an exact time-scaling penalty minimised with Adam.

Any speed shape c ≥ 0 becomes feasible when slowed by k(c) = max over the limit rows of
(|rate|/max_rate, (|accel|/max_accel)^½, (|jerk|/max_jerk)^⅓), since rates scale with 1/k, accelerations with
1/k² and jerks with 1/k³. So the time-optimal problem is the unconstrained, scale-invariant

    minimise  T(c)·k(c),   T(c) = L/(w·c),

whose limits enter as a penalty that is exact (no tuning weight): the max is smoothed by a log-sum-exp whose
temperature anneals towards 0, and its softmax weights converge to the active limits' multipliers.

The solve starts from a phase-plane guess computed in JAX: the speed under the rate limit, then forward and
backward passes (a ``lax.scan`` along the path table) that cap the path acceleration by the wheel-acceleration
limit, sampled at the spline's Greville points. The spline is evaluated span by span
(:class:`~jaxbeam._spline.LocalBasis`, 4 multiply-adds a point), and the whole solve (guess, Adam in a
``lax.scan``, exact final time-scaling) is one jitted function ``vmap``-ed over formations; one formation runs
as a batch of one, through the same compiled code.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam import _spline


def _ratios(c, table, local, limits, length):
    """T(c) and log k_p (P,): the slow-down each local point needs, k_p = max over wheels and kinds of
    (|rate|/max_rate, (|accel|/max_accel)^½, (|jerk|/max_jerk)^⅓). The max over a point's wheels is taken
    exactly (only the log-sum-exp over points is smoothed), which keeps transcendentals to a few per point."""
    duration = length / (jnp.asarray(local.w) @ c)
    S, v, dv, ddv = local.evaluate(c)
    g, dg, ddg = table.at(duration * S)
    v3, a3 = v[:, None, None], (dv / duration)[:, None, None]

    def worst(x):
        return jnp.max(jnp.abs(x), axis=(1, 2))

    def log(x):  # finite at rest (x = 0), where no limit is near
        return jnp.log(x + 1e-30)

    logk = jnp.maximum(log(worst(g * v3) / limits.max_rate), log(worst(dg * v3**2 + g * a3) / limits.max_accel) / 2)
    if limits.max_jerk is not None:
        j3 = (ddv / duration**2)[:, None, None]
        logk = jnp.maximum(logk, log(worst(ddg * v3**3 + 3 * dg * v3 * a3 + g * j3) / limits.max_jerk) / 3)
    return duration, logk


def log_scaled_duration(c, table, local, limits, length, temperature):
    """log(T(c)·k_τ(c)) with the smoothed max k_τ (≥ the exact k; equal as τ → 0)."""
    duration, logs = _ratios(c, table, local, limits, length)
    return jnp.log(duration) + temperature * jax.nn.logsumexp(logs / temperature)


def _greville(spans):
    t = _spline._knots(spans)
    k = _spline.DEGREE
    g = np.array([t[i + 1 : i + k + 1].mean() for i in range(t.size - k - 1)])
    return g[k:-k]


SHIFT = 1.0


def phase_plane_guess(table, limits, spans):
    """Speed shape c (M,) (mean 1): the phase-plane (TOPP) profile under the rate and acceleration limits.

    With b = ṡ², each wheel's |g'·b + g·s̈| ≤ max_accel bounds s̈ between a_min(b) and a_max(b); b is capped by
    the rate limit and by the largest b with a_min(b) ≤ a_max(b) (bisection), then raised from rest by a forward
    pass (b' = 2·a_max) and lowered to rest by a backward pass (b' = 2·a_min), as ``lax.scan`` loops.
    """
    ss = table.s
    ds = ss[1] - ss[0]
    g = table.g.reshape(ss.shape[0], -1)
    dg = table.dg.reshape(ss.shape[0], -1)
    tiny = 1e-9
    safe = jnp.where(jnp.abs(g) > tiny, g, tiny)
    reach, drift = limits.max_accel / jnp.abs(safe), dg / safe  # s̈ ∈ [-reach - drift·b, reach - drift·b]

    def bounds(k, b):
        return jnp.max(-reach[k] - drift[k] * b), jnp.min(reach[k] - drift[k] * b)

    def feasible(b):
        lo, hi = jax.vmap(bounds)(jnp.arange(ss.shape[0]), b)
        return lo <= hi

    cap = (limits.max_rate / jnp.maximum(jnp.max(jnp.abs(g), 1), tiny)) ** 2
    lo_b, hi_b = jnp.zeros_like(cap), cap
    for _ in range(24):  # the velocity-limit curve from the accelerations, below the rate cap
        mid = 0.5 * (lo_b + hi_b)
        ok = feasible(mid)
        lo_b, hi_b = jnp.where(ok, mid, lo_b), jnp.where(ok, hi_b, mid)
    cap = jnp.where(feasible(cap), cap, lo_b)

    def forward(b, k):
        nxt = jnp.minimum(cap[k + 1], b + 2 * ds * jnp.maximum(bounds(k, b)[1], 0.0))
        return nxt, nxt

    def backward(b, k):
        nxt = jnp.minimum(fwd[k - 1], b - 2 * ds * jnp.minimum(bounds(k, b)[0], 0.0))
        return nxt, nxt

    zero = jnp.zeros((), ss.dtype)
    _, fwd = jax.lax.scan(forward, zero, jnp.arange(ss.shape[0] - 1))
    fwd = jnp.concatenate([zero[None], fwd])
    _, bwd = jax.lax.scan(backward, zero, jnp.arange(ss.shape[0] - 1, 0, -1))
    speed = jnp.sqrt(jnp.maximum(jnp.concatenate([bwd[::-1], zero[None]]), 0.0))
    t = jnp.concatenate([zero[None], jnp.cumsum(2 * ds / jnp.maximum(speed[1:] + speed[:-1], tiny))])
    # the spline's first and last three coefficients are pinned at 0 (C2 rest), so it leaves rest about
    # SHIFT spans later than the phase-plane profile: sample that profile on the remaining time
    shift = SHIFT / spans
    tau = np.clip((_greville(spans) - shift) / (1 - 2 * shift), 0.0, 1.0)
    c = jnp.interp(jnp.asarray(tau) * t[-1], t, speed)
    return c / jnp.mean(c)


def _solve_one(table, length, lr, t_start, t_end, *, local, dense, limits, steps):
    c0 = phase_plane_guess(table, limits, local.spans)
    temps = jnp.geomspace(t_start, t_end, steps)
    grad = jax.grad(log_scaled_duration)
    opt = optax.adam(optax.cosine_decay_schedule(lr, steps, alpha=0.05))

    def step(state, temperature):
        c, opt_state = state
        updates, opt_state = opt.update(grad(c, table, local, limits, length, temperature), opt_state, c)
        c = optax.projections.projection_non_negative(optax.apply_updates(c, updates))
        return (c / jnp.mean(c), opt_state), None

    (c, _), _ = jax.lax.scan(step, (c0, opt.init(c0)), temps)
    duration, logs = _ratios(c, table, dense, limits, length)  # exact scaling on 10 points per span
    k = jnp.exp(jnp.max(logs))
    return c / k, duration * k, jnp.max(logs)


@partial(jax.jit, static_argnames=("local", "dense", "limits", "steps"))
def _solve_batch(tables, length, lr, t_start, t_end, *, local, dense, limits, steps):
    run = partial(_solve_one, local=local, dense=dense, limits=limits, steps=steps)
    return jax.vmap(run, in_axes=(0, None, None, None, None))(tables, length, lr, t_start, t_end)


def solve(tables, spans, length, limits, options, points_per_span):
    """Batched solve: returns (c (B, M), T (B,), status tuple, message tuple, steps)."""
    steps = int(options.get("steps", 200))
    lr, t_start, t_end = (
        float(options.get("lr", 0.002)),
        float(options.get("t_start", 0.005)),
        float(options.get("t_end", 2e-4)),
    )
    local, dense = _spline.local_basis(spans, points_per_span), _spline.local_basis(spans, 10)
    c, duration, log_k = _solve_batch(
        tables, length, lr, t_start, t_end, local=local, dense=dense, limits=limits, steps=steps
    )
    c, duration = np.asarray(c), np.asarray(duration)
    ok = np.isfinite(duration) & np.all(np.isfinite(c), axis=-1) & np.isfinite(np.asarray(log_k))
    status = tuple("converged" if o else "failed" for o in ok)
    message = tuple(
        f"Adam finished {steps} steps on the time-scaling penalty" if o else "the optax solve produced NaN/inf"
        for o in ok
    )
    return c, duration, status, message, steps
