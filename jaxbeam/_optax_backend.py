"""optax backend of :func:`jaxbeam.optimize.time_optimal`: an exact time-scaling penalty minimised with Adam.

Any speed shape c ≥ 0 becomes feasible when slowed by k(c) = max over the limit rows of
(|rate|/max_rate, (|accel|/max_accel)^½, (|jerk|/max_jerk)^⅓), since rates scale with 1/k, accelerations with
1/k² and jerks with 1/k³. So the time-optimal problem is the unconstrained, scale-invariant

    minimise  T(c)·k(c),   T(c) = L/(w·c),

whose limits enter as a penalty that is exact (no tuning weight): the max is smoothed by a log-sum-exp whose
temperature anneals towards 0, and its softmax weights converge to the active limits' multipliers.

The solve starts from a phase-plane (TOPP) profile computed in JAX (:mod:`jaxbeam._phase_plane`), sampled at
the spline's Greville points. The spline is evaluated span by
span (:class:`~jaxbeam._spline.LocalBasis`, 4 multiply-adds a point); the gradient sees only the few points of
each span nearest their limits, re-chosen at every check of the exact objective on the dense grid (a limit's
maximum within a span moves little over a few steps). The whole solve (start, Adam in
``lax.scan`` chunks inside a ``lax.while_loop`` until converged, exact final time-scaling) is one jitted
function over the batch: ``batch_size`` formations ``vmap``-ed at a time, each slot taking the next formation
as soon as its own has converged (:func:`_solve_pool`); with several devices, each works through its share of
the batch (``shard_map``). One formation runs as a batch of one, through the same compiled code.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam import _spline
from jaxbeam._compile import batch_jit, device_array, grouped
from jaxbeam._devices import shard_map, spread
from jaxbeam._phase_plane import best_start, planned_breaks
from jaxbeam._status import Status
from jaxbeam._time_scaling import Gains, local_violation, log_slowdowns, recheck_per_span
from jaxbeam.limits import TracedLimits


def log_scaled_duration(c, gains, local, limits, length, temperature):
    """log(T(c)·k_τ(c)), smoothed max k_τ (≥ the exact k; equal as τ → 0); ``gains``: a
    :class:`~jaxbeam._time_scaling.Gains`."""
    duration, logs = log_slowdowns(c, gains, local, limits, length)
    return jnp.log(duration) + temperature * jax.nn.logsumexp(logs / temperature)


T_END = 2e-4  # final log-sum-exp temperature


def dense_points(points_per_span) -> int:
    """Points a span of the grid on which the solve checks the exact objective and time-scales at the end:
    ``points_per_span``, at least 10."""
    return max(10, int(points_per_span))


def _top_points(x, m):
    """Indices (spans, m) of each row's m largest entries of ``x`` (spans, pps): m masked argmaxes, about 6×
    faster than ``lax.top_k`` on XLA CPU for these short rows (18 against 112 µs at 200 × 10)."""
    picks = []
    for _ in range(m):
        i = jnp.argmax(x, 1)
        picks.append(i)
        x = jnp.where(jnp.arange(x.shape[1]) == i[:, None], -jnp.inf, x)
    return jnp.stack(picks, 1)


def _cosine(x):
    return 0.05 + 0.95 * 0.5 * (1 + jnp.cos(jnp.pi * jnp.minimum(x, 1.0)))


class _Start(NamedTuple):
    """One formation's fixed data in the solve: the table's :class:`~jaxbeam._time_scaling.Gains`, the dense
    span-local grid, Adam's per-coefficient step scale, the start c0 (M,), its exact objective v0 and its
    per-point log slow-downs (spans·pps,)."""

    gains: Gains
    dense: _spline.LocalBasis
    precondition: jax.Array
    c0: jax.Array
    v0: jax.Array
    logs0: jax.Array


class _Iterate(NamedTuple):
    """One formation's solve between checks: c, Adam's state, steps taken, the best iterate so far, the best
    values of the last ``patience`` checks (oldest first), the last check's log slow-downs, converged."""

    c: jax.Array
    opt_state: tuple
    n: jax.Array
    best: jax.Array
    history: jax.Array
    logs: jax.Array
    done: jax.Array


