"""The initial guesses of the time-optimal solvers: the phase-plane (TOPP) profile of a path table in JAX, its
sampling as a spline speed shape, and the best of a few such starts.

The time-optimal profile under rate and acceleration limits alone, by reachability passes in the manner of
TOPP-RA: the velocity limit curve, a backward ``lax.scan`` for the controllable sets, a forward one for the
greatest admissible path acceleration. It meets every limit at the table's stations and its time is within 1%
of toppra's on the benchmark cases. Both backends start from :func:`best_start` (the optax solve inside its
compiled loop; CasADi through :func:`casadi_start` and :func:`initial_guess`, time-scaled onto its check
points).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _spline
from jaxbeam._compile import device_array, quick_jit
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

    def bisect(_, bounds):  # the velocity-limit curve from the accelerations, below the rate cap
        lo_b, hi_b = bounds
        mid = 0.5 * (lo_b + hi_b)
        ok = feasible(mid)
        return jnp.where(ok, mid, lo_b), jnp.where(ok, hi_b, mid)

    # a loop, not 24 unrolled steps: traced and compiled once (the same iterates)
    lo_b, _ = jax.lax.fori_loop(0, 24, bisect, (jnp.zeros_like(cap), cap))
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


ADAPT_SHARE = 0.7  # share of the spans placed where the phase-plane profile's acceleration jumps
ADAPT_WIDTH = 0.1  # their spread around each jump, in uniform spans (the std of a Gaussian)
_BINS_PER_SPAN = 16  # resolution, a span, of the knot density


def adaptive_breaks(table, limits, spans: int, plan=None):
    """Spline breaks (spans + 1,) in τ placed where the time-optimal profile switches between limits.

    Without a jerk bound the fastest profile is bang–bang in the path acceleration s̈: it jumps wherever the
    active limit changes (leaving rest, reaching a rate limit, braking into a corner), and a C2 spline rounds each
    jump over about a span, losing a fraction of a span's time there. So the breaks equidistribute a density:
    (1 − ADAPT_SHARE) uniform, plus ADAPT_SHARE in proportion to the jumps of the :func:`phase_plane` profile's
    s̈ (the total variation of s̈ near each τ, the rests at both ends included), each spread by a Gaussian of
    ADAPT_WIDTH uniform spans. On the corner course this takes the C2 minimum time from +1.0% above toppra's
    (non-C2) bound to +0.02-0.04% (CasADi; optax +0.05-0.15%) at 200 spans. Uniform breaks wherever the plan is
    not finite.

    Args:
        table: the path table. limits: ``TracedLimits`` (rate and acceleration; a jerk limit is not in the plan).
        spans: spline spans (static). plan: :func:`phase_plane` (stations,) under ``limits``, when the caller
            has it (computed here otherwise).
    """
    b = phase_plane(table, limits) if plan is None else plan
    ds, tiny = table.s[1] - table.s[0], 1e-9
    speed = jnp.sqrt(b)
    zero = jnp.zeros((1,), b.dtype)
    t = jnp.concatenate([zero, jnp.cumsum(2 * ds / jnp.maximum(speed[1:] + speed[:-1], tiny))])
    accel = jnp.concatenate([zero, (b[1:] - b[:-1]) / (2 * ds), zero])  # s̈ per cell, at rest outside
    jumps = jnp.concatenate([zero, jnp.cumsum(jnp.abs(accel[1:] - accel[:-1]))])  # total variation up to τ_k
    bins = _BINS_PER_SPAN * spans
    edges = jnp.linspace(0.0, 1.0, bins + 1, dtype=b.dtype)
    below = jumps[jnp.searchsorted(t / t[-1], edges, side="left")]  # binary search: compare_all was 8x slower
    below = below.at[-1].set(jumps[-1])  # the stop at τ = 1 belongs to the last bin
    mass = below[1:] - below[:-1]  # per bin, smoothed below by shifted sums (13 of them)
    sigma = ADAPT_WIDTH * _BINS_PER_SPAN
    reach = int(4 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-reach, reach + 1) / sigma) ** 2)
    padded = jnp.pad(mass, reach)
    mass = sum(float(k) * padded[i : i + bins] for i, k in enumerate(kernel / kernel.sum()))
    cumulative = jnp.concatenate([zero, jnp.cumsum(mass)])  # (its last entry, not a sum: one summation order)
    cdf = (1 - ADAPT_SHARE) * edges + ADAPT_SHARE * cumulative / jnp.maximum(cumulative[-1], tiny)
    uniform = jnp.asarray(_spline.uniform_breaks(spans), b.dtype)
    breaks = jnp.interp(uniform, cdf, edges)
    breaks = breaks.at[0].set(0.0).at[-1].set(1.0)
    ok = jnp.all(jnp.isfinite(cdf)) & jnp.all(breaks[1:] > breaks[:-1])  # a NaN anywhere in the plan: uniform
    return jnp.where(ok, breaks, uniform)


def phase_plane_guess(table, plan, breaks):
    """Speed shape c (M,) (mean 1) on the spline's ``breaks`` (spans + 1,): the :func:`phase_plane` profile
    ``plan`` (stations,) delayed by SHIFT end spans at each end and sampled at the spline's Greville points."""
    ds, tiny = table.s[1] - table.s[0], 1e-9
    speed = jnp.sqrt(plan)
    zero = jnp.zeros((), speed.dtype)
    t = jnp.concatenate([zero[None], jnp.cumsum(2 * ds / jnp.maximum(speed[1:] + speed[:-1], tiny))])
    # the spline's first and last three coefficients are pinned at 0 (C2 rest), so it leaves rest about
    # SHIFT end spans later than the phase-plane profile: sample that profile on the remaining time
    first, last = SHIFT * (breaks[1] - breaks[0]), SHIFT * (breaks[-1] - breaks[-2])
    tau = jnp.clip((_spline.greville(breaks) - first) / (1 - first - last), 0.0, 1.0)
    c = jnp.interp(tau * t[-1], t, speed)
    return c / jnp.mean(c)


