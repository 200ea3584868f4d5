"""Time-optimal C2 profiles: limits on a dense re-check, C2, rest to rest, backends agree, toppra bound, jerk
limits, batched optax, geometry gradients, outcomes reported, stretch, design.

Every solve uses N spans (and every rollout NS steps) unless the check needs more, so each backend and limit kind
compiles once; solved results are shared through module fixtures. (Bad input: tests/test_bad_input.py.)"""

import dataclasses
import json
import math
import os
import subprocess
import sys

import casadi as ca
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _casadi_backend, _spline
from jaxbeam import optimize as opt
from jaxbeam._time_scaling import profile_violation, wheel_derivatives
from jaxbeam.path import interpolate, linear_cells, path_table, toppra_lower_bound
from tests.helpers import lowered_programs

LIMITS = jb.WheelLimits(max_rate=8.0, max_accel=12.0)
N = 120  # spline spans of the solves
NS = 40 * N  # rollout steps of the dense re-checks: 40 a span, 4x the solvers' own 10-point re-check
HS = (0.08, 0.15, 0.22)  # hitch offsets of the batch
TIGHT = jb.make_track(  # tight corners; the long last straight gives it the main track's node count (one compile)
    [jb.Straight(0.5), jb.Corner(0.4, np.pi / 2, 0.2), jb.Straight(0.3), jb.Corner(0.5, -np.pi / 2, 0.2)]
    + [jb.Straight(1.75)]
)
CHILD = f"""
import json, jax
jax.config.update("jax_enable_x64", True)
import numpy as np, jaxbeam as jb
from jaxbeam import optimize as opt
track = jb.make_track([jb.Straight(0.8), jb.Corner(0.7, np.pi / 2, 0.3), jb.Straight(0.6),
                       jb.Corner(0.8, -1.0, 0.3), jb.Straight(0.5)])
fs = jb.stack([jb.Formation(hitch_offset=h) for h in {HS!r}])
res = opt.time_optimal(fs, track, jb.WheelLimits(8.0, 12.0), backend="optax", spans={N})
out = {{"devices": jax.device_count(), "durations": np.asarray(res.duration).tolist()}}
print(json.dumps({{**out, "breaks": np.asarray(res.problem.breaks).tolist()}}))
"""
MULTI_DEVICE_TEST = "test_batch_spread_over_several_devices_matches_one_device"


@pytest.fixture(scope="module", autouse=True)
def multi_device_child(request):
    """The 2-device child process of the multi-device test, started first so that it runs beside the others."""
    if not any(item.name == MULTI_DEVICE_TEST for item in request.session.items):
        yield None
        return
    # the parent's XLA flags (tests/conftest.py's emitter choice) plus the device count: the same code generation
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2".strip()
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def _track():  # EVERY_CHILD builds the same track and formation
    return jb.make_track(
        [
            jb.Straight(0.8),
            jb.Corner(0.7, np.pi / 2, 0.3),
            jb.Straight(0.6),
            jb.Corner(0.8, -1.0, 0.3),
            jb.Straight(0.5),
        ]
    )


def _formation():
    return jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=0.15, wheel_radius=0.05)


@pytest.fixture(scope="module")
def track():
    return _track()


@pytest.fixture(scope="module")
def formation():
    return _formation()


@pytest.fixture(scope="module")
def solved(formation, track):
    return {b: opt.time_optimal(formation, track, LIMITS, backend=b, spans=N) for b in ("casadi", "optax")}


@pytest.fixture(scope="module")
def rollouts(solved, formation, track):
    """Each result's profile through the model, NS steps."""
    return {
        b: jb.simulate(formation, track, res.profile, dt=float(res.duration) / NS, n_steps=NS)
        for b, res in solved.items()
    }


@pytest.fixture(scope="module")
def batch(track):
    return opt.time_optimal(jb.stack([jb.Formation(hitch_offset=h) for h in HS]), track, LIMITS, "optax", spans=N)


def _max_abs(x):
    return float(jnp.max(jnp.abs(x)))


