"""Time-optimal C2 speed profiles along a track under wheel limits, on two backends (CasADi/IPOPT and optax).

The problem (see :mod:`jaxbeam.path` for why it is posed in the path coordinate's gains g(s)): find the
duration T and a rest-to-rest C2 speed v(τ) = Σ c_k B_k(τ) (cubic B-spline in τ = t/T, see
:mod:`jaxbeam._spline`) that minimise T subject to

    T·(w·c) = L (the whole track),   c ≥ 0 (forward motion),
    |g(s)·v| ≤ max_rate,   |g'(s)·v² + g(s)·s̈| ≤ max_accel,   |g''·v³ + 3g'·v·s̈ + g·s⃛| ≤ max_jerk (optional)

at check points (CasADi: 1 per spline span, refined where a 10-per-span re-check finds an excess; optax: 10 per
span). ``backend="casadi"`` solves it with IPOPT; ``backend="optax"`` minimises the exactly time-scaled duration
with Adam from a phase-plane start, jit-compiled and mapped over a batch of formations. Both finish with an
exact time-scaling that makes every checked constraint hold, and return an :class:`OptimizeResult` whose
``profile`` :func:`jaxbeam.simulate` accepts. :func:`duration_gradient` gives d(T*)/d(geometry) by the
envelope theorem (multipliers × ∂constraints/∂geometry, by JAX AD through the path table).
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _spline
from jaxbeam.formation import Formation
from jaxbeam.limits import WheelLimits
from jaxbeam.path import PathTable, path_table
from jaxbeam.profile import Profile
from jaxbeam.track import Track

__all__ = [
    "OptimizeResult",
    "TrackingResult",
    "constraint_rows",
    "duration_gradient",
    "fixed_time",
    "stretch",
    "time_optimal",
]

_BACKENDS = ("casadi", "optax")


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """Outcome of :func:`time_optimal`. For a batch of B formations every array gains a leading B axis and
    ``status``/``message`` become tuples.

    Attributes:
        duration: minimum time T, s. status: ``"converged"``, ``"max_iterations"``, ``"limits_violated"`` or
            ``"failed"``. message: a plain sentence. t, s, speed: (N,) samples of the profile (s, m, m/s).
        profile: a :class:`~jaxbeam.profile.Profile` (batched for a batch). coeffs: spline coefficients c.
        multipliers: constraint multipliers (for :func:`duration_gradient`). max_violation: largest relative
            excess over a limit at the checked points after time-scaling (≤ 0 when all hold).
        backend, iterations, solve_time_s: bookkeeping; context: what :func:`duration_gradient` needs.
    """

    duration: object
    status: object
    message: object
    t: object
    s: object
    speed: object
    profile: Profile
    coeffs: object
    multipliers: object
    max_violation: object
    backend: str
    iterations: object
    solve_time_s: float
    context: dict = dataclasses.field(repr=False, default_factory=dict)

    @property
    def success(self):
        ok = (
            np.asarray(self.status == "converged")
            if isinstance(self.status, str)
            else np.array([s == "converged" for s in self.status])
        )
        return bool(ok) if ok.ndim == 0 else ok


def constraint_rows(c, duration, table: PathTable, basis: _spline.SplineBasis, limits: WheelLimits):
    """Normalised limit rows h ≤ 0 (JAX): ±rate/max_rate − 1, ±accel/max_accel − 1[, ±jerk/max_jerk − 1].

    Args:
        c: free spline coefficients (M,), m/s. duration: T, s. table: the formation's path table.

    Returns:
        Array (P·n·2·k·2,) ordered (kind, point, robot, wheel, sign).
    """

    def times(name):  # dense products: one GEMM when vmapped over formations (gathers/scatters are slow)
        return basis.device[name] @ c

    s = duration * times("S")
    v = times("B0")
    a = times("B1") / duration
    g, dg, ddg = table.at(s)
    v3, a3 = v[:, None, None], a[:, None, None]
    rows = [g * v3 / limits.max_rate, (dg * v3**2 + g * a3) / limits.max_accel]
    if limits.max_jerk is not None:
        j3 = (times("B2") / duration**2)[:, None, None]
        rows.append((ddg * v3**3 + 3 * dg * v3 * a3 + g * j3) / limits.max_jerk)
    x = jnp.stack(rows)
    return jnp.stack([x - 1.0, -x - 1.0], -1).reshape(-1)


def _time_scale(c, duration, table, basis, limits):
    """Slows a profile by the least factor k ≥ 1 that makes every checked limit hold (v/k, a/k², j/k³)."""
    h = np.asarray(constraint_rows(jnp.asarray(c), duration, table, basis, limits)) + 1.0
    kinds = h.reshape(3 if limits.max_jerk is not None else 2, -1)
    ratios = [np.max(kinds[i]) ** (1.0 / (i + 1)) for i in range(kinds.shape[0])]
    k = max(1.0, *ratios)
    return c / k, duration * k, k


def _initial_guess(table, basis, length, limits):
    """A feasible start: the phase-plane profile on the spline (see :mod:`jaxbeam._optax_backend`), slowed by
    the least factor that makes every checked limit hold."""
    from jaxbeam._optax_backend import TracedLimits

    c = np.asarray(_phase_plane(table, TracedLimits.of(limits), float(table.s[-1]), basis.spans), float)
    c, duration, _ = _time_scale(c, length / float(basis.w @ c), table, basis, limits)
    return c, duration


@partial(jax.jit, static_argnames=("spans",))
def _phase_plane(table, limits, length, spans):
    from jaxbeam._optax_backend import Gains, best_start

    return best_start(
        table, Gains.of(table, limits.max_jerk is not None), limits, _spline.local_basis(spans, 10), length
    )


def _sample(basis, c, duration, n=None):
    prof = _spline.to_profile(basis.spans, c, duration)
    t = np.linspace(0, duration, n or 4 * basis.spans + 1)
    s, v, _ = prof.at(jnp.asarray(t))
    return prof, t, np.asarray(s), np.asarray(v)


def _validate(track, limits, backend, intervals):
    if not isinstance(track, Track):
        raise ValueError(f"track={track!r} must be a jaxbeam Track (see jaxbeam.corner_track)")
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={limits!r} must be a jaxbeam.WheelLimits")
    if backend not in _BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown; choose one of {_BACKENDS}")
    if int(intervals) != intervals or intervals < 6:
        raise ValueError(f"intervals={intervals!r} must be an integer >= 6")


def time_optimal(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    backend: str = "casadi",
    *,
    intervals: int = 200,
    points_per_span: int | None = None,
    table_points: int = 2001,
    beta_f0=None,
    options: dict | None = None,
    progress=None,
) -> OptimizeResult:
    """The fastest rest-to-rest C2 profile along ``track`` whose wheel rates respect ``limits``.

    Args:
        formation: one formation, or (``backend="optax"`` only) a batch with leading axis B.
        track: the exact path of M. limits: :class:`~jaxbeam.limits.WheelLimits`.
        backend: ``"casadi"`` (IPOPT) or ``"optax"`` (exact time-scaling penalty + Adam, batched with ``lax.map``).
        intervals: spline spans (the optimisation grid). points_per_span: limit check points per span in the
            solve (default 1 for CasADi, which then adds points where a 10-per-span re-check finds a limit
            exceeded; for optax the dense grid, at least 10, checked every few steps and exactly time-scaled on
            at the end, of which the gradient sees each span's ``active_points`` nearest their limits); the
            final time-scaling re-checks on 10 points per span.
        table_points: stations of the path table g(s). beta_f0: initial junction angles (default 0).
        options: backend options (casadi: ``ipopt`` dict, ``max_iter``, ``refine`` rounds, ``refine_tol``;
            optax: ``max_steps``, ``anneal``, ``chunk``, ``lr``, ``t_start``, ``t_end``, ``tol``,
            ``active_points``, ``patience``, ``batch_size``, see ``_optax_backend.solve``; unknown keys are an
            error).
        progress: optional callable(str) for stage messages.

    Returns:
        :class:`OptimizeResult`; ``status``/``message`` say plainly when the solver did not converge.
    """
    _validate(track, limits, backend, intervals)
    say = progress or (lambda msg: None)
    batched = jnp.ndim(formation.beam_length) == 1
    if batched and backend != "optax":
        raise ValueError("a batch of formations needs backend='optax' (CasADi solves one formation at a time)")
    if points_per_span is None:
        points_per_span = 1 if backend == "casadi" else 10
    if int(points_per_span) != points_per_span or points_per_span < 1:
        raise ValueError(f"points_per_span={points_per_span!r} must be a positive integer")
    basis = _spline.basis(int(intervals), int(points_per_span))
    length = float(track.length)
    say("building the path table g(s) by autodiff")
    table = path_table(formation, track, points=table_points, beta_f0=beta_f0)
    jax.block_until_ready(table)  # dispatch is asynchronous: keep the table's cost out of solve_time_s
    context = dict(
        formation=formation,
        track=track,
        limits=limits,
        basis=basis,
        table_points=table_points,
        beta_f0=beta_f0,
        options=dict(options or {}),
    )
    t0 = time.perf_counter()
    if backend == "casadi":
        from jaxbeam._casadi_backend import check_options, solve

        check_options(options or {})  # before the start's compile, not after
        c0, d0 = _initial_guess(table, basis, length, limits)
        say("solving the NLP with IPOPT")
        c, duration, lam, iters, status, message, basis = solve(table, basis, length, limits, c0, d0, options or {})
        context["basis"] = basis  # the refined check points, which the multipliers belong to
        elapsed = time.perf_counter() - t0
        say("time-scaling and re-checking the limits")
        return _finish_casadi(table, basis, limits, c, duration, lam, iters, status, message, elapsed, context)
    from jaxbeam._optax_backend import solve

    say("solving the time-scaling penalty with optax (Adam)")
    tables = table if batched else jax.tree.map(lambda x: x[None], table)
    c, duration, status, message, iters = solve(tables, basis.spans, length, limits, options or {}, points_per_span)
    context["points_per_span"] = int(points_per_span)
    prof = _spline.to_profile(basis.spans, c, duration)
    viol = np.asarray(_dense_violation(jnp.asarray(c), jnp.asarray(duration), tables, basis.spans, limits))
    t, s, v = _samples(prof, duration, 4 * basis.spans + 1)
    elapsed = time.perf_counter() - t0
    if batched:
        return OptimizeResult(duration, status, message, t, s, v, prof, c, None, viol, "optax", iters, elapsed, context)
    one = jax.tree.map(lambda x: x[0], prof)
    fields = (float(duration[0]), status[0], message[0], t[0], s[0], v[0], one, c[0], None, float(viol[0]))
    return OptimizeResult(*fields, "optax", int(iters[0]), elapsed, context)


@jax.jit
def _profile_samples(prof, t):
    return jax.vmap(lambda p, ti: p.at(ti)[:2])(prof, t)


def _samples(prof, duration, n):
    """(t, s, ṡ) at n uniform times per profile, batched (B, n)."""
    t = np.linspace(0.0, 1.0, n)[None, :] * np.asarray(duration)[:, None]
    s, v = _profile_samples(prof, jnp.asarray(t))
    return t, np.asarray(s), np.asarray(v)


def _dense_violation(c, duration, tables, spans, limits):
    """Largest relative limit excess on 10 points per span (plus τ = 1) of each profile, (B,) — an independent
    re-check by :func:`constraint_rows` of the optax backend's own time-scaling."""
    from jaxbeam._optax_backend import TracedLimits

    return _dense_violation_jit(c, duration, tables, _spline.basis(spans, 10), TracedLimits.of(limits))


@partial(jax.jit, static_argnames=("dense",))
def _dense_violation_jit(c, duration, tables, dense, limits):
    return jax.vmap(lambda ci, di, tab: jnp.max(constraint_rows(ci, di, tab, dense, limits)))(c, duration, tables)


def _finish_casadi(table, basis, limits, c, duration, lam, iters, status, message, elapsed, context):
    dense = _spline.basis(basis.spans, 10)
    c, duration, k = _time_scale(np.maximum(np.asarray(c, float), 0.0), float(duration), table, basis, limits)
    c, duration, k_dense = _time_scale(c, duration, table, dense, limits)  # between the solver's check points too
    viol = float(np.max(np.asarray(constraint_rows(jnp.asarray(c), duration, table, dense, limits))))
    slowed = k * k_dense
    if status == "converged" and slowed > 1.01:
        status = "limits_violated"
        message = (
            f"the solver's profile exceeded a limit (between its check points: raise options['refine']); "
            f"slowed by {100 * (slowed - 1):.1f}% to hold every limit"
        )
    prof, t, s, v = _sample(basis, c, duration)
    return OptimizeResult(duration, status, message, t, s, v, prof, c, lam, viol, "casadi", iters, elapsed, context)


def duration_gradient(result: OptimizeResult) -> Formation:
    """d(minimum time)/d(geometry) of a single-formation result, as a :class:`Formation` of partials (s/m).

    By the envelope theorem dT*/dθ = Σ_i λ_i ∂h_i/∂θ at the optimum, with θ entering through the path table
    (differentiated by JAX through the rollout that builds it).
    """
    ctx = result.context
    if np.ndim(result.duration) != 0:
        raise ValueError("duration_gradient takes a single-formation result")
    basis, limits = ctx["basis"], ctx["limits"]
    c, duration = jnp.asarray(result.coeffs), float(result.duration)

    def table(f):
        return path_table(f, ctx["track"], points=ctx["table_points"], beta_f0=ctx["beta_f0"])

    if result.backend == "optax":  # unconstrained min of T·k_τ: dT*/dθ = T*·∂ log k_τ/∂θ at the optimum
        from jaxbeam._optax_backend import T_END, Gains, dense_basis, log_scaled_duration

        length = float(ctx["track"].length)
        t_end = float(ctx.get("options", {}).get("t_end", T_END))
        local = dense_basis(basis.spans, ctx["points_per_span"])  # the grid the solve's objective was checked on
        jerk = limits.max_jerk is not None

        def objective(f):
            return log_scaled_duration(c / jnp.mean(c), Gains.of(table(f), jerk), local, limits, length, t_end)

        grad = jax.grad(objective)
        return jax.tree.map(lambda g: g * duration, grad(ctx["formation"]))
    lam = jnp.asarray(result.multipliers)
    return jax.grad(lambda f: lam @ constraint_rows(c, duration, table(f), basis, limits))(ctx["formation"])


def stretch(result: OptimizeResult, duration: float) -> Profile:
    """The time-optimal profile slowed to exactly ``duration`` (every limit then holds with margin).

    Raises:
        ValueError: ``duration`` below the minimum time (the message states the minimum).
    """
    from jaxbeam._checks import positive

    duration = positive("duration", duration, "a duration in seconds")
    t_min = float(result.duration)
    if duration < t_min * (1 - 1e-12):
        raise ValueError(
            f"duration={duration:g} s is below the minimum time {t_min:.4f} s for these limits; "
            "use fixed_time() to track the path as closely as the limits allow instead"
        )
    c = np.asarray(result.coeffs) * t_min / duration
    return _spline.to_profile(result.context["basis"].spans, c, duration)


def design(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    field: str = "hitch_offset",
    *,
    bounds: tuple[float, float],
    steps: int = 8,
    backend: str = "casadi",
    intervals: int = 150,
    step_size: float = 0.02,
):
    """Picks the value of one scalar geometry ``field`` in ``bounds`` that minimises the minimum time, by
    projected gradient descent on :func:`duration_gradient` with step halving when the time does not drop.
    Other fields (``attach`` included) are kept as given.

    Returns:
        ``(best_formation, history)`` where history lists ``(value, duration, gradient)`` per evaluation.
    """
    if field not in ("beam_length", "half_track", "hitch_offset", "wheel_radius"):
        raise ValueError(f"field={field!r} must be one of beam_length, half_track, hitch_offset, wheel_radius")
    lo, hi = (float(b) for b in bounds)
    if not lo < hi:
        raise ValueError(f"bounds={bounds!r} must be (low, high) with low < high")

    def evaluate(value):
        f = dataclasses.replace(formation, **{field: value})
        res = time_optimal(f, track, limits, backend=backend, intervals=intervals)
        return f, float(res.duration), float(getattr(duration_gradient(res), field))

    value = float(np.clip(float(getattr(formation, field)), lo, hi))
    best = evaluate(value)
    history = [(value, best[1], best[2])]
    step = step_size * (hi - lo)
    for _ in range(int(steps)):
        trial = float(np.clip(value - step * np.sign(best[2]), lo, hi))
        if trial == value:
            break
        candidate = evaluate(trial)
        history.append((trial, candidate[1], candidate[2]))
        if candidate[1] < best[1]:
            value, best = trial, candidate
        else:
            step /= 2
    return best[0], history


from jaxbeam.tracking import TrackingResult, fixed_time  # noqa: E402  (public here; defined beside its model)
