"""The fastest collision-free manoeuvre through a corridor: a free C2 beam motion, rest to rest, in minimum time.

The beam has three free degrees of freedom (x_M, y_M, φ); the robots steer it through their junction angles β_f,
which the inverse kinematics integrate along the motion. Following a centreline with the beam tangent to it
wastes them: in a narrow hallway the beam must cut the corner and turn like a ladder carried round a bend. Here
the motion is a :class:`~jaxbeam.motion.SplineMotion` — a quartic B-spline in τ = t/T whose first and last four
control poses are pinned to ``start`` and ``goal`` (rest to rest, zero acceleration and jerk at both ends) — and
the problem is

    min T   s.t.  |α̇|, |α̈| (|α⃛|, ṡ) within the wheel limits,  |β_f| ≤ β_max,  clearance ≥ margin

at every step of the RK4 rollout (:func:`jaxbeam.rollout`'s core), the clearance being the exact signed distance
of every body (:class:`~jaxbeam.geometry.Footprint`) from every wall (:func:`jaxbeam.geometry.clearance`).

It is solved in two phases from the time-optimal motion along a ``guide`` track (which usually collides):

1. **Untangle** (both backends): with T fixed, Levenberg–Marquardt moves the control poses to clear the walls by
   the margin and keep β_f within its bound (squared penalties, plus a small weight on the wheel rates that keeps
   the path smooth), on the forward-mode Jacobian through the rollout that IPOPT uses next. The clearance and
   β_f depend only on the path, not on its timing, so the result is then slowed uniformly onto the wheel limits:
   a feasible start.
2. **Minimise T**: ``backend="casadi"`` hands the objective and every row, with their Jacobians from JAX
   (forward mode), to IPOPT as hard constraints — elastic ones (clearance ≥ z ≤ margin, |β_f| ≤ b·β_max with
   b ≥ 1, the shortfalls penalised exactly), so that the start is strictly feasible whatever the untangling
   reached; ``backend="optax"`` minimises T in an augmented Lagrangian with Adam, ``jax.vmap``-ed over a batch
   of formations. Where the minimum-time phase loses the start's clearance, the start itself is returned
   (``MAX_ITERATIONS``: collision-free, slower than the optimum).

Every result is re-simulated at ``RECHECK``× finer steps: it is slowed uniformly if a wheel limit is exceeded
between steps (exact: slowing by k divides rates by k and accelerations by k²), and, if the clearance dips more
than ``CLEARANCE_TOLERANCE`` below the margin between steps, re-solved with the margin raised by the dip. A
motion that still collides, or breaks the β_f bound, is returned with ``Status.INFEASIBLE`` and its best
clearance — never called converged.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam import _casadi_jax, _checks, _spline
from jaxbeam._augmented_lagrangian import minimise
from jaxbeam._compile import device_array, loop_jit
from jaxbeam._pytree import pytree_dataclass
from jaxbeam._status import Status
from jaxbeam.formation import Formation
from jaxbeam.geometry import Clearance, Corridor, Footprint, body_wall_distances, clearance, footprint_polygons
from jaxbeam.integrators import RK4
from jaxbeam.limits import TOLERANCE, TracedLimits, WheelLimits
from jaxbeam.motion import Motion, SplineMotion
from jaxbeam.rollout import Trajectory, count, rollout_steps
from jaxbeam.track import track_from_waypoints

__all__ = [
    "CLEARANCE_TOLERANCE",
    "RECHECK",
    "CorridorResult",
    "NarrowestResult",
    "narrowest_corridor",
    "through_corridor",
]

DEGREE = 4  # quartic: four pinned controls at each end give rest with zero acceleration and jerk
RECHECK = 10
"""The dense re-check's steps per optimised step."""
CLEARANCE_TOLERANCE = 1e-3
"""m: how far the clearance may dip below the margin between optimised steps on the dense re-check."""
_BACKENDS = ("casadi", "optax")
_COMMON = ("start_steps", "rounds")
_AL = ("outer", "inner", "lr")
_OPTIONS = {"casadi": ("max_iter", "ipopt", *_AL, *_COMMON), "optax": (*_AL, *_COMMON)}


@dataclasses.dataclass(frozen=True, eq=False)
class CorridorResult:
    """Outcome of :func:`jaxbeam.optimize.through_corridor`. For a batch of B formations (optax) every array gains
    a leading B axis, ``status``/``message`` become tuples and ``motion``/``trajectory``/``clearance`` are
    stacked pytrees.

    Attributes:
        duration: T, s. status: ``CONVERGED`` (IPOPT converged, or optax's fixed budget of augmented-Lagrangian
            steps ended, at a motion that holds on the dense re-check), ``MAX_ITERATIONS`` (holds, maybe not the
            fastest), ``INFEASIBLE`` (the best motion found still collides or breaks the β_f bound),
            ``LIMITS_VIOLATED`` or ``FAILED``.
        message: a plain sentence saying what happened and what to do.
        motion: the :class:`~jaxbeam.motion.SplineMotion` to pass to :func:`jaxbeam.rollout`.
        trajectory: its rollout at the optimised ``n_steps`` (a :class:`~jaxbeam.rollout.Trajectory`).
        clearance: the :class:`~jaxbeam.geometry.Clearance` on the dense re-check (``RECHECK``× finer steps):
            ``min_clearance`` (m) is its minimum, ``binding_time`` (s), ``binding_body`` (0 … n − 1 robots, n the
            beam) and ``binding_wall`` say where it binds. max_violation: the largest relative excess over a
            wheel limit on the dense re-check (≤ 0.1 % once slowed onto them). max_beta: largest |β_f|, rad.
        guide_duration: the time-optimal duration along the guide (s), and guide_clearance its min clearance (m;
            negative where following the guide collides). margin: the required clearance, m. backend,
            iterations (of the minimum-time phase), solve_time_s: bookkeeping.
    """

    duration: float | np.ndarray
    status: Status | tuple[Status, ...]
    message: str | tuple[str, ...]
    motion: SplineMotion
    trajectory: Trajectory
    clearance: Clearance
    min_clearance: float | np.ndarray
    binding_time: float | np.ndarray
    binding_body: int | np.ndarray
    binding_wall: int | np.ndarray
    max_violation: float | np.ndarray
    max_beta: float | np.ndarray
    guide_duration: float | np.ndarray
    guide_clearance: float | np.ndarray
    margin: float
    backend: str
    iterations: int | np.ndarray
    solve_time_s: float

    @property
    def success(self) -> bool | np.ndarray:
        """True where the motion is collision-free within the limits and the solver converged."""
        if isinstance(self.status, Status):
            return self.status is Status.CONVERGED
        return np.array([s is Status.CONVERGED for s in self.status])

    @property
    def feasible(self) -> bool | np.ndarray:
        """True where the returned motion keeps the clearance, the β_f bound and the limits (converged or not)."""
        if isinstance(self.status, Status):
            return self.status in (Status.CONVERGED, Status.MAX_ITERATIONS)
        return np.array([s in (Status.CONVERGED, Status.MAX_ITERATIONS) for s in self.status])


