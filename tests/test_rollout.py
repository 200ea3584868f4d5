"""The one rollout core: IK-driven rollouts of any motion, simulate as its shorthand, the FK emulator; the
closed-over-profile idiom under jit(vmap), compile counts, convergence orders."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxbeam as jb
from jaxbeam.integrators import RK4
from jaxbeam.rollout import length_bucket, rollout_steps
from tests.helpers import cut_profile, lowered_programs


def test_rollout_of_path_motion_is_simulate_bit_for_bit(short_course):
    track, prof = short_course
    f = jb.Formation(hitch_offset=0.15)
    a = jb.rollout(f, jb.PathMotion(track, prof), dt=0.05)
    b = jb.simulate(f, track, prof, dt=0.05)
    for name in a.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.t.shape == (jb.PathMotion(track, prof).n_steps(0.05) + 1,)


def test_closed_over_profile_under_jit_vmap_equals_loop(short_course):
    """The natural JAX idiom: a concrete profile closed over, the formations batched; no n_steps needed."""
    track, prof = short_course
    fs = [jb.Formation(hitch_offset=h) for h in (0.05, 0.2)]
    batched = jax.jit(jax.vmap(lambda ff: jb.simulate(ff, track, prof, dt=0.05).wheel_rates))(jb.stack(fs))
    for i, f in enumerate(fs):
        np.testing.assert_allclose(batched[i], jb.simulate(f, track, prof, dt=0.05).wheel_rates, atol=1e-12)
    motion = jb.PathMotion(track, prof)
    rates = jax.jit(lambda ff: jb.rollout(ff, motion, dt=0.05).wheel_rates)(fs[0])
    np.testing.assert_allclose(rates, batched[0], atol=1e-12)


def test_simulated_m_follows_the_track_with_beam_along_heading(course, paper_run):
    track, prof = course
    _, traj, _ = paper_run
    xy, heading, _ = track.at(traj.s)
    assert float(jnp.max(jnp.linalg.norm(traj.pose[:, :2] - xy, axis=-1))) <= 1e-6
    np.testing.assert_allclose(traj.pose[:, 2], heading, atol=1e-12)
    np.testing.assert_allclose(traj.t[-1], np.ceil(float(prof.duration) / 0.01) * 0.01, atol=1e-9)
    np.testing.assert_allclose(traj.speed[jnp.array([0, -1])], 0.0, atol=1e-12)  # rest to rest
    np.testing.assert_allclose(traj.pose[-1, :2], track.position(track.length), atol=1e-9)


def test_rollout_wheels_do_not_slip_and_rates_match_paper(paper_run):
    f, traj, _ = paper_run
    k = np.arange(0, traj.t.shape[0], 97)
    slip = jax.vmap(jb.slip_velocities, in_axes=(None, 0, 0, 0, 0, 0))(
        f, traj.pose[k], traj.beta_f[k], traj.twist[k], traj.beta_f_dot[k], traj.wheel_rates[k]
    )
    np.testing.assert_allclose(slip, 0.0, atol=1e-12)
    paper = jax.vmap(jb.paper.inverse_kinematics, in_axes=(None, 0, 0, 0))(
        f, traj.pose[k], traj.beta_f[k], traj.twist[k]
    )
    np.testing.assert_allclose(traj.wheel_rates[k], paper[0], atol=1e-10)


def test_wheel_accel_and_jerk_are_time_derivatives(paper_run):
    _, traj, _ = paper_run
    dt = float(traj.t[1] - traj.t[0])
    fd_acc = (traj.wheel_rates[2:] - traj.wheel_rates[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd_acc, traj.wheel_accel[1:-1], atol=2e-3)
    fd_jerk = (traj.wheel_accel[2:] - traj.wheel_accel[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd_jerk, traj.wheel_jerk[1:-1], atol=5e-2)


def test_emulator_drift_small_at_dt_001(paper_run):
    _, traj, emu = paper_run
    assert float(emu.max_drift) <= 1e-4
    assert float(jnp.max(emu.residual)) < 1e-8
    np.testing.assert_array_equal(emu.t, traj.t)
    assert float(emu.drift[0]) == 0.0 and emu.pose.shape == traj.pose.shape


def test_emulator_drift_converges_at_fourth_order(short_course):
    track, prof = short_course
    f = jb.Formation()
    drifts = []
    for dt in (0.2, 0.1, 0.05):
        traj = jb.simulate(f, track, prof, dt=dt)
        drifts.append(float(jb.emulate(f, traj).max_drift))
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert np.all(orders > 3.3), (drifts, orders)


def test_lower_order_integrators_converge_slower(short_course):
    track, prof = short_course
    f = jb.Formation()
    drift = {
        name: float(jb.emulate(f, jb.simulate(f, track, prof, 0.05, integrator=name), integrator=name).max_drift)
        for name in ("euler", "rk4")
    }
    assert drift["euler"] > 100 * drift["rk4"]


def test_motion_evaluated_once_a_step_is_the_integrators_step(short_course):
    """A built-in integrator runs from its tableau with the motion evaluated once a step at all its stage times; a
    user's integrator with only a ``step`` (the same method) is run by that step, the motion evaluated per stage
    time. The two are the same rollout to round-off: a stage given another stage time's pose or twist is not."""
    track, prof = short_course
    f = jb.Formation(hitch_offset=0.15)

    class StepOnly:
        def step(self, fn, t, y, dt):
            return jb.RK4().step(fn, t, y, dt)

    a = jb.simulate(f, track, prof, 0.05)
    b = jb.simulate(f, track, prof, 0.05, integrator=StepOnly())
    for field in ("beta_f", "wheel_angles", "wheel_rates", "wheel_accel", "wheel_jerk"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-11, err_msg=field)


