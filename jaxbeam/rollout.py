"""THE rollout: one loop that follows a beam motion by inverse kinematics and, alongside, emulates it.

:func:`rollout` moves the beam along any :class:`~jaxbeam.motion.Motion` and integrates the junction angles
β_f and wheel angles α whose rates the inverse kinematics gives (paper Figs 3–7); :func:`simulate` is its
shorthand for a track and a speed profile. :func:`emulate` is the paper's emulator (Fig. 8): from the sampled
wheel rates alone it integrates pose, β_f and α by the forward kinematics and reports the drift of M.

Every one of them — and :func:`jaxbeam.sweep`'s metrics, the optimiser's path table and fixed-time tracking —
runs through :func:`scan_samples`, one loop over samples k = 0 … N (so does the closed loop of
:mod:`jaxbeam.control`):

* a *source* gives sample k (a :class:`Trajectory` row): the IK flow, stepped by the integrator from sample
  k − 1 (for a backward-facing motion from sample k + 1: the scan runs from the end, see :func:`rollout_steps`),
  stored samples, or a disturbed plant under feedback;
* the *emulator* (optional) steps the FK state from sample k − 1 to k, driven by the cubic Hermite
  interpolant of the wheel rates and accelerations of the two samples (O(dt⁴), like RK4 itself), so an
  emulation streamed beside the rollout equals :func:`emulate` of the stored trajectory;
* each step's record is stacked, or folded into running reductions (memory independent of N).

The loop is a ``lax.scan`` over exactly the samples inside a caller's trace (differentiable in both modes); at
top level (:func:`rollout`, :func:`emulate`, :func:`jaxbeam.sweep`) it is a while loop over a traced count, so one
compiled program serves every ``n_steps`` and ``dt`` of a length bucket (:func:`length_bucket`), and, with the
motion's pieces padded (:meth:`~jaxbeam.motion.Motion.padded`), every piece count of a size bucket.

Everything is written for one formation; ``jax.vmap`` it (or use :func:`jaxbeam.sweep`) for batches.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks, integrators
from jaxbeam._compile import array_namespace, bucket, device_array, quick_jit, top_level
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.formation import Formation
from jaxbeam.integrators import resolve
from jaxbeam.kinematics import forward_kinematics, inverse_kinematics
from jaxbeam.limits import LimitWarning, WheelLimits, limit_report
from jaxbeam.motion import Motion, PathMotion
from jaxbeam.profile import Profile
from jaxbeam.track import Track

__all__ = ["Emulation", "State", "Trajectory", "emulate", "rollout", "simulate"]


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
        t (N,) s; s (N,) m, the distance along the motion's path; speed (N,) m/s of M; pose (N, 3); twist (N, 3);
        beta_f, beta_f_dot (N, n); wheel_angles (N, n, 2) rad; wheel_rates (N, n, 2) rad/s; wheel_accel (N, n, 2)
        rad/s²; wheel_jerk (N, n, 2) rad/s³ (exact total time derivatives along the motion, by nested JVPs).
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
    the FK rigidity residual of the commanded wheel rates (m/s); ``drift`` (N,) distance of the emulated M from
    the commanded M (m); ``max_drift`` its maximum."""

    t: jax.Array
    pose: jax.Array
    beta_f: jax.Array
    wheel_angles: jax.Array
    residual: jax.Array
    drift: jax.Array
    max_drift: jax.Array