def test_speed_is_linear_beta_f_independent_of_profile(solved, rollouts, formation, track):
    """The model's key property: β_f(s) is the same for any forward profile; α̇ = g(s)·ṡ."""
    table = path_table(formation, track)
    slow = opt.stretch(solved["casadi"], 2.0 * float(solved["casadi"].duration))
    trajs = [*rollouts.values(), jb.simulate(formation, track, slow, dt=float(slow.duration) / NS, n_steps=NS)]
    for traj in trajs:  # two speed shapes and a slowed one
        inside = np.asarray(traj.s) < float(track.length) - 1e-6
        beta = np.stack([np.interp(traj.s, table.s, table.beta_f[:, i]) for i in range(2)], -1)
        np.testing.assert_allclose(traj.beta_f[inside], beta[inside], atol=2e-5)
        gains = table.at(traj.s)[0]
        np.testing.assert_allclose(traj.wheel_rates, gains * traj.speed[:, None, None], atol=5e-4)


def test_chain_rule_matches_the_model_along_the_optimal_profile(solved, rollouts, formation, track):
    """The limit rows' chain rule on the path table gives the rollout's wheel rates, accelerations and jerks."""
    res, traj = solved["casadi"], rollouts["casadi"]
    s, v, a = res.profile.at(traj.t)
    j = jax.jit(jax.vmap(jax.grad(lambda t: res.profile.at(t)[2])))(traj.t)
    wheel = wheel_derivatives(*path_table(formation, track).at(s), *(x[:, None, None] for x in (v, a, j)))
    models = (traj.wheel_rates, traj.wheel_accel, traj.wheel_jerk)
    for model, chain, tol in zip(models, wheel, (1e-4, 1e-3, 1e-2), strict=True):  # g″ kinks between stations
        np.testing.assert_allclose(chain, model, atol=tol * _max_abs(model))


@pytest.mark.parametrize("backend", ["casadi", "optax"])
def test_limits_hold_on_dense_recheck_rest_to_rest_c2(solved, rollouts, track, backend):
    res, traj = solved[backend], rollouts[backend]
    assert res.status is opt.Status.CONVERGED and res.success, res.message
    assert _max_abs(traj.wheel_rates) <= LIMITS.max_rate * 1.01
    assert _max_abs(traj.wheel_accel) <= LIMITS.max_accel * 1.01
    np.testing.assert_allclose(traj.pose[-1, :2], track.position(track.length), atol=1e-6)
    s, v, a = res.profile.at(jnp.array([0.0, float(res.duration)]))
    np.testing.assert_allclose(v, 0, atol=1e-9)
    np.testing.assert_allclose(a, 0, atol=1e-7)
    for order in (1, 2, 3):  # speed, acceleration and jerk continuous at every knot: each piece's own end values
        left, right = _piece_ends(res.profile, order)
        np.testing.assert_allclose(left, right, rtol=1e-9, atol=1e-9 * np.max(np.abs(left)))
    assert res.max_violation <= 1e-9


def _piece_ends(profile, order):
    """The ``order``-th time derivative of s at the end of each piece but the last and at the start of the next,
    from the pieces' own polynomials (exact: no evaluation on either side of a knot)."""
    coeffs, width = np.asarray(profile.coeffs), np.diff(np.asarray(profile.knots))
    powers = np.arange(coeffs.shape[1])
    falling = np.array([np.prod(np.arange(p - order + 1, p + 1)) if p >= order else 0.0 for p in powers])
    end = coeffs @ falling / width**order  # at u = 1
    start = coeffs[:, order] * math.factorial(order) / width**order  # at u = 0
    return end[:-1], start[1:]


def test_backends_agree_and_never_beat_toppra(solved, formation, track):
    """On adaptive breaks both C2 optima lie within 0.2% above toppra's (non-C2) bound (measured +0.05% and
    +0.08% at N spans) and within 0.1% of each other; on uniform breaks the same spans leave CasADi 1.7% above."""
    tc, to = float(solved["casadi"].duration), float(solved["optax"].duration)
    assert abs(tc - to) / tc < 1e-3
    bound = toppra_lower_bound(path_table(formation, track), LIMITS, grid=800)
    assert tc >= bound * (1 - 1e-4) and to >= bound * (1 - 1e-4)
    assert tc <= bound * 1.002 and to <= bound * 1.002
    uniform = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N, knot_placement="uniform")
    assert float(uniform.duration) > bound * 1.01 and np.all(np.diff(uniform.problem.breaks) == pytest.approx(1 / N))


