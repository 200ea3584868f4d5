"""Closed-loop control of a beam formation: a disturbed plant, LQR gains from autodiff, Monte Carlo robustness.

The paper builds the inverse kinematics "to build the control system" and drives its emulator open loop. Here
the same model closes the loop:

* **Reference** (:func:`reference`): the beam motion's IK rollout (:func:`jaxbeam.rollout`) at the controller's
  step dt: poses, junction angles and wheel rates at t_k = k·dt, and the *feed-forward* command held over each
  step [t_k, t_k+1), the mean of the reference wheel rates at its two ends (second order in dt). For a
  backward-facing :class:`~jaxbeam.motion.PathMotion` the junction angles come from the end, integrated
  backwards in time (they are unstable forwards).
* **Plant** (:func:`plant_step`, with a :class:`Disturbance`): the motor rates are the command plus noise,
  saturated; the wheels put ``applied = wheel_radius_scale · motor`` on the floor (rad/s of a nominal wheel:
  a 1 % larger wheel rolls 1 % further). Held over the step, the applied rates move the formation through the
  forward kinematics (:func:`jaxbeam.forward_kinematics`, least squares when the wheels disagree, the slip
  residual recorded), integrated by one RK4 step of dt. The controller measures pose and β_f with noise.
* **LQR** (:func:`lqr`): the state x = (x_M, y_M, φ, β_1f … β_nf), the input u = the 2n wheel rates. The plant's
  step map x_k+1 = F(x_k, u_k) is linearised along the reference by ``jax.jacfwd`` (A_k = ∂F/∂x, B_k = ∂F/∂u),
  and a discrete Riccati recursion runs backwards in one ``lax.scan``; the command is u_k = u_ff,k − K_k e_k
  with e_k the measured state minus the reference (angles wrapped). No transcribed Jacobian anywhere.
* **Baseline** (:func:`kanayama`): each robot tracks its own reference axle pose with Kanayama's law, the
  robots unaware of each other.
* :func:`closed_loop` runs one disturbed formation through :func:`jaxbeam.rollout.scan_samples`, the library's
  one scan; :func:`monte_carlo` vmaps it over random keys (and formations), folding each run into its summary
  inside the scan so memory does not grow with the runs' length.

Units: m, rad, s; wheel rates in rad/s. Everything is written for one formation and jit/vmap-able over keys,
disturbances and controllers (``jax.vmap(lambda k: closed_loop(f, m, ctrl, dist, dt, k).max_error)(keys)``).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks, integrators
from jaxbeam._compile import device_array, quick_jit
from jaxbeam._numerics import safe_norm
from jaxbeam._pytree import pytree_dataclass
from jaxbeam.dh import axle_poses
from jaxbeam.formation import Formation
from jaxbeam.integrators import RK4
from jaxbeam.kinematics import forward_kinematics
from jaxbeam.limits import TracedLimits, WheelLimits
from jaxbeam.metrics import JACKKNIFE_BOUND
from jaxbeam.motion import Motion
from jaxbeam.rollout import check_horizon, count, initial_angles, rollout_steps, scan_samples

__all__ = [
    "LQR",
    "ClosedLoop",
    "Disturbance",
    "Kanayama",
    "MonteCarlo",
    "Reference",
    "closed_loop",
    "kanayama",
    "lqr",
    "monte_carlo",
    "plant_step",
    "reference",
]

#: Default LQR weights (Bryson's rule: 1 / acceptable deviation²): 1 cm in x_M, y_M; 0.02 rad in φ; 0.05 rad in
#: each β_if; 1 rad/s in each wheel rate.
DEFAULT_TOLERANCES = {"position": 0.01, "heading": 0.02, "beta": 0.05, "wheel_rate": 1.0}


def _wrap(angle):
    """An angle wrapped to [−π, π)."""
    return jnp.mod(angle + jnp.pi, 2 * jnp.pi) - jnp.pi


def _is_traced(*values) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(values))


@pytree_dataclass
class Disturbance:
    """What the real formation does differently from the model; the default disturbs nothing.

    Args:
        wheel_radius_scale: true radius / nominal radius per wheel, shape (n, 2) (column 0 wheel B, 1 wheel C) or
            a scalar for all: a wheel of scale 1.01 rolls 1 % further per radian. > 0.
        radius_noise: σ of a random relative error of every wheel's radius, drawn once per run (manufacturing
            tolerance, tyre wear): the scale of a run is ``wheel_radius_scale · (1 + radius_noise · N(0, 1))``
            (keep it small: a draw below −1/radius_noise would make a radius negative).
        rate_noise: σ of white Gaussian noise on every motor rate, drawn per step and held over it, rad/s. >= 0.
        pose_noise: σ of the measurement noise on (x_M, y_M, φ), m and rad: a scalar for all three or shape (3,).
        beta_noise: σ of the measurement noise on each β_if, rad (scalar or (n,)).
        initial_offset: (dx, dy, dφ) of the true start from the reference's, m, m, rad (world frame).
        initial_beta_offset: offset of the true β_f(0) from the reference's, rad (scalar or (n,)).
        saturate: optional :class:`~jaxbeam.limits.WheelLimits`: the motors clip their rate to ``max_rate`` and,
            when set, change it by at most ``max_accel``·dt per step (``max_jerk``, ``max_speed`` are not
            motor limits and are ignored here). Held as :class:`~jaxbeam.limits.TracedLimits` (arrays), so other
            limit values reuse the compiled loop.

    Noise is drawn from the key given to :func:`closed_loop`: with ``radii, steps = jax.random.split(key)``, the
    radii from ``radii`` and step k from ``jax.random.fold_in(steps, k)``, so the same key gives the same run,
    batched or not. All array fields are
    pytree leaves (vmap over disturbances).
    """

    wheel_radius_scale: jax.Array = 1.0
    radius_noise: jax.Array = 0.0
    rate_noise: jax.Array = 0.0
    pose_noise: jax.Array = 0.0
    beta_noise: jax.Array = 0.0
    initial_offset: jax.Array = (0.0, 0.0, 0.0)
    initial_beta_offset: jax.Array = 0.0
    saturate: WheelLimits | TracedLimits | None = None

    def __post_init__(self):
        names = ("wheel_radius_scale", "radius_noise", "rate_noise", "pose_noise", "beta_noise", "initial_offset")
        names += ("initial_beta_offset",)
        if isinstance(self.saturate, WheelLimits):
            object.__setattr__(self, "saturate", TracedLimits.of(self.saturate))
        if _is_traced(*(getattr(self, n) for n in names)):
            for name in names:
                object.__setattr__(self, name, jnp.asarray(getattr(self, name)))
            return
        for name in names:
            object.__setattr__(self, name, _checks.as_float(f"Disturbance: {name}", getattr(self, name)))
        if self.saturate is not None and not isinstance(self.saturate, TracedLimits):
            raise ValueError(
                f"Disturbance: saturate={_checks.describe(self.saturate)} must be a jaxbeam.WheelLimits or None"
            )
        shapes = {
            "wheel_radius_scale": "a scalar or shape (n, 2) (one per wheel)",
            "radius_noise": "a scalar (a fraction of the radius)",
            "rate_noise": "a scalar (rad/s)",
            "pose_noise": "a scalar or shape (3,) for (x_M, y_M, φ)",
            "beta_noise": "a scalar or shape (n,)",
            "initial_offset": "shape (3,): (dx, dy, dφ) in m, m, rad",
            "initial_beta_offset": "a scalar or shape (n,)",
        }
        allowed = {
            "wheel_radius_scale": lambda s: s == () or (len(s) == 2 and s[1] == 2),
            "radius_noise": lambda s: s == (),
            "rate_noise": lambda s: s == (),
            "pose_noise": lambda s: s in ((), (3,)),
            "beta_noise": lambda s: len(s) <= 1,
            "initial_offset": lambda s: s == (3,),
            "initial_beta_offset": lambda s: len(s) <= 1,
        }
        for name in names:
            value = np.asarray(getattr(self, name))
            if not allowed[name](value.shape):
                raise ValueError(f"Disturbance: {name} has shape {value.shape}; give {shapes[name]}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Disturbance: {name}={value.tolist()} contains NaN or inf; give finite numbers")
        scale = np.asarray(self.wheel_radius_scale)
        if np.any(scale <= 0):
            raise ValueError(
                f"Disturbance: wheel_radius_scale={scale.tolist()} must be > 0 (true radius / nominal radius, "
                "e.g. 1.01 for a wheel 1 % larger)"
            )
        for name in ("radius_noise", "rate_noise", "pose_noise", "beta_noise"):
            if np.any(np.asarray(getattr(self, name)) < 0):
                raise ValueError(f"Disturbance: {name}={np.asarray(getattr(self, name)).tolist()} is a σ; give >= 0")

    def check(self, n: int) -> None:
        """Checks the per-robot shapes against a formation of ``n`` robots (ValueError naming the field)."""
        for name, shape in (("wheel_radius_scale", (n, 2)), ("beta_noise", (n,)), ("initial_beta_offset", (n,))):
            value = jnp.shape(getattr(self, name))
            if value not in ((), shape):
                raise ValueError(
                    f"Disturbance: {name} has shape {value} but the formation has {n} robots; give a scalar or "
                    f"shape {shape}"
                )


@pytree_dataclass
class Reference:
    """The reference a controller follows, sampled at t_k = k·dt, N samples.

    Attributes:
        t: (N,) s. pose: (N, 3) (x_M, y_M, φ). beta_f: (N, n) rad. wheel_rates: (N, n, 2) the IK wheel rates at
        t_k, rad/s. feedforward: (N, n, 2) the command held over [t_k, t_k+1): the mean of the wheel rates at the
        step's two ends (the last sample's own rates), rad/s.
    """

    t: jax.Array
    pose: jax.Array
    beta_f: jax.Array
    wheel_rates: jax.Array
    feedforward: jax.Array

    @property
    def state(self):
        """The reference state x_k = (x_M, y_M, φ, β_f), (N, 3 + n)."""
        return jnp.concatenate([self.pose, self.beta_f], -1)


def _check_formation(formation, *, batch_ok=False):
    if not isinstance(formation, Formation):
        raise ValueError(f"formation={_checks.describe(formation)} must be a jaxbeam Formation")
    if jnp.ndim(formation.beam_length) > (1 if batch_ok else 0):
        raise ValueError(
            "formation is a batch; this function takes one formation"
            + (" or a batch with one leading axis (jaxbeam.stack)" if batch_ok else " (use jax.vmap)")
        )


def _check_motion(motion):
    if not isinstance(motion, Motion):
        raise ValueError(
            f"motion={_checks.describe(motion)} must be a jaxbeam Motion (jb.PathMotion or jb.SplineMotion)"
        )


def _reference(formation, motion, dt, n_steps) -> Reference:
    beta = initial_angles(formation, None, motion)  # β_f(0) = 0, or β_f(T) = π facing backward
    traj = rollout_steps(formation, motion, beta, device_array(dt, beta.dtype), n_steps, RK4(), order=1)
    return Reference(traj.t, traj.pose, traj.beta_f, traj.wheel_rates, _feedforward(traj.wheel_rates))


@quick_jit
def _feedforward(w):
    """The rates held over each step (N, n, 2): the mean of its two samples' (the last sample's own)."""
    return jnp.concatenate([(w[:-1] + w[1:]) / 2, w[-1:]])


def reference(formation: Formation, motion: Motion, dt: float = 0.01, *, n_steps: int | None = None) -> Reference:
    """The :class:`Reference` of ``motion`` for one formation at step ``dt``: its IK rollout and feed-forward.

    Args:
        formation: one formation. motion: a :class:`~jaxbeam.motion.Motion` (forward or backward-facing).
        dt: the controller's step, s. n_steps: steps (default: cover ``motion.duration``).

    Returns:
        A :class:`Reference` with N = n_steps + 1 samples.
    """
    _check_formation(formation)
    _check_motion(motion)
    dt = _checks.positive("dt", dt, "the controller's time step in seconds")
    n_steps = motion.n_steps(dt) if n_steps is None else count("n_steps", n_steps)
    check_horizon(motion, dt, n_steps)
    return _reference(formation, motion, dt, n_steps)


def plant_step(formation: Formation, pose, beta_f, applied, dt):
    """The true motion over one controller step: wheel rates ``applied`` held constant for ``dt`` seconds.

    One RK4 step of the forward kinematics (:func:`jaxbeam.forward_kinematics`: the least-squares twist and
    β̇_f of the applied rates). This is the map F(x, u) whose Jacobians the LQR uses.

    Args:
        formation: one formation. pose: (3,). beta_f: (n,) rad. applied: (n, 2) rad/s. dt: s.

    Returns:
        ``(pose, beta_f, slip)`` at t + dt, and the FK slip residual at the start (m/s).
    """
    _check_formation(formation)
    n = formation.n_robots
    pose, beta_f, applied = _checks.shapes(pose=(pose, (3,)), beta_f=(beta_f, (n,)), applied=(applied, (n, 2)))
    if not isinstance(dt, jax.core.Tracer):
        dt = _checks.positive("dt", dt, "the step in seconds")
    return _plant_step(formation, pose, beta_f, applied, dt)


@quick_jit
def _plant_step(formation, pose, beta_f, applied, dt):
    def rates(_, x):
        twist, beta_f_dot, _ = forward_kinematics(formation, x[:3], x[3:], applied)
        return jnp.concatenate([twist, beta_f_dot])

    twist, beta_f_dot, slip = forward_kinematics(formation, pose, beta_f, applied)  # the first stage, and the slip
    first = jnp.concatenate([twist, beta_f_dot])
    x = integrators.scanned_step(RK4(), rates, 0.0, jnp.concatenate([pose, beta_f]), dt, first)
    return x[:3], x[3:], slip


def _step_map(formation, x, u, dt):
    """F(x, u): :func:`plant_step` on the flat state, every stage in the scan (the same numbers; a smaller program
    for ``jax.jacfwd``, which compiles in half the time without the separate first stage)."""
    w = u.reshape(formation.n_robots, 2)

    def rates(_, x):
        twist, beta_f_dot, _ = forward_kinematics(formation, x[:3], x[3:], w)
        return jnp.concatenate([twist, beta_f_dot])

    return integrators.scanned_step(RK4(), rates, 0.0, x, dt)


def _state_error(x, x_ref):
    """x − x_ref with every angle (φ, β_f) wrapped to [−π, π)."""
    e = x - x_ref
    return jnp.concatenate([e[..., :2], _wrap(e[..., 2:])], -1)


@pytree_dataclass(static=("dt",))
class LQR:
    """A time-varying LQR along a :class:`Reference`: u_k = u_ff,k − K_k (x̂_k − x_ref,k).

    Attributes:
        reference: the :class:`Reference`. gains: K_k, (N, 2n, 3 + n): rows the wheel rates robot by robot
            (B, C), columns (x_M, y_M, φ, β_1f … β_nf); the last row repeats the one before (no step follows).
        A: (N − 1, 3 + n, 3 + n), B: (N − 1, 3 + n, 2n): the linearised step map along the reference.
        cost_to_go: P_0, (3 + n, 3 + n), the Riccati solution at t = 0. dt: the step the gains are for, s (static).
    """

    reference: Reference
    gains: jax.Array
    A: jax.Array
    B: jax.Array
    cost_to_go: jax.Array
    dt: float

    def command(self, formation, k, pose, beta_f):
        """The command (n, 2) at sample ``k`` for the measured ``pose`` (3,) and ``beta_f`` (n,)."""
        x = jnp.concatenate([pose, beta_f])
        u = -self.gains[k] @ _state_error(x, self.reference.state[k])
        return self.reference.feedforward[k] + u.reshape(-1, 2)


@pytree_dataclass(static=("dt",))
class Kanayama:
    """The baseline: every robot tracks its own reference axle pose (A_i, β_i) with Kanayama's law (1990).

    With e = (e_x, e_y) the reference axle position minus the robot's in the robot's frame, e_θ = β_i,ref − β_i,
    and (v_r, ω_r) the reference's forward speed and turn rate of the robot (from the feed-forward wheel rates):
    v = v_r cos e_θ + k_x e_x, ω = ω_r + k_y v_r e_y + k_θ |v_r| sin e_θ (|v_r|: the same law in reverse). The
    robots ignore the beam; the least-squares plant absorbs their disagreement as slip.

    Attributes:
        reference: the :class:`Reference`. k_x: 1/s. k_y: 1/m². k_theta: 1/m. dt: s (static).
    """

    reference: Reference
    k_x: jax.Array
    k_y: jax.Array
    k_theta: jax.Array
    dt: float

    def command(self, formation, k, pose, beta_f):
        ref = self.reference
        axle, heading = axle_poses(formation, pose, beta_f)
        axle_ref, _ = axle_poses(formation, ref.pose[k], ref.beta_f[k])
        d = axle_ref - axle
        e_x = heading[:, 0] * d[:, 0] + heading[:, 1] * d[:, 1]
        e_y = -heading[:, 1] * d[:, 0] + heading[:, 0] * d[:, 1]
        e_theta = _wrap(ref.pose[k, 2] + ref.beta_f[k] - pose[2] - beta_f)
        r, l1 = formation.wheel_radius, formation.half_track
        w = ref.feedforward[k]
        v_r, omega_r = r * (w[:, 0] + w[:, 1]) / 2, r * (w[:, 0] - w[:, 1]) / (2 * l1)
        v = v_r * jnp.cos(e_theta) + self.k_x * e_x
        omega = omega_r + self.k_y * v_r * e_y + self.k_theta * jnp.abs(v_r) * jnp.sin(e_theta)
        return jnp.stack([(v + omega * l1) / r, (v - omega * l1) / r], -1)


@pytree_dataclass(static=("dt",))
class _FeedForward:
    """Open loop: the reference's feed-forward wheel rates, whatever happens."""

    reference: Reference
    dt: float

    def command(self, formation, k, pose, beta_f):
        return self.reference.feedforward[k]