def test_second_call_does_not_recompile(course, paper_run):
    track, prof = course
    before = rollout_steps._cache_size()
    jb.simulate(jb.Formation(hitch_offset=0.2, half_track=0.1), track, prof, dt=0.01)
    jb.rollout(jb.Formation(wheel_radius=0.04), jb.PathMotion(track, prof), dt=0.01)
    assert rollout_steps._cache_size() == before


def test_a_new_step_count_in_the_bucket_lowers_no_program(course, paper_run):
    """A rollout and its emulation at another dt in the same length bucket lower nothing: their rows are cut to
    the count and padded back on the host (a small program for each count had done it)."""
    track, prof = course
    f, traj, _ = paper_run
    programs = lowered_programs()
    other = jb.simulate(f, track, prof, dt=0.0102)
    emulation = jb.emulate(f, other)
    assert lowered_programs() == programs
    assert other.t.shape[0] != traj.t.shape[0] and length_bucket(other.t.shape[0]) == length_bucket(traj.t.shape[0])
    assert emulation.pose.shape == other.pose.shape and isinstance(emulation.pose, jax.Array)


def test_top_level_rollouts_share_a_program_per_length_bucket_and_equal_the_scan(short_course):
    """At top level n_steps and dt are traced: counts in one length bucket share a program (so does another track
    in the same size bucket), the loop runs exactly n_steps steps. Inside jit the rollout is the scan over exactly
    n_steps + 1 samples; the two agree, forwards and (from the end) backwards."""
    track, prof = short_course
    f = jb.Formation(hitch_offset=0.15)
    assert [length_bucket(k) for k in (1, 128, 129, 1000, 1024, 1025)] == [128, 128, 256, 1024, 1024, 2048]
    for facing in ("forward", "backward"):
        motion = jb.PathMotion(track, prof, facing=facing)
        n = motion.n_steps(0.05)
        assert length_bucket(n + 1) == length_bucket(motion.n_steps(0.04) + 1)  # the counts below share one
        before = rollout_steps._cache_size()
        top = {dt: jb.rollout(f, motion, dt=dt) for dt in (0.05, 0.04)}
        beta_f0 = top[0.05].beta_f[-1 if facing == "backward" else 0]
        float_dt = rollout_steps(f, motion, beta_f0, 0.05, n, RK4())  # a Python float dt: the same program
        assert rollout_steps._cache_size() - before <= 1
        np.testing.assert_array_equal(float_dt.wheel_rates, top[0.05].wheel_rates)
        assert top[0.04].t.shape == (motion.n_steps(0.04) + 1,)
        scanned = jax.jit(lambda ff, m=motion: jb.rollout(ff, m, dt=0.05))(f)  # inside a trace
        for name in scanned.__dataclass_fields__:
            np.testing.assert_allclose(getattr(top[0.05], name), getattr(scanned, name), atol=1e-12, err_msg=name)
    other = jb.make_track([jb.Straight(0.45), jb.Corner(0.55, 1.1, 0.3), jb.Straight(0.35)])  # the same size bucket
    moved = jb.PathMotion(other, jb.speed_profile(other, 0.25, max_accel=0.2))
    assert length_bucket(moved.n_steps(0.05) + 1) == length_bucket(n + 1)
    before = rollout_steps._cache_size()
    jb.rollout(f, moved, dt=0.05)
    assert rollout_steps._cache_size() == before  # another track in the same buckets: no new rollout program
    emulated, traced = jb.emulate(f, top[0.04]), jax.jit(lambda tr: jb.emulate(f, tr))(top[0.04])  # the same
    for name in traced.__dataclass_fields__:
        np.testing.assert_allclose(getattr(emulated, name), getattr(traced, name), atol=1e-12, err_msg=name)


