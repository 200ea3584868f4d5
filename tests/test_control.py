"""Closed-loop control: the LQR against a finite-difference linearisation and a numpy Riccati recursion, the plant
against an independent replay of its applied wheel rates, Monte Carlo against a loop of single runs, and the
issue's numbers: 1 % radius error on the default course, forwards and in reverse."""

import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import control

RADIUS_ERROR = jnp.array([[1.01, 1.0], [1.0, 1.0]])  # robot 1's wheel B 1 % larger


@pytest.fixture(scope="module")
def readme():
    """The README's control block, run as written: its variables (LQR, closed and open loop on the default course
    with one wheel 1 % larger, a Monte Carlo, the reverse run)."""
    text = (pathlib.Path(__file__).parent.parent / "README.md").read_text()
    code = re.search(r"## Closed-loop control.*?\n\n```python\n(.*?)```", text, re.S).group(1)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    return namespace


@pytest.fixture(scope="module")
def forward(readme):
    """LQR, closed and open loop on the default course, 1 % radius error on one wheel, no noise (the README's)."""
    return tuple(readme[k] for k in ("f", "motion", "ctrl", "dist", "run", "drift"))


def test_lqr_keeps_m_within_1cm_where_open_loop_ends_10x_further_off(forward):
    _, motion, _, _, closed, open_ = forward
    assert closed.t.shape == (motion.n_steps(0.01) + 1,)
    assert float(closed.max_error) <= 0.01
    assert not bool(closed.jackknife)
    assert float(open_.final_error) >= 10 * float(closed.max_error)
    assert float(open_.final_error) >= 0.1  # metres: the open loop really drifts (3 m measured)
    np.testing.assert_allclose(closed.max_error, np.max(closed.error))
    np.testing.assert_allclose(closed.final_error, closed.error[-1])
    # the error is the distance of M from the reference's M, recomputed here from the stored poses
    np.testing.assert_allclose(closed.error, np.linalg.norm(closed.pose[:, :2] - closed.reference.pose[:, :2], axis=1))


def test_replaying_applied_rates_through_forward_kinematics_reproduces_the_pose(forward):
    """The plant is what it claims: an independent integrator (RK4, 4 substeps per held command) of
    jb.forward_kinematics under run.applied gives run.pose and run.beta_f; applied = scale × command."""
    f, _, _, dist, closed, _ = forward
    np.testing.assert_allclose(closed.applied, closed.command * np.asarray(dist.wheel_radius_scale), rtol=1e-12)
    dt, sub = 0.01, 4

    def rates(x, w):
        twist, bd, _ = jb.forward_kinematics(f, x[:3], x[3:], w)
        return jnp.concatenate([twist, bd])

    def held(x, w):
        def substep(_, x):
            h = dt / sub
            k1 = rates(x, w)
            k2 = rates(x + h / 2 * k1, w)
            k3 = rates(x + h / 2 * k2, w)
            k4 = rates(x + h * k3, w)
            return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

        x = jax.lax.fori_loop(0, sub, substep, x)
        return x, x

    x0 = jnp.concatenate([closed.pose[0], closed.beta_f[0]])
    _, xs = jax.jit(lambda x0, w: jax.lax.scan(held, x0, w))(x0, closed.applied[:-1])
    np.testing.assert_allclose(xs[:, :3], closed.pose[1:], atol=1e-9)
    np.testing.assert_allclose(xs[:, 3:], closed.beta_f[1:], atol=1e-9)
    slip = jax.vmap(lambda p, b, w: jb.forward_kinematics(f, p, b, w)[2])(closed.pose, closed.beta_f, closed.applied)
    np.testing.assert_allclose(closed.slip, slip, atol=1e-12)


def _numpy_riccati(A, B, Q, R):
    P, gains = Q, []
    for a, b in zip(A[::-1], B[::-1], strict=True):
        k = np.linalg.solve(R + b.T @ P @ b, b.T @ P @ a)
        P = Q + a.T @ P @ (a - b @ k)
        P = (P + P.T) / 2
        gains.append(k)
    return np.array(gains[::-1])