def start_plans(table, limits: TracedLimits):
    """The :func:`phase_plane` profiles (scales, stations) that :func:`best_start` picks from, planned with the
    acceleration limit scaled by ACCEL_SCALES (JERK_ACCEL_SCALES under a jerk limit); the first scale is 1."""
    scales = ACCEL_SCALES if limits.max_jerk is None else JERK_ACCEL_SCALES
    return jax.vmap(lambda k: phase_plane(table, limits._replace(max_accel=limits.max_accel * k)))(jnp.asarray(scales))


def best_start(table, gains: Gains, limits: TracedLimits, breaks, dense: _spline.LocalBasis, length, plans=None):
    """The phase-plane start with the least exactly time-scaled duration (on ``dense``) among versions planned
    with reduced acceleration limits (:func:`start_plans`): c (M,), mean 1.

    Args:
        table: the path table. gains: its :class:`~jaxbeam._time_scaling.Gains`. limits: traced limits.
        breaks: the spline's breaks (spans + 1,). dense: the span-local grid on them that the durations are
            compared on. length: track length, m. plans: :func:`start_plans`, when the caller has them.
    """

    def candidate(plan):
        c = phase_plane_guess(table, plan, breaks)
        duration, logs = log_slowdowns(c, gains, dense, limits, length)
        return c, jnp.log(duration) + jnp.max(logs)

    cands, values = jax.vmap(candidate)(start_plans(table, limits) if plans is None else plans)
    return cands[jnp.argmin(values)]


def adapts(limits) -> bool:
    """Whether adaptive placement moves the breaks under these limits (not under a jerk limit: see
    :func:`breaks_for`); the one place that rule lives."""
    return limits.max_jerk is None


def breaks_for(table, limits, spans: int, adaptive: bool, given=None, plan=None):
    """The spline's breaks (spans + 1,): :func:`adaptive_breaks` when ``adaptive``, else ``given`` (a user's
    breaks, or uniform ones when ``None``); JAX, traceable (the optax backend places a batch's in one vmapped
    program before spreading the batch over devices). ``plan``: :func:`phase_plane` under ``limits``, when the
    caller has it.

    Under a jerk limit adaptive breaks are uniform: s̈ may then change only at max_jerk, so the optimum has no
    jumps to resolve, and spans shrunk around the phase plane's jumps (which ignores the jerk limit) made the
    optax solve's jerk rows ill-conditioned (durations 30-60% longer, measured on two tracks)."""
    uniform = jnp.asarray(_spline.uniform_breaks(spans), table.s.dtype)
    if adaptive and adapts(limits):
        return adaptive_breaks(table, limits, spans, plan)
    return uniform if given is None or adaptive else jnp.asarray(given, table.s.dtype)


def planned_breaks(table, limits, spans: int, adaptive: bool, given=None):
    """(plans, breaks): the :func:`start_plans` and the spline's :func:`breaks_for`, planned once (the adaptive
    breaks follow the first plan, at scale 1); JAX, traceable."""
    plans = start_plans(table, limits)
    return plans, breaks_for(table, limits, spans, adaptive, given, plan=plans[0])


@quick_jit(persist=True, static_argnames=("spans", "adaptive"))
def _placed_start(table, limits, length, spans, adaptive, given):
    plans, breaks = planned_breaks(table, limits, spans, adaptive, given)
    gains = Gains.of(table, limits.max_jerk is not None)
    return breaks, best_start(table, gains, limits, breaks, _spline.local_basis(breaks, 10), length, plans)


def casadi_start(table, limits, spans: int, placement):
    """The CasADi solve's breaks and start, in one compiled program (the phase plane traced and compiled once).

    Args:
        table: one formation's path table. limits: :class:`~jaxbeam.limits.WheelLimits`. spans: spline spans.
        placement: ``"adaptive"``, ``"uniform"`` or given breaks (spans + 1,) (validated by the caller).

    Returns:
        ``(breaks, shape)`` as float64 NumPy: the breaks (spans + 1,) and :func:`best_start`'s speed shape (M,)
        on them (mean 1), for :func:`initial_guess` to time-scale onto the solve's check points.
    """
    adaptive = isinstance(placement, str) and placement == "adaptive"
    given = _spline.as_breaks(spans if isinstance(placement, str) else placement)  # float64, as the user gave them
    breaks, shape = _placed_start(
        table,
        TracedLimits.of(limits),
        float(np.asarray(table.s)[-1]),
        spans,
        adaptive,
        device_array(given, table.s.dtype),
    )
    placed = adaptive and adapts(limits)  # else the breaks are ``given`` (uniform under a jerk limit), exactly
    return _spline.as_breaks(np.asarray(breaks, float)) if placed else given, np.asarray(shape, float)


def initial_guess(table, basis: _spline.SplineBasis, length: float, limits, shape):
    """A feasible start for the CasADi solve: the speed ``shape`` (M,) from :func:`casadi_start` on ``basis``'
    breaks, time-scaled so that every limit holds at ``basis``' check points and one is reached. Returns
    ``(c (M,), duration)``."""
    c, duration, _ = time_scale(shape, length / float(basis.w @ shape), table, basis, limits, speed_up=True)
    return c, duration