def test_backends_agree_where_acceleration_is_forced():
    """High limits on a tight track, where some wheel forces s̈ > 0 (see tests/test_phase_plane.py): optax,
    started from the phase plane, stays within 0.5% of CasADi, which stays within 2% of toppra."""
    f, limits = jb.Formation(), jb.WheelLimits(100.0, 400.0)
    res = {b: opt.time_optimal(f, TIGHT, limits, backend=b, spans=N) for b in ("casadi", "optax")}
    assert res["optax"].status is opt.Status.CONVERGED, res["optax"].message
    assert abs(float(res["optax"].duration) / float(res["casadi"].duration) - 1) < 0.005
    bound = toppra_lower_bound(path_table(f, TIGHT), limits, grid=800)
    assert bound * (1 - 1e-3) <= float(res["casadi"].duration) <= bound * 1.02


EVERY = jb.WheelLimits(8.0, 12.0, max_jerk=40.0, max_speed=0.3)  # every kind of limit at once
EVERY_CHILD = f"""
import json, warnings
warnings.simplefilter("error")  # Python's default float32 world, as a user has it: not one warning
import jax, jax.numpy as jnp, numpy as np, jaxbeam as jb
from jaxbeam import optimize as opt
track = jb.make_track([jb.Straight(0.8), jb.Corner(0.7, np.pi / 2, 0.3), jb.Straight(0.6),
                       jb.Corner(0.8, -1.0, 0.3), jb.Straight(0.5)])
f = jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=0.15, wheel_radius=0.05)
out = {{}}
for backend in opt.BACKENDS:
    res = opt.time_optimal(f, track, jb.WheelLimits(8.0, 12.0, max_jerk=40.0, max_speed=0.3), backend, spans={N})
    traj = jb.simulate(f, track, res.profile, dt=float(res.duration) / {NS}, n_steps={NS})
    peak = lambda x: float(jnp.max(jnp.abs(x)))
    out[backend] = dict(status=str(res.status), message=res.message, limits_hold=bool(res.limits_hold),
                        duration=float(res.duration), dtype=str(res.profile.knots.dtype),
                        sim_dtype=str(traj.wheel_rates.dtype), rate=peak(traj.wheel_rates),
                        accel=peak(traj.wheel_accel), jerk=peak(traj.wheel_jerk), speed=peak(traj.speed))
# the issue's own blocker: the default course under 10 / 20 / 50 (its float32 table once ended in g = 0)
f, track = jb.Formation(), jb.corner_track()
res = opt.time_optimal(f, track, jb.WheelLimits(10.0, 20.0, max_jerk=50.0), "casadi", spans={N})
traj = jb.simulate(f, track, res.profile, dt=float(res.duration) / {NS}, n_steps={NS})
out["corner_track"] = dict(status=str(res.status), limits_hold=bool(res.limits_hold), message=res.message,
                           rate=peak(traj.wheel_rates), accel=peak(traj.wheel_accel), jerk=peak(traj.wheel_jerk))
for backend in opt.BACKENDS:  # adaptive breaks at the default 200 spans: their shortest spans, stored in float32
    res = opt.time_optimal(f, track, jb.WheelLimits(14.0, 10.0), backend)
    out["adaptive", backend] = dict(status=str(res.status), limits_hold=bool(res.limits_hold), message=res.message,
                                    violation=float(res.max_violation), dtype=str(res.profile.knots.dtype),
                                    shortest=float(np.min(np.diff(res.problem.breaks))), spans=res.problem.spans)
print(json.dumps({{" ".join(k) if isinstance(k, tuple) else k: v for k, v in out.items()}}))
"""


def _outcome(res, traj):
    return dict(
        status=str(res.status),
        message=res.message,
        limits_hold=bool(res.limits_hold),
        duration=float(res.duration),
        dtype=str(res.profile.knots.dtype),
        sim_dtype=str(traj.wheel_rates.dtype),
        rate=_max_abs(traj.wheel_rates),
        accel=_max_abs(traj.wheel_accel),
        jerk=_max_abs(traj.wheel_jerk),
        speed=_max_abs(traj.speed),
    )


@pytest.fixture(scope="module")
def every_limit(formation, track):
    """Under every limit, re-simulated by the model in the result's dtype: CasADi in float64 here, both backends
    in float32 (the Python default) in a child process that has never turned x64 on and turns every warning into
    an error. {(dtype, backend): outcome}."""
    child = subprocess.Popen(
        [sys.executable, "-c", EVERY_CHILD],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"},
    )
    res = opt.time_optimal(formation, track, EVERY, backend="casadi", spans=N)  # optax: in float32 (the child)
    traj = jb.simulate(formation, track, res.profile, dt=float(res.duration) / NS, n_steps=NS)
    out = {("float64", "casadi"): _outcome(res, traj)}
    stdout, stderr = child.communicate(timeout=600)
    assert child.returncode == 0, stderr[-3000:]
    for key, outcome in json.loads(stdout.strip().splitlines()[-1]).items():
        out["float32", key] = outcome
    return out