@pytree_dataclass(static=("n_steps", "jerk"))
class _Problem:
    """The manoeuvre in the flat variables x = (u, free control poses): T = t_ref·u. A pytree: one compilation
    per shape, whatever the geometry, corridor coordinates, margin or limit values."""

    formation: Formation
    start: jax.Array
    goal: jax.Array
    t_ref: jax.Array
    corridor: Corridor
    footprint: Footprint
    margin: jax.Array
    scale: jax.Array  # the clearance rows' length unit, m: max(margin, 1 cm)
    beta_bound: jax.Array
    limits: TracedLimits
    n_steps: int
    jerk: bool

    def motion(self, x) -> SplineMotion:
        return SplineMotion.rest_to_rest(self.start, self.goal, x[1:].reshape(-1, 3), self.t_ref * x[0], degree=DEGREE)

    def rollout(self, x, n_steps=None) -> Trajectory:
        n = self.n_steps if n_steps is None else n_steps
        beta_f0 = jnp.zeros((self.formation.n_robots,), x.dtype)
        dt = self.t_ref * x[0] / n
        return rollout_steps(self.formation, self.motion(x), beta_f0, dt, n, RK4(), order=2 if self.jerk else 1)

    def limit_rows(self, traj):
        """``[(signed ratio to a limit, p)]`` per limit: slowing the motion uniformly by k scales the ratio by
        1/k^p (rates and the speed p = 1, accelerations 2, jerks 3)."""
        lim = self.limits
        rows = [(traj.wheel_rates / lim.max_rate, 1), (traj.wheel_accel / lim.max_accel, 2)]
        if self.jerk:
            rows.append((traj.wheel_jerk / lim.max_jerk, 3))
        if lim.max_speed is not None:
            rows.append((traj.speed / lim.max_speed, 1))
        return rows

    def parts(self, x, n_steps=None):
        """``(limit rows, β rows, clearance (N, bodies))``: signed ratios to the limits (|row| ≤ 1 where they hold),
        β_f / β_max, and the signed distance of each body from the nearest wall, m."""
        traj = self.rollout(x, n_steps)
        rows = jnp.concatenate([r.ravel() for r, _ in self.limit_rows(traj)])
        polygons = footprint_polygons(self.formation, traj.pose, traj.beta_f, self.footprint)
        distance = jnp.min(body_wall_distances(polygons, self.corridor), -1)
        return rows, (traj.beta_f / self.beta_bound).ravel(), distance


def _slowdown(rows):
    """The factor k by which slowing uniformly puts the peak of ``rows`` (:meth:`_Problem.limit_rows`) exactly on
    the limits (k < 1: it may speed up)."""
    return jnp.max(jnp.stack([jnp.max(jnp.abs(r)) ** (1.0 / p) for r, p in rows]))


@loop_jit
def _retime(problem: _Problem, x):
    """x slowed (or sped up) uniformly so that its peak lies 0.1 % inside the wheel limits."""
    rows = problem.limit_rows(problem.rollout(x))
    return x.at[0].multiply(_slowdown(rows) * (1 + TOLERANCE))


_ELASTIC = 10.0  # objective weight of a clearance shortfall of one length unit, or of β_f one bound over


def _elastic(y, problem: _Problem, u_start):
    """The NLP in y = (x, z, b) handed to IPOPT: minimise T/T_start + w·(margin − z)/scale + w·(b − 1) with the
    clearance ≥ z (z ≤ margin) and |β_f| ≤ b·β_max (b ≥ 1): an exact penalty whose start is strictly feasible
    whatever the untangling reached, since IPOPT starts its barrier small only from a feasible point. Returns the
    objective and the rows stacked (the problem and u_start are arguments: one compilation per shape)."""
    x, z, b = y[:-2], y[-2], y[-1]
    rows, beta, distance = problem.parts(x)
    shortfall = (problem.margin - z) / problem.scale
    objective = x[0] / u_start + _ELASTIC * (shortfall + (b - 1.0))
    gap = (distance.ravel() - z) / problem.scale
    return jnp.concatenate([objective[None], rows, beta - b, beta + b, gap])