class _Adam(NamedTuple):
    """The pieces of one formation's solve (:func:`_adam`): ``setup``, ``init``, ``chunk``, ``going`` and
    ``finish``, each for one formation (vmapped by :func:`_solve_pool`)."""

    setup: object
    init: object
    chunk: object
    going: object
    finish: object


def _adam(length, lr, t_start, t_end, tol, max_steps, *, active, patience, pps, limits, anneal, chunk):
    """One formation's solve, in pieces: from the best of the phase-plane plans (:func:`best_start`) on the
    spline's breaks, Adam in chunks of ``chunk`` steps, each followed by a check of the exact objective log(T·k)
    on the dense grid (``pps`` points a span), until over the last ``patience`` checks the best value improved
    by less than ``tol`` per 100 steps (or ``max_steps``). The temperature anneals geometrically from
    ``t_start`` to ``t_end`` over ``anneal`` steps while the learning rate follows a cosine from lr to lr/20,
    where both then stay. Between checks the gradient sees only each span's ``active`` dense points that were
    nearest their limits at the last check (every point when ``active`` ≥ the grid's). ``finish`` time-scales
    the best iterate exactly on the dense grid and the final re-check's."""
    grad = jax.grad(log_scaled_duration)
    opt = optax.chain(optax.scale_by_adam(), optax.scale_by_schedule(lambda n: -lr * _cosine(n / anneal)))
    window = chunk * patience  # steps over which the best must improve by tol per 100 steps

    def exact(gains, dense, c):
        duration, logs = log_slowdowns(c, gains, dense, limits, length)
        return jnp.log(duration) + jnp.max(logs), logs

    def setup(table, breaks, polynomials, plans):
        gains = Gains.of(table, limits.max_jerk is not None)
        dense = _spline.local_basis(breaks, pps, polynomials)
        c0 = best_start(table, gains, limits, breaks, dense, length, plans)
        v0, logs0 = exact(gains, dense, c0)
        # Adam moves every coefficient alike, but on a short span a coefficient's step moves the acceleration
        # ~1/width more: steps in proportion to each function's support (all 1 on uniform breaks)
        return _Start(gains, dense, dense.w / jnp.mean(dense.w), c0, v0, logs0)

    def init(start):
        zero, history = jnp.asarray(0, jnp.int32), jnp.full(patience + 1, start.v0)
        return _Iterate(start.c0, opt.init(start.c0), zero, start.c0, history, start.logs0, jnp.asarray(False))

    def nearest(dense, logs):
        if active >= dense.pps:
            return dense
        return dense.select(_top_points(logs.reshape(dense.spans, dense.pps), active))

    def run_chunk(start, state):
        points = nearest(start.dense, state.logs)

        def step(carry, n):
            c, opt_state = carry
            temperature = jnp.maximum(t_end, t_start * (t_end / t_start) ** (n / anneal))
            g = grad(c, start.gains, points, limits, length, temperature)
            updates, opt_state = opt.update(g, opt_state, c)
            c = optax.projections.projection_non_negative(optax.apply_updates(c, updates * start.precondition))
            return (c / jnp.mean(c), opt_state), None

        (c, opt_state), _ = jax.lax.scan(step, (state.c, state.opt_state), state.n + jnp.arange(chunk))
        value, logs = exact(start.gains, start.dense, c)
        best_value = state.history[-1]
        best = jnp.where(value < best_value, c, state.best)
        history = jnp.append(state.history[1:], jnp.minimum(value, best_value))
        n = state.n + chunk
        done = (n >= anneal + window) & (history[0] - history[-1] < tol * window / 100)
        return _Iterate(c, opt_state, n, best, history, logs, done)

    def going(state):
        return (~state.done) & (state.n < max_steps)

    def finish(start, breaks, polynomials, c):
        gains, dense = start.gains, start.dense
        duration, logs = log_slowdowns(c, gains, dense, limits, length)  # exact scaling on the dense grid
        log_k = jnp.max(logs)
        recheck = _spline.local_basis(breaks, recheck_per_span(dense.spans), polynomials)  # and the re-check's
        if recheck.pps != dense.pps:
            log_k = jnp.maximum(log_k, jnp.max(log_slowdowns(c, gains, recheck, limits, length)[1]))
        k = jnp.exp(log_k)
        c, duration = c / k, duration * k
        return c, duration, log_k, local_violation(c, gains, recheck, limits, length)

    return _Adam(setup, init, run_chunk, going, finish)


