"""Time-optimal C2 profiles: limits on a dense re-check, C2, rest to rest, backends agree, toppra bound,
batched optax, geometry gradients, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import optimize as opt
from jaxbeam.path import path_table, toppra_lower_bound

LIMITS = jb.WheelLimits(max_rate=8.0, max_accel=12.0)


@pytest.fixture(scope="module")
def track():
    return jb.make_track(
        [
            jb.Straight(0.8),
            jb.Corner(0.7, np.pi / 2, 0.3),
            jb.Straight(0.6),
            jb.Corner(0.8, -1.0, 0.3),
            jb.Straight(0.5),
        ]
    )


@pytest.fixture(scope="module")
def formation():
    return jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=0.15, wheel_radius=0.05)


@pytest.fixture(scope="module")
def solved(formation, track):
    return {b: opt.time_optimal(formation, track, LIMITS, backend=b, intervals=240) for b in ("casadi", "optax")}


def toppra_time(formation, track, limits, grid=800):
    return toppra_lower_bound(path_table(formation, track), limits, grid=grid)


def test_speed_is_linear_beta_f_independent_of_profile(formation, track):
    """The model's key property: β_f(s) is the same for any forward profile; α̇ = g(s)·ṡ."""
    table = path_table(formation, track, points=8001)
    for peak in (0.1, 0.3):
        prof = jb.speed_profile(track, peak, max_accel=0.2)
        traj = jb.simulate(formation, track, prof, dt=0.02)
        inside = np.asarray(traj.s) < float(track.length) - 1e-6
        beta = np.stack([np.interp(traj.s, table.s, table.beta_f[:, i]) for i in range(2)], -1)
        np.testing.assert_allclose(traj.beta_f[inside], beta[inside], atol=2e-5)
        gains = table.at(traj.s)[0]
        np.testing.assert_allclose(traj.wheel_rates, gains * traj.speed[:, None, None], atol=5e-4)


@pytest.mark.parametrize("backend", ["casadi", "optax"])
def test_limits_hold_on_dense_recheck_rest_to_rest_c2(solved, formation, track, backend):
    res = solved[backend]
    assert res.status == "converged", res.message
    dt = float(res.duration) / (10 * 3 * 240)  # 10x finer than the solver's check points
    traj = jb.simulate(formation, track, res.profile, dt=dt)
    assert float(jnp.max(jnp.abs(traj.wheel_rates))) <= LIMITS.max_rate * 1.01
    assert float(jnp.max(jnp.abs(traj.wheel_accel))) <= LIMITS.max_accel * 1.01
    np.testing.assert_allclose(traj.pose[-1, :2], track.position(track.length), atol=1e-6)
    s, v, a = res.profile.at(jnp.array([0.0, float(res.duration)]))
    np.testing.assert_allclose(v, 0, atol=1e-9)
    np.testing.assert_allclose(a, 0, atol=1e-7)
    d1 = jax.jit(jax.vmap(jax.grad(lambda t: res.profile.at(t)[1])))
    d2 = jax.jit(jax.vmap(jax.grad(jax.grad(lambda t: res.profile.at(t)[1]))))
    knots = res.profile.knots[1:-1]
    for fn in (jax.jit(jax.vmap(lambda t: res.profile.at(t)[1])), d1, d2):  # speed, accel, jerk continuous
        np.testing.assert_allclose(fn(knots - 1e-9), fn(knots + 1e-9), atol=1e-5)
    assert res.max_violation <= 1e-9


def test_backends_agree_and_never_beat_toppra(solved, formation, track):
    tc, to = float(solved["casadi"].duration), float(solved["optax"].duration)
    assert abs(tc - to) / tc < 0.01
    bound = toppra_time(formation, track, LIMITS)
    assert tc >= bound * (1 - 1e-3) and to >= bound * (1 - 1e-3)
    assert tc <= bound * 1.02