@pytest.mark.parametrize("backend", opt.BACKENDS)
def test_float32_adaptive_breaks_hold_their_limits(every_limit, backend):
    """Adaptive breaks' shortest spans (~1e-4 of τ at 200 spans) survive float32: the stored profile's pieces are
    re-expanded on its float32 knot times (a rounded width scaled s̈ by its squared error: 0.18% over a limit)."""
    got = every_limit["float32", f"adaptive {backend}"]
    assert got["dtype"] == "float32" and got["status"] == "converged" and got["limits_hold"], got["message"]
    assert got["violation"] <= 1e-5 and got["shortest"] < 0.2 / got["spans"]


def test_float32_default_course_under_a_jerk_limit_holds(every_limit):
    """The issue's blocker as reported (CasADi, jb.corner_track(), WheelLimits(10, 20, max_jerk=50), float32):
    re-simulated it peaked at 191.9 rad/s³; with the float32 path table's last station fixed it holds (red with
    the old 1e-9 end padding: 96.6 rad/s³ at these spans)."""
    got = every_limit["float32", "corner_track"]
    assert got["status"] == "converged" and got["limits_hold"], got["message"]
    assert got["rate"] <= 10.0 * 1.01 and got["accel"] <= 20.0 * 1.01 and got["jerk"] <= 50.0 * 1.01


@pytest.mark.parametrize(("dtype", "backend"), [("float64", "casadi"), ("float32", "casadi"), ("float32", "optax")])
def test_every_limit_holds_when_re_simulated_in_the_result_dtype(every_limit, solved, dtype, backend):
    """The float32 blocker of issue 13: a result must hold in the dtype it is returned in, re-simulated by the
    model (not by the optimiser's own chain rule), within 1%, and a jerk or speed limit slows the profile."""
    got = every_limit[dtype, backend]
    assert got["dtype"] == got["sim_dtype"] == dtype
    assert got["status"] == "converged" and got["limits_hold"], got["message"]
    assert got["rate"] <= EVERY.max_rate * 1.01
    assert got["accel"] <= EVERY.max_accel * 1.01
    assert got["jerk"] <= EVERY.max_jerk * 1.01
    assert got["speed"] <= EVERY.max_speed * 1.01
    assert got["speed"] >= EVERY.max_speed * 0.99  # the speed limit is reached, not just respected
    assert got["duration"] > float(solved["casadi"].duration) * 1.01


def test_every_limit_backends_and_dtypes_agree(every_limit):
    durations = {key: got["duration"] for key, got in every_limit.items() if key[1] in opt.BACKENDS}
    reference = durations["float64", "casadi"]
    for key, value in durations.items():
        assert value == pytest.approx(reference, rel=2e-3 if key[1] == "optax" else 1e-3), key


def test_the_dtype_re_check_reads_the_profile_as_stored(solved):
    """The re-check evaluates the returned Profile itself (not the spline it came from): the same profile made
    1% faster exceeds the rate limit by 1%, and a converged status then turns into LIMITS_VIOLATED."""
    res = solved["casadi"]
    faster = res.profile.retimed(0.99 * float(res.duration))
    p = res.problem
    assert profile_violation(res.profile, p.table(), p.limits) <= 1e-6
    excess = profile_violation(faster, p.table(), p.limits)
    assert excess == pytest.approx(1 / 0.99**2 - 1, rel=0.05)  # the acceleration limit binds: (1/0.99)² − 1
    status, message = opt._in_dtype(opt.Status.CONVERGED, "IPOPT converged", excess, faster)
    assert status is opt.Status.LIMITS_VIOLATED and "exceeds a limit by 2.0" in message


def test_batched_optax_equals_per_formation(batch, track):
    assert np.shape(batch.duration) == (3,) and batch.profile.knots.shape[0] == 3
    assert batch.status == (opt.Status.CONVERGED,) * 3 and batch.success.tolist() == [True] * 3
    for i, h in enumerate(HS):
        one = opt.time_optimal(jb.Formation(hitch_offset=h), track, LIMITS, backend="optax", spans=N)
        np.testing.assert_allclose(batch.duration[i], one.duration, rtol=5e-4)  # same optimum, solver tolerance
        np.testing.assert_allclose(batch.problem.breaks[i], one.problem.breaks, atol=1e-12)  # placed per formation
    assert np.ptp(batch.problem.breaks, axis=0).max() > 1e-3  # ... and differently for each
    formations = jb.stack([jb.Formation(hitch_offset=h) for h in HS])
    given = opt.time_optimal(formations, track, LIMITS, backend="optax", knot_placement=batch.problem.breaks)
    assert given.problem.knot_placement == "given" and given.problem.spans == N
    np.testing.assert_array_equal(given.duration, batch.duration)  # the same breaks: the same solve