def _where(mask, new, old):
    """Per slot (S,) ``new`` where ``mask``, else ``old``: for every leaf of the (S, ...) pytrees."""
    return jax.tree.map(lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b), new, old)


def _solve_pool(solve: _Adam, slots: int, valid, tables, breaks, polynomials, plans):
    """The first ``valid`` (traced) of K formations (leading axis; the rest are padding, never solved) through
    ``slots`` vmapped solves: whenever a slot's formation stops (converged or ``max_steps``), the next formation
    takes the slot, so no slot waits for the slowest of a group (grouped in fours, the 256-formation benchmark had
    run 1.2× the steps it needed). Each formation runs the same steps as alone. Returns, per formation, c (K, M),
    T, log k, steps, converged and the re-check's largest excess."""
    count = breaks.shape[0]
    slots = min(slots, count)
    starts = jax.vmap(solve.setup)(tables, breaks, polynomials, plans)

    def assign(index):  # a slot's formation, or count (idle) once none is left
        return jnp.where(index < valid, index, count)

    def take(index):  # the starts of the slots' formations; an idle slot computes the last one's
        return jax.tree.map(lambda x: x[jnp.minimum(index, count - 1)], starts)

    index = assign(jnp.arange(slots))
    results = (jnp.zeros_like(starts.c0), jnp.zeros(count, jnp.int32), jnp.zeros(count, bool))  # best c, steps, done
    carry = (index, take(index), jax.vmap(solve.init)(take(index)), jnp.asarray(slots), results)

    def hand_over(carry, finished):  # finished slots store their formation's result and take the next one
        index, slot_starts, states, upcoming, (best, steps, done) = carry
        into = jnp.where(finished, index, count)  # count: dropped
        best = best.at[into].set(states.best, mode="drop")
        steps = steps.at[into].set(states.n, mode="drop")
        done = done.at[into].set(states.done, mode="drop")
        index = jnp.where(finished, assign(upcoming + jnp.cumsum(finished) - 1), index)
        fresh = take(index)
        slot_starts = _where(finished, fresh, slot_starts)
        states = _where(finished, jax.vmap(solve.init)(fresh), states)
        return index, slot_starts, states, upcoming + jnp.sum(finished), (best, steps, done)

    def body(carry):
        index, slot_starts, states, upcoming, results = carry
        running = (index < count) & jax.vmap(solve.going)(states)
        states = _where(running, jax.vmap(solve.chunk)(slot_starts, states), states)
        finished = (index < count) & ~jax.vmap(solve.going)(states)
        carry = (index, slot_starts, states, upcoming, results)
        return jax.lax.cond(jnp.any(finished), hand_over, lambda carry, _: carry, carry, finished)

    *_, (best, steps, done) = jax.lax.while_loop(lambda carry: jnp.any(carry[0] < count), body, carry)
    c, duration, log_k, violation = jax.vmap(solve.finish)(starts, breaks, polynomials, best)
    return c, duration, log_k, steps, done, violation


# formations a pool works through: at least POOL, and POOL_PER_SLOT a slot (a pool's starts are kept, ~0.5 MB a
# formation; the slots idle while a pool's last formations finish: 256 formations on 2 CPU devices solved in
# 2.55-2.63 s in pools of 8, 2.45-2.52 s of 32, 2.32-2.33 s of 128)
POOL, POOL_PER_SLOT = 128, 8

_STATIC = ("active", "patience", "pps", "anneal", "chunk", "batch_size", "mesh")  # max_steps is traced