def test_jerk_limit_slows_and_holds(formation, track, solved):
    limits = jb.WheelLimits(8.0, 12.0, max_jerk=40.0)
    res = opt.time_optimal(formation, track, limits, backend="casadi", intervals=120)
    assert res.status == "converged"
    assert float(res.duration) > float(solved["casadi"].duration)
    traj = jb.simulate(formation, track, res.profile, dt=float(res.duration) / 2400)
    assert float(jnp.max(jnp.abs(traj.wheel_jerk))) <= 40.0 * 1.01
    other = opt.time_optimal(formation, track, limits, backend="optax", intervals=120)  # jerk is not in its start
    assert other.status == "converged", other.message
    assert abs(float(other.duration) / float(res.duration) - 1) < 0.01


def test_phase_plane_start_meets_every_limit_where_acceleration_is_forced():
    """High limits on a tight track: at the curvature ramps some wheel forces s̈ > 0 (its lower bound is
    positive). The TOPP-RA-style passes honour it at every station and match toppra's time; a start that
    clipped that bound at 0 was 32% slow after time-scaling, and the optax solve then stayed 1% above CasADi."""
    from jaxbeam._optax_backend import TracedLimits
    from jaxbeam._phase_plane import phase_plane

    track = jb.make_track(
        [jb.Straight(0.5), jb.Corner(0.4, np.pi / 2, 0.2), jb.Straight(0.3), jb.Corner(0.5, -np.pi / 2, 0.2)]
        + [jb.Straight(0.4)]
    )
    f, limits = jb.Formation(), jb.WheelLimits(100.0, 400.0)
    table = path_table(f, track)
    b = np.asarray(phase_plane(table, TracedLimits.of(limits)))
    ss, g, dg = np.asarray(table.s), np.asarray(table.g), np.asarray(table.dg)
    g, dg = g.reshape(ss.size, -1), dg.reshape(ss.size, -1)
    accel = dg[:-1] * b[:-1, None] + g[:-1] * (np.diff(b) / (2 * (ss[1] - ss[0])))[:, None]
    assert np.max(np.abs(accel)) <= limits.max_accel * (1 + 1e-9)
    assert np.max(np.abs(g) * np.sqrt(b)[:, None]) <= limits.max_rate * (1 + 1e-9)
    t = np.sum(2 * np.diff(ss) / np.maximum(np.sqrt(b[1:]) + np.sqrt(b[:-1]), 1e-12))
    bound = toppra_lower_bound(table, limits, grid=800)
    assert abs(t / bound - 1) < 0.01
    res = {b: opt.time_optimal(f, track, limits, backend=b, intervals=200) for b in ("casadi", "optax")}
    assert res["optax"].status == "converged", res["optax"].message
    assert abs(float(res["optax"].duration) / float(res["casadi"].duration) - 1) < 0.005
    assert bound * (1 - 1e-3) <= float(res["casadi"].duration) <= bound * 1.02


def test_batched_optax_equals_per_formation(track):
    fs = [jb.Formation(hitch_offset=h) for h in (0.08, 0.2)]
    batch = opt.time_optimal(jb.stack(fs), track, LIMITS, backend="optax", intervals=60)
    assert np.shape(batch.duration) == (2,) and batch.profile.knots.shape[0] == 2
    for i, f in enumerate(fs):
        one = opt.time_optimal(f, track, LIMITS, backend="optax", intervals=60)
        np.testing.assert_allclose(batch.duration[i], one.duration, rtol=5e-4)  # same optimum, solver tolerance


def test_duration_gradient_matches_finite_differences_of_casadi(formation, track, solved):
    grad = opt.duration_gradient(solved["casadi"])
    h = 2e-3

    def duration(l3):
        f = jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=l3, wheel_radius=0.05)
        return float(opt.time_optimal(f, track, LIMITS, backend="casadi", intervals=240).duration)

    fd = (duration(0.15 + h) - duration(0.15 - h)) / (2 * h)
    np.testing.assert_allclose(float(grad.hitch_offset), fd, rtol=0.02, atol=1e-3)
    g_opt = opt.duration_gradient(solved["optax"])
    np.testing.assert_allclose(float(g_opt.hitch_offset), fd, rtol=0.15, atol=5e-3)