def test_slots_take_the_next_formation_and_each_result_lands_on_its_own(batch, track):
    """Two slots over the batch in reverse order: one slot solves two formations one after the other (the second
    from its own start once the first has converged), and every formation gets its own steps and duration."""
    reverse = jb.stack([jb.Formation(hitch_offset=h) for h in HS[::-1]])
    slots = opt.time_optimal(reverse, track, LIMITS, "optax", spans=N, options={"batch_size": 2})
    assert len(set(batch.iterations.tolist())) > 1  # the formations converge after different numbers of steps
    np.testing.assert_array_equal(slots.iterations[::-1], batch.iterations)
    np.testing.assert_allclose(slots.duration[::-1], batch.duration, rtol=1e-12)
    np.testing.assert_allclose(slots.profile.coeffs[::-1], batch.profile.coeffs, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_batch_spread_over_several_devices_matches_one_device(multi_device_child, batch):
    """With several devices (here 2 forced CPU devices in a child process, started with the module) each maps
    over its share of the batch; 3 formations exercise the padding. The breaks are placed on the whole batch
    before it is spread, so they are the one-device solve's bit for bit; the durations equal its durations to the
    solver's tolerance (the sharded program rounds differently, and Adam's path amplifies round-off: 7e-5 measured;
    before the per-formation breaks the two agreed to 1e-9)."""
    out, err = multi_device_child.communicate(timeout=600)
    assert multi_device_child.returncode == 0, err[-3000:]
    child = json.loads(out.strip().splitlines()[-1])
    assert child["devices"] == 2
    np.testing.assert_array_equal(child["breaks"], batch.problem.breaks)
    np.testing.assert_allclose(child["durations"], np.asarray(batch.duration), rtol=1e-4)


def test_duration_gradient_matches_finite_differences_of_casadi(formation, track, solved):
    """The envelope gradient is d(T*)/d(geometry) on the result's breaks: finite differences hold them fixed
    (adaptive breaks, placed anew for each formation, would add their own small change)."""
    h = 2e-3
    breaks = solved["casadi"].problem.breaks

    def duration(l3):
        f = jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=l3, wheel_radius=0.05)
        return float(opt.time_optimal(f, track, LIMITS, backend="casadi", knot_placement=breaks).duration)

    fd = (duration(0.15 + h) - duration(0.15 - h)) / (2 * h)
    grad = opt.duration_gradient(solved["casadi"])
    np.testing.assert_allclose(float(grad.hitch_offset), fd, rtol=0.02, atol=1e-3)
    # every partial finite, though the track's straights (κ = 0) are singular places of the path table's gradient
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grad))
    # an optax result's gradient: polished by IPOPT on its own breaks (2N spans: other breaks than the FD's)
    fine = opt.time_optimal(formation, track, LIMITS, backend="optax", spans=2 * N)
    np.testing.assert_allclose(float(opt.duration_gradient(fine).hitch_offset), fd, rtol=0.02, atol=1e-3)