def _weights(name, value, size, default):
    """A symmetric PSD weight matrix (size, size) from None (the default diagonal), a vector, or a matrix."""
    value = default if value is None else _checks.as_float(name, value)
    value = jnp.asarray(value)
    if value.ndim == 0:
        value = jnp.full((size,), value)
    if value.shape == (size,):
        value = jnp.diag(value)
    if value.shape != (size, size):
        raise ValueError(
            f"{name} has shape {tuple(value.shape)}; give ({size},) diagonal weights or a ({size}, {size}) matrix"
        )
    m = np.asarray(value)
    if not np.all(np.isfinite(m)) or not np.allclose(m, m.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"{name} must be a finite symmetric matrix (weights of the LQR cost)")
    eig = np.linalg.eigvalsh(m)
    if eig.min() < -1e-9 * max(1.0, abs(eig.max())):
        raise ValueError(f"{name} has a negative eigenvalue {eig.min():.3g}; the LQR weights must be >= 0")
    return value


def _riccati(A, B, Q, R, Q_final):
    """Discrete Riccati recursion backwards over the steps: gains K_k (N − 1, m, s) and P_0."""

    def back(P, ab):
        a, b = ab
        bp = b.T @ P
        k = jnp.linalg.solve(R + bp @ b, bp @ a)
        p = Q + a.T @ P @ (a - b @ k)
        return (p + p.T) / 2, k

    P0, gains = jax.lax.scan(back, Q_final, (A, B), reverse=True)
    return gains, P0