def _solve_casadi(problem: _Problem, x0, options):
    """IPOPT with every row hard, from the untangled start made strictly feasible by the elastic variables
    (:func:`_elastic`), not pushed inside its bounds (a thousand rows near their bounds would otherwise drown the
    objective in the barrier; measured: 23-41 iterations to converge instead of none in 300)."""
    x0 = np.asarray(x0, float)
    rows, beta, distance = (np.asarray(a) for a in _parts(problem, jnp.asarray(x0)))
    margin, scale = float(problem.margin), float(problem.scale)
    z0 = min(margin, float(distance.min())) - 1e-4 * scale
    b0 = max(1.0, float(np.abs(beta).max())) + 1e-4
    y0 = np.concatenate([x0, [z0, b0]])
    n_rows, n_beta, n_gap = rows.size, beta.size, distance.size
    lbg = np.concatenate([-np.ones(n_rows), np.full(n_beta, -np.inf), np.zeros(n_beta + n_gap)])
    ubg = np.concatenate([np.ones(n_rows), np.zeros(n_beta), np.full(n_beta + n_gap, np.inf)])
    lbx, ubx = np.full(y0.size, -np.inf), np.full(y0.size, np.inf)
    lbx[0], lbx[-1], ubx[-2], ubx[-1] = 1e-3 * x0[0], 1.0, margin, math.pi / float(problem.beta_bound)
    ipopt = {"max_iter": int(options.get("max_iter", 200))}
    ipopt.update(bound_push=1e-6, bound_frac=1e-6, slack_bound_push=1e-6, slack_bound_frac=1e-6)
    ipopt.update(dict(options.get("ipopt", {})))
    args = (problem, float(x0[0]))  # a Python float: weakly typed, as the constant it replaces
    y, raw, its = _casadi_jax.ipopt("corridor", _elastic, y0, lbg, ubg, args=args, lbx=lbx, ubx=ubx, options=ipopt)
    return y[:-2], raw, its


_parts = loop_jit(lambda problem, x: problem.parts(x))
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _holds(problem: _Problem, x) -> bool:
    """Whether x keeps every row at its optimised steps (the margin within the re-check's tolerance)."""
    rows, beta, distance = (np.asarray(a) for a in _parts(problem, jnp.asarray(x)))
    ok = np.all(np.isfinite(rows)) and np.max(np.abs(rows)) <= 1 + TOLERANCE and np.max(np.abs(beta)) <= 1 + TOLERANCE
    return bool(ok and np.min(distance) >= float(problem.margin) - CLEARANCE_TOLERANCE)


def _solve_casadi_recovering(problem: _Problem, x0, options):
    """IPOPT from the untangled start; where it stops short of a solution that holds, the augmented Lagrangian
    (``outer``, ``inner``, ``lr`` of ``options``) from the same start and IPOPT again from its answer, keeping
    the first that converged and holds (else the fastest of the three answers that holds, else IPOPT's last).
    IPOPT's limited-memory Hessian on these nonsmooth rows converges from most settled starts (23-41
    iterations) but not from all."""
    x, raw, its = _solve_casadi(problem, x0, options)
    if raw in _CONVERGED and _holds(problem, x):
        return x, raw, its
    x_al = np.asarray(_optax_solver(options)(problem, jnp.asarray(x0)))
    x2, raw2, its2 = _solve_casadi(problem, x_al, options)
    its += its2 + int(options.get("outer", 10)) * int(options.get("inner", 150))
    if raw2 in _CONVERGED and _holds(problem, x2):
        return x2, raw2, its
    holding = [(y[0], y, r) for y, r in ((x, raw), (x2, raw2), (x_al, f"{raw2}; the augmented Lagrangian's answer"))]
    holding = [(t, y, r) for t, y, r in holding if np.isfinite(t) and _holds(problem, y)]
    if holding:
        _, y, r = min(holding, key=lambda item: item[0])  # the fastest that holds
        return y, r, its
    return x2, raw2, its


@loop_jit
def _minimum_time(problem: _Problem, x0, outer, inner, lr):
    """Minimum T in an augmented Lagrangian: ``outer`` multiplier updates, each after ``inner`` Adam steps."""
    u_start = x0[0]

    def parts(x):
        rows, beta, distance = problem.parts(x)
        cons = jnp.concatenate(
            [jnp.abs(rows) - 1, jnp.abs(beta) - 1, (problem.margin - distance.ravel()) / problem.scale]
        )
        return x[0] / u_start, cons

    # the duration's variable u moves on its own scale (a fraction of the start), the control poses in metres
    step_scale = jnp.concatenate([u_start[None], jnp.ones_like(x0[1:])])
    opt = optax.adam(lr)
    return minimise(parts, x0, outer, inner, opt, growth=2.0, rho_max=1e4, step_scale=step_scale)


def _fit(motion: Motion, start, goal, spans: int, n_samples: int) -> np.ndarray:
    """Interior control poses (spans − 4, 3) whose rest-to-rest spline from ``start`` to ``goal`` fits
    ``motion``'s poses in time (least squares at ``n_samples`` times; φ unwrapped)."""
    duration = motion.duration
    tau = np.linspace(0.0, 1.0, n_samples)
    pose = np.array(motion.pose_twist(device_array(tau * duration))[0], float)
    pose[:, 2] = np.unwrap(pose[:, 2])
    pose[:, 2] += 2 * np.pi * np.round((start[2] - pose[0, 2]) / (2 * np.pi))  # on start's branch of φ
    basis = _spline.values(spans, tau, DEGREE)
    pinned = basis[:, :DEGREE] @ np.tile(start, (DEGREE, 1)) + basis[:, -DEGREE:] @ np.tile(goal, (DEGREE, 1))
    return np.linalg.lstsq(basis[:, DEGREE:-DEGREE], pose - pinned, rcond=None)[0]


def _vmapped(fn, batched: bool, in_axes):
    return jax.vmap(fn, in_axes=in_axes) if batched else fn