def _ik_rates_and_derivatives(formation, pose_jet, beta_f, order):
    """IK at one motion sample and the exact total time derivatives of its wheel rates along the flow.

    Args:
        pose_jet: ``(pose, twist, acceleration[, jerk])`` of the motion at the sample (:meth:`Motion.derivatives`).
        beta_f: junction angles there, (n,). order: 1 for (α̇, β̇_f, α̈); 2 adds α⃛ (needs the jerk).

    Returns:
        ``(α̇, β̇_f, α̈, α⃛ or None)``. Time derivatives are JVPs of the IK along (twist, β̇_f, acceleration[,
        jerk]), the tangent of β_f being β̇_f itself (so the second JVP sees β̈_f): no finite differences, and
        the motion is differentiated once, by the motion itself.
    """

    def ik(pose, beta_f, twist):
        return inverse_kinematics(formation, pose, beta_f, twist)

    def first(pose, beta_f, twist, acc):
        (w, bd), push = jax.linearize(ik, pose, beta_f, twist)
        w_dot, _ = push(twist, bd, acc)
        return w, bd, w_dot

    pose, twist, acc = pose_jet[:3]
    if order == 1:
        w, bd, w_dot = first(pose, beta_f, twist, acc)
        return w, bd, w_dot, None
    bd = ik(pose, beta_f, twist)[1]
    (w, bd, w_dot), (_, _, w_ddot) = jax.jvp(first, (pose, beta_f, twist, acc), (twist, bd, acc, pose_jet[3]))
    return w, bd, w_dot, w_ddot


def _ik_source(formation, motion, beta_f0, dt, integrator, order):
    """(y0, advance): the IK flow as a source of samples; ``order`` 2 computes jerks, 1 leaves them NaN.

    ``advance(y, k) -> (y_next, sample_k)``: the sample at t = k·dt from the state y there, and the state one
    integrator step later. The sample's IK rates are the integrator's first stage. For an explicit Runge–Kutta
    integrator (:func:`~jaxbeam.integrators.explicit_tableau`: the built-in ones) the motion is evaluated once a
    step, vectorised over the step's distinct stage times (t, t + dt/2, t + dt for RK4): one copy of the track's
    and profile's arithmetic in the compiled loop instead of one per stage time (the paper's rollout with jerks
    compiled ~10 900 HLO lines instead of ~14 500). Any other integrator's stages share one evaluation of the
    motion per distinct stage time.
    """
    tableau = integrators.explicit_tableau(integrator)
    if tableau is not None:
        fractions = sorted(set(tableau[2]))  # the distinct stage times, in steps; 0 (the sample's) first
        row_of_stage = [fractions.index(c) for c in tableau[2]]

    def ik_rates(pose, beta_f, twist):
        w, bd = inverse_kinematics(formation, pose, beta_f, twist)
        return bd, w

    def advance(y, k):
        t = k * dt
        beta_f, alpha = y
        s, speed = motion.progress(t)
        if tableau is None:
            jet = motion.derivatives(t, order + 1)
        else:  # every stage time's pose and twist, and above them the sample's (row 0) derivatives
            jets = motion.derivatives(t + dt * np.asarray(fractions, t.dtype), order + 1)
            jet = tuple(x[0] for x in jets)
        w, bd, w_dot, w_ddot = _ik_rates_and_derivatives(formation, jet, beta_f, order)
        if w_ddot is None:
            w_ddot = jnp.full_like(w, jnp.nan)
        sample = Trajectory(t, s, speed, jet[0], jet[1], beta_f, bd, alpha, w, w_dot, w_ddot)
        if tableau is not None:

            def stage(i, y):
                row = row_of_stage[i]
                return ik_rates(jets[0][row], y[0], jets[1][row])

            return integrators.tableau_step(tableau, stage, y, dt, (bd, w)), sample
        poses = {}  # the motion at each stage time, by the identity of the (traced) time the integrator passes

        def deriv(tau, y):
            if id(tau) not in poses:
                poses[id(tau)] = (tau, motion.pose_twist(tau))
            pose, twist = poses[id(tau)][1]
            return ik_rates(pose, y[0], twist)

        return integrators.step(integrator, deriv, t, y, dt, (bd, w)), sample

    return (beta_f0, jnp.zeros((formation.n_robots, 2), beta_f0.dtype)), advance


@pytree_dataclass
class _EmulatedSample:
    """The emulator's state at a sample; ``rates``: its FK rates under the sample's commanded wheel rates (the
    next step's first stage), ``residual`` the FK residual of those rates, ``drift`` of M there."""

    state: State
    rates: State
    residual: jax.Array
    drift: jax.Array