@jax.jit
def _lqr_core(formation, ref: Reference, dt, Q, R, Q_final):
    x, u = ref.state[:-1], ref.feedforward[:-1].reshape(ref.t.shape[0] - 1, -1)
    jac = jax.vmap(jax.jacfwd(lambda x, u: _step_map(formation, x, u, dt), argnums=(0, 1)))
    A, B = jac(x, u)
    gains, P0 = _riccati(A, B, Q, R, Q_final)
    return jnp.concatenate([gains, gains[-1:]]), A, B, P0


def lqr(
    formation: Formation,
    motion: Motion,
    dt: float = 0.01,
    *,
    q=None,
    r=None,
    q_final=None,
    n_steps: int | None = None,
) -> LQR:
    """Time-varying LQR gains along ``motion``, from the autodiff linearisation of the plant's step map.

    Minimises Σ_k e_kᵀ Q e_k + δu_kᵀ R δu_k + e_Nᵀ Q_f e_N for the linearised error dynamics e_k+1 = A_k e_k +
    B_k δu_k, with A_k, B_k = ``jax.jacfwd`` of :func:`plant_step` at the reference (x_k, u_ff,k); the discrete
    Riccati recursion runs backwards in one ``lax.scan``.

    Args:
        formation: one formation, or a batch (leading axis B; every leaf of the result gains that axis).
        motion: the reference beam motion (:class:`~jaxbeam.motion.PathMotion`, also backward-facing, or
            :class:`~jaxbeam.motion.SplineMotion`).
        dt: the controller's step, s (the plant holds each command for dt).
        q: state weights: (3 + n,) diagonal or (3 + n, 3 + n), for (x_M, y_M, φ, β_f) errors in m and rad.
            Default (Bryson's rule) 1/0.01² per m², 1/0.02² per rad² of φ, 1/0.05² per rad² of β_if.
        r: input weights: (2n,) or (2n, 2n), per (rad/s)² of wheel-rate correction (robot by robot, B then C);
            a scalar for all. Default 1. q_final: the terminal weight Q_f (default ``q``).
        n_steps: steps (default: cover ``motion.duration``).

    Returns:
        An :class:`LQR`.

    Example:
        >>> import jax, jaxbeam as jb
        >>> track = jb.make_track([jb.Straight(1.0)])
        >>> ctrl = jb.control.lqr(jb.Formation(), jb.PathMotion(track, jb.speed_profile(track, 0.2)), dt=0.05)
        >>> ctrl.gains.shape[1:]
        (4, 5)
    """
    _check_formation(formation, batch_ok=True)
    _check_motion(motion)
    dt = _checks.positive("dt", dt, "the controller's time step in seconds")
    n_steps = motion.n_steps(dt) if n_steps is None else count("n_steps", n_steps)
    check_horizon(motion, dt, n_steps)
    n = formation.n_robots
    tol = DEFAULT_TOLERANCES
    q_default = jnp.array([tol["position"]] * 2 + [tol["heading"]] + [tol["beta"]] * n) ** -2.0
    Q = _weights("q", q, 3 + n, q_default)
    R = _weights("r", r, 2 * n, jnp.full((2 * n,), tol["wheel_rate"] ** -2.0))
    if np.linalg.eigvalsh(np.asarray(R)).min() <= 0:
        raise ValueError("r must be positive definite (every wheel-rate correction must cost something)")
    Q_final = Q if q_final is None else _weights("q_final", q_final, 3 + n, None)

    if formation.batch_shape:  # one program for the batch (eagerly, vmap would run it operation by operation)
        return LQR(*_lqr_batch(formation, motion, dt, Q, R, Q_final, n_steps=n_steps), dt)
    return LQR(*_lqr_one(formation, motion, dt, Q, R, Q_final, n_steps), dt)