def test_result_profile_is_accepted_by_simulate_and_samples(solved, rollouts, track):
    """The result's samples are its profile's, and the model driven by the profile covers the track, ending there
    at rest (rollouts at t = k·T/NS hit the samples' times t = k·T/(4N) every 10th step)."""
    for backend, res in solved.items():
        traj = rollouts[backend]
        assert isinstance(res.profile, jb.Profile) and res.t.shape == res.s.shape == res.speed.shape == (4 * N + 1,)
        np.testing.assert_allclose(traj.t[::10], res.t, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(traj.s[::10], res.s, atol=1e-9)
        np.testing.assert_allclose(traj.speed[::10], res.speed, atol=1e-9)
        assert float(traj.s[-1]) == pytest.approx(float(track.length), abs=1e-9)
        np.testing.assert_allclose(traj.pose[-1, :2], track.position(track.length), atol=1e-6)
        np.testing.assert_allclose(traj.twist[-1], 0.0, atol=1e-9)  # at rest
        assert res.s[-1] == pytest.approx(res.profile.distance)


def test_result_records_its_problem(solved, formation, track):
    """The typed problem is what duration_gradient and stretch rebuild from: the breaks, the refined CasADi check
    points (more than the 2 a span it started from), optax's temperature."""
    pc, po = solved["casadi"].problem, solved["optax"].problem
    assert pc.formation is formation and pc.track is track and pc.limits == LIMITS and pc.spans == po.spans == N
    assert pc.points_per_span == 2 and pc.knot_placement == "adaptive" and pc.breaks.shape == (N + 1,)
    assert pc.check_tau.size > 2 * N + 1 and np.all(np.diff(pc.check_tau) > 0) and pc.t_end is None
    assert po.check_tau is None and po.t_end == pytest.approx(2e-4) and po.points_per_span == 10
    assert len(solved["casadi"].multipliers) == 2 * 2 * pc.check_tau.size * 4  # (kind, point, robot, wheel, sign)


def test_intervals_is_a_deprecated_alias_and_progress_counts_the_stages(formation, track, solved):
    seen = []
    with pytest.warns(DeprecationWarning, match="spans="):
        res = opt.time_optimal(
            formation, track, LIMITS, "optax", intervals=N, progress=lambda done, total: seen.append((done, total))
        )
    assert res.problem.spans == N and float(res.duration) == float(solved["optax"].duration)
    assert seen == [(1, 3), (2, 3), (3, 3)] and len(opt.STAGES) == 3


def test_non_convergence_is_reported(formation, track):
    res = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N, options={"max_iter": 2})
    assert res.status is opt.Status.MAX_ITERATIONS and not res.success
    assert "did not converge" in res.message and "options['max_iter']" in res.message  # says what to raise
    coarse = opt.time_optimal(
        formation, track, LIMITS, backend="casadi", spans=N, options={"refine": 0}, points_per_span=1
    )
    assert coarse.status is opt.Status.LIMITS_VIOLATED and "slowed by" in coarse.message  # 1 point a span
    assert "options['refine']" in coarse.message
    assert coarse.max_violation <= 1e-9  # the returned profile itself holds every limit
    steps = opt.time_optimal(formation, track, LIMITS, "optax", spans=N, options={"max_steps": 5})  # traced: no compile
    assert steps.status is opt.Status.MAX_ITERATIONS and "options['max_steps']" in steps.message
    assert steps.max_violation <= 1e-9


def test_stretch_and_duration_below_minimum(solved):
    res = solved["casadi"]
    slow = opt.stretch(res, float(res.duration) * 1.5)
    assert float(slow.duration) == pytest.approx(float(res.duration) * 1.5)
    assert float(slow.distance) == pytest.approx(float(res.profile.distance), rel=1e-12)  # the same path
    with pytest.raises(ValueError, match=r"below the minimum time \d+\.\d+ s"):
        opt.stretch(res, float(res.duration) * 0.5)


def test_design_loop_lowers_the_time(track):
    seen = []
    best, history = opt.design(
        jb.Formation(hitch_offset=0.08),
        track,
        LIMITS,
        bounds=(0.04, 0.3),
        steps=2,
        spans=N,
        progress=lambda done, total: seen.append((done, total)),
    )
    durations = [h[1] for h in history]
    assert min(durations) < durations[0]  # a longer hitch is faster on this track
    assert float(best.hitch_offset) == pytest.approx(history[int(np.argmin(durations))][0])
    assert seen == [(i + 1, 3) for i in range(len(history))] + ([(3, 3)] if len(history) < 3 else [])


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


