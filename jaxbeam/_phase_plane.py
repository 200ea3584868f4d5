"""The initial guesses of the time-optimal solvers: the phase-plane (TOPP) profile of a path table in JAX, its
sampling as a spline speed shape, and the best of a few such starts.

The time-optimal profile under rate and acceleration limits alone, by reachability passes in the manner of
TOPP-RA: the velocity limit curve, a backward ``lax.scan`` for the controllable sets, a forward one for the
greatest admissible path acceleration. It meets every limit at the table's stations and its time is within 1%
of toppra's on the benchmark cases. Both backends start from :func:`best_start` (the optax solve inside its
compiled loop; CasADi through :func:`initial_guess`, time-scaled onto its check points).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _spline
from jaxbeam._compile import quick_jit
from jaxbeam._time_scaling import Gains, log_slowdowns, time_scale
from jaxbeam.limits import TracedLimits

SHIFT = 1.0  # spans by which the phase-plane profile is delayed at each end (measured best of 0, 1, 1.5, 2, 3)
ACCEL_SCALES = (1.0,)  # phase-plane starts tried without a jerk limit (more starts measured no better)
JERK_ACCEL_SCALES = (1.0, 0.7, 0.5, 0.35, 0.25, 0.18)  # a jerk limit is not in the phase plane: gentler ramps


def phase_plane(table, limits):
    """The phase-plane (TOPP) profile b = ṡ² (stations,) on the path table under the rate and acceleration limits.

    With b = ṡ², wheel w's |g'_w·b + g_w·s̈| ≤ max_accel bounds s̈ between L_w(b) = -reach_w - drift_w·b and
    U_w(b) = reach_w - drift_w·b (reach = max_accel/|g|, drift = g'/g). The velocity limit curve b ≤ cap(s) is
    the rate limit and the largest b with max_w L_w ≤ min_w U_w (bisection). Then, as in reachability-based
    TOPP (TOPP-RA), a backward ``lax.scan`` finds the controllable set, the largest b at each station from which
    some admissible s̈ (including a *forced* acceleration, L_w > 0) reaches the next station's set,
    b_k ≤ (B_{k+1} + 2·ds·reach_w)/(1 - 2·ds·drift_w); a forward pass takes the greatest admissible s̈ that
    stays inside it, so consecutive stations satisfy every wheel's acceleration limit with
    s̈ = (b_{k+1} - b_k)/(2·ds).
    """
    ss = table.s
    n = ss.shape[0]
    ds = ss[1] - ss[0]
    g = table.g.reshape(n, -1)
    dg = table.dg.reshape(n, -1)
    tiny = 1e-9
    safe = jnp.where(jnp.abs(g) > tiny, g, tiny)
    reach, drift = limits.max_accel / jnp.abs(safe), dg / safe  # s̈ ∈ [-reach - drift·b, reach - drift·b]

    def feasible(b):  # (n,): an admissible s̈ exists at b
        return jnp.max(-reach - drift * b[:, None], 1) <= jnp.min(reach - drift * b[:, None], 1)

    cap = (limits.max_rate / jnp.maximum(jnp.max(jnp.abs(g), 1), tiny)) ** 2
    if limits.max_speed is not None:
        cap = jnp.minimum(cap, limits.max_speed**2)
    lo_b, hi_b = jnp.zeros_like(cap), cap
    for _ in range(24):  # the velocity-limit curve from the accelerations, below the rate cap
        mid = 0.5 * (lo_b + hi_b)
        ok = feasible(mid)
        lo_b, hi_b = jnp.where(ok, mid, lo_b), jnp.where(ok, hi_b, mid)
    cap = jnp.where(feasible(cap), cap, lo_b)
    den = 1.0 - 2 * ds * drift
    step_limit = jnp.where(den > 0, 2 * ds * reach / jnp.where(den > 0, den, 1.0), jnp.inf)  # den ≤ 0: no bound
    gain = jnp.where(den > 0, 1.0 / jnp.where(den > 0, den, 1.0), 0.0)

    def backward(b_next, station):  # controllable set at a station from the one at the next
        cap_k, gain_k, step_k = station
        b = jnp.minimum(cap_k, jnp.min(gain_k * b_next + step_k))
        return b, b

    def forward(b, station):  # the greatest admissible s̈ that stays controllable
        reach_k, drift_k, ctrl_next = station
        accel = jnp.minimum(jnp.min(reach_k - drift_k * b), (ctrl_next - b) / (2 * ds))
        b = jnp.clip(b + 2 * ds * accel, 0.0, ctrl_next)
        return b, b

    zero = jnp.zeros((), ss.dtype)
    _, ctrl = jax.lax.scan(backward, zero, (cap[:-1], gain[:-1], step_limit[:-1]), reverse=True)
    _, b = jax.lax.scan(forward, zero, (reach[:-1], drift[:-1], jnp.concatenate([ctrl[1:], zero[None]])))
    return jnp.concatenate([zero[None], b])


def phase_plane_guess(table, limits, spans):
    """Speed shape c (M,) (mean 1): :func:`phase_plane` delayed by SHIFT spans at each end and sampled at the
    spline's Greville points."""
    ds, tiny = table.s[1] - table.s[0], 1e-9
    speed = jnp.sqrt(phase_plane(table, limits))
    zero = jnp.zeros((), speed.dtype)
    t = jnp.concatenate([zero[None], jnp.cumsum(2 * ds / jnp.maximum(speed[1:] + speed[:-1], tiny))])
    # the spline's first and last three coefficients are pinned at 0 (C2 rest), so it leaves rest about
    # SHIFT spans later than the phase-plane profile: sample that profile on the remaining time
    shift = SHIFT / spans
    tau = np.clip((_spline.greville(spans) - shift) / (1 - 2 * shift), 0.0, 1.0)
    c = jnp.interp(jnp.asarray(tau) * t[-1], t, speed)
    return c / jnp.mean(c)


def best_start(table, gains: Gains, limits: TracedLimits, dense: _spline.LocalBasis, length):
    """The phase-plane start with the least exactly time-scaled duration (on ``dense``) among versions planned
    with reduced acceleration limits (ACCEL_SCALES, or JERK_ACCEL_SCALES under a jerk limit): c (M,), mean 1.

    Args:
        table: the path table. gains: its :class:`~jaxbeam._time_scaling.Gains`. limits: traced limits.
        dense: the span-local grid the durations are compared on. length: track length, m.
    """

    def candidate(scale):
        c = phase_plane_guess(table, limits._replace(max_accel=limits.max_accel * scale), dense.spans)
        duration, logs = log_slowdowns(c, gains, dense, limits, length)
        return c, jnp.log(duration) + jnp.max(logs)

    scales = ACCEL_SCALES if limits.max_jerk is None else JERK_ACCEL_SCALES
    cands, values = jax.vmap(candidate)(jnp.asarray(scales))
    return cands[jnp.argmin(values)]


@quick_jit(static_argnames=("spans",))
def _best_start(table, limits, length, spans):
    gains = Gains.of(table, limits.max_jerk is not None)
    return best_start(table, gains, limits, _spline.local_basis(spans, 10), length)


def initial_guess(table, basis: _spline.SplineBasis, length: float, limits):
    """A feasible start for the CasADi solve: :func:`best_start` on the spline, time-scaled so that every limit
    holds at ``basis``' check points and one is reached. Returns ``(c (M,), duration)``."""
    c = np.asarray(_best_start(table, TracedLimits.of(limits), float(table.s[-1]), basis.spans), float)
    c, duration, _ = time_scale(c, length / float(basis.w @ c), table, basis, limits, speed_up=True)
    return c, duration