def _lqr_one(formation, motion, dt, Q, R, Q_final, n_steps):
    """One formation's reference and ``(gains, A, B, P0)``: :class:`LQR`'s fields but ``dt``."""
    ref = _reference(formation, motion, dt, n_steps)
    dtype = ref.pose.dtype
    weights = (device_array(m, dtype) for m in (Q, R, Q_final))
    gains, A, B, P0 = _lqr_core(formation, ref, device_array(dt, dtype), *weights)
    return ref, gains, A, B, P0


@quick_jit(static_argnames=("n_steps",))
def _lqr_batch(formations, motion, dt, Q, R, Q_final, *, n_steps):
    return jax.vmap(lambda f: _lqr_one(f, motion, dt, Q, R, Q_final, n_steps))(formations)


def kanayama(
    formation: Formation,
    motion: Motion,
    dt: float = 0.01,
    *,
    k_x: float = 2.0,
    k_y: float = 50.0,
    k_theta: float = 10.0,
    n_steps: int | None = None,
) -> Kanayama:
    """The baseline controller (:class:`Kanayama`): each robot tracks its reference axle pose on its own.

    Args:
        formation: one formation. motion: the reference beam motion. dt: step, s.
        k_x: along-track gain, 1/s (default 2). k_y: cross-track gain, 1/m² (default 50). k_theta: heading gain,
            1/m (default 10): our choice, critically damped about v_r ≈ 0.2 m/s.
        n_steps: steps (default: cover ``motion.duration``).
    """
    _check_formation(formation)
    gains = {  # checked before the reference is rolled out: a mistake costs no rollout
        name: _checks.positive(name, v, "a feedback gain")
        for name, v in (("k_x", k_x), ("k_y", k_y), ("k_theta", k_theta))
    }
    ref = reference(formation, motion, dt, n_steps=n_steps)
    dtype = ref.pose.dtype
    return Kanayama(ref, *(jnp.asarray(g, dtype) for g in gains.values()), float(dt))