def _emulated(formation, y: State, sample: Trajectory) -> _EmulatedSample:
    twist, beta_f_dot, residual = forward_kinematics(formation, y.pose, y.beta_f, sample.wheel_rates)
    rates = State(twist, beta_f_dot, sample.wheel_rates)
    return _EmulatedSample(y, rates, residual, safe_norm(y.pose[:2] - sample.pose[:2]))


def _emulator_step(formation, integrator, e: _EmulatedSample, a: Trajectory, b: Trajectory, dt) -> State:
    """One FK step of the emulated state ``e`` from sample ``a`` to ``b``: wheel rates between them by cubic
    Hermite interpolation of the rates and accelerations at both ends. The first stage is the FK at ``a`` that
    ``e`` already holds (the interpolant equals ``a.wheel_rates`` there)."""

    def wheel_rates(t):
        x = (t - a.t) / dt
        h00, h10 = (1 + 2 * x) * (1 - x) ** 2, x * (1 - x) ** 2
        h01, h11 = x * x * (3 - 2 * x), x * x * (x - 1)
        return h00 * a.wheel_rates + h10 * dt * a.wheel_accel + h01 * b.wheel_rates + h11 * dt * b.wheel_accel

    def deriv(t, y):
        w = wheel_rates(t)
        twist, bd, _ = forward_kinematics(formation, y.pose, y.beta_f, w)
        return State(twist, bd, w)

    return integrators.step(integrator, deriv, a.t, e.state, dt, e.rates)


def scan_samples(
    formation, y0, advance, xs, dt, integrator, *, emulator: bool, fold=None, init=None, n_samples=None, length=None
):
    """THE loop over samples k = 0 … N (see the module docstring).

    Args:
        y0, advance: the source's carry and ``advance(carry, x) -> (carry, sample)`` for each ``x``: the rows of
            ``xs`` (a pytree of arrays, one row per sample), or, with ``n_samples``, ``xs(i)`` for sample index i.
        emulator: stream the FK emulator beside the samples (it starts at sample 0 and steps from sample k − 1
            to k). fold, init: ``fold(acc, sample, emulated_or_None) -> acc`` reduces the records, from ``init``,
            instead of stacking them.
        n_samples, length: a count of samples that may be traced, and (stacking) the static number of rows to
            store, ≥ ``n_samples``: the loop is then a ``lax.while_loop`` that runs exactly ``n_samples`` steps,
            so one compiled program serves every count (:func:`rollout_steps`' length buckets, a sweep of any
            ``n_steps``); rows past ``n_samples`` stay zero. Forward-mode only: reverse-mode differentiation
            needs the ``lax.scan`` over the rows of ``xs`` (``n_samples`` None).

    Returns:
        ``(samples, emulated)`` stacked (``emulated`` None without the emulator), or the folded accumulator.
    """
    x_at = xs if n_samples is not None else lambda i: jax.tree.map(lambda x: x[i], xs)
    prev, e_init = None, None
    if emulator:  # the previous sample and the emulated state, carried from step to step
        first = jax.eval_shape(lambda: advance(y0, x_at(0))[1])
        prev = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), first)
        e_init = _emulated(formation, State(prev.pose, prev.beta_f, prev.wheel_angles), prev)

    def body(carry, x):
        y, prev, e, acc, started = carry
        y, sample = advance(y, x)
        if emulator:
            prev = jax.tree.map(lambda a, b: jnp.where(started, a, b), prev, sample)
            start = State(sample.pose, sample.beta_f, sample.wheel_angles)
            state = _emulator_step(formation, integrator, e, prev, sample, dt)
            state = jax.tree.map(lambda a, b: jnp.where(started, a, b), state, start)
            e = _emulated(formation, state, sample)
        record = (sample, e if emulator else None)
        prev = sample if emulator else None
        if fold is None:
            return (y, prev, e, acc, jnp.asarray(True)), record
        return (y, prev, e, fold(acc, *record), jnp.asarray(True)), None

    carry = (y0, prev, e_init, init, jnp.asarray(False))
    if n_samples is None:
        (_, _, _, acc, _), stacked = jax.lax.scan(body, carry, xs)
        return acc if fold is not None else stacked
    rows = None
    if fold is None:
        shapes = jax.eval_shape(lambda: body(carry, x_at(0))[1])
        rows = jax.tree.map(lambda a: jnp.zeros((length, *a.shape), a.dtype), shapes)

    def step(i, state):
        carry, rows = state
        carry, record = body(carry, x_at(i))
        if fold is None:
            rows = jax.tree.map(lambda r, v: jax.lax.dynamic_update_index_in_dim(r, v, i, 0), rows, record)
        return carry, rows

    (_, _, _, acc, _), rows = jax.lax.fori_loop(0, n_samples, step, (carry, rows))
    return acc if fold is not None else rows


