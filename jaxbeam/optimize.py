"""Time-optimal C2 speed profiles along a track under wheel limits, on two backends (CasADi/IPOPT and optax).

The problem (see :mod:`jaxbeam.path` for why it is posed in the path coordinate's gains g(s)): find the
duration T and a rest-to-rest C2 speed v(τ) = Σ c_k B_k(τ) (cubic B-spline in τ = t/T, see
:mod:`jaxbeam._spline`) that minimise T subject to

    T·(w·c) = L (the whole track),   c ≥ 0 (forward motion),
    |g(s)·v| ≤ max_rate,   |g'(s)·v² + g(s)·s̈| ≤ max_accel,   |g''·v³ + 3g'·v·s̈ + g·s⃛| ≤ max_jerk (optional)
    v ≤ max_speed (optional: the path speed of M)

(the chain rule of :mod:`jaxbeam._time_scaling`) at check points (CasADi: 2 per spline span on uneven breaks, 1
on even ones, refined where a re-check (10 a span, at least 2000 points) finds an excess; optax: 10 per span), on
breaks placed where the limits switch (:func:`jaxbeam._phase_plane.adaptive_breaks`). ``backend="casadi"`` solves
it with IPOPT; ``backend="optax"`` minimises the exactly time-scaled duration with Adam from a phase-plane start
(:mod:`jaxbeam._phase_plane`), jit-compiled and mapped over a batch of formations. Both finish with an exact
time-scaling that makes every checked constraint hold, and return an :class:`OptimizeResult` whose ``profile``
:func:`jaxbeam.simulate` accepts and whose ``problem`` says what was solved. :func:`duration_gradient` gives
d(T*)/d(geometry) by the envelope theorem (multipliers × ∂constraints/∂geometry, by JAX AD through the path
table); :func:`fixed_time` tracks the track in a duration below the minimum (:mod:`jaxbeam.tracking`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _casadi_backend, _optax_backend, _spline, manoeuvre, tracking
from jaxbeam._checks import positive
from jaxbeam._compile import batch_jit, device_array, host_rows, on_host
from jaxbeam._phase_plane import adapts, casadi_start, initial_guess
from jaxbeam._status import Status
from jaxbeam._time_scaling import (
    constraint_rows,
    point_violations,
    profile_violation,
    recheck_basis,
    time_scale,
    weighted_rows,
)
from jaxbeam.formation import Formation
from jaxbeam.geometry import Corridor, Footprint, hallway
from jaxbeam.limits import TOLERANCE, WheelLimits
from jaxbeam.manoeuvre import CorridorResult, NarrowestResult
from jaxbeam.motion import PathMotion
from jaxbeam.path import PathTable, path_table
from jaxbeam.profile import Profile
from jaxbeam.track import Track, track_from_waypoints
from jaxbeam.tracking import TrackingResult

__all__ = [
    "BACKENDS",
    "STAGES",
    "CorridorResult",
    "NarrowestResult",
    "OptimizeResult",
    "Status",
    "TimeOptimalProblem",
    "TrackingResult",
    "constraint_rows",
    "design",
    "duration_gradient",
    "fixed_time",
    "narrowest_corridor",
    "stretch",
    "through_corridor",
    "time_optimal",
]

BACKENDS = ("casadi", "optax")
KNOT_PLACEMENTS = ("adaptive", "uniform")
STAGES = ("path table g(s)", "solve", "time-scaling and dense re-check")
"""The stages of :func:`time_optimal`: ``progress(done, len(STAGES))`` is called as each ends (so a CLI prints
``STAGES[done - 1]``)."""


@dataclasses.dataclass(frozen=True, eq=False)
class TimeOptimalProblem:
    """What a :func:`time_optimal` result was solved for: enough to rebuild its path table and check points.

    Attributes:
        formation: the formation (a batch, leading axis B, for a batched result). track, limits: as given.
        spans: spline spans. points_per_span: check points a span in the solve. table_points, beta_f0: of the
            path table. check_tau: (P,) τ of the CasADi check points the multipliers belong to (refined by the
            solve; ``None`` for optax). t_end: the final log-sum-exp temperature of the optax objective (``None``
            for CasADi). knot_placement: ``"adaptive"``, ``"uniform"`` or ``"given"``. breaks: (spans + 1,) the spline's
            breaks in τ = t/T that the coefficients belong to ((B, spans + 1) for a batch).
    """

    formation: Formation
    track: Track
    limits: WheelLimits
    spans: int
    points_per_span: int
    table_points: int
    beta_f0: object = None
    check_tau: np.ndarray | None = None
    t_end: float | None = None
    knot_placement: str = "adaptive"
    breaks: np.ndarray | None = None

    def table(self, formation: Formation | None = None) -> PathTable:
        """The path table of ``formation`` (default: the problem's) on this track (differentiable in it), with g''
        only under a jerk limit (NaN without one: :func:`~jaxbeam.path.path_table`'s ``jerk=False``, whose rollout
        compiles in about half the time)."""
        f = self.formation if formation is None else formation
        jerk = self.limits.max_jerk is not None
        return path_table(f, self.track, points=self.table_points, beta_f0=self.beta_f0, jerk=jerk)


@dataclasses.dataclass(frozen=True, eq=False)
class OptimizeResult:
    """Outcome of :func:`time_optimal`. For a batch of B formations every array gains a leading B axis and
    ``status``/``message`` become tuples.

    Attributes:
        duration: minimum time T, s. status: a :class:`~jaxbeam._status.Status` (``status.advice`` says what to
            do). message: a plain sentence, with what to change when the solve did not converge. t, s, speed:
            (N,) samples of the profile (s, m, m/s). profile: a :class:`~jaxbeam.profile.Profile` (batched for a
            batch). coeffs: spline coefficients c (M,). multipliers: CasADi's constraint multipliers in
            :func:`constraint_rows` order on ``problem.check_tau`` (``None`` for optax). max_violation: largest
            relative excess over a limit (the path-speed limit included) after time-scaling, on the re-check grid
            (10 points a span, at least 2000 in all), of the spline and of the returned ``profile`` as stored, in
            its own dtype (≤ 0 when all hold; a float32 result is re-checked in float32). ``limits_hold`` says
            whether it is within round-off (0.1%). backend,
            iterations, solve_time_s: bookkeeping. problem: the :class:`TimeOptimalProblem` solved.
    """

    duration: float | np.ndarray
    status: Status | tuple[Status, ...]
    message: str | tuple[str, ...]
    t: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    profile: Profile
    coeffs: np.ndarray
    multipliers: np.ndarray | None
    max_violation: float | np.ndarray
    backend: str
    iterations: int | np.ndarray
    solve_time_s: float
    problem: TimeOptimalProblem = dataclasses.field(repr=False)

    @property
    def limits_hold(self) -> bool | np.ndarray:
        """True where the returned profile keeps every limit (``max_violation`` ≤ 0.1%), whatever the solver's
        status: a profile stopped at an iteration cap but time-scaled onto the limits still holds them."""
        held = np.asarray(self.max_violation) <= TOLERANCE  # NaN: False
        return held if held.ndim else bool(held)

    @property
    def success(self) -> bool | np.ndarray:
        """True where the solver converged (an array for a batch)."""
        if isinstance(self.status, Status):
            return self.status is Status.CONVERGED
        return np.array([s is Status.CONVERGED for s in self.status])


def _spans(spans, intervals, default):
    """``spans``, or the deprecated ``intervals`` alias (a DeprecationWarning; both given is an error)."""
    if intervals is not None:
        if spans is not None:
            raise ValueError(f"spans={spans!r} and intervals={intervals!r} both given: give spans only (its new name)")
        warnings.warn("intervals= is deprecated; use spans= (the same number)", DeprecationWarning, stacklevel=3)
        spans = intervals
    spans = default if spans is None else spans
    if not isinstance(spans, int | np.integer) or spans < 6:
        raise ValueError(f"spans={spans!r} must be an integer >= 6 (spline spans of the optimisation grid)")
    return int(spans)


def _knot_placement(knot_placement):
    """``(label, given breaks or None)``: ``"adaptive"``/``"uniform"``, or ``"given"`` and the breaks (spans + 1,)
    or (B, spans + 1), each row strictly increasing from 0 to 1."""
    if isinstance(knot_placement, str):
        if knot_placement not in KNOT_PLACEMENTS:
            raise ValueError(
                f"knot_placement={knot_placement!r} is unknown; choose one of {KNOT_PLACEMENTS} or give breaks"
            )
        return knot_placement, None
    try:
        given = np.asarray(knot_placement, float)
        rows = [_spline.as_breaks(row) for row in given.reshape(-1, given.shape[-1])] if given.ndim in (1, 2) else []
    except (TypeError, ValueError, IndexError):
        rows = []
    if not rows:
        raise ValueError(
            f"knot_placement={knot_placement!r:.80} must be 'adaptive', 'uniform' or breaks: (spans + 1,) strictly "
            "increasing values from 0 to 1 (e.g. an earlier result's problem.breaks), at least 6 spans"
        )
    return "given", given


CACHED_TABLES = 8  # path tables kept for later calls (~100 kB each for two robots)
_TABLES: OrderedDict = OrderedDict()  # least recently used first


def _table_of(problem) -> PathTable:
    """``problem.table()``, kept for later calls with the same formation, track, start angles, stations and
    jerk flag: the table does not depend on the limit values or the spans, so a sweep over limits or spans, or a
    repeated solve, computes it once (its rollout is ~60 ms at 2 001 stations on a 2-core CPU). Keyed by the
    values of those arrays (concrete at this top-level call), their shapes and dtypes, and the float precision."""
    inputs = (problem.formation, problem.track, problem.beta_f0)
    leaves, structure = jax.tree.flatten(inputs)
    values = tuple((np.asarray(x).tobytes(), np.shape(x), np.asarray(x).dtype.str) for x in leaves)
    jerk = problem.limits.max_jerk is not None
    key = (structure, values, problem.table_points, jerk, bool(jax.config.jax_enable_x64))
    if key in _TABLES:
        _TABLES.move_to_end(key)
        return _TABLES[key]
    table = _TABLES[key] = problem.table()
    if len(_TABLES) > CACHED_TABLES:
        _TABLES.popitem(last=False)
    return table


def _placement_of(problem):
    return problem.breaks if problem.knot_placement == "given" else problem.knot_placement


def _check_progress(progress):
    if progress is not None and not callable(progress):
        raise ValueError(f"progress={progress!r} must be None or a callable progress(done, total)")
    return progress or (lambda done, total: None)


def _validate(formation, track, limits, backend, options):
    if not isinstance(formation, Formation):
        raise ValueError(f"formation={formation!r} must be a jaxbeam.Formation (or a batch from jaxbeam.stack)")
    if not isinstance(track, Track):
        raise ValueError(f"track={track!r} must be a jaxbeam Track (see jaxbeam.corner_track)")
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={limits!r} must be a jaxbeam.WheelLimits")
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown; choose one of {BACKENDS}")
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"options={options!r} must be a dict of {backend} options")


def time_optimal(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    backend: str = "casadi",
    *,
    spans: int | None = None,
    points_per_span: int | None = None,
    table_points: int = 2001,
    beta_f0=None,
    options: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    intervals: int | None = None,
    knot_placement="adaptive",
) -> OptimizeResult:
    """The fastest rest-to-rest C2 profile along ``track`` whose wheel rates respect ``limits``.

    Args:
        formation: one formation, or (``backend="optax"`` only) a batch with leading axis B.
        track: the exact path of M. limits: :class:`~jaxbeam.limits.WheelLimits`.
        backend: ``"casadi"`` (IPOPT) or ``"optax"`` (exact time-scaling penalty + Adam, batched: vmapped slots).
        spans: spline spans, the optimisation grid (default 200; ``intervals=`` is its deprecated old name).
        points_per_span: limit check points per span in the solve (CasADi: default 2 on adaptive breaks, 1 on
            uniform ones, to which it adds points where a 10-per-span re-check finds a limit exceeded; optax: the
            dense grid, at least 10, checked every few steps and exactly time-scaled on at the end, of which the
            gradient sees each span's ``active_points`` nearest their limits); the final time-scaling re-checks
            on 10 points per span (at least 2000 points in all).
        table_points: stations of the path table g(s). beta_f0: initial junction angles (n,) rad (default 0).
        options: backend options (casadi: ``ipopt`` dict, ``max_iter``, ``refine`` rounds, ``refine_tol``;
            optax: ``max_steps``, ``anneal``, ``chunk``, ``lr``, ``t_start``, ``t_end``, ``tol``,
            ``active_points``, ``patience``, ``batch_size``, see ``_optax_backend.resolve_options``; unknown keys
            are an error).
        progress: optional ``progress(done, total)``, called as each of the ``total = len(STAGES)`` stages ends.
        knot_placement: where the spline's spans lie in τ = t/T: ``"adaptive"`` (default; per formation, dense
            where the phase-plane profile's acceleration jumps, see :func:`jaxbeam._phase_plane.adaptive_breaks`:
            the C2 optimum then comes within 0.2% of toppra's non-C2 bound at 200 spans, against ~1% on uniform
            spans), ``"uniform"``, or given breaks (spans + 1,) from 0 to 1 (with optax also (B, spans + 1), one
            row a formation), e.g. an earlier result's ``problem.breaks``: held fixed, durations are then smooth
            in the formation (finite differences, design loops); ``spans`` defaults to their count.

    Returns:
        :class:`OptimizeResult`; ``status``/``message`` say plainly when the solver did not converge.

    Example:
        >>> import jaxbeam as jb
        >>> res = jb.optimize.time_optimal(jb.Formation(), jb.corner_track(), jb.WheelLimits(10.0, 20.0), spans=60)
        >>> res.status, round(float(res.duration), 1)  # doctest: +SKIP
        (<Status.CONVERGED: 'converged'>, 23.0)
    """
    placement, given = _knot_placement(knot_placement)
    spans = _spans(spans, intervals, 200 if given is None else given.shape[-1] - 1)
    _validate(formation, track, limits, backend, options)
    limits.require("max_accel", needed_by="time_optimal (without it the fastest profile jumps to full speed)")
    report = _check_progress(progress)
    options = dict(options or {})
    batched = jnp.ndim(formation.beam_length) == 1
    if batched and backend != "optax":
        raise ValueError("a batch of formations needs backend='optax' (CasADi solves one formation at a time)")
    count = np.shape(formation.beam_length)[0] if batched else 1
    if given is not None and given.ndim == 2 and given.shape[0] == 1:
        given = given[0]  # one row for every formation
    if given is not None and (given.shape[-1] != spans + 1 or (given.ndim == 2 and given.shape[0] != count)):
        raise ValueError(
            f"knot_placement: breaks of shape {given.shape} do not fit spans={spans} and {count} formation(s): give "
            "(spans + 1,) breaks for every formation, or (B, spans + 1), one row a formation of a batch (optax)"
        )
    # even breaks: asked for, given, or what adaptive placement gives under a jerk limit
    even = (
        placement == "uniform"
        or (given is not None and np.allclose(np.diff(given), 1 / spans))
        or (placement == "adaptive" and not adapts(limits))
    )
    if points_per_span is None:  # CasADi on uneven breaks: 2 a span left fewer points to add, in half the time
        points_per_span = (1 if even else 2) if backend == "casadi" else 10
    if not isinstance(points_per_span, int | np.integer) or points_per_span < 1:
        raise ValueError(f"points_per_span={points_per_span!r} must be a positive integer")
    if not isinstance(table_points, int | np.integer) or table_points < 3:
        raise ValueError(f"table_points={table_points!r} must be an integer >= 3 (stations of the path table)")
    if backend == "casadi":
        _casadi_backend.check_options(options)  # before the start's compile, not after
    else:
        options = _optax_backend.resolve_options(options, limits, points_per_span, adaptive=not even)
    problem = TimeOptimalProblem(formation, track, limits, spans, int(points_per_span), int(table_points), beta_f0)
    problem = dataclasses.replace(problem, knot_placement=placement, breaks=given)
    table = _table_of(problem)
    jax.block_until_ready(table)  # dispatch is asynchronous: keep the table's cost out of solve_time_s
    report(1, len(STAGES))
    solve = _solve_casadi if backend == "casadi" else _solve_optax
    return solve(problem, table, options, report)


def _solve_casadi(problem, table, options, report):
    t0 = time.perf_counter()
    length, limits = float(problem.track.length), problem.limits
    breaks, shape = casadi_start(table, limits, problem.spans, _placement_of(problem))
    basis = _spline.basis(breaks, problem.points_per_span)
    c0, d0 = initial_guess(table, basis, length, limits, shape)
    c, duration, lam, iters, status, message, basis = _casadi_backend.solve(
        table, basis, length, limits, c0, d0, options
    )
    elapsed = time.perf_counter() - t0
    report(2, len(STAGES))
    recheck = recheck_basis(breaks)
    union = np.union1d(basis.tau, recheck.tau)  # the refined points are re-check points: usually no new ones
    check = recheck if union.size == recheck.tau.size else _spline.basis_at(breaks, union)
    c, duration, slowed = time_scale(np.maximum(np.asarray(c, float), 0.0), float(duration), table, check, limits)
    viol = float(np.max(point_violations(c, duration, table, check, limits)))  # its own points and the re-check's
    if status is Status.CONVERGED and slowed > 1.01:
        status = Status.LIMITS_VIOLATED
        message = (
            f"IPOPT's profile exceeded a limit between its check points and was slowed by {100 * (slowed - 1):.1f}% "
            "to hold every limit: raise options['refine'] (refinement rounds) or spans for a faster profile"
        )
    problem = dataclasses.replace(problem, check_tau=basis.tau, breaks=breaks)  # what the multipliers belong to
    prof, t, s, v = _unbatch(*_profile_and_samples(breaks[None], c[None], np.array([duration])))
    viol = max(viol, profile_violation(prof, table, problem.limits))
    status, message = _in_dtype(status, message, viol, prof)
    report(3, len(STAGES))
    return OptimizeResult(duration, status, message, t, s, v, prof, c, lam, viol, "casadi", iters, elapsed, problem)


def _solve_optax(problem, table, opts, report):
    batched = jnp.ndim(problem.formation.beam_length) == 1
    spans, limits = problem.spans, problem.limits
    tables = table if batched else jax.tree.map(lambda x: device_array(np.asarray(x)[None]), table)  # no program
    t0 = time.perf_counter()
    c, duration, status, message, iters, breaks, viol = _optax_backend.solve(
        tables, spans, float(problem.track.length), limits, opts, problem.points_per_span, _placement_of(problem)
    )  # time-scaled exactly on its dense grid and the re-check's, inside the compiled solve
    report(2, len(STAGES))
    c, duration, breaks = np.array(c, float), np.array(duration, float), np.array(breaks, float)
    breaks[:, 0], breaks[:, -1] = 0.0, 1.0
    problem = dataclasses.replace(problem, t_end=float(opts["t_end"]), breaks=breaks if batched else breaks[0])
    prof, t, s, v = _profile_and_samples(breaks, c, duration)
    viol = np.maximum(np.asarray(viol, float), profile_violation(prof, tables, limits))
    checked = [_in_dtype(st, msg, x, prof) for st, msg, x in zip(status, message, viol, strict=True)]
    status, message = tuple(c_[0] for c_ in checked), tuple(c_[1] for c_ in checked)
    elapsed = time.perf_counter() - t0
    report(3, len(STAGES))
    if batched:
        return OptimizeResult(duration, status, message, t, s, v, prof, c, None, viol, "optax", iters, elapsed, problem)
    one = _unbatch(prof, t, s, v)
    fields = (float(duration[0]), status[0], message[0], *one[1:], one[0], c[0], None, float(viol[0]))
    return OptimizeResult(*fields, "optax", int(iters[0]), elapsed, problem)


def _sample(prof, t):
    return prof.at(t)[:2]


_profile_samples = batch_jit(jax.vmap(_sample))  # more than QUICK_BATCH profiles; fewer are sampled on the host


def _profile_and_samples(breaks, c, duration):
    """The batched profile of breaks (B, spans + 1), coefficients c (B, M) and durations (B,), and its (t, s, ṡ)
    at 4·spans + 1 uniform times each (B, N)."""
    prof = _spline.to_profile(breaks, c, duration)
    spans = np.shape(breaks)[-1] - 1
    t = np.linspace(0.0, 1.0, 4 * spans + 1)[None, :] * np.asarray(duration)[:, None]
    s, v = host_rows(_sample, (prof, t)) if on_host(t.shape[0], prof) else _profile_samples(prof, device_array(t))
    return prof, t, np.asarray(s), np.asarray(v)


def _in_dtype(status, message, violation, profile):
    """A converged status becomes LIMITS_VIOLATED when the returned profile, re-checked as stored in its own
    dtype, exceeds a limit (e.g. float32 round-off near rest); the message says by how much and what to do."""
    if status is Status.CONVERGED and not np.isfinite(violation):  # NaN or inf somewhere in the profile
        return Status.FAILED, f"the returned profile is not finite (NaN or inf values): {Status.FAILED.advice}"
    if status is Status.CONVERGED and violation > TOLERANCE:
        dtype = np.dtype(profile.knots.dtype).name
        return Status.LIMITS_VIOLATED, (
            f"the returned profile, evaluated in {dtype}, exceeds a limit by {100 * violation:.2f}%: "
            + ("enable float64 (jax.config.update('jax_enable_x64', True))" if dtype == "float32" else "raise spans")
        )
    return status, message


def _unbatch(*batched):
    """The first entry of each batched result; JAX arrays are cut by NumPy (a JAX slice compiles a program)."""

    def first(x):
        return device_array(np.asarray(x)[0]) if isinstance(x, jax.Array) else x[0]

    return tuple(jax.tree.map(first, b) for b in batched)


def _single(result: OptimizeResult, what: str):
    if not isinstance(result, OptimizeResult):
        raise ValueError(f"result={result!r} must be an OptimizeResult from time_optimal")
    if np.ndim(result.duration) != 0:
        raise ValueError(f"{what} takes a single-formation result; index the batch's formations one at a time")


def duration_gradient(result: OptimizeResult) -> Formation:
    """d(minimum time)/d(geometry) of a single-formation result, as a :class:`Formation` of partials (s/m).

    By the envelope theorem dT*/dθ = Σ_i λ_i ∂h_i/∂θ at the optimum, with CasADi's multipliers λ on its check
    points and θ entering through the path table: the derivative with respect to the table's gains, pulled back
    through the rollout that builds them by JAX AD (compiled once per track and limit kind, then shared by both
    backends and design loops). The derivative is taken on the result's breaks (held fixed). An optax result is
    first polished by IPOPT on its own breaks (one CasADi solve): the optax objective's softmax weights are
    multipliers only at an exact optimum of a vanishing temperature, and differentiated at Adam's approximate
    one they gave gradients off by 10-170% against finite differences.
    """
    _single(result, "duration_gradient")
    if result.backend == "optax":
        p = result.problem
        result = time_optimal(
            p.formation,
            p.track,
            p.limits,
            "casadi",
            spans=p.spans,
            table_points=p.table_points,
            beta_f0=p.beta_f0,
            knot_placement=p.breaks,
        )
        if result.status is not Status.CONVERGED:
            raise RuntimeError(
                f"duration_gradient polishes an optax result with IPOPT on its breaks, which ended {result.status}: "
                f"{result.message}. Solve with backend='casadi' and take the gradient of that result"
            )
    p = result.problem
    c, duration = jnp.asarray(result.coeffs), float(result.duration)
    jerk = p.limits.max_jerk is not None
    basis = _spline.basis_at(p.breaks, p.check_tau)
    ct = jax.grad(lambda table: weighted_rows(result.multipliers, c, duration, table, basis, p.limits))(p.table())
    # the stations s do not depend on the geometry: only the gains' cotangents are pulled back
    return _table_pullback(_TableSpec.of(p), 3 if jerk else 2)(p.formation, (ct.g, ct.dg, ct.ddg)[: 3 if jerk else 2])


@dataclasses.dataclass(frozen=True)
class _TableSpec:
    """What builds a path table besides the formation, hashed by content (a cache key)."""

    key: tuple
    track: Track = dataclasses.field(compare=False)
    table_points: int = dataclasses.field(compare=False)
    beta_f0: object = dataclasses.field(compare=False)

    @classmethod
    def of(cls, problem: TimeOptimalProblem) -> _TableSpec:
        def content(tree):
            leaves, treedef = jax.tree.flatten(tree)
            return treedef, tuple((np.shape(x), np.asarray(x).tobytes()) for x in leaves)

        key = (content(problem.track), problem.table_points, content(problem.beta_f0))
        return cls(key, problem.track, problem.table_points, problem.beta_f0)


@functools.lru_cache(maxsize=8)
def _table_pullback(spec: _TableSpec, kinds: int):
    """Jitted (formation, cotangents of the table's first ``kinds`` of g, g′, g″) → the formation's cotangent.
    Only the kinds a problem uses are differentiated (g″'s third-order jets would double the compile)."""

    def gains(formation):  # without a jerk limit the table's g'' is not needed, nor the rollout's jerks
        table = path_table(formation, spec.track, points=spec.table_points, beta_f0=spec.beta_f0, jerk=kinds == 3)
        return (table.g, table.dg, table.ddg)[:kinds]

    return jax.jit(lambda formation, cts: jax.vjp(gains, formation)[1](cts)[0])


def stretch(result: OptimizeResult, duration: float) -> Profile:
    """The time-optimal profile slowed to exactly ``duration`` (every limit then holds with margin).

    Raises:
        ValueError: ``duration`` below the minimum time (the message states the minimum).
    """
    _single(result, "stretch")
    duration = positive("duration", duration, "a duration in seconds")
    t_min = float(result.duration)
    if duration < t_min * (1 - 1e-12):
        raise ValueError(
            f"duration={duration:g} s is below the minimum time {t_min:.4f} s for these limits; "
            "use fixed_time() to track the path as closely as the limits allow instead"
        )
    c = np.asarray(result.coeffs) * t_min / duration
    return _spline.to_profile(result.problem.breaks, c, duration)


def fixed_time(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    duration: float,
    backend: str = "optax",
    *,
    spans: int = 24,
    n_steps: int = 200,
    options: dict | None = None,
) -> TrackingResult:
    """Commands the beam for a fixed ``duration``: exactly along the track when the limits allow it, else as close
    to it as they allow, ending at rest at the track's end (:func:`jaxbeam.tracking.fixed_time`, given the
    time-optimal profile of :func:`time_optimal` with ``backend="optax"`` on ``max(4·spans, 60)`` spans).

    Args:
        formation: one formation. track, limits: as for :func:`time_optimal`. duration: T, s (> 0).
        backend: of the tracking solve, ``"optax"`` (limits penalised) or ``"casadi"`` (limits hard in IPOPT).
        spans: B-spline spans of the commanded motion. n_steps: RK4 steps of the rollout. options: of the
            tracking backend (see :func:`jaxbeam.tracking.fixed_time`).
    """
    duration = positive("duration", duration, "a duration in seconds")
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown; choose one of {BACKENDS}")
    if not isinstance(spans, int | np.integer):
        raise ValueError(f"spans={spans!r} must be an integer (B-spline spans of the commanded motion)")
    best = time_optimal(formation, track, limits, "optax", spans=max(4 * int(spans), 60))
    return tracking.fixed_time(
        formation,
        track,
        limits,
        duration,
        optimal_profile=best.profile,
        backend=backend,
        spans=spans,
        n_steps=n_steps,
        options=options,
    )


def design(
    formation: Formation,
    track: Track,
    limits: WheelLimits,
    field: str = "hitch_offset",
    *,
    bounds: tuple[float, float],
    steps: int = 8,
    backend: str = "casadi",
    spans: int | None = None,
    step_size: float = 0.02,
    progress: Callable[[int, int], None] | None = None,
    intervals: int | None = None,
):
    """Picks the value of one scalar geometry ``field`` in ``bounds`` that minimises the minimum time, by
    projected gradient descent on :func:`duration_gradient` with step halving when the time does not drop.
    Other fields (``attach`` included) are kept as given. Each solve places its own adaptive breaks (the
    gradient holds them fixed), so the durations compared carry the placement's few hundredths of a percent.

    Args:
        field: ``beam_length``, ``half_track``, ``hitch_offset`` or ``wheel_radius``. bounds: (low, high), m.
        steps: descent steps (one time-optimal solve each, after the first). backend, spans: of each solve
            (default 150 spans; ``intervals=`` is the deprecated old name). step_size: first step as a fraction
            of the bounds' width. progress: optional ``progress(done, total)`` after each of the at most
            ``total = steps + 1`` solves.

    Returns:
        ``(best_formation, history)`` where history lists ``(value, duration, gradient)`` per evaluation.
    """
    spans = _spans(spans, intervals, 150)
    report = _check_progress(progress)
    if field not in ("beam_length", "half_track", "hitch_offset", "wheel_radius"):
        raise ValueError(f"field={field!r} must be one of beam_length, half_track, hitch_offset, wheel_radius")
    lo, hi = (float(b) for b in bounds)
    if not lo < hi:
        raise ValueError(f"bounds={bounds!r} must be (low, high) with low < high")
    if not isinstance(steps, int | np.integer) or steps < 0:
        raise ValueError(f"steps={steps!r} must be an integer >= 0")
    total = int(steps) + 1

    def evaluate(value):
        f = dataclasses.replace(formation, **{field: value})
        res = time_optimal(f, track, limits, backend, spans=spans)
        report(len(history) + 1, total)
        return f, float(res.duration), float(getattr(duration_gradient(res), field))

    history = []
    value = float(np.clip(float(getattr(formation, field)), lo, hi))
    best = evaluate(value)
    history.append((value, best[1], best[2]))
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
    if len(history) < total:
        report(total, total)  # stopped early at a bound: the loop is done
    return best[0], history


def _guide_motions(formation, guide: Track, limits: WheelLimits) -> list[PathMotion]:
    """Per formation, the time-optimal motion along ``guide`` (optax, 60 spans; batched for a batch)."""
    best = time_optimal(formation, guide, limits, "optax", spans=60)
    if np.ndim(formation.beam_length) == 0:
        return [PathMotion(guide, best.profile)]
    return [PathMotion(guide, jax.tree.map(lambda a, i=i: a[i], best.profile)) for i in range(len(best.status))]


def _default_guide(start, goal) -> Track:
    """From ``start`` along its heading to where that line meets the line into ``goal`` along its heading, then
    to ``goal``, the vertex filleted (its tangent legs 40% of the shorter leg, radius at most 0.5 m); a straight
    line when the headings do not meet ahead or turn by more than 135°."""
    p0, p1 = np.asarray(start[:2], float), np.asarray(goal[:2], float)
    d0 = np.array([np.cos(start[2]), np.sin(start[2])])
    d1 = np.array([np.cos(goal[2]), np.sin(goal[2])])
    cross = d0[0] * d1[1] - d0[1] * d1[0]
    if abs(cross) > 1e-6:
        a, b = np.linalg.solve(np.stack([d0, -d1], 1), p1 - p0)  # p0 + a d0 = p1 + b d1
        turn = abs(np.arctan2(cross, d0 @ d1))
        if a > 0 and b < 0 and turn < 0.75 * np.pi:
            corner = p0 + a * d0
            radius = 0.4 * min(a, -b) / np.tan(turn / 2)  # its tangent legs take 40% of the shorter leg
            return track_from_waypoints([p0, corner, p1], min(0.5, radius))
    if np.linalg.norm(p1 - p0) < 1e-6:
        raise ValueError(f"start={start.tolist()} and goal={goal.tolist()} share a position: give a guide= track")
    return track_from_waypoints([p0, p1], 1.0)


def through_corridor(
    formation: Formation,
    corridor: Corridor,
    start,
    goal,
    limits: WheelLimits,
    *,
    footprint: Footprint | None = None,
    margin: float = 0.02,
    guide: Track | None = None,
    backend: str = "casadi",
    beta_bound: float = np.deg2rad(80.0),
    spans: int = 16,
    n_steps: int = 120,
    options: dict | None = None,
) -> CorridorResult:
    """The fastest collision-free manoeuvre: a free C2 beam motion (x_M, y_M, φ)(t), rest to rest from ``start``
    to ``goal``, in minimum time under the wheel limits, |β_f| ≤ ``beta_bound`` and clearance ≥ ``margin`` at
    every rollout step, starting from the time-optimal motion along ``guide`` (see :mod:`jaxbeam.manoeuvre`).

    Args:
        formation: one formation, or a batch (leading axis B) with ``backend="optax"``.
        corridor: the walls (:func:`jaxbeam.hallway`, :func:`jaxbeam.corridor`, ``Corridor.from_file``).
        start, goal: poses (x_M, y_M, φ), m and rad; at rest, the robots along the beam at the start.
        limits: :class:`~jaxbeam.limits.WheelLimits` (``max_accel`` required; ``max_jerk``, ``max_speed`` too).
        footprint: the bodies (default AmigoBot). margin: required clearance, m (default 0.02).
        guide: a track from start to goal that the first guess follows with the beam tangent to it (default: along
            start's heading to where it meets goal's, filleted). backend: ``"casadi"`` (IPOPT, every row hard) or
            ``"optax"`` (augmented Lagrangian, batched over formations). beta_bound: rad (default 80°).
        spans, n_steps, options: see :func:`jaxbeam.manoeuvre.through_corridor`.

    Returns:
        A :class:`~jaxbeam.manoeuvre.CorridorResult`: ``duration``, ``status``, ``message``, ``motion`` (accepted by
        :func:`jaxbeam.rollout`), ``trajectory``, ``min_clearance`` and where it binds.

    Example:
        >>> import jaxbeam as jb, numpy as np  # doctest: +SKIP
        >>> res = jb.optimize.through_corridor(jb.Formation(), jb.hallway(0.6), (-1.7, 0, 0), (0, 1.7, np.pi / 2),
        ...                                    jb.WheelLimits(10.0, 20.0))
        >>> res.status, round(res.duration, 2), res.min_clearance >= 0.019
    """
    start, goal = manoeuvre._pose("start", start), manoeuvre._pose("goal", goal)
    if guide is None:
        guide = _default_guide(start, goal)
    elif not isinstance(guide, Track):
        raise ValueError(f"guide={guide!r:.60} must be a jaxbeam Track from start to goal (or None)")
    for name, pose, end in (("start", start, 0.0), ("goal", goal, float(guide.length))):
        at = np.asarray(guide.position(jnp.asarray(end)), float)
        gap = float(np.linalg.norm(at - pose[:2]))
        if gap > 0.05:
            raise ValueError(
                f"guide {'starts' if end == 0 else 'ends'} at {at.round(3).tolist()}, {gap:.3f} m "
                f"from {name}={pose.tolist()}: give a guide track from start to goal (within 0.05 m)"
            )
    options = {} if options is None else options
    manoeuvre.validate(formation, corridor, start, goal, limits, footprint, margin, beta_bound, backend, options)
    manoeuvre.check_counts(spans, n_steps)
    return manoeuvre.through_corridor(
        formation,
        corridor,
        start,
        goal,
        limits,
        guide_motions=_guide_motions(formation, guide, limits),
        footprint=footprint,
        margin=margin,
        beta_bound=beta_bound,
        backend=backend,
        spans=spans,
        n_steps=n_steps,
        options=options,
    )


def narrowest_corridor(
    formation: Formation,
    footprint: Footprint | None = None,
    angle: float = np.pi / 2,
    *,
    limits: WheelLimits | None = None,
    margin: float = 0.02,
    low: float | None = None,
    high: float = 0.8,
    tol: float = 0.005,
    leg: float = 2.5,
    radius: float = 0.5,
    backend: str = "casadi",
    spans: int = 16,
    n_steps: int = 120,
    options: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> NarrowestResult:
    """The narrowest L-shaped hallway (equal legs, sharp corners, :func:`jaxbeam.hallway`) that the formation
    passes: bisection over the width on :func:`through_corridor`, from the straight middle of one leg to the
    other's (the whole formation inside each leg, 0.1 m from its end), guided by the centreline filleted by
    ``radius``.

    Args:
        formation: one formation. footprint: the bodies (default AmigoBot). angle: the turn, rad, in (0, π).
        limits: wheel limits (default ``WheelLimits(10, 20)``: AmigoBot 0.5 m/s over r = 0.05 m, 20 rad/s²).
        margin: required clearance, m. low, high: the bracket, m (``low`` default the rigid parts' lower bound;
            ``low`` is taken as not passable without solving it, ``high`` is solved first and must be passable).
            tol: bracket width to stop, m.
        leg: each leg's length beyond the corner, m. radius: the guide's corner radius, m. backend, spans,
        n_steps, options: of each :func:`through_corridor` solve. progress: ``progress(done, total)`` per solve.

    Returns:
        A :class:`~jaxbeam.manoeuvre.NarrowestResult` (the width, the manoeuvre there, the history and the rigid
        parts' lower bounds).
    """
    limits = WheelLimits(10.0, 20.0) if limits is None else limits
    footprint = Footprint() if footprint is None else footprint
    if not isinstance(footprint, Footprint):
        raise ValueError(f"footprint={footprint!r:.60} must be a jaxbeam Footprint or None")
    if not isinstance(formation, Formation) or np.ndim(formation.beam_length) != 0:
        raise ValueError("formation must be one jaxbeam Formation (narrowest_corridor solves one at a time)")
    angle = positive("angle", angle, "the turn in rad, between 0 and pi")
    if angle >= np.pi:
        raise ValueError(f"angle={angle!r} is invalid; give a left turn between 0 and pi rad")
    tol = positive("tol", tol, "the bracket width in metres at which the bisection stops")
    high = positive("high", high, "the widest hallway in metres to try (it must be passable)")
    leg = positive("leg", leg, "each leg's length in metres")
    radius = positive("radius", radius, "the guide's corner radius in metres")
    report = _check_progress(progress)
    bounds = manoeuvre.rigid_bounds(formation, footprint, angle)
    known = [b for b in bounds.values() if not np.isnan(b)]
    if low is None:
        low = max(known) if known else 0.5 * high
        if not low < high:
            raise ValueError(
                f"high={high:g} m is below what the rigid parts alone need ({low:.3f} m, the default low): raise high"
            )
    low = positive("low", low, "the narrowest width to try")
    if not low < high:
        raise ValueError(f"low={low:g} m must be below high={high:g} m (the bracket of the bisection)")
    manoeuvre.check_counts(spans, n_steps)
    start, goal, guide = manoeuvre.hallway_manoeuvre(formation, footprint, angle, leg, radius)
    options = {} if options is None else options
    corridor_ = hallway(high, leg=leg, angle=angle)
    manoeuvre.validate(formation, corridor_, start, goal, limits, footprint, margin, np.deg2rad(80.0), backend, options)
    guide_motions = _guide_motions(formation, guide, limits)

    def solve(width, initial):
        return manoeuvre.through_corridor(
            formation,
            hallway(width, leg=leg, angle=angle),
            start,
            goal,
            limits,
            guide_motions=guide_motions,
            initial_motions=initial,
            footprint=footprint,
            margin=margin,
            backend=backend,
            spans=spans,
            n_steps=n_steps,
            options=options,
        )

    return manoeuvre.narrowest_corridor(formation, solve, bounds=bounds, low=low, high=high, tol=tol, progress=report)