_UNTANGLE_TARGET = 0.5  # the untangling aims this many length units past the margin (the smoothing term holds it back)
_BEND = 0.9  # |β_f| / β_max beyond which the untangling penalises the junction angles
_SMOOTH = 0.1  # weight of the mean squared ratio to the wheel limits in the untangling penalty


def _untangling_residuals(values, jacobian, sizes, margin, scale):
    """The untangling penalty as residuals r (the penalty is |r|²) from :func:`_elastic`'s rows at (z, b) = (0, 0),
    where they are the limit rows, β_f / β_max (twice) and distance / scale: squared shortfalls of the clearance
    below margin + ``_UNTANGLE_TARGET``·scale (in length units), of |β_f| beyond ``_BEND``·β_max, and
    ``_SMOOTH`` × the mean squared ratio to the wheel limits (it keeps the path smooth).

    Args:
        values: (B, 1 + m) the rows; jacobian: (B, 1 + m, n + 2) their Jacobian in y = (x, z, b), or None.
        sizes: (limit rows, β rows). margin, scale: (B,) m.

    Returns:
        ``(r (B, k), its Jacobian in the free control poses (B, k, n − 1) or None, closest (B,) m, bent (B,))``,
        ``bent`` the largest |β_f| / β_max.
    """
    n_rows, n_beta = sizes
    rows, beta = values[:, 1 : 1 + n_rows], values[:, 1 + n_rows : 1 + n_rows + n_beta]
    gap = values[:, 1 + n_rows + 2 * n_beta :]
    short = (margin / scale + _UNTANGLE_TARGET)[:, None] - gap
    over, weight = np.abs(beta) - _BEND, math.sqrt(_SMOOTH / n_rows)
    r = np.concatenate([np.maximum(short, 0.0), np.maximum(over, 0.0), weight * rows], -1)
    closest, bent = np.min(gap, -1) * scale, np.max(np.abs(beta), -1)
    if jacobian is None:
        return r, None, closest, bent
    free = jacobian[:, :, 1:-2]  # T (u) fixed; z and b are not variables here
    j_rows, j_beta = free[:, 1 : 1 + n_rows], free[:, 1 + n_rows : 1 + n_rows + n_beta]
    j_gap = free[:, 1 + n_rows + 2 * n_beta :]
    d_short = -(short > 0).astype(float)[..., None]  # the derivative of max(short, 0) by the gap
    d_over = ((over > 0) * np.sign(beta))[..., None]  # of max(|β| − bend, 0) by β
    j = np.concatenate([d_short * j_gap, d_over * j_beta, weight * j_rows], 1)
    return r, j, closest, bent


def _start(problems, x, batched, steps, sizes):
    """Phase 1: Levenberg–Marquardt on the untangling penalty (:func:`_untangling_residuals`) at fixed T, each
    formation on its own damping, until it clears the walls by its margin within 0.95 β_max, or has settled (the
    penalty fell by less than 1 % over 10 iterations) within half a length unit of the margin and within β_max,
    or stalls (less than 0.1 % over 10 iterations, or no step lowers it), or ``steps`` iterations are spent; then
    each is slowed onto its limits.

    The Jacobians are those of IPOPT's program (:func:`_elastic`, forward mode, :func:`jaxbeam._casadi_jax.programs`):
    no program of its own to compile. IPOPT mends a last millimetre from a settled path, but not from a half-moved
    one. Measured on the README's hallway: clear after ~80 iterations (~4 s) where 1000 Adam steps took 23 s.

    Args:
        problems: a :class:`_Problem` (leaves with a leading B axis where ``batched``). x: (n,) or (B, n).
        steps: iterations at most. sizes: (limit rows, β rows) of one formation.

    Returns:
        ``(x re-timed, closest (B,) m, bent (B,))``.
    """
    jacobian_program, value_program = _casadi_jax.programs(_elastic, batched)
    margin = np.atleast_1d(np.asarray(problems.margin, float))
    scale = np.atleast_1d(np.asarray(problems.scale, float))

    def evaluate(x, with_jacobian):
        y = jnp.asarray(np.concatenate([x, np.zeros((len(x), 2))], -1))
        if batched:
            out = jacobian_program(y, (problems, 1.0)) if with_jacobian else (None, value_program(y, (problems, 1.0)))
        else:  # called as IPOPT calls them: the same compiled programs
            call = jacobian_program if with_jacobian else value_program
            out = call(y[0], args=(problems, 1.0))
            out = (out[0][None], out[1][None]) if with_jacobian else (None, out[None])
        jac, values = (None if a is None else np.asarray(a, float) for a in out)
        return _untangling_residuals(values, jac, sizes, margin, scale)

    x = np.array(x, float).reshape(len(margin), -1)
    r, j, closest, bent = evaluate(x, True)
    penalty = np.sum(r * r, -1)
    history, damping = [penalty], np.full(len(x), 1e-2)
    active = np.ones(len(x), bool)
    for _ in range(steps):
        clear = (closest >= margin) & (bent <= 0.95)
        fell = np.ones_like(penalty)  # the penalty's relative fall over the last 10 iterations
        if len(history) > 10:
            fell = (history[-11] - penalty) / np.maximum(history[-11], np.finfo(float).tiny)
        settled = (fell <= 0.01) & (closest >= margin - _UNTANGLE_TARGET * scale) & (bent <= 1.0)
        stalled = (fell <= 1e-3) | (damping > 1e8)  # no step lowers the penalty any more: it cannot clear
        active &= ~(clear | settled | stalled)
        if not active.any():
            break
        hessian = np.einsum("bki,bkj->bij", j, j)
        diagonal = np.einsum("bii->bi", hessian)
        scaled = damping[:, None] * (diagonal + 1e-9 * (1.0 + diagonal.max(-1, keepdims=True)))
        gradient = np.einsum("bki,bk->bi", j, r)
        step = np.linalg.solve(hessian + scaled[:, :, None] * np.eye(hessian.shape[-1]), -gradient[..., None])[..., 0]
        trial = x.copy()
        trial[active, 1:] += step[active]
        r_trial, _, _, _ = evaluate(trial, False)
        lower = np.sum(r_trial * r_trial, -1)
        better = active & (lower < penalty)
        damping = np.where(better, damping / 3, np.where(active, damping * 3, damping))
        if better.any():
            x[better] = trial[better]
            r, j, closest, bent = evaluate(x, True)
            penalty = np.sum(r * r, -1)
        history.append(penalty)
    x = jnp.asarray(x if batched else x[0])
    return _vmapped(_retime, batched, (0, 0))(problems, x), closest, bent