def _solve_batch(tables, splines, scalars, limits, *, active, patience, pps, anneal, chunk, batch_size, mesh):
    """The batch in one compiled loop: pools of up to ``max(POOL, POOL_PER_SLOT · batch_size)`` formations one
    after another (``lax.map``; the last padded, its padding never solved), each worked through by ``batch_size``
    vmapped solves (:func:`_solve_pool`). With a ``mesh`` (several devices) each device works through its own
    slice of the batch (``shard_map``)."""

    def mapped(tables, splines, scalars, limits):
        solve = _adam(*scalars, limits=limits, active=active, patience=patience, pps=pps, anneal=anneal, chunk=chunk)
        count = splines[0].shape[0]
        pool = min(max(POOL, POOL_PER_SLOT * batch_size), count)
        pools = -(-count // pool)
        rows = jax.tree.map(
            lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pools * pool - count, 0)]), (tables, *splines)
        )
        rows = jax.tree.map(lambda x: x.reshape(pools, pool, *x.shape[1:]), rows)
        valid = jnp.minimum(pool, count - pool * jnp.arange(pools))
        out = jax.lax.map(lambda x: _solve_pool(solve, batch_size, x[0], *x[1]), (valid, rows))
        c, duration, log_k, steps, done, violation = jax.tree.map(
            lambda x: x.reshape(pools * pool, *x.shape[2:])[:count], out
        )
        return c, duration, log_k, steps, done, splines[0], violation

    if mesh is None:
        return mapped(tables, splines, scalars, limits)
    batch, whole = jax.sharding.PartitionSpec("batch"), jax.sharding.PartitionSpec()
    sharded = shard_map(mapped, mesh=mesh, in_specs=(batch, batch, whole, whole), out_specs=batch)
    return sharded(tables, splines, scalars, limits)


# one formation's loop compiles with QUICK_COMPILE, a batch's with XLA's defaults (jaxbeam._compile.batch_jit)
_solver = batch_jit(_solve_batch, persist=True, static_argnames=_STATIC)


def _check_options(opts):
    """Clear errors for option values that would hang or break the loop (chunk 0 never advances)."""
    integers = {"max_steps": 0, "anneal": 1, "chunk": 1, "batch_size": 1, "active_points": 1, "patience": 1}
    for key, low in integers.items():
        value = opts[key]
        if not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"options[{key!r}]={value!r} must be an integer >= {low}")
    for key in ("lr", "t_start", "t_end", "tol"):
        value = opts[key]
        if not isinstance(value, int | float | np.floating) or not np.isfinite(value) or value < 0:
            raise ValueError(f"options[{key!r}]={value!r} must be a finite number >= 0")
    if not 0 < opts["t_end"] <= opts["t_start"]:
        raise ValueError(f"options t_start={opts['t_start']!r}, t_end={opts['t_end']!r}: need 0 < t_end <= t_start")
    if opts["lr"] <= 0:
        raise ValueError(f"options['lr']={opts['lr']!r} must be > 0")


def resolve_options(options, limits, points_per_span, adaptive: bool = True) -> dict:
    """Every optax option, the given ``options`` over the defaults (per jerk / no jerk limit, and per uneven
    (``adaptive``) / even breaks), checked.

    ``max_steps`` (Adam steps at most), ``anneal`` (steps over which the temperature falls from ``t_start`` to
    ``t_end`` and the learning rate ``lr`` follows its cosine), ``chunk`` (steps between checks of the exact
    minimum time on the dense grid), ``active_points`` (of each span's dense points, how many the gradient sees
    between checks: those nearest their limits at the last check), ``patience`` (the solve stops once the best
    minimum time has improved by less than ``tol`` relative per 100 steps over the last ``patience`` checks),
    ``batch_size`` (formations vmapped at a time: slots, each of which takes the next formation once its own has
    converged). Unknown keys are an error naming the valid ones.
    """
    # without a jerk limit the phase-plane start is within 0.4-6% of the optimum (the spline rounds the profile's
    # corners): a short, gentle polish. The gradient sees each span's 4 of 10 points nearest their limits,
    # re-chosen every 5 steps, which costs 0.4x a step on all 10 and, measured on 2 tracks x 3 cases x 120/200
    # spans, stays within 0.16% of CasADi (all 10 points: 0.16%; 3 points: 0.22%; checks every 10 steps: 0.31%).
    # On adaptive breaks (start 0.3-2% above the optimum, which is itself within 0.05% of toppra) half the step:
    # lr 0.001 stays within 0.15% of CasADi on the default course's 6 limit cases at 200 spans (0.002: 0.3%),
    # in ~140 steps instead of ~70; uniform breaks keep 0.002.
    # A jerk limit (absent from the phase plane) needs a long anneal from a smoother objective on every point.
    # CPU: 4 formations vmapped at a time amortise the per-kernel overhead of these small arrays (measured
    # 6-25% faster than 1 across noisy runs); accelerators want wide vmaps
    batch_size = 4 if jax.default_backend() == "cpu" else 256
    defaults = dict(
        max_steps=4000, anneal=30, chunk=5, lr=0.001 if adaptive else 0.002, t_start=0.008, t_end=T_END, tol=1e-4
    )
    defaults.update(batch_size=batch_size)
    defaults.update(active_points=4, patience=4)
    if limits.max_jerk is not None:
        pps = dense_points(points_per_span)
        defaults.update(anneal=3000, chunk=100, lr=0.01, t_start=0.05, active_points=pps, patience=1)
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ValueError(f"options={unknown} are not optax options; choose from {sorted(defaults)}")
    opts = {**defaults, **options}
    _check_options(opts)
    return opts