def test_casadi_gain_lookup_is_the_path_tables_interpolation(formation, track):
    """The NLP's gather of (value, slope) cells on CasADi symbols equals jaxbeam.path.interpolate, inside the table,
    at its stations and clamped beyond both ends."""
    table = path_table(formation, track, points=101)
    stations, ds = table.s.shape[0], float(table.s[1] - table.s[0])
    rng = np.random.default_rng(5)
    s = np.concatenate([rng.uniform(-0.2, float(track.length) + 0.2, 40), np.asarray(table.s[::10])])
    sym = ca.MX.sym("s", s.size)
    cells = ca.MX.sym("cells", 2 * 3 * 4 * (stations - 1))
    rows = ca.MX.sym("rows", s.size)  # the table row looked up at each point, as the NLP's picked wheels are
    gains = _casadi_backend._gain_lookup(sym, cells, ds, stations, [rows + r for r in range(12)], 12)
    lookup = ca.Function("lookup", [sym, cells, rows], [ca.horzcat(*gains)])
    got = np.asarray(lookup(s, _casadi_backend._cells(table, 3), np.zeros(s.size)))  # (points, kind × wheel rows)
    for k, values in enumerate((table.g, table.dg, table.ddg)):
        expected = np.asarray(interpolate(linear_cells(values), ds, jnp.asarray(s))).reshape(s.size, 4)
        np.testing.assert_allclose(got[:, 4 * k : 4 * (k + 1)], expected, rtol=1e-12, atol=1e-9)
    shifted = np.asarray(lookup(s, _casadi_backend._cells(table, 3), np.full(s.size, 4.0)))  # row r + 4: g' of r
    np.testing.assert_allclose(shifted[:, :8], got[:, 4:], rtol=1e-12, atol=1e-12)


THREE = jb.Formation(beam_length=1.6, attach=[0.8, 0.1, -0.8])  # a middle robot: six wheels whose loads differ


def test_casadi_keeps_the_rows_of_every_wheel_that_can_bind():
    """The NLP's limit rows are the wheels that can bind: for any motion with ṡ ≥ 0 the largest |row| of the kept
    wheels is every wheel's (the rate's exactly; the others' to the sampled directions), with far fewer rows."""
    table = path_table(THREE, TIGHT, points=401)
    values = _casadi_backend._values(table, 3)
    binding = _casadi_backend._station_binding(values, 6, 3)  # (kind, station, wheel)
    gains = values.reshape(3, 6, -1)
    rng = np.random.default_rng(7)
    at = rng.integers(0, gains.shape[2], 4000)
    v, a, j = rng.uniform(0.0, 0.6, at.size), rng.normal(0.0, 3.0, at.size), rng.normal(0.0, 40.0, at.size)
    rows = np.abs(np.stack(wheel_derivatives(*(k[:, at] for k in gains), v, a, j)))  # (kind, wheel, sample)
    largest_kept = np.where(binding[:, at].transpose(0, 2, 1), rows, 0.0).max(1)
    np.testing.assert_array_equal(largest_kept[0], rows[0].max(0))
    np.testing.assert_array_less(rows[1:].max(1) * (1 - 1e-3), largest_kept[1:])
    assert binding.sum(2).mean() < 3.0, "a wheel kept only where it can bind: on average under half of the six"
    # a check point keeps what binds at any station from its neighbours' cells
    ds, s = float(table.s[1] - table.s[0]), np.sort(rng.uniform(0.0, float(TIGHT.length), 50))
    kept = _casadi_backend._binding_wheels(binding, ds, s)
    cell = np.floor(s / ds).astype(int)
    for i in range(s.size):
        lo, hi = cell[max(i - 1, 0)], cell[min(i + 1, s.size - 1)] + 1
        np.testing.assert_array_equal(kept[:, i], binding[:, lo : hi + 1].any(1))


def test_casadi_wheel_rows_are_the_constraint_rows(formation, track, solved):
    """The NumPy rows that pick the NLP's wheels are constraint_rows' (the JAX re-check's) at the same points."""
    res = solved["casadi"]
    problem, table = res.problem, res.problem.table()
    basis = _spline.basis(np.asarray(problem.breaks), 3)
    c, duration = np.asarray(res.coeffs), float(res.duration)
    s = duration * basis.S @ c
    limits = np.asarray([LIMITS.max_rate, LIMITS.max_accel])
    rows = _casadi_backend._wheel_rows(
        _casadi_backend._values(table, 2), float(table.s[1] - table.s[0]), s, c, duration, basis, limits
    )
    expected = np.asarray(opt.constraint_rows(c, duration, table, basis, LIMITS)).reshape(2, s.size, -1, 2)[..., 0]
    np.testing.assert_allclose(rows, expected + 1.0, rtol=1e-10, atol=1e-10)


def _first_wheel_only(values, wheels, kinds):
    return np.broadcast_to(np.arange(wheels) == 0, (kinds, values.shape[1], wheels))