@loop_jit(static_argnames="n_steps")
def _dense(problem: _Problem, x, n_steps: int):
    """The rollout at ``n_steps``, its slowdown factor onto the limits, its largest ratio to a limit and its
    clearance (one compiled program per shape)."""
    traj = problem.rollout(x, n_steps)
    rows = problem.limit_rows(traj)
    peak = jnp.max(jnp.stack([jnp.max(jnp.abs(r)) for r, _ in rows]))
    return traj, _slowdown(rows), peak, clearance(problem.formation, traj, problem.corridor, problem.footprint)


def _recheck(problem: _Problem, x):
    """The dense re-check of one solution (``RECHECK``× finer steps), slowed onto the limits where it exceeds
    them between steps: ``(x, fine trajectory, Clearance, max violation)``."""
    x = np.array(x, float)
    for attempt in range(3):
        traj, k, peak, c = _dense(problem, jnp.asarray(x), problem.n_steps * RECHECK)
        if not float(k) > 1 + TOLERANCE / 2 or attempt == 2:
            break
        x[0] *= float(k) * (1 + TOLERANCE / 4)
    return x, traj, c, float(peak) - 1.0


def _body_name(body: int, n_robots: int) -> str:
    return "the beam" if body == n_robots else f"robot {body + 1}"


def _stack(trees):
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def _pose(name: str, value) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}={value!r} is not a pose; give (x_M, y_M, φ) in metres and rad") from err
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name}={value!r} is invalid; give a finite pose (x_M, y_M, φ) of shape (3,), m and rad")
    return p


def _formations(formation) -> list[Formation]:
    if not isinstance(formation, Formation):
        raise ValueError(f"formation={_checks.describe(formation)} must be a jaxbeam Formation")
    shape = np.shape(formation.beam_length)
    if len(shape) > 1:
        raise ValueError(f"formation has batch shape {shape}; give one formation or a batch with one leading axis")
    if not shape:
        return [formation]
    return [jax.tree.map(lambda a, i=i: a[i], formation) for i in range(shape[0])]


def check_counts(spans, n_steps) -> tuple[int, int]:
    """``spans`` (≥ 5: at least one free control pose) and ``n_steps`` (≥ 1) as whole numbers."""
    spans, n_steps = count("spans", spans), count("n_steps", n_steps)
    if spans < 2 * DEGREE - 3:
        raise ValueError(f"spans={spans} is too few; give spans >= {2 * DEGREE - 3} (spans - 4 free control poses)")
    return spans, n_steps


def validate(formation, corridor, start, goal, limits, footprint, margin, beta_bound, backend, options):
    """Argument checks of :func:`through_corridor`; returns ``(formations, start, goal, footprint, margin,
    beta_bound)``."""
    formations = _formations(formation)
    if len(formations) > 1 or np.ndim(formation.beam_length) == 1:
        if backend != "optax":
            raise ValueError(
                f"formation is a batch of {len(formations)}; backend={backend!r} solves one formation at a time: "
                "use backend='optax' for a batch, or loop over the formations"
            )
    if not isinstance(corridor, Corridor):
        raise ValueError(f"corridor={_checks.describe(corridor)} must be a jaxbeam Corridor (see jaxbeam.hallway)")
    start, goal = _pose("start", start), _pose("goal", goal)
    if not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={_checks.describe(limits)} must be a jaxbeam.WheelLimits")
    limits.require("max_accel", needed_by="through_corridor")
    footprint = Footprint() if footprint is None else footprint
    if not isinstance(footprint, Footprint):
        raise ValueError(f"footprint={_checks.describe(footprint)} must be a jaxbeam Footprint or None")
    try:
        margin = float(margin)
    except (TypeError, ValueError) as err:
        raise ValueError(f"margin={margin!r} is not a number; give the required clearance in metres (>= 0)") from err
    if not math.isfinite(margin) or margin < 0:
        raise ValueError(f"margin={margin!r} is invalid; give the required clearance in metres (a finite number >= 0)")
    beta_bound = _checks.positive("beta_bound", beta_bound, "the junction-angle bound |β_f| in rad, below pi")
    if beta_bound >= math.pi:
        raise ValueError(f"beta_bound={beta_bound!r} is invalid; give the bound on |β_f| in rad, below pi")
    if backend not in _BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown; choose one of {_BACKENDS}")
    if not isinstance(options, dict):
        raise ValueError(f"options={_checks.describe(options)} must be a dict of {backend} options or None")
    unknown = sorted(set(options) - set(_OPTIONS[backend]))
    if unknown:
        raise ValueError(
            f"options={unknown} are not {backend} options of through_corridor; choose from {list(_OPTIONS[backend])}"
        )
    for key, value in options.items():
        if key == "ipopt" and not isinstance(value, dict):
            raise ValueError(f"options['ipopt']={_checks.describe(value)} must be a dict of IPOPT options")
        if key == "lr":
            _checks.positive(f"options['{key}']", value, "a step size > 0")
        elif key != "ipopt" and (isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0):
            raise ValueError(f"options['{key}']={value!r} is invalid; give a whole number >= 0")
    for name, pose in (("start", start), ("goal", goal)):
        for f in formations:
            at_rest = float(_rest_clearance(f, pose, corridor, footprint))
            if at_rest < margin:
                raise ValueError(
                    f"{name}={pose.tolist()} leaves the bodies {at_rest:.3f} m from the walls (robots along the beam), "
                    f"less than margin={margin:g} m: move the {name} pose away from the walls"
                )
    return formations, start, goal, footprint, margin, beta_bound