def test_lqr_gains_equal_a_finite_difference_linearisation(forward):
    """A_k, B_k against five-point central differences of the public plant_step at every sample of the default
    course, and the gains against a numpy Riccati recursion on those finite-difference matrices. (The recursion over
    5346 steps amplifies a perturbation of A, B about 1e5-fold: plain two-point differences, good to ~1e-10, would
    move the gains by ~1e-5 relative.)"""
    f, _, ctrl, *_ = forward
    ref = ctrl.reference
    step = jax.jit(
        jax.vmap(lambda x, u: jnp.concatenate(control.plant_step(f, x[:3], x[3:], u.reshape(2, 2), 0.01)[:2]))
    )
    x, u = np.asarray(ref.state[:-1]), np.asarray(ref.feedforward[:-1]).reshape(-1, 4)
    h = 1e-3  # the five-point stencil's error ~h⁴ and round-off ~eps/h are both ~1e-13 here

    def central(which, size):
        cols = []
        for j in range(size):
            e = np.zeros(size)
            e[j] = h
            at = [step(x + c * e, u) if which == "x" else step(x, u + c * e) for c in (-2, -1, 1, 2)]
            cols.append(
                (np.asarray(at[0]) - 8 * np.asarray(at[1]) + 8 * np.asarray(at[2]) - np.asarray(at[3])) / (12 * h)
            )
        return np.stack(cols, -1)

    A, B = central("x", 5), central("u", 4)
    np.testing.assert_allclose(ctrl.A, A, atol=1e-11)
    np.testing.assert_allclose(ctrl.B, B, atol=1e-11)
    tol = control.DEFAULT_TOLERANCES
    Q = np.diag(np.array([tol["position"]] * 2 + [tol["heading"]] + [tol["beta"]] * 2) ** -2.0)
    R = np.eye(4) * tol["wheel_rate"] ** -2.0
    gains = _numpy_riccati(A, B, Q, R)
    scale = np.max(np.abs(gains))
    np.testing.assert_allclose(ctrl.gains[:-1], gains, atol=1e-6 * scale)
    np.testing.assert_array_equal(ctrl.gains[-1], ctrl.gains[-2])
    assert scale > 1.0  # the gains are real feedback, not zeros


def test_monte_carlo_equals_a_loop_of_closed_loop_over_the_same_keys(readme):
    """The README's 64 noisy runs: run i is closed_loop with key split(key, 64)[i]; the same key, the same run."""
    f, motion, ctrl, noisy, mc = (readme[k] for k in ("f", "motion", "ctrl", "noisy", "mc"))
    assert mc.max_error.shape == (64,) and mc.jackknife.dtype == bool
    keys = jax.random.split(jax.random.key(1), 64)
    for i in (0, 41, 63):
        run = control.closed_loop(f, motion, ctrl, noisy, dt=0.01, key=keys[i])
        np.testing.assert_allclose(mc.max_error[i], run.max_error, rtol=1e-10)
        np.testing.assert_allclose(mc.final_error[i], run.final_error, rtol=1e-10)
        np.testing.assert_allclose(mc.max_beta_error[i], run.max_beta_error, rtol=1e-10)
        np.testing.assert_allclose(mc.peak_wheel_rate[i], np.max(np.abs(run.command)), rtol=1e-10)
        np.testing.assert_allclose(mc.max_slip[i], np.max(run.slip), rtol=1e-10)
        assert bool(mc.jackknife[i]) == bool(run.jackknife)
    again = control.closed_loop(f, motion, ctrl, noisy, dt=0.01, key=keys[63])
    np.testing.assert_array_equal(again.pose, run.pose)
    other = control.closed_loop(f, motion, ctrl, noisy, dt=0.01, key=keys[62])
    assert not np.array_equal(other.pose, run.pose)
    assert len(np.unique(np.asarray(mc.max_error))) == 64  # every run draws its own noise
    assert not np.any(np.asarray(mc.jackknife)) and float(np.max(mc.max_error)) <= 0.01
    q = mc.quantiles((0.5, 1.0))
    np.testing.assert_allclose(q["max_error"], [np.sort(mc.max_error)[31], np.max(mc.max_error)])


def test_saturation_clips_the_motors_and_the_offset_is_corrected(forward):
    f, motion, ctrl, *_ = forward
    limits = jb.WheelLimits(max_rate=6.0, max_accel=3.0)
    dist = control.Disturbance(initial_offset=(0.05, -0.05, 0.1), saturate=limits)
    run = control.closed_loop(f, motion, ctrl, dist, dt=0.01, key=jax.random.key(1))
    motor = np.asarray(run.applied)  # scale 1: the applied rates are the motor rates
    assert np.max(np.abs(motor)) <= limits.max_rate + 1e-12
    change = np.max(np.abs(np.diff(motor, axis=0)))
    assert change == pytest.approx(limits.max_accel * 0.01, rel=1e-9)  # the acceleration limit binds
    asked = np.max(np.abs(run.command[0] - ctrl.reference.feedforward[0]))  # the first correction, from rest
    assert asked > 5 * change  # the controller asked for more than the motors may change in one step
    assert float(run.error[0]) == pytest.approx(np.hypot(0.05, 0.05))
    assert float(run.final_error) <= 0.001
    # motors slower than the reference itself needs (4 rad/s on the straights): clipped, the formation falls behind
    slow = control.Disturbance(saturate=jb.WheelLimits(max_rate=3.0, max_accel=3.0))
    lag = control.closed_loop(f, motion, ctrl, slow, dt=0.01, key=jax.random.key(1))
    assert np.max(np.abs(lag.applied)) <= 3.0 + 1e-12
    assert float(lag.max_error) > 0.05