def test_the_path_table_is_kept_for_other_limits_and_spans_and_rebuilt_for_another_formation(solved, formation, track):
    """time_optimal's table cache: a solve under other limits or spans on the same formation and track reuses the
    table (it depends on neither); another formation's value, another track or another start angle rebuilds it,
    and a kept table equals a freshly built one."""
    problem = solved["casadi"].problem
    kept = opt._table_of(problem)
    other_limits = dataclasses.replace(problem, limits=jb.WheelLimits(3.0, 4.0), spans=N // 2)
    assert opt._table_of(other_limits) is kept
    for changed in (
        dataclasses.replace(problem, formation=dataclasses.replace(formation, hitch_offset=0.16)),
        dataclasses.replace(problem, track=TIGHT),
        dataclasses.replace(problem, beta_f0=np.array([0.01, 0.0])),
        dataclasses.replace(problem, limits=dataclasses.replace(LIMITS, max_jerk=50.0)),  # g'' needed now
    ):
        assert opt._table_of(changed) is not kept
    fresh = problem.table()
    for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(fresh), strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(opt._TABLES) <= opt.CACHED_TABLES


def test_a_casadi_solve_at_new_spans_compiles_only_its_start(solved, formation, track):
    """With the path table kept, a CasADi solve at a new spans count lowers one program, the start's (its spans
    are static): the re-checks, time-scalings, samples and the stored profile's re-check run on the host, where
    each had compiled a program per count of points (0.5 s of a first call at 500 spans)."""
    programs = lowered_programs()
    res = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=37)
    assert res.status is opt.Status.CONVERGED and res.max_violation <= 1e-6, res.message
    assert lowered_programs() - programs <= 1  # none if another test has solved at 37 spans


def test_casadi_first_solve_stops_loose_and_ends_at_the_tight_optimum(solved, formation, track):
    """The first solve stops at LOOSE_TOL (its points are refined next); the result is the optimum of solving every
    round to IPOPT's tol. When the first re-check adds nothing (refine_tol huge), IPOPT goes on from the loose
    solve on the same points to its tol: stopping there instead ends ~3e-6 short of the optimum (infeasible)."""
    finished = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N, options={"refine_tol": 1e9})
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(_casadi_backend, "LOOSE_TOL", 0.0)  # every solve to IPOPT's tol
        tight = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N)
        tight_unrefined = opt.time_optimal(
            formation, track, LIMITS, backend="casadi", spans=N, options={"refine_tol": 1e9}
        )
    assert solved["casadi"].status is tight.status is finished.status is opt.Status.CONVERGED
    np.testing.assert_allclose(float(solved["casadi"].duration), float(tight.duration), rtol=1e-8)
    np.testing.assert_allclose(float(finished.duration), float(tight_unrefined.duration), rtol=1e-8)
    assert tight.problem.check_tau.size > finished.problem.check_tau.size  # the first re-check refines here


@pytest.fixture(scope="module")
def every_wheel(formation, track):
    """The same solve as ``solved["casadi"]`` with every wheel's rows at every check point (the NLP before the
    binding wheels were picked)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(_casadi_backend, "_binding_wheels", lambda b, ds, s: np.ones((b.shape[0], s.size, 4), bool))
        return opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N)


@pytest.mark.parametrize("kept", ["binding", "first wheel"])
def test_casadi_on_the_binding_rows_reaches_the_every_wheel_optimum(
    monkeypatch, formation, track, solved, every_wheel, kept
):
    """Solving on the rows of the wheels that can bind gives the optimum of every wheel's rows, and so does a
    start that keeps too few (one wheel everywhere): the re-check adds each wheel that exceeds its limit."""
    if kept == "first wheel":
        monkeypatch.setattr(_casadi_backend, "_station_binding", _first_wheel_only)
        got = opt.time_optimal(formation, track, LIMITS, backend="casadi", spans=N)
    else:
        got = solved["casadi"]
    assert every_wheel.status is got.status is opt.Status.CONVERGED
    assert float(got.max_violation) <= 1e-9
    np.testing.assert_allclose(float(got.duration), float(every_wheel.duration), rtol=1e-6)


def test_path_table_without_jerk_equals_the_full_table_and_leaves_g2_nan(formation, track):
    """``jerk=False`` (what duration_gradient differentiates without a jerk limit) is the same table, g'' aside."""
    full, first = (path_table(formation, track, points=101, jerk=jerk) for jerk in (True, False))
    for name in ("s", "g", "dg", "beta_f"):
        np.testing.assert_allclose(getattr(first, name), getattr(full, name), rtol=1e-13, atol=1e-13, err_msg=name)
    assert bool(jnp.all(jnp.isfinite(full.ddg))) and bool(jnp.all(jnp.isnan(first.ddg)))