@batch_jit(persist=True, static_argnames=("spans", "adaptive"))
def _placed(tables, limits, given, *, spans, adaptive):
    """Per formation the breaks (placed, or the ``given`` ones), their span polynomials and the phase-plane plans
    the solve starts from, (B, spans + 1), (B, spans, 4, 4) and (B, plans, stations): computed on the whole batch
    before it is spread over devices, so that a formation's spline never depends on how many devices share the
    batch (fused batched code rounds differently), and planned once (the adaptive breaks follow the first)."""

    def one(table, given):
        plans, breaks = planned_breaks(table, limits, spans, adaptive, given)
        return breaks, _spline.span_polynomials(breaks), plans

    return grouped(one)(tables, given)  # in groups that stay in cache


def solve(tables, spans, length, limits, opts, points_per_span, placement):
    """Batched solve on breaks placed by ``placement`` (``"adaptive"``, ``"uniform"``, or given breaks (spans + 1,)
    or (B, spans + 1)): returns (c (B, M), T (B,), statuses, messages, Adam steps (B,), breaks (B, spans + 1),
    the splines' largest limit excess on the re-check grid (B,)), statuses a tuple of
    :class:`~jaxbeam._status.Status`; ``opts`` from :func:`resolve_options`."""
    max_steps, tol = int(opts["max_steps"]), float(opts["tol"])
    batch = np.shape(tables.s)[0]
    given = _spline.uniform_breaks(spans) if isinstance(placement, str) else np.asarray(placement, float)
    given = device_array(np.broadcast_to(given, (batch, spans + 1)))
    adaptive = isinstance(placement, str) and placement == "adaptive"
    splines = _placed(tables, TracedLimits.of(limits), given, spans=int(spans), adaptive=adaptive)
    (tables, splines), mesh, count = spread((tables, splines))
    out = _solver(
        tables,
        splines,
        (
            *(device_array(float(x)) for x in (length, *(opts[k] for k in ("lr", "t_start", "t_end", "tol")))),
            device_array(max_steps, jnp.int32),
        ),
        TracedLimits.of(limits),
        active=int(opts["active_points"]),
        patience=int(opts["patience"]),
        pps=dense_points(points_per_span),
        anneal=int(opts["anneal"]),
        chunk=int(opts["chunk"]),
        batch_size=int(opts["batch_size"]),
        mesh=mesh,
    )
    c, duration, log_k, steps, done, breaks, violation = (np.asarray(x)[:count] for x in out)
    ok = np.isfinite(duration) & np.all(np.isfinite(c), axis=-1) & np.isfinite(np.asarray(log_k))
    ended = (Status.MAX_ITERATIONS, Status.CONVERGED)
    status = tuple(ended[bool(d)] if o else Status.FAILED for o, d in zip(ok, done, strict=True))

    def message(status, n):
        if status is Status.CONVERGED:
            return f"Adam converged in {n} steps (the minimum time improved by < {tol:g} relative per 100 steps)"
        if status is Status.MAX_ITERATIONS:
            return (
                f"Adam did not converge in options['max_steps']={max_steps} steps; the profile holds every limit "
                "after the exact time-scaling but may be slower than the optimum: raise options['max_steps']"
            )
        return f"the optax solve produced NaN/inf: {status.advice}"

    messages = tuple(message(st, int(n)) for st, n in zip(status, steps, strict=True))
    return c, duration, status, messages, steps, breaks, violation