def test_monte_carlo_over_a_batch_of_formations_uses_common_keys(readme):
    """Three hitch offsets on the default course: row i of the batch is formation i's own runs, key for key, also
    in the padded last chunk."""
    f, motion, ctrl, noisy = (readme[k] for k in ("f", "motion", "ctrl", "noisy"))
    fs = jb.stack([jb.Formation(hitch_offset=h) for h in (0.05, 0.1, 0.2)])
    ctrls = control.lqr(fs, motion, dt=0.01)
    scale = float(np.max(np.abs(ctrl.gains)))
    np.testing.assert_allclose(ctrls.gains[1], ctrl.gains, atol=1e-9 * scale)  # hitch_offset 0.1 is the default
    key = jax.random.key(2)
    mc = control.monte_carlo(fs, motion, ctrls, noisy, n=6, key=key, chunk_size=4)  # 4 + 2 padded to 4
    assert mc.max_error.shape == (3, 6) and mc.jackknife.shape == (3, 6)
    for j in (0, 5):
        run = control.closed_loop(f, motion, ctrl, noisy, dt=0.01, key=jax.random.split(key, 6)[j])
        np.testing.assert_allclose(mc.max_error[1, j], run.max_error, rtol=1e-10)
        np.testing.assert_allclose(mc.final_error[1, j], run.final_error, rtol=1e-10)
    assert not np.array_equal(mc.max_error[0], mc.max_error[2])  # the geometries differ, the keys do not


def test_kanayama_baseline_tracks_the_course_where_open_loop_drifts(forward):
    f, motion, _, dist, run, drift = forward
    base = control.kanayama(f, motion, dt=0.01)
    baseline = control.closed_loop(f, motion, base, dist, dt=0.01, key=jax.random.key(0))
    assert float(baseline.max_error) <= 0.01
    assert float(baseline.final_error) * 10 < float(drift.final_error)


def test_reverse_driving_follows_in_closed_loop_and_jackknifes_open_loop(readme):
    f, track, profile, rev, back, dist = (readme[k] for k in ("f", "track", "profile", "rev", "back", "dist"))
    ref = jb.rollout(f, rev, dt=0.01)
    np.testing.assert_allclose(ref.beta_f[-1], np.pi, atol=1e-12)
    assert np.all(np.abs(ref.beta_f - np.pi) < np.pi / 2)  # β_f ≈ π throughout: pushing, not jackknifed
    assert np.all(ref.wheel_rates[ref.speed > 0.05] < 0)  # the robots drive in reverse
    np.testing.assert_allclose(back.reference.beta_f, ref.beta_f, atol=1e-12)
    assert float(back.max_error) <= 0.05
    assert float(back.max_beta_error) <= 0.2
    assert not bool(back.jackknife)
    open_ = control.closed_loop(f, rev, None, dist, dt=0.01, key=jax.random.key(0))
    assert bool(open_.jackknife)
    # even without a disturbance, a 0.01 rad start offset of β_f grows open loop: the reference is unstable forwards
    tilt = control.closed_loop(
        f, rev, None, control.Disturbance(initial_beta_offset=0.01), dt=0.01, key=jax.random.key(0)
    )
    assert float(tilt.max_beta_error) > 0.5


def test_closed_loop_vmaps_over_keys(readme):
    f, motion, ctrl, noisy, mc = (readme[k] for k in ("f", "motion", "ctrl", "noisy", "mc"))
    keys = jax.random.split(jax.random.key(1), 64)[:2]
    batched = jax.vmap(lambda k: control.closed_loop(f, motion, ctrl, noisy, 0.01, k).max_error)(keys)
    np.testing.assert_allclose(batched, mc.max_error[:2], rtol=1e-10)


def test_measurement_noise_reaches_the_controller_not_the_plant(forward):
    f, motion, _, dist, _, drift = forward
    sensed = control.Disturbance(dist.wheel_radius_scale, pose_noise=0.01, beta_noise=0.01)
    blind = control.closed_loop(f, motion, None, sensed, dt=0.01, key=jax.random.key(4))  # open loop ignores them
    np.testing.assert_array_equal(blind.pose, drift.pose)


def test_monte_carlo_summaries_of_runs_that_went_non_finite():
    inf, nan = np.inf, np.nan
    mc = control.MonteCarlo(
        jnp.array([1e-3, 2e-3, inf]),
        jnp.array([1e-4, 2e-4, nan]),
        jnp.array([5.0, 6.0, nan]),
        jnp.array([0.01, 0.02, nan]),
        jnp.array([0.1, 0.2, nan]),
        jnp.array([False, False, True]),
    )
    q = mc.quantiles((0.5, 1.0))
    assert q["max_error"][1] == inf  # the lost run is the worst
    np.testing.assert_allclose(q["final_error"], [1e-4, 2e-4])  # the others: over the runs that have values
    assert mc.jackknife_rate() == pytest.approx(1 / 3)