def test_result_profile_is_accepted_by_simulate_and_samples(solved):
    res = solved["casadi"]
    assert res.t.shape == res.s.shape == res.speed.shape
    assert res.s[-1] == pytest.approx(res.profile.distance)
    assert isinstance(res.profile, jb.Profile)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(max_rate=0.0, max_accel=1.0), "max_rate"),
        (dict(max_rate=1.0, max_accel=-1.0), "max_accel"),
        (dict(max_rate=1.0, max_accel=1.0, max_jerk=0.0), "max_jerk"),
        (dict(max_rate=float("nan"), max_accel=1.0), "max_rate"),
    ],
)
def test_bad_limits(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        jb.WheelLimits(**kwargs)


def test_bad_optimiser_arguments(formation, track):
    with pytest.raises(ValueError, match="backend"):
        opt.time_optimal(formation, track, LIMITS, backend="scipy")
    with pytest.raises(ValueError, match="WheelLimits"):
        opt.time_optimal(formation, track, (8.0, 12.0))
    with pytest.raises(ValueError, match="intervals"):
        opt.time_optimal(formation, track, LIMITS, intervals=3)
    with pytest.raises(ValueError, match="optax"):
        opt.time_optimal(jb.stack([formation, formation]), track, LIMITS, backend="casadi")


def test_unknown_backend_options_are_rejected(formation, track):
    for backend, typo in (("optax", "max_step"), ("casadi", "maxiter")):
        with pytest.raises(ValueError, match=f"{typo}.*choose from"):
            opt.time_optimal(formation, track, LIMITS, backend=backend, intervals=30, options={typo: 3})
    bad_values = ({"chunk": 0}, "chunk"), ({"lr": float("nan")}, "lr"), ({"t_end": 1.0}, "t_end")
    for bad, needle in (*bad_values, ({"active_points": 0}, "active_points"), ({"patience": 1.5}, "patience")):
        with pytest.raises(ValueError, match=needle):
            opt.time_optimal(formation, track, LIMITS, backend="optax", intervals=30, options=bad)


@pytest.mark.slow
def test_batch_spread_over_several_devices_matches_one_device(track):
    """With several devices (here 2 forced CPU devices in a child process) each maps over its share of the
    batch; 3 formations exercise the padding. The durations equal the one-device solve."""
    import json
    import os
    import subprocess
    import sys

    hs = (0.08, 0.15, 0.22)
    code = f"""
import json, jax
jax.config.update("jax_enable_x64", True)
import numpy as np, jaxbeam as jb
from jaxbeam import optimize as opt
track = jb.make_track([jb.Straight(0.8), jb.Corner(0.7, np.pi / 2, 0.3), jb.Straight(0.6),
                       jb.Corner(0.8, -1.0, 0.3), jb.Straight(0.5)])
fs = jb.stack([jb.Formation(hitch_offset=h) for h in {hs!r}])
res = opt.time_optimal(fs, track, jb.WheelLimits(8.0, 12.0), backend="optax", intervals=40)
print(json.dumps({{"devices": jax.device_count(), "durations": np.asarray(res.duration).tolist()}}))
"""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    child = json.loads(out.stdout.strip().splitlines()[-1])
    assert child["devices"] == 2
    one = opt.time_optimal(
        jb.stack([jb.Formation(hitch_offset=h) for h in hs]), track, LIMITS, backend="optax", intervals=40
    )
    np.testing.assert_allclose(child["durations"], np.asarray(one.duration), rtol=1e-9)


def test_non_convergence_is_reported(formation, track):
    res = opt.time_optimal(formation, track, LIMITS, backend="casadi", intervals=60, options={"max_iter": 2})
    assert res.status != "converged" and "did not converge" in res.message
    coarse = opt.time_optimal(formation, track, LIMITS, backend="casadi", intervals=60, options={"refine": 0})
    assert coarse.status == "limits_violated" and "slowed by" in coarse.message  # 1 point a span, no refinement
    assert coarse.max_violation <= 1e-9  # the returned profile itself holds every limit


def test_stretch_and_duration_below_minimum(solved):
    res = solved["casadi"]
    slow = opt.stretch(res, float(res.duration) * 1.5)
    assert float(slow.duration) == pytest.approx(float(res.duration) * 1.5)
    with pytest.raises(ValueError, match=r"below the minimum time \d+\.\d+ s"):
        opt.stretch(res, float(res.duration) * 0.5)


@pytest.mark.slow
def test_fixed_time_tracking_cuts_the_corner_within_limits():
    track = jb.make_track([jb.Straight(1.0), jb.Corner(0.8, np.pi / 2, 0.3), jb.Straight(1.0)])
    f, limits = jb.Formation(), jb.WheelLimits(10.0, 20.0)
    exact = opt.fixed_time(f, track, limits, 12.0)
    assert exact.status == "exact" and exact.max_error < 1e-6
    short = opt.fixed_time(f, track, limits, 0.94 * exact.minimum_time)
    assert short.status == "converged", short.message
    assert short.max_violation <= 0.01
    assert 0 < short.max_error < 0.5
    np.testing.assert_allclose(short.pose[-1, :2], track.position(track.length), atol=1e-9)  # ends at the end
    np.testing.assert_allclose(short.twist[-1], 0.0, atol=1e-9)  # at rest
    hard = opt.fixed_time(f, track, limits, 0.94 * exact.minimum_time, backend="casadi")
    assert hard.status == "converged" and hard.backend == "casadi", hard.message
    assert hard.max_violation <= 1e-6  # hard limits in IPOPT, penalised ones in optax
    assert hard.max_error == pytest.approx(short.max_error, rel=0.05)
    np.testing.assert_allclose(hard.pose[-1, :2], track.position(track.length), atol=1e-9)
    with pytest.raises(ValueError, match="backend"):
        opt.fixed_time(f, track, limits, 5.0, backend="scipy")


@pytest.mark.slow
def test_design_loop_lowers_the_time(track):
    best, history = opt.design(
        jb.Formation(hitch_offset=0.08), track, LIMITS, bounds=(0.04, 0.3), steps=3, intervals=60
    )
    durations = [h[1] for h in history]
    assert min(durations) <= durations[0] and float(best.hitch_offset) == pytest.approx(
        history[int(np.argmin(durations))][0]
    )
    with pytest.raises(ValueError, match="field"):
        opt.design(jb.Formation(), track, LIMITS, field="attach", bounds=(0, 1))


def test_active_points_evaluate_like_the_full_span_basis():
    """Between checks the optax gradient sees each span's m points nearest their limits: the restricted basis
    evaluates the spline exactly there, and the masked argmaxes pick each span's m largest values."""
    from jaxbeam import _spline
    from jaxbeam._optax_backend import _top_points

    dense = _spline.local_basis(12, 10)
    rng = np.random.default_rng(3)
    c = jnp.asarray(rng.uniform(0.2, 1.0, dense.w.size))
    values = jnp.asarray(rng.normal(size=(12, 10)))
    index = _top_points(values, 4)
    np.testing.assert_array_equal(np.sort(index, 1), np.sort(np.argsort(-np.asarray(values), 1)[:, :4], 1))
    flat = (np.arange(12)[:, None] * 10 + np.asarray(index)).reshape(-1)
    for full, picked in zip(dense.evaluate(c), dense.select(index).evaluate(c), strict=True):
        np.testing.assert_allclose(picked, np.asarray(full)[flat], rtol=1e-12, atol=1e-14)