SHORTEST_BUCKET = 128


def length_bucket(n_samples: int) -> int:
    """The rows a top-level rollout of ``n_samples`` samples stores: the next power of two ≥ ``n_samples``, at
    least :data:`SHORTEST_BUCKET`. Every count in a bucket shares one compiled program (a new ``dt`` or
    ``n_steps`` in a notebook compiles nothing new); the program stores at most twice the samples, and cutting
    them to the count copies them once more."""
    return bucket(n_samples, SHORTEST_BUCKET)


def _ik_rollout(formation, motion, beta_f0, dt, n_steps, integrator, order, length=None):
    """The rollout's loop: a ``lax.scan`` over ``n_steps + 1`` samples (``length`` None, ``n_steps`` static), or
    the while loop over a traced ``n_steps + 1`` of ``length`` stored rows (see :func:`scan_samples`)."""
    backward = motion.facing == "backward"
    step = -dt if backward else dt
    y0, advance = _ik_source(formation, motion, beta_f0, step, integrator, order)
    dtype = beta_f0.dtype
    if length is None:
        ks = jnp.arange(n_steps + 1, dtype=dtype)
        traj, _ = scan_samples(formation, y0, advance, -ks[::-1] if backward else ks, step, integrator, emulator=False)
        order_rows = (lambda x: x[::-1]) if backward else None
    else:  # sample i at k = i, or backwards k = −(n_steps − i): t = k·step runs from n_steps·dt down to 0
        k_of = (lambda i: jnp.asarray(i - n_steps, dtype)) if backward else (lambda i: jnp.asarray(i, dtype))
        traj, _ = scan_samples(
            formation, y0, advance, k_of, step, integrator, emulator=False, n_samples=n_steps + 1, length=length
        )
        rows = jnp.clip(n_steps - jnp.arange(length), 0, length - 1)
        order_rows = (lambda x: x[rows]) if backward else None
    if not backward:
        return traj
    traj = jax.tree.map(order_rows, traj)  # t = -k·(-dt): samples from the end back to 0, reversed
    return dataclasses.replace(traj, wheel_angles=traj.wheel_angles - traj.wheel_angles[0])


_bucketed_rollout = quick_jit(_ik_rollout, persist=True, static_argnames=("integrator", "order", "length"))


def _leading(tree, n: int):
    """The first ``n`` rows of every leaf with rows: copied on the host when concrete (a program for each
    (bucket, n), ~35 ms apiece in a first call and again for every new step count, had done the copy), in the
    caller's trace otherwise."""
    host = array_namespace(tree) is np

    def cut(x):
        if not x.ndim:
            return x
        return device_array(np.asarray(x)[:n]) if host else x[:n]

    return jax.tree.map(cut, tree)