@loop_jit
def _rest_clearance(formation, pose, corridor_, footprint):
    """Clearance of the formation at ``pose`` with the robots along the beam (β_f = 0), m."""
    beta_f = jnp.zeros((formation.n_robots,), jnp.result_type(float))
    polygons = footprint_polygons(formation, jnp.asarray(pose, beta_f.dtype), beta_f, footprint)
    return jnp.min(body_wall_distances(polygons, corridor_))


def through_corridor(
    formation: Formation,
    corridor: Corridor,
    start,
    goal,
    limits: WheelLimits,
    *,
    guide_motions: list[Motion],
    initial_motions: list[Motion] | None = None,
    footprint: Footprint | None = None,
    margin: float = 0.02,
    beta_bound: float = math.radians(80.0),
    backend: str = "casadi",
    spans: int = 16,
    n_steps: int = 120,
    options: dict | None = None,
) -> CorridorResult:
    """The minimum-time collision-free rest-to-rest motion from ``start`` to ``goal`` (see the module docstring).

    :func:`jaxbeam.optimize.through_corridor` computes the time-optimal motion along its guide and calls this.

    Args:
        formation: one formation, or (``backend="optax"``) a batch with one leading axis.
        corridor: the walls. start, goal: beam poses (x_M, y_M, φ) at rest, m and rad (robots along the beam at
            the start). limits: wheel limits (``max_accel`` required; ``max_jerk``, ``max_speed`` honoured).
        guide_motions: per formation, the motion along the guide (its duration and clearance are reported).
        initial_motions: per formation, the motion the optimisation starts from (default the guide's).
        footprint: the bodies (default AmigoBot). margin: required clearance at every step, m (≥ 0).
        beta_bound: bound on every |β_f|, rad (default 80°). backend: ``"casadi"`` or ``"optax"``.
        spans: B-spline spans of the motion (≥ 5; ``spans − 4`` free control poses). n_steps: RK4 steps of the
            optimised rollout (the re-check takes ``RECHECK``× more). options: ``start_steps`` (Levenberg–Marquardt
            iterations of the untangling phase at most, 200), ``rounds`` (re-solves when the clearance dips
            between steps, 2); casadi ``max_iter`` (200), ``ipopt`` (IPOPT options); ``outer`` (10), ``inner``
            (150), ``lr`` (0.002) of the augmented Lagrangian (optax's solver; casadi's recovery where IPOPT stops
            short of a solution that holds).

    Returns:
        A :class:`CorridorResult`.
    """
    options = {} if options is None else options
    formations, start, goal, footprint, margin, beta_bound = validate(
        formation, corridor, start, goal, limits, footprint, margin, beta_bound, backend, options
    )
    options = dict(options)
    spans, n_steps = check_counts(spans, n_steps)
    initial_motions = guide_motions if initial_motions is None else initial_motions
    tic = time.perf_counter()
    dtype = jnp.result_type(float)
    problems, xs = [], []
    for f, motion in zip(formations, initial_motions, strict=True):
        free = _fit(motion, start, goal, spans, 2 * n_steps + 1)
        problems.append(
            _Problem(
                f,
                device_array(start, dtype),
                device_array(goal, dtype),
                device_array(motion.duration, dtype),
                corridor,
                footprint,
                device_array(margin, dtype),
                device_array(max(margin, 0.01), dtype),
                device_array(beta_bound, dtype),
                limits.traced(dtype),
                n_steps,
                limits.max_jerk is not None,
            )
        )
        xs.append(device_array(np.concatenate([[1.0], np.ravel(free)]), dtype))
    batched = np.ndim(formation.beam_length) == 1
    stacked_problem = _stack(problems) if batched else problems[0]
    x = jnp.stack(xs) if batched else xs[0]
    steps = int(options.get("start_steps", 200))
    rows, beta, _ = jax.eval_shape(_parts, problems[0], xs[0])
    x, _, _ = _start(stacked_problem, x, batched, steps, (rows.size, beta.size))
    starts = [np.asarray(x[b]) for b in range(len(problems))] if batched else [np.asarray(x)]
    if backend == "optax":
        solve = _optax_solver(options)
        x = np.asarray(_vmapped(solve, batched, (0, 0))(stacked_problem, x))
        raws, iterations = ["optax"] * len(problems), [int(options.get("outer", 10)) * int(options.get("inner", 150))]
        iterations = iterations * len(problems)
        x = [x[b] for b in range(len(problems))] if batched else [x]
    else:
        x, raw, its = _solve_casadi_recovering(problems[0], np.asarray(x), options)
        x, raws, iterations = [x], [raw], [its]
    results = []
    for b, problem in enumerate(problems):
        result = _finish(problem, x[b], raws[b], iterations[b], guide_motions[b], backend, options, margin)
        if not result.feasible:  # the minimum-time phase lost a collision-free start: return the start instead
            start_result = _finish(problem, starts[b], "the start", 0, guide_motions[b], backend, {"rounds": 0}, margin)
            better = start_result.min_clearance > result.min_clearance or not np.isfinite(result.min_clearance)
            if start_result.feasible or better:
                result = dataclasses.replace(
                    start_result,
                    status=Status.MAX_ITERATIONS if start_result.feasible else start_result.status,
                    message=f"the minimum-time phase ({raws[b]}) ended at a motion that does not hold; returned the "
                    f"untangled start, {'feasible but ' if start_result.feasible else ''}slower than the optimum: "
                    f"{start_result.message}",
                    iterations=result.iterations,
                )
        results.append(result)
    toc = time.perf_counter() - tic
    if not batched:
        return dataclasses.replace(results[0], solve_time_s=toc)
    return _combine(results, toc)