@pytree_dataclass
class _Sample:
    """One sample of a closed-loop run (see :class:`ClosedLoop`)."""

    t: jax.Array
    pose: jax.Array
    beta_f: jax.Array
    command: jax.Array
    applied: jax.Array
    error: jax.Array
    heading_error: jax.Array
    beta_error: jax.Array
    slip: jax.Array


@pytree_dataclass
class ClosedLoop(_Sample):
    """One disturbed run, sampled at t_k = k·dt (N samples); step k holds ``command[k]`` over [t_k, t_k+1).

    Attributes:
        t: (N,) s. pose: (N, 3) the true beam pose. beta_f: (N, n) the true junction angles, rad.
        command: (N, n, 2) what the controller asked, rad/s. applied: (N, n, 2) what the wheels put on the floor
            (rad/s of a nominal wheel: motor rate after noise and saturation, times the radius scale); replaying
            it through :func:`plant_step` from ``pose[0]``, ``beta_f[0]`` reproduces ``pose`` and ``beta_f``.
        error: (N,) distance of M from the reference's M, m. heading_error: (N,) φ − φ_ref, rad (wrapped).
        beta_error: (N, n) β_f − β_f,ref, rad (wrapped). slip: (N,) the FK residual of the applied rates, m/s.
        reference: the :class:`Reference` followed.
        max_error: max of ``error`` (inf if the run went non-finite), m. final_error: ``error[-1]``, m.
        max_beta_error: max |beta_error|, rad. jackknife: some |β_f − β_f,ref| exceeded 90° (or non-finite).
    """

    reference: Reference
    max_error: jax.Array
    final_error: jax.Array
    max_beta_error: jax.Array
    jackknife: jax.Array