def rollout_steps(formation, motion, beta_f0, dt, n_steps: int, integrator, order: int = 2) -> Trajectory:
    """The compiled core of :func:`rollout`, without argument checks (``dt`` may be traced; ``integrator`` an
    object; ``order`` 1 skips the jerks, NaN), shared by every caller (the path table, tracking, control).

    Called at top level (concrete arguments) it compiles once per (shapes, motion kind, integrator, order),
    :func:`length_bucket` of the sample count and size bucket of the motion's pieces (:meth:`Motion.padded`):
    ``n_steps`` and ``dt`` are traced, the loop runs exactly ``n_steps`` steps and the samples are cut to
    ``n_steps + 1`` (a second small program per count). Inside a caller's trace (``jit``, ``grad``, ``vmap``) it
    is the ``lax.scan`` over exactly ``n_steps + 1`` samples, differentiable in both modes, inlined into the
    caller's program.

    ``beta_f0`` is β_f at the first sample, or, for a motion with ``facing == "backward"``, at the last: the
    junction angles are then integrated from t = n_steps·dt backwards in time (the direction in which they are
    stable), the same loop with step −dt, and the samples returned in time order with α(0) = 0.
    """
    if not top_level():
        return _ik_rollout(formation, motion, beta_f0, dt, n_steps, integrator, order)
    motion = motion.padded()  # the pieces to their bucket: profiles of similar size share the program
    length = length_bucket(n_steps + 1)
    dt = device_array(dt, beta_f0.dtype)  # a Python float (weakly typed) and an array share the program
    rows = _bucketed_rollout(formation, motion, beta_f0, dt, device_array(n_steps), integrator, order, length)
    return rows if length == n_steps + 1 else _leading(rows, n_steps + 1)


rollout_steps._cache_size = _bucketed_rollout._cache_size


def streamed(formation, motion, beta_f0, dt, n_steps, integrator, fold, init, *, order):
    """The rollout with the emulator streamed beside it, its records folded by ``fold`` (for batch metrics):
    memory does not grow with ``n_steps``, which may be traced (the loop runs exactly ``n_steps`` steps, one
    program for every count). Not jitted (the caller's batch is); not reverse-differentiable."""
    y0, advance = _ik_source(formation, motion, beta_f0, dt, integrator, order)
    dtype = beta_f0.dtype
    return scan_samples(
        formation, y0, advance, lambda i: jnp.asarray(i, dtype), dt, integrator, emulator=True, fold=fold,
        init=init, n_samples=n_steps + 1,
    )  # fmt: skip


def check_horizon(motion: Motion, dt: float, n_steps: int) -> None:
    """A backward-facing motion's junction angles are pinned to π at t = n_steps·dt, so the steps must reach the
    motion's end (ValueError otherwise: pinned mid-manoeuvre, the reference would be wrong)."""
    if motion.facing == "backward" and n_steps * dt < motion.duration - 1e-9:
        raise ValueError(
            f"n_steps={n_steps} at dt={dt} ends at {n_steps * dt:g} s, before the motion's end at "
            f"{motion.duration:g} s: a backward-facing motion's junction angles are integrated from its end; give "
            f"n_steps >= {motion.n_steps(dt)} (or leave it out)"
        )


def initial_angles(formation: Formation, beta_f0, motion: Motion | None = None):
    """β_f(0) (n,) checked, default zeros (robots along the beam), in the formation's float dtype.

    For a backward-facing ``motion`` it is β_f at the motion's end instead, π (robots aligned behind the beam's
    direction of travel, pushing it); a start angle cannot be given there (:func:`rollout` says why).
    """
    n = formation.n_robots
    dtype = jnp.result_type(formation.beam_length, float)
    if motion is not None and motion.facing == "backward":
        if beta_f0 is not None:
            raise ValueError(
                f"beta_f0={_checks.describe(beta_f0)} cannot be given for a motion with facing='backward': its "
                "junction angles are unstable forwards in time, so the reference is integrated from the end "
                "(beta_f = pi) backwards; drop beta_f0, and to run a real formation from another start use "
                "jb.control.closed_loop (initial offsets in jb.control.Disturbance)"
            )
        return device_array(np.full((n,), np.pi, dtype))
    return device_array(np.zeros((n,), dtype)) if beta_f0 is None else _checks.shapes(beta_f0=(beta_f0, (n,)))[0]