def test_motions_with_pieces_in_one_size_bucket_share_the_rollout_program(short_course):
    """A top-level rollout pads the motion's pieces to their size bucket (Motion.padded): the short course's
    profile (3 pieces) and the same profile cut into 6 share a program and a rollout, and so do spline motions
    of 10 and 13 spans (bucket 16)."""
    track, prof = short_course
    f = jb.Formation(hitch_offset=0.15)
    cut = cut_profile(prof, 1, [0.2, 0.5, 0.9])
    assert cut.knots.shape == (7,) and float(cut.knots[-1]) == float(prof.knots[-1])
    np.testing.assert_allclose(
        cut.at(jnp.linspace(0.0, prof.duration, 97))[0], prof.at(jnp.linspace(0.0, prof.duration, 97))[0], atol=1e-14
    )
    whole = jb.simulate(f, track, prof, dt=0.05)
    before = rollout_steps._cache_size()
    again = jb.simulate(f, track, cut, dt=0.05)
    assert rollout_steps._cache_size() == before  # 6 pieces after 3: no new rollout program
    for name in whole.__dataclass_fields__:
        np.testing.assert_allclose(getattr(again, name), getattr(whole, name), atol=1e-11, err_msg=name)
    start, end = jnp.array([0.0, 0.0, 0.0]), jnp.array([1.5, 0.8, 0.9])
    rollouts = []
    for n_interior in (6, 9):  # 10 and 13 spans
        interior = jnp.linspace(start, end, n_interior + 2)[1:-1] + jnp.array([0.0, -0.1, 0.2])
        rollouts.append(jb.rollout(f, jb.SplineMotion.rest_to_rest(start, end, interior, 10.0), dt=0.1))
        if n_interior == 6:
            before = rollout_steps._cache_size()
    assert rollout_steps._cache_size() == before
    assert rollouts[1].t.shape == rollouts[0].t.shape == (101,)


def test_spline_motion_rollout_rolls_without_slip_and_follows_the_motion():
    start, end = jnp.array([0.0, 0.0, 0.0]), jnp.array([1.5, 0.8, 0.9])
    interior = jnp.linspace(start, end, 8)[1:-1] + jnp.array([0.0, -0.1, 0.2])
    motion = jb.SplineMotion.rest_to_rest(start, end, interior, 10.0)
    f = jb.Formation()
    traj = jb.rollout(f, motion, dt=0.1)
    pose, twist, _, _ = motion.at(traj.t)
    np.testing.assert_allclose(traj.pose, pose, atol=1e-14)
    np.testing.assert_allclose(traj.twist, twist, atol=1e-14)
    slip = jax.vmap(jb.slip_velocities, in_axes=(None, 0, 0, 0, 0, 0))(
        f, traj.pose, traj.beta_f, traj.twist, traj.beta_f_dot, traj.wheel_rates
    )
    np.testing.assert_allclose(slip, 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.s[-1], motion.progress(10.0)[0], rtol=1e-12)
    np.testing.assert_allclose(traj.wheel_rates[jnp.array([0, -1])], 0.0, atol=1e-12)  # rest to rest
    assert float(jb.emulate(f, traj).max_drift) < 1e-4


def test_a_traced_motion_needs_n_steps(short_course):
    track, prof = short_course
    f = jb.Formation()
    with pytest.raises(ValueError, match="n_steps"):
        jax.jit(lambda p: jb.simulate(f, track, p, dt=0.05).t)(prof)
    n = jb.PathMotion(track, prof).n_steps(0.05)
    traced = jax.jit(lambda p: jb.simulate(f, track, p, dt=0.05, n_steps=n).wheel_rates)(prof)
    np.testing.assert_allclose(traced, jb.simulate(f, track, prof, dt=0.05).wheel_rates, atol=1e-12)


def test_backward_facing_reference_solves_the_ik_ode_from_its_end(short_course):
    """facing="backward": the same beam motion, β_f integrated from β_f(T) = π backwards in time; checked against
    scipy's adaptive integrator run backwards from the end on the IK's β̇_f."""
    track, prof = short_course
    f = jb.Formation(hitch_offset=0.15)
    rev = jb.PathMotion(track, prof, facing="backward")
    ref = jb.rollout(f, rev, dt=0.05)
    fwd = jb.rollout(f, jb.PathMotion(track, prof), dt=0.05)
    np.testing.assert_allclose(ref.pose, fwd.pose, rtol=1e-14, atol=1e-14)  # the same beam motion
    np.testing.assert_allclose(ref.t, fwd.t, rtol=1e-14)
    np.testing.assert_allclose(ref.beta_f[-1], np.pi, atol=1e-12)
    np.testing.assert_array_equal(ref.wheel_angles[0], np.zeros((2, 2)))
    assert np.all(ref.wheel_rates[ref.speed > 0.05] < 0)  # pushing: every wheel turns backwards

    @jax.jit
    def ik(t, beta_f):
        pose, twist = rev.pose_twist(t)
        return jb.inverse_kinematics(f, pose, beta_f, twist)[1]

    end = float(ref.t[-1])
    sol = solve_ivp(
        lambda t, b: np.asarray(ik(t, b)), (end, 0.0), np.full(2, np.pi), rtol=1e-10, atol=1e-12, dense_output=True
    )
    np.testing.assert_allclose(ref.beta_f, sol.sol(np.asarray(ref.t)).T, atol=1e-5)
    assert np.max(np.abs(ref.beta_f - np.pi)) > 0.1  # the corner really turns the robots