@pytree_dataclass
class _Summary:
    """Running reductions of a run (what :func:`monte_carlo` keeps)."""

    max_error: jax.Array
    final_error: jax.Array
    peak_wheel_rate: jax.Array
    max_beta_error: jax.Array
    max_slip: jax.Array
    finite: jax.Array


def _summary_init(dtype):
    zero = jnp.zeros((), dtype)
    return _Summary(zero, zero, zero, zero, zero, jnp.asarray(True))


def _summary_fold(acc: _Summary, s: _Sample, _=None) -> _Summary:
    finite = _finite(s)
    return _Summary(
        jnp.maximum(acc.max_error, s.error),
        s.error,
        jnp.maximum(acc.peak_wheel_rate, jnp.max(jnp.abs(s.command))),
        jnp.maximum(acc.max_beta_error, jnp.max(jnp.abs(s.beta_error))),
        jnp.maximum(acc.max_slip, s.slip),
        acc.finite & finite,
    )


def _saturated(motor, previous, limits: TracedLimits | None, dt):
    if limits is None:
        return motor
    if limits.max_accel is not None:
        step = limits.max_accel * dt
        motor = previous + jnp.clip(motor - previous, -step, step)
    return jnp.clip(motor, -limits.max_rate, limits.max_rate)


def _run(formation, controller, disturbance: Disturbance, key, *, fold):
    """The disturbed closed loop through the library's one scan; stacked samples or a folded :class:`_Summary`."""
    ref: Reference = controller.reference
    n, dt = formation.n_robots, controller.dt
    dtype = ref.pose.dtype
    d = disturbance
    key_radius, key_steps = jax.random.split(key)
    radius_error = d.radius_noise * jax.random.normal(key_radius, (n, 2), dtype)
    scale = jnp.broadcast_to(jnp.asarray(d.wheel_radius_scale, dtype), (n, 2)) * (1 + radius_error)
    pose0 = ref.pose[0] + jnp.asarray(d.initial_offset, dtype)
    beta0 = ref.beta_f[0] + jnp.asarray(d.initial_beta_offset, dtype)

    def advance(carry, k):
        pose, beta_f, motor_prev = carry
        z = jax.random.normal(jax.random.fold_in(key_steps, k), (3 * n + 3,), dtype)  # one draw per step
        pose_hat = pose + d.pose_noise * z[:3]
        beta_hat = beta_f + d.beta_noise * z[3 : 3 + n]
        command = controller.command(formation, k, pose_hat, beta_hat)
        motor = command + d.rate_noise * z[3 + n :].reshape(n, 2)
        motor = _saturated(motor, motor_prev, d.saturate, dt)
        applied = scale * motor
        pose_next, beta_next, slip = _plant_step(formation, pose, beta_f, applied, dt)
        beta_error = _wrap(beta_f - ref.beta_f[k])
        error = safe_norm(pose[:2] - ref.pose[k, :2])  # NaN-free gradient at zero error
        sample = _Sample(
            ref.t[k], pose, beta_f, command, applied, error, _wrap(pose[2] - ref.pose[k, 2]), beta_error, slip
        )
        return (pose_next, beta_next, motor), sample

    carry = (pose0, beta0, ref.wheel_rates[0])  # the motors start at the reference's rates (at rest: zero)
    ks = jnp.arange(ref.t.shape[0])
    if fold:
        return scan_samples(
            formation, carry, advance, ks, dt, RK4(), emulator=False, fold=_summary_fold, init=_summary_init(dtype)
        )
    samples, _ = scan_samples(formation, carry, advance, ks, dt, RK4(), emulator=False)
    return samples


_run_stacked = jax.jit(lambda f, c, d, k: _run(f, c, d, k, fold=False))
_run_folded = jax.jit(jax.vmap(lambda f, c, d, k: _run(f, c, d, k, fold=True), in_axes=(None, None, None, 0)))


@quick_jit(static_argnames=("n_steps",))
def _references(formations, motion, dt, *, n_steps):
    """The :class:`Reference` of each formation of a batch, one program."""
    return jax.vmap(lambda f: _reference(f, motion, dt, n_steps))(formations)