def rollout(
    formation: Formation,
    motion: Motion,
    dt: float = 0.01,
    *,
    n_steps: int | None = None,
    beta_f0=None,
    integrator="rk4",
    limits: WheelLimits | None = None,
) -> Trajectory:
    """IK-driven rollout of one formation following a beam ``motion`` (jit/vmap/grad-able over its arguments).

    Args:
        formation: the geometry (one formation; ``jax.vmap`` for a batch).
        motion: a :class:`~jaxbeam.motion.Motion` (:class:`~jaxbeam.motion.PathMotion`,
            :class:`~jaxbeam.motion.SplineMotion`).
        dt: step in seconds (> 0).
        n_steps: number of steps; default covers ``motion.duration`` (read from a concrete motion, also one
            closed over inside ``jit``; a traced motion needs ``n_steps``).
        beta_f0: initial junction angles β_f (n,), rad; default 0 (robots along the beam). Not for a motion with
            ``facing="backward"``: its β_f are integrated from the end (β_f = π) backwards in time.
        integrator: ``"rk4"`` (default), ``"heun"``, ``"euler"`` or an integrator object.
        limits: optional :class:`~jaxbeam.limits.WheelLimits`: a :class:`~jaxbeam.limits.LimitWarning` names each
            limit the rollout exceeds, where and why (:func:`~jaxbeam.limits.limit_report`). Needs concrete
            values: under ``jit``/``vmap`` call ``jb.limit_report`` on the result instead.

    Returns:
        A :class:`Trajectory` with N = n_steps + 1 samples at t = 0, dt, …, n_steps·dt.

    Example:
        >>> import jaxbeam as jb
        >>> track = jb.corner_track()
        >>> traj = jb.rollout(jb.Formation(), jb.PathMotion(track, jb.speed_profile(track)), dt=0.1)
        >>> traj.wheel_rates.shape
        (536, 2, 2)
    """
    dt = _checks.positive("dt", dt, "the time step in seconds")
    if not isinstance(formation, Formation):
        raise ValueError(f"formation={_checks.describe(formation)} must be a jaxbeam Formation")
    if jnp.ndim(formation.beam_length) != 0:
        raise ValueError("formation is a batch; rollout takes one formation (use jax.vmap or jb.sweep)")
    if not isinstance(motion, Motion):
        raise ValueError(
            f"motion={_checks.describe(motion)} must be a jaxbeam Motion (jb.PathMotion or jb.SplineMotion)"
        )
    integrator = resolve(integrator)
    n_steps = motion.n_steps(dt) if n_steps is None else count("n_steps", n_steps)
    check_horizon(motion, dt, n_steps)
    beta_f0 = initial_angles(formation, beta_f0, motion)
    if limits is not None and not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={_checks.describe(limits)} must be a jaxbeam.WheelLimits or None")
    traj = rollout_steps(formation, motion, beta_f0, device_array(dt, beta_f0.dtype), n_steps, integrator)
    if limits is not None:
        _warn_limits(formation, traj, limits, stacklevel=3)
    return traj


def _warn_limits(formation, traj, limits, stacklevel):
    """A :class:`~jaxbeam.limits.LimitWarning` per exceeded limit of a concrete trajectory."""
    if isinstance(traj.t, jax.core.Tracer):
        raise ValueError(
            "limits= needs concrete values, but this rollout is traced (inside jit/vmap/grad): drop limits= there "
            "and call jb.limit_report(formation, traj, limits) on the result"
        )
    for message in limit_report(formation, traj, limits).messages():
        warnings.warn(message, LimitWarning, stacklevel=stacklevel)


