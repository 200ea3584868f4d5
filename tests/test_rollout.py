"""IK-driven rollouts and the FK emulator on the default course; batching, sharding, compile counts."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.rollout import _simulate


@pytest.fixture(scope="module")
def course():
    track = jb.corner_track()
    return track, jb.speed_profile(track, peak_speed=0.2)


@pytest.fixture(scope="module")
def run(course):
    track, prof = course
    f = jb.Formation()
    traj = jb.simulate(f, track, prof, dt=0.01)
    return f, traj, jb.emulate(f, traj)


def test_simulated_m_follows_the_track_with_beam_along_heading(course, run):
    track, prof = course
    _, traj, _ = run
    xy, heading, _ = track.at(traj.s)
    assert float(jnp.max(jnp.linalg.norm(traj.pose[:, :2] - xy, axis=-1))) <= 1e-6
    np.testing.assert_allclose(traj.pose[:, 2], heading, atol=1e-12)
    np.testing.assert_allclose(traj.t[-1], np.ceil(float(prof.duration) / 0.01) * 0.01, atol=1e-9)
    np.testing.assert_allclose(traj.speed[jnp.array([0, -1])], 0.0, atol=1e-12)  # rest to rest
    np.testing.assert_allclose(traj.pose[-1, :2], track.position(track.length), atol=1e-9)


def test_rollout_wheels_do_not_slip_and_rates_match_paper(run):
    f, traj, _ = run
    k = np.arange(0, traj.t.shape[0], 97)
    slip = jax.vmap(jb.slip_velocities, in_axes=(None, 0, 0, 0, 0, 0))(
        f, traj.pose[k], traj.beta_f[k], traj.twist[k], traj.beta_f_dot[k], traj.wheel_rates[k]
    )
    np.testing.assert_allclose(slip, 0.0, atol=1e-12)
    paper = jax.vmap(jb.paper.inverse_kinematics, in_axes=(None, 0, 0, 0))(
        f, traj.pose[k], traj.beta_f[k], traj.twist[k]
    )
    np.testing.assert_allclose(traj.wheel_rates[k], paper[0], atol=1e-10)


def test_wheel_accel_and_jerk_are_time_derivatives(run):
    _, traj, _ = run
    dt = float(traj.t[1] - traj.t[0])
    fd_acc = (traj.wheel_rates[2:] - traj.wheel_rates[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd_acc, traj.wheel_accel[1:-1], atol=2e-3)
    fd_jerk = (traj.wheel_accel[2:] - traj.wheel_accel[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd_jerk, traj.wheel_jerk[1:-1], atol=5e-2)


def test_emulator_drift_small_at_dt_001(run):
    _, _, emu = run
    assert float(emu.max_drift) <= 1e-4
    assert float(jnp.max(emu.residual)) < 1e-8


@pytest.mark.slow
def test_emulator_drift_converges_at_fourth_order(course):
    track, prof = course
    f = jb.Formation()
    drifts = []
    for dt in (0.08, 0.04, 0.02):
        traj = jb.simulate(f, track, prof, dt=dt)
        drifts.append(float(jb.emulate(f, traj).max_drift))
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert np.all(orders > 3.3), (drifts, orders)


def test_lower_order_integrators_converge_slower(course):
    track, prof = course
    f = jb.Formation()
    drift = {
        name: float(jb.emulate(f, jb.simulate(f, track, prof, 0.02, integrator=name), integrator=name).max_drift)
        for name in ("euler", "rk4")
    }
    assert drift["euler"] > 100 * drift["rk4"]


def test_second_call_does_not_recompile(course, run):
    track, prof = course
    before = _simulate._cache_size()
    jb.simulate(jb.Formation(hitch_offset=0.2, half_track=0.1), track, prof, dt=0.01)
    assert _simulate._cache_size() == before


def test_vmap_simulate_over_formations_equals_loop(course):
    track = jb.make_track([jb.Straight(0.5), jb.Corner(0.5, 1.0, 0.2)])
    prof = jb.speed_profile(track, 0.2, max_accel=0.2)
    fs = [jb.Formation(hitch_offset=h) for h in (0.05, 0.2)]
    batched = jax.vmap(lambda f: jb.simulate(f, track, prof, dt=0.05))(jb.stack(fs))
    for i, f in enumerate(fs):
        one = jb.simulate(f, track, prof, dt=0.05)
        np.testing.assert_allclose(batched.wheel_rates[i], one.wheel_rates, atol=1e-12)


def test_sweep_metrics_equal_per_formation_simulate(course):
    track = jb.make_track([jb.Straight(0.5), jb.Corner(0.6, 1.2, 0.3), jb.Straight(0.3)])
    prof = jb.speed_profile(track, 0.25, max_accel=0.2)
    fs = [jb.Formation(hitch_offset=h, half_track=l1) for h, l1 in ((0.05, 0.08), (0.15, 0.1), (0.3, 0.12))]
    limits = jb.WheelLimits(max_rate=6.5, max_accel=5.0, max_jerk=50.0)
    m = jb.sweep(jb.stack(fs), track, prof, dt=0.02, limits=limits)
    for i, f in enumerate(fs):
        traj = jb.simulate(f, track, prof, dt=0.02)
        emu = jb.emulate(f, traj)
        np.testing.assert_allclose(m.peak_wheel_rate[i], jnp.max(jnp.abs(traj.wheel_rates)), rtol=1e-12)
        np.testing.assert_allclose(m.peak_wheel_accel[i], jnp.max(jnp.abs(traj.wheel_accel)), rtol=1e-12)
        np.testing.assert_allclose(m.peak_wheel_jerk[i], jnp.max(jnp.abs(traj.wheel_jerk)), rtol=1e-12)
        np.testing.assert_allclose(m.peak_beta_f[i], jnp.max(jnp.abs(traj.beta_f)), rtol=1e-12)
        assert float(m.max_drift[i]) < 1e-6 and float(emu.max_drift) < 1e-6
        ok = (
            (jnp.max(jnp.abs(traj.wheel_rates)) <= 6.5)
            & (jnp.max(jnp.abs(traj.wheel_accel)) <= 5.0)
            & (jnp.max(jnp.abs(traj.wheel_jerk)) <= 50.0)
        )
        assert bool(m.within_limits[i]) == bool(ok)
    assert not bool(jnp.all(m.within_limits)) or not bool(jnp.any(~m.within_limits))


def test_sweep_batched_profiles_and_initial_angles():
    track = jb.make_track([jb.Straight(0.6), jb.Corner(0.5, 1.0, 0.2)])
    profs = [jb.speed_profile(track, v, max_accel=0.2) for v in (0.1, 0.2)]
    batch_prof = jax.tree.map(lambda *x: jnp.stack(x), *profs)
    fs = jb.stack([jb.Formation(), jb.Formation()])
    beta0 = jnp.array([[0.0, 0.0], [0.1, -0.1]])
    m = jb.sweep(fs, track, batch_prof, dt=0.05, beta_f0=beta0)
    for i in range(2):
        traj = jb.simulate(
            jb.Formation(),
            track,
            profs[i],
            dt=0.05,
            beta_f0=beta0[i],
            n_steps=int(np.ceil(float(profs[0].duration) / 0.05 - 1e-9)),
        )
        np.testing.assert_allclose(m.peak_wheel_rate[i], jnp.max(jnp.abs(traj.wheel_rates)), rtol=1e-12)


def test_sharded_sweep_equals_unsharded(tmp_path):
    script = textwrap.dedent("""
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np, jaxbeam as jb
        assert jax.device_count() == 2, jax.devices()
        track = jb.make_track([jb.Straight(0.4), jb.Corner(0.5, 1.0, 0.2)])
        prof = jb.speed_profile(track, 0.2, max_accel=0.2)
        fs = jb.stack([jb.Formation(hitch_offset=h) for h in np.linspace(0.05, 0.3, 5)])
        seen = []
        sharded = jb.sweep(fs, track, prof, dt=0.05, chunk_size=4, progress=lambda d, t: seen.append((d, t)))
        single = jb.sweep(fs, track, prof, dt=0.05, devices=jax.devices()[:1])
        for k in sharded.__dataclass_fields__:
            np.testing.assert_allclose(np.asarray(getattr(sharded, k), float), np.asarray(getattr(single, k), float),
                                       rtol=1e-13, atol=1e-15)
        assert seen == [(4, 5), (5, 5)], seen
        print("SHARDED-OK")
    """)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert "SHARDED-OK" in out.stdout, out.stderr[-3000:]


def test_bad_rollout_arguments(course):
    track, prof = course
    f = jb.Formation()
    for dt in (0.0, -0.01, float("nan")):
        with pytest.raises(ValueError, match="dt"):
            jb.simulate(f, track, prof, dt=dt)
    with pytest.raises(ValueError, match="beta_f0"):
        jb.simulate(f, track, prof, dt=0.01, beta_f0=jnp.zeros(3))
    with pytest.raises(ValueError, match="integrator"):
        jb.simulate(f, track, prof, dt=0.01, integrator="leapfrog")
    with pytest.raises(ValueError, match="batch"):
        jb.simulate(jb.stack([f, f]), track, prof)
    with pytest.raises(ValueError, match="batched Formation"):
        jb.sweep(f, track, prof)
    with pytest.raises(ValueError, match="limits"):
        jb.sweep(jb.stack([f, f]), track, prof, limits=(1.0, 2.0))