def _controller_for(formation, motion, controller, dt, n_steps, *, batched=False):
    """The controller to run: ``controller`` (checked against dt and the motion), or open loop for None."""
    if controller is None:
        if batched:
            return _FeedForward(_references(formation, motion, dt, n_steps=n_steps), dt)
        return _FeedForward(_reference(formation, motion, dt, n_steps), dt)
    if not isinstance(controller, (LQR, Kanayama, _FeedForward)):
        raise ValueError(
            f"controller={_checks.describe(controller)} must be None (open loop), jb.control.lqr(...) or "
            "jb.control.kanayama(...)"
        )
    ref = controller.reference
    if ref.t.ndim != (2 if batched else 1):
        raise ValueError(
            "controller is for a batch of formations but formation is one (index it: jax.tree.map(lambda x: x[i], "
            "controller))"
            if ref.t.ndim > 1
            else "controller is for one formation but formation is a batch; build it with jb.control.lqr(batch, ...)"
        )
    if batched and ref.t.shape[0] != formation.batch_shape[0]:
        raise ValueError(f"controller has {ref.t.shape[0]} formations but formation has {formation.batch_shape[0]}")
    if not math.isclose(controller.dt, dt, rel_tol=1e-12):
        raise ValueError(f"controller was built for dt={controller.dt} but dt={dt}; build it with the same dt")
    steps = ref.t.shape[-1] - 1
    if steps != n_steps:
        raise ValueError(
            f"controller covers {steps} steps but the motion needs {n_steps} at dt={dt}; build the controller for "
            "this motion (jb.control.lqr(f, motion, dt))"
        )
    if not _is_traced(ref.pose, motion):  # the same beam motion: its poses at the reference's times, its facing
        end_beta = np.asarray(ref.beta_f[..., -1, :])
        facing = "backward" if np.all(np.abs(end_beta - np.pi) < 1e-9) else "forward"  # a backward one ends at π
        if facing != motion.facing:
            raise ValueError(
                f"controller was built for a motion facing {facing!r} but motion faces {motion.facing!r}; build it "
                "for this motion (jb.control.lqr(f, motion, dt))"
            )
        pose = np.asarray(motion.pose_twist(ref.t[0] if batched else ref.t)[0])
        ref_pose = np.asarray(ref.pose[0] if batched else ref.pose)
        if not np.allclose(pose, ref_pose, rtol=0, atol=1e-9):
            raise ValueError(
                "controller was built for another motion (its reference poses differ from motion's by up to "
                f"{np.max(np.abs(pose - ref_pose)):.3g}); build it for this motion (jb.control.lqr(f, motion, dt))"
            )
    return controller


def _check_key(key):
    typed = isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
    raw = isinstance(key, jax.Array) and key.dtype == jnp.uint32
    if not (typed and key.shape == () or raw and key.shape == (2,)):
        raise ValueError(
            f"key={_checks.describe(key)} must be one JAX random key (jax.random.key(seed)), not a batch of keys"
        )
    return key


def _check_disturbance(disturbance, n):
    disturbance = Disturbance() if disturbance is None else disturbance
    if not isinstance(disturbance, Disturbance):
        raise ValueError(f"disturbance={_checks.describe(disturbance)} must be a jb.control.Disturbance or None")
    disturbance.check(n)
    return disturbance


def _finite(s: _Sample):
    """Whether a sample (or all of a stack of them) is finite: the one test of a run that went non-finite."""
    return jnp.all(jnp.isfinite(s.error)) & jnp.all(jnp.isfinite(s.beta_error)) & jnp.all(jnp.isfinite(s.command))


@quick_jit
def _finish(s: _Sample, ref: Reference) -> ClosedLoop:
    finite = _finite(s)
    max_beta = jnp.max(jnp.abs(s.beta_error))
    return ClosedLoop(
        **{name: getattr(s, name) for name in _Sample.__dataclass_fields__},
        reference=ref,
        max_error=jnp.where(finite, jnp.max(s.error), jnp.inf),
        final_error=s.error[-1],
        max_beta_error=max_beta,
        jackknife=~(max_beta <= JACKKNIFE_BOUND) | ~finite,
    )


def closed_loop(
    formation: Formation,
    motion: Motion,
    controller,
    disturbance: Disturbance | None = None,
    dt: float = 0.01,
    key=None,
    *,
    n_steps: int | None = None,
) -> ClosedLoop:
    """One run of the disturbed formation following ``motion`` under ``controller`` (jit/vmap-able).

    Args:
        formation: one formation. motion: the reference beam motion.
        controller: :func:`lqr`'s or :func:`kanayama`'s result for this formation, motion and ``dt``; ``None``
            runs open loop (the feed-forward wheel rates only).
        disturbance: a :class:`Disturbance` (default none). dt: the step, s (the controller's).
        key: a ``jax.random.key`` for the noise (default ``jax.random.key(0)``).
        n_steps: steps (default: cover ``motion.duration``; the controller must have been built for as many).

    Returns:
        A :class:`ClosedLoop` with N = n_steps + 1 samples.
    """
    _check_formation(formation)
    _check_motion(motion)
    dt = _checks.positive("dt", dt, "the controller's time step in seconds")
    n_steps = motion.n_steps(dt) if n_steps is None else count("n_steps", n_steps)
    controller = _controller_for(formation, motion, controller, dt, n_steps)
    disturbance = _check_disturbance(disturbance, formation.n_robots)
    key = _check_key(jax.random.key(0) if key is None else key)
    return _finish(_run_stacked(formation, controller, disturbance, key), controller.reference)


