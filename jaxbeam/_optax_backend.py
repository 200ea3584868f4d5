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
(:class:`~jaxbeam._spline.LocalBasis`, 4 multiply-adds a point), and the whole solve (start, Adam in
``lax.scan`` chunks inside a ``lax.while_loop`` until converged, exact final time-scaling) is one jitted
function mapped over formations (``lax.map``, ``batch_size`` of them ``vmap``-ed at a time); one formation runs
as a batch of one, through the same compiled code.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam import _spline


class TracedLimits(NamedTuple):
    """The limits as traced arrays (a pytree: jit compiles once per jerk/no-jerk, not per value)."""

    max_rate: jax.Array
    max_accel: jax.Array
    max_jerk: jax.Array | None

    @classmethod
    def of(cls, limits):
        jerk = None if limits.max_jerk is None else jnp.asarray(float(limits.max_jerk))
        return cls(jnp.asarray(float(limits.max_rate)), jnp.asarray(float(limits.max_accel)), jerk)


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


SHIFT = 1.0  # spans by which the phase-plane profile is delayed at each end (measured best of 0, 1, 1.5, 2, 3)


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


CHUNK = 100  # Adam steps between convergence checks
ACCEL_SCALES = (1.0, 0.7, 0.5, 0.35, 0.25, 0.18)  # phase-plane starts tried; gentler ramps suit jerk limits


def best_start(table, limits, dense, length):
    """The phase-plane start with the least exactly time-scaled duration among versions planned with reduced
    acceleration limits (a jerk limit is not in the phase plane; slower ramps have less jerk)."""

    def candidate(scale):
        c = phase_plane_guess(table, limits._replace(max_accel=limits.max_accel * scale), dense.spans)
        duration, logs = _ratios(c, table, dense, limits, length)
        return c, jnp.log(duration) + jnp.max(logs)

    cands, values = jax.vmap(candidate)(jnp.asarray(ACCEL_SCALES))
    return cands[jnp.argmin(values)]


def _cosine(x):
    return 0.05 + 0.95 * 0.5 * (1 + jnp.cos(jnp.pi * jnp.minimum(x, 1.0)))


def _solve_one(table, length, lr, t_start, t_end, tol, *, local, dense, limits, max_steps, anneal):
    """Adam in chunks of CHUNK steps until the exact objective log(T·k) on the dense grid improves by less than
    ``tol`` over a chunk (or ``max_steps``); keeps the best iterate. The temperature anneals geometrically from
    ``t_start`` to ``t_end`` over ``anneal`` steps while the learning rate follows a cosine from lr to lr/20,
    where both then stay."""
    c0 = best_start(table, limits, dense, length)
    grad = jax.grad(log_scaled_duration)
    opt = optax.chain(optax.scale_by_adam(), optax.scale_by_schedule(lambda n: -lr * _cosine(n / anneal)))

    def exact(c):
        duration, logs = _ratios(c, table, dense, limits, length)
        return jnp.log(duration) + jnp.max(logs)

    def step(state, n):
        c, opt_state = state
        temperature = jnp.maximum(t_end, t_start * (t_end / t_start) ** (n / anneal))
        updates, opt_state = opt.update(grad(c, table, local, limits, length, temperature), opt_state, c)
        c = optax.projections.projection_non_negative(optax.apply_updates(c, updates))
        return (c / jnp.mean(c), opt_state), None

    def chunk(state):
        c, opt_state, n, best, best_value, _ = state
        (c, opt_state), _ = jax.lax.scan(step, (c, opt_state), n + jnp.arange(CHUNK))
        value = exact(c)
        better = value < best_value
        done = (n + CHUNK >= anneal) & (best_value - value < tol)
        best = jnp.where(better, c, best)
        return c, opt_state, n + CHUNK, best, jnp.minimum(value, best_value), done

    def going(state):
        return (~state[5]) & (state[2] < max_steps)

    start = (c0, opt.init(c0), jnp.asarray(0, jnp.int32), c0, exact(c0), jnp.asarray(False))
    _, _, n, c, _, done = jax.lax.while_loop(going, chunk, start)
    duration, logs = _ratios(c, table, dense, limits, length)  # exact scaling on 10 points per span
    k = jnp.exp(jnp.max(logs))
    return c / k, duration * k, jnp.max(logs), n, done


@partial(jax.jit, static_argnames=("local", "dense", "max_steps", "anneal", "batch_size"))
def _solve_batch(tables, length, lr, t_start, t_end, tol, *, local, dense, limits, max_steps, anneal, batch_size):
    """The batch in one compiled loop, ``batch_size`` formations vmapped at a time (``lax.map``), so each group
    stops at its own convergence rather than at the slowest formation's."""
    run = partial(_solve_one, local=local, dense=dense, limits=limits, max_steps=max_steps, anneal=anneal)
    return jax.lax.map(lambda tab: run(tab, length, lr, t_start, t_end, tol), tables, batch_size=batch_size)


def solve(tables, spans, length, limits, options, points_per_span):
    """Batched solve: returns (c (B, M), T (B,), status tuple, message tuple, Adam steps (B,))."""
    # without a jerk limit the phase-plane start is within ~0.2% of the optimum: a short, gentle polish; a jerk
    # limit (absent from the phase plane) needs a long anneal from a smoother objective
    # CPU: one formation at a time in the compiled loop was fastest (256 formations: 23.9 s against 29.4 s with 8
    # vmapped and 30.7 s fully vmapped; one formation's grid stays in cache); accelerators want wide vmaps
    batch_size = 1 if jax.default_backend() == "cpu" else 256
    defaults = dict(max_steps=4000, anneal=200, lr=0.002, t_start=0.005, t_end=2e-4, tol=1e-4, batch_size=batch_size)
    if limits.max_jerk is not None:
        defaults.update(anneal=3000, lr=0.01, t_start=0.05)
    opts = {**defaults, **options}
    max_steps, anneal = int(opts["max_steps"]), int(opts["anneal"])
    lr, t_start, t_end, tol = (float(opts[k]) for k in ("lr", "t_start", "t_end", "tol"))
    local, dense = _spline.local_basis(spans, points_per_span), _spline.local_basis(spans, 10)
    c, duration, log_k, steps, done = _solve_batch(
        tables,
        length,
        lr,
        t_start,
        t_end,
        tol,
        local=local,
        dense=dense,
        limits=TracedLimits.of(limits),
        max_steps=max_steps,
        anneal=anneal,
        batch_size=int(opts["batch_size"]),
    )
    c, duration, steps, done = np.asarray(c), np.asarray(duration), np.asarray(steps), np.asarray(done)
    ok = np.isfinite(duration) & np.all(np.isfinite(c), axis=-1) & np.isfinite(np.asarray(log_k))
    status = tuple(("converged" if d else "max_iterations") if o else "failed" for o, d in zip(ok, done, strict=True))
    message = tuple(
        (
            f"Adam converged in {n} steps (the minimum time changed by < {tol:g} relative over {CHUNK} steps)"
            if d
            else f"Adam did not converge in {max_steps} steps (limits hold after the exact time-scaling)"
        )
        if o
        else "the optax solve produced NaN/inf"
        for o, d, n in zip(ok, done, steps, strict=True)
    )
    return c, duration, status, message, steps