def _optax_solver(options):
    outer, inner = int(options.get("outer", 10)), int(options.get("inner", 150))
    lr = float(options.get("lr", 0.002))

    def solve(problem, x):
        x = _minimum_time(problem, x, outer, inner, lr)
        return _retime(problem, x)

    return solve


def _finish(problem: _Problem, x, raw, iterations, guide_motion, backend, options, margin) -> CorridorResult:
    """Dense re-check, re-solves with a raised margin where the clearance dips between steps, status."""
    rounds = int(options.get("rounds", 2))
    best = (x, raw, *_recheck(problem, x))  # (x, raw, x re-timed, fine trajectory, clearance, violation)
    raised = problem
    for _ in range(rounds):
        dip = margin - float(best[4].min)
        if not (dip > CLEARANCE_TOLERANCE and float(best[4].min) > margin - 10 * problem.scale):
            break  # clear on the dense grid, or so far off that the start, not the step, is the problem
        raised = dataclasses.replace(raised, margin=raised.margin + dip + CLEARANCE_TOLERANCE / 2)
        if backend == "casadi":
            x, raw, its = _solve_casadi(raised, np.asarray(best[2]), options)
        else:
            x = np.asarray(_optax_solver(options)(raised, jnp.asarray(best[2])))
            its = int(options.get("outer", 10)) * int(options.get("inner", 150))
        iterations += its
        candidate = (x, raw, *_recheck(problem, x))
        if float(candidate[4].min) > float(best[4].min):  # a re-solve that dips deeper is not kept
            best = candidate
    _, raw, x, fine, c, violation = best
    x = jnp.asarray(x)
    traj = problem.rollout(x)
    max_beta = float(np.max(np.abs(fine.beta_f)))
    guide_traj = rollout_steps(
        problem.formation,
        guide_motion,
        jnp.zeros((problem.formation.n_robots,), x.dtype),
        jnp.asarray(guide_motion.duration / problem.n_steps, x.dtype),
        problem.n_steps,
        RK4(),
        order=1,
    )
    guide_c = clearance(problem.formation, guide_traj, problem.corridor, problem.footprint)
    duration = float(problem.t_ref * x[0])
    status, message = _outcome(
        problem, raw, duration, c, violation, max_beta, guide_motion.duration, float(guide_c.min)
    )
    return CorridorResult(
        duration=duration,
        status=status,
        message=message,
        motion=problem.motion(x),
        trajectory=traj,
        clearance=c,
        min_clearance=float(c.min),
        binding_time=float(c.time),
        binding_body=int(c.body),
        binding_wall=int(c.wall),
        max_violation=violation,
        max_beta=max_beta,
        guide_duration=float(guide_motion.duration),
        guide_clearance=float(guide_c.min),
        margin=margin,
        backend=backend,
        iterations=int(iterations),
        solve_time_s=0.0,
    )


def _outcome(problem, raw, duration, c, violation, max_beta, guide_duration, guide_clearance):
    n = problem.formation.n_robots
    where = f"at t = {float(c.time):.2f} s, {_body_name(int(c.body), n)} to wall {int(c.wall)}"
    guide = (
        f"following the guide takes {guide_duration:.3f} s and "
        + ("collides" if guide_clearance < 0 else "clears the walls")
        + f" (clearance {guide_clearance:+.3f} m)"
    )
    margin, bound = float(problem.margin), float(problem.beta_bound)
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(float(c.min)) and np.isfinite(violation)):
        return Status.FAILED, f"the solve produced non-finite values ({raw}); check the limits, poses and corridor"
    if float(c.min) < margin - CLEARANCE_TOLERANCE:
        return Status.INFEASIBLE, (
            f"no collision-free motion found: the best clearance reached is {float(c.min):+.4f} m {where}, below "
            f"margin {margin:g} m; widen the corridor, lower the margin, or give a guide with more room ({guide})"
        )
    if max_beta > bound * (1 + TOLERANCE):
        return Status.INFEASIBLE, (
            f"no motion found within the junction-angle bound: |β_f| reaches {math.degrees(max_beta):.1f}° > "
            f"{math.degrees(bound):.1f}°; widen the corridor or raise beta_bound ({guide})"
        )
    if violation > TOLERANCE:
        return Status.LIMITS_VIOLATED, (
            f"the motion exceeds a wheel limit by {100 * violation:.2f}% between steps even after slowing it: raise "
            f"n_steps ({guide})"
        )
    summary = f"T = {duration:.3f} s, min clearance {float(c.min):.4f} m {where} (margin {margin:g} m); {guide}"
    if raw in ("optax", *_CONVERGED):
        return Status.CONVERGED, f"collision-free within the limits: {summary}"
    if raw == "the start":
        return Status.MAX_ITERATIONS, f"collision-free within the limits, not minimised: {summary}"
    return Status.MAX_ITERATIONS, (
        f"IPOPT stopped ({raw}) at a collision-free motion within the limits that may not be the fastest: "
        f"{summary}; raise options['max_iter']"
    )