@pytree_dataclass
class MonteCarlo:
    """Per-run summaries of :func:`monte_carlo`; each array (runs,), or (B, runs) for a batch of formations.

    Attributes:
        max_error: max distance of M from the reference, m (inf for a run that went non-finite).
        final_error: at the end, m. peak_wheel_rate: max |command|, rad/s. max_beta_error: max |β_f − β_f,ref|,
        rad. max_slip: max FK residual, m/s. jackknife: max_beta_error > 90° or non-finite.
    """

    max_error: jax.Array
    final_error: jax.Array
    peak_wheel_rate: jax.Array
    max_beta_error: jax.Array
    max_slip: jax.Array
    jackknife: jax.Array

    def quantiles(self, q=(0.5, 0.9, 0.99)) -> dict[str, np.ndarray]:
        """Empirical quantiles ``q`` of each summary over the runs (last axis; the smallest value with at least a
        fraction q of the runs at or below it): {name: array (len(q),) or (B, len(q))}. A run that went non-finite
        counts as the worst in ``max_error`` (inf) and is left out of the others (NaN there)."""
        q = np.asarray(q, float)
        if q.ndim != 1 or np.any((q < 0) | (q > 1)):
            raise ValueError(f"q={q.tolist()} must be quantiles in [0, 1]")
        names = ("max_error", "final_error", "peak_wheel_rate", "max_beta_error", "max_slip")
        return {  # empirical quantiles (no interpolation): a lost run (max_error inf) is the worst; NaNs are left out
            name: np.moveaxis(np.nanquantile(np.asarray(getattr(self, name)), q, axis=-1, method="inverted_cdf"), 0, -1)
            for name in names
        }

    def jackknife_rate(self):
        """The fraction of runs that jackknifed (per formation for a batch)."""
        return np.mean(np.asarray(self.jackknife), axis=-1)


def monte_carlo(
    formation: Formation,
    motion: Motion,
    controller,
    disturbance: Disturbance | None = None,
    n: int = 1000,
    key=None,
    *,
    dt: float | None = None,
    chunk_size: int | None = None,
    devices=None,
    progress=None,
) -> MonteCarlo:
    """``n`` disturbed runs of :func:`closed_loop`, vmapped and folded into per-run summaries.

    Run i uses ``jax.random.split(key, n)[i]``, so it equals ``closed_loop(..., key=jax.random.split(key, n)[i])``.
    The random draws differ between runs only through the noise of the :class:`Disturbance` (a deterministic
    disturbance gives ``n`` equal runs). Over a batch of formations (``formation`` with a leading axis B and a
    batched ``controller`` from ``lqr`` on it) every formation sees the same keys: common random numbers, so their
    summaries compare geometries, not luck.

    Args:
        formation: one formation, or a batch (B,). motion: the reference. controller: as for :func:`closed_loop`
            (batched with the formations), or None for open loop.
        disturbance: the :class:`Disturbance`. n: runs. key: a ``jax.random.key`` (default ``key(0)``).
        dt: the step; default the controller's (0.01 s for open loop).
        chunk_size: runs per compiled batch (bounds memory; default all). devices: devices to shard the runs over
            (default all ``jax.devices()``). progress: optional ``progress(done, total)`` after each chunk.

    Returns:
        A :class:`MonteCarlo`: arrays (n,), or (B, n).
    """
    _check_formation(formation, batch_ok=True)
    _check_motion(motion)
    n = count("n", n)
    key = _check_key(jax.random.key(0) if key is None else key)
    if controller is not None and not isinstance(controller, (LQR, Kanayama)):
        raise ValueError(
            f"controller={_checks.describe(controller)} must be None (open loop), jb.control.lqr(...) or "
            "jb.control.kanayama(...)"
        )
    if dt is None:
        dt = 0.01 if controller is None else controller.dt
    dt = _checks.positive("dt", dt, "the controller's time step in seconds")
    steps = motion.n_steps(dt)
    disturbance = _check_disturbance(disturbance, formation.n_robots)
    chunk = min(n, count("chunk_size", chunk_size) if chunk_size is not None else n)
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices=[] is empty; give the devices to run on (default: jax.devices())")
    chunk = math.ceil(chunk / len(devices)) * len(devices)
    keys = jax.random.split(key, n)
    batched = bool(formation.batch_shape)
    ctrl = _controller_for(formation, motion, controller, dt, steps, batched=batched)
    mesh = jax.sharding.Mesh(np.array(devices), ("runs",)) if len(devices) > 1 else None
    outputs = []
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        part = keys[np.arange(start, start + chunk).clip(max=n - 1)]  # the last chunk padded by its end
        if mesh is not None:
            part = jax.device_put(part, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("runs")))
        else:
            part = jax.device_put(part, devices[0])
        if batched:
            out = jax.vmap(_run_folded, in_axes=(0, 0, None, None))(formation, ctrl, disturbance, part)
        else:
            out = _run_folded(formation, ctrl, disturbance, part)
        outputs.append(jax.tree.map(lambda x, m=stop - start: np.asarray(x)[..., :m], out))
        if progress is not None:
            progress(stop, n)
    s = jax.tree.map(lambda *xs: np.concatenate(xs, axis=-1), *outputs)
    jackknife = ~(s.max_beta_error <= JACKKNIFE_BOUND) | ~s.finite
    return MonteCarlo(
        device_array(np.where(s.finite, s.max_error, np.inf)),
        device_array(s.final_error),
        device_array(s.peak_wheel_rate),
        device_array(s.max_beta_error),
        device_array(s.max_slip),
        device_array(jackknife),
    )