def count(name: str, value) -> int:
    """A whole number >= 1 (a static count such as ``n_steps``); ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or int(_checks.positive(name, value, "a whole number >= 1")) != value:
        raise ValueError(f"{name}={value!r} is invalid; give a whole number >= 1")
    return int(value)


def simulate(
    formation: Formation,
    track: Track,
    profile: Profile,
    dt: float = 0.01,
    *,
    beta_f0=None,
    n_steps: int | None = None,
    integrator="rk4",
    limits: WheelLimits | None = None,
) -> Trajectory:
    """Shorthand for ``rollout(formation, PathMotion(track, profile), dt, ...)``: M along the track at the
    profile's speed, the beam tangent to it (paper Figs 3–7). Arguments as for :func:`rollout` (``limits``
    warns of every limit exceeded, where and why).

    Example:
        >>> import jaxbeam as jb
        >>> track = jb.make_track([jb.Straight(1.0)])
        >>> traj = jb.simulate(jb.Formation(), track, jb.speed_profile(track, 0.3), 0.1, limits=jb.WheelLimits(4.0))
        ... # doctest: +SKIP
        LimitWarning: max_rate = 4 rad/s exceeded by 50.0% (peak 6 rad/s at t = ..., robot 1 wheel B): the speed of
        M alone, 0.3 m/s, needs v/r = 6 rad/s on every wheel on a straight (r = 0.05 m); max_rate is 4: ...
    """
    if limits is not None and not isinstance(limits, WheelLimits):
        raise ValueError(f"limits={_checks.describe(limits)} must be a jaxbeam.WheelLimits or None")
    traj = rollout(formation, PathMotion(track, profile), dt, n_steps=n_steps, beta_f0=beta_f0, integrator=integrator)
    if limits is not None:
        _warn_limits(formation, traj, limits, stacklevel=3)
    return traj


def _emulation(formation, traj, n_samples, integrator):
    """The emulator over the rows of ``traj``: a ``lax.scan`` over all of them (``n_samples`` None), or the while
    loop over the first ``n_samples`` (traced) of a trajectory padded to its length bucket."""
    dt = traj.t[1] - traj.t[0]
    rows = traj if n_samples is None else (lambda i: jax.tree.map(lambda x: x[i], traj))
    length = traj.t.shape[0]
    _, e = scan_samples(
        formation, None, lambda y, row: (y, row), rows, dt, integrator, emulator=True, n_samples=n_samples,
        length=length,
    )  # fmt: skip
    drift = e.drift if n_samples is None else jnp.where(jnp.arange(length) < n_samples, e.drift, -jnp.inf)
    return Emulation(traj.t, e.state.pose, e.state.beta_f, e.state.wheel_angles, e.residual, e.drift, jnp.max(drift))


_bucketed_emulation = quick_jit(_emulation, persist=True, static_argnames=("integrator",))


def _padded(tree, length: int):
    """Every leaf's rows padded with zeros to ``length``: on the host when concrete (as :func:`_leading`), in the
    caller's trace otherwise."""
    xp = array_namespace(tree)

    def pad(x):
        x = xp.pad(xp.asarray(x), [(0, length - x.shape[0])] + [(0, 0)] * (x.ndim - 1))
        return device_array(x) if xp is np else x

    return jax.tree.map(pad, tree)


def emulate(formation: Formation, traj: Trajectory, *, integrator="rk4") -> Emulation:
    """The paper's emulator: integrates pose, β_f and α from the sampled wheel rates by forward kinematics.

    Between samples the wheel rates follow the cubic Hermite interpolant of ``traj.wheel_rates`` and
    ``traj.wheel_accel`` (O(dt⁴)), so the emulated path converges to the commanded one at the integrator's
    order (up to 4) as dt shrinks. :func:`jaxbeam.sweep` streams the same emulator beside its rollouts.

    Args:
        formation: the geometry. traj: a :class:`Trajectory` (uniform ``t``, at least 2 samples); its first
            pose, β_f and wheel angles are the initial state and its poses the commanded path.

    Returns:
        An :class:`Emulation`.
    """
    if not isinstance(traj, Trajectory):
        raise ValueError(f"traj={type(traj).__name__} must be a jaxbeam Trajectory (from jb.rollout/jb.simulate)")
    if traj.t.ndim != 1 or traj.t.shape[0] < 2:
        raise ValueError(f"traj has {traj.t.shape[0] if traj.t.ndim else 0} sample(s); the emulator needs at least 2")
    integrator = resolve(integrator)
    if not top_level():
        return _emulation(formation, traj, None, integrator)
    n, length = traj.t.shape[0], length_bucket(traj.t.shape[0])
    if length == n:
        return _bucketed_emulation(formation, traj, device_array(n), integrator)
    return _leading(_bucketed_emulation(formation, _padded(traj, length), device_array(n), integrator), n)