def _combine(results: list[CorridorResult], toc: float) -> CorridorResult:
    def arr(name):
        return np.array([getattr(r, name) for r in results])

    fields = {f.name: arr(f.name) for f in dataclasses.fields(CorridorResult)}
    fields.update(
        status=tuple(r.status for r in results),
        message=tuple(r.message for r in results),
        motion=_stack([r.motion for r in results]),
        trajectory=_stack([r.trajectory for r in results]),
        clearance=_stack([r.clearance for r in results]),
        margin=results[0].margin,
        backend=results[0].backend,
        solve_time_s=toc,
    )
    return CorridorResult(**fields)


# ----------------------------------------------------------------------------------------------- narrowest corridor


@dataclasses.dataclass(frozen=True, eq=False)
class NarrowestResult:
    """Outcome of :func:`jaxbeam.optimize.narrowest_corridor`.

    Attributes:
        width: the narrowest equal-leg hallway width found passable (m), within ``tol`` of the narrowest
            infeasible one tried (NaN when even ``high`` is not passable). status: ``CONVERGED`` or
            ``INFEASIBLE``. message: a plain sentence. result: the :class:`CorridorResult` at ``width`` (at
            ``high`` when infeasible). history: ``(width, status, duration, min_clearance)`` per solve.
        bounds: necessary widths from the rigid parts alone (right-angled corners; NaN for other angles), m:
            ``beam`` — a rectangle l × W passes only if l ≤ 2(√2·w − W), so w ≥ (l/2 + W)/√2; ``thin_beam`` — the
            ladder bound for a segment of length l, w ≥ l/(2√2) (from L ≤ (a^(2/3) + b^(2/3))^(3/2) with a = b);
            ``body`` — one robot body, w ≥ max(W_b, (L_b/2 + W_b)/√2). lower_bound: the largest of them.
    """

    width: float
    status: Status
    message: str
    result: CorridorResult
    history: tuple
    bounds: dict
    lower_bound: float


def rigid_bounds(formation: Formation, footprint: Footprint, angle: float) -> dict:
    """The necessary equal-leg widths of :class:`NarrowestResult` ``bounds`` (NaN unless the corner is right)."""
    if not math.isclose(angle, math.pi / 2):
        return {"beam": math.nan, "thin_beam": math.nan, "body": math.nan}
    l, w_beam = float(formation.beam_length), float(footprint.beam_width)
    length, width = float(footprint.body_length), float(footprint.body_width)
    root2 = math.sqrt(2.0)
    return {
        "beam": (l / 2 + w_beam) / root2,
        "thin_beam": l / (2 * root2),
        "body": max(width, (length / 2 + width) / root2),
    }


def hallway_manoeuvre(formation: Formation, footprint: Footprint, angle: float, leg: float, radius: float):
    """Start and goal poses in :func:`jaxbeam.hallway` (corner at the origin) with the whole formation inside each
    leg, 0.1 m from the leg's open end, and the guide: the centreline filleted at the corner by ``radius``.

    Returns:
        ``(start (3,), goal (3,), guide Track)``.
    """
    polygons = np.asarray(footprint_polygons(formation, np.zeros(3), np.zeros(formation.n_robots), footprint))
    reach = float(np.max(np.abs(polygons[..., 0])))  # how far the bodies reach along the beam from M
    into = leg - reach - 0.1
    fillet = radius / math.tan((math.pi - angle) / 2) + 0.05  # how far the filleted corner reaches into each leg
    if into <= fillet:
        raise ValueError(
            f"leg={leg:g} m is too short for this formation (it reaches {reach:.2f} m from M and the corner of "
            f"radius {radius:g} m takes {fillet:.2f} m of each leg): give leg > {reach + 0.1 + fillet:.2f} m"
        )
    d = np.array([math.cos(angle), math.sin(angle)])
    start = np.array([-into, 0.0, 0.0])
    goal = np.array([*(into * d), angle])
    return start, goal, track_from_waypoints([start[:2], [0.0, 0.0], goal[:2]], radius)


def narrowest_corridor(
    formation: Formation,
    solve: Callable[[float, list[Motion] | None], CorridorResult],
    *,
    bounds: dict,
    low: float,
    high: float,
    tol: float,
    progress: Callable[[int, int], None] | None = None,
) -> NarrowestResult:
    """Bisection over the width on ``solve(width, initial_motions)`` (a through-corridor solve of that hallway),
    each solve starting from the motion found at the narrowest passable width so far."""
    history = []
    total = 1 + max(0, math.ceil(math.log2(max(high - low, tol) / tol)))

    def attempt(width, initial):
        res = solve(width, initial)
        history.append((width, res.status, res.duration, res.min_clearance))
        if progress is not None:
            progress(len(history), total)
        return res

    lower = (
        max(b for b in bounds.values() if not math.isnan(b))
        if any(not math.isnan(b) for b in bounds.values())
        else math.nan
    )
    best = attempt(high, None)
    if not best.feasible:
        return NarrowestResult(
            math.nan,
            Status.INFEASIBLE,
            f"even width={high:g} m is not passable ({best.message}); raise high",
            best,
            tuple(history),
            bounds,
            lower,
        )
    passable, blocked = high, low
    while passable - blocked > tol:
        width = 0.5 * (passable + blocked)
        res = attempt(width, [best.motion])
        if res.feasible:
            passable, best = width, res
        else:
            blocked = width
    return NarrowestResult(
        passable,
        Status.CONVERGED,
        f"narrowest passable width {passable:.4f} m (not passable at {blocked:.4f} m) in {best.duration:.3f} s; "
        f"the rigid parts alone need at least {lower:.3f} m",
        best,
        tuple(history),
        bounds,
        lower,
    )
