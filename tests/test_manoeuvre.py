"""The fastest collision-free manoeuvre: re-simulated at 10x finer steps it keeps the margin (within 1 mm) and the
limits (within 1%) where following the centreline collides; an impassable hallway is reported infeasible with
its best clearance, never converged; the optax backend batches formations; the bisection of narrowest_corridor
and its rigid bounds. (Bad input: tests/test_bad_input.py.)"""

import math
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _casadi_jax, manoeuvre
from jaxbeam._status import Status

F = jb.Formation()
FP = jb.Footprint()
LIMITS = jb.WheelLimits(10.0, 20.0)
START, GOAL = (-1.7, 0.0, 0.0), (0.0, 1.7, math.pi / 2)
SMALL = {"n_steps": 80, "spans": 14}  # one shape for every solve here: the programs compile once


@pytest.fixture(scope="module")
def narrow():
    """The README's manoeuvre block, run as written: the default formation through a 0.55 m right-angled hallway
    (centreline-following collides there), on the shapes of ``SMALL``."""
    readme = (pathlib.Path(__file__).parent.parent / "README.md").read_text()
    code = re.search(r"### The fastest collision-free way round the corner\n\n.*?```python\n(.*?)```", readme, re.S)
    namespace = {}
    exec(compile(code.group(1), "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    assert namespace["traj"].t.shape == (10 * SMALL["n_steps"] + 1,)
    return namespace["hall"], namespace["res"]


def test_the_manoeuvre_keeps_margin_and_limits_at_finer_steps_where_the_centreline_collides(narrow):
    cor, res = narrow
    assert res.status is Status.CONVERGED, res.message
    assert res.guide_clearance < 0  # the guide's time-optimal motion (beam tangent to the centreline) collides
    traj = jb.rollout(F, res.motion, dt=res.duration / (10 * SMALL["n_steps"]))  # the user's re-simulation
    c = jb.clearance(F, traj, cor, FP)
    assert float(c.min) >= 0.02 - 1e-3
    assert float(jnp.max(jnp.abs(traj.wheel_rates))) <= 1.01 * LIMITS.max_rate
    assert float(jnp.max(jnp.abs(traj.wheel_accel))) <= 1.01 * LIMITS.max_accel
    assert float(jnp.max(jnp.abs(traj.beta_f))) <= math.radians(80) * 1.001
    np.testing.assert_allclose(traj.pose[0], START, atol=1e-12)  # rest to rest, from start to goal
    np.testing.assert_allclose(traj.pose[-1], GOAL, atol=1e-9)
    assert float(jnp.max(jnp.abs(traj.twist[jnp.array([0, -1])]))) < 1e-9
    assert res.min_clearance == pytest.approx(float(c.min), abs=1e-6)  # the result reports its dense re-check
    assert res.max_violation <= 1e-3 and res.duration == pytest.approx(float(res.motion.duration))
    assert 0 <= res.binding_body <= F.n_robots and 0 <= res.binding_wall < 2
    assert res.trajectory.t.shape == (SMALL["n_steps"] + 1,)
    assert "collision-free" in res.message and "collides" in res.message


def test_an_impassable_hallway_is_infeasible_with_its_best_clearance(narrow):
    """0.36 m is below what the beam alone needs ((l/2 + W)/sqrt 2 = 0.382 m): no motion can pass."""
    cor = jb.hallway(0.36, leg=2.5)
    _, passable = narrow
    res = jb.optimize.through_corridor(
        F,
        cor,
        START,
        GOAL,
        LIMITS,
        footprint=jb.Footprint(body_length=0.2, body_width=0.15),
        **SMALL,
        options={"start_steps": 30, "max_iter": 15, "rounds": 0, "outer": 1, "inner": 10},
    )
    assert res.status is Status.INFEASIBLE and not res.success and not res.feasible
    assert res.min_clearance < 0.02 - 1e-3
    assert f"{res.min_clearance:+.4f}" in res.message and "widen the corridor" in res.message
    assert passable.feasible


def test_optax_batches_formations_and_each_result_is_what_it_claims():
    cor = jb.hallway(0.62, leg=2.5)
    batch = jb.stack([F, jb.Formation(hitch_offset=0.12)])
    opts = {"outer": 3, "inner": 60, "start_steps": 400}
    res = jb.optimize.through_corridor(batch, cor, START, GOAL, LIMITS, backend="optax", options=opts, **SMALL)
    assert len(res.status) == 2 and res.duration.shape == (2,) and res.min_clearance.shape == (2,)
    assert res.trajectory.pose.shape == (2, SMALL["n_steps"] + 1, 3)
    assert np.all(res.feasible), res.message  # a 0.62 m hallway is passable for both
    for b, f in enumerate((F, jb.Formation(hitch_offset=0.12))):
        motion = jax.tree.map(lambda a, b=b: a[b], res.motion)
        traj = jb.rollout(f, motion, dt=float(res.duration[b]) / (10 * SMALL["n_steps"]))
        c = float(jb.clearance(f, traj, cor, FP).min)
        assert c == pytest.approx(float(res.min_clearance[b]), abs=1e-6)  # what it reports is what it is
        assert c >= 0.02 - 1e-3
        assert float(jnp.max(jnp.abs(traj.wheel_rates))) <= 1.01 * LIMITS.max_rate
        assert float(jnp.max(jnp.abs(traj.wheel_accel))) <= 1.01 * LIMITS.max_accel


def test_untangling_residuals_are_the_penalty_and_their_jacobian_its_derivative():
    """The Levenberg–Marquardt untangling reads its residuals and Jacobian off IPOPT's program (the elastic rows at
    z = b = 0): |r|² equals the penalty written out from the rollout's parts, and 2 Jᵀr its directional
    derivatives by central differences. At a start that cuts the inner corner, so the clearance terms are active."""
    spans, n_steps = SMALL["spans"], SMALL["n_steps"]
    dtype = jnp.float64
    problem = manoeuvre._Problem(
        F, jnp.asarray(START, dtype), jnp.asarray(GOAL, dtype), jnp.asarray(8.0, dtype), jb.hallway(0.55, leg=2.5), FP,
        jnp.asarray(0.02, dtype), jnp.asarray(0.02, dtype), jnp.asarray(math.radians(80), dtype),
        LIMITS.traced(dtype), n_steps, False,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    line = np.linspace(START, GOAL, spans - manoeuvre.DEGREE + 2)[1:-1]  # straight across the corner, perturbed
    x = np.concatenate([[1.0], (line + 0.02 * rng.standard_normal(line.shape)).ravel()])
    rows, beta, distance = (np.asarray(a) for a in manoeuvre._parts(problem, jnp.asarray(x)))
    jacobian, values = _casadi_jax.programs(manoeuvre._elastic)
    sizes, margin, scale = (rows.size, beta.size), np.array([0.02]), np.array([0.02])

    def residuals(x, with_jacobian=False):
        y = jnp.asarray(np.concatenate([x, [0.0, 0.0]]))
        j, v = jacobian(y, args=(problem, 1.0)) if with_jacobian else (None, values(y, args=(problem, 1.0)))
        j = None if j is None else np.asarray(j)[None]
        return manoeuvre._untangling_residuals(np.asarray(v)[None], j, sizes, margin, scale)

    r, j, closest, bent = residuals(x, True)
    shortfall = np.maximum(0.02 + 0.5 * 0.02 - distance, 0.0) / 0.02
    penalty = np.sum(shortfall**2) + np.sum(np.maximum(np.abs(beta) - 0.9, 0.0) ** 2) + 0.1 * np.mean(rows**2)
    assert np.sum(shortfall > 0) > 0 and closest[0] == pytest.approx(distance.min())
    assert bent[0] == pytest.approx(np.abs(beta).max()) and np.sum(r**2) == pytest.approx(penalty, rel=1e-12)
    bend = np.maximum(np.abs(beta) - 0.9, 0.0)
    expected = np.concatenate([shortfall.ravel(), bend, math.sqrt(0.1 / rows.size) * rows])
    np.testing.assert_allclose(r[0], expected, rtol=1e-12, atol=1e-12)  # each residual in its place
    for v in rng.standard_normal((3, x.size - 1)):
        h = np.concatenate([[0.0], 1e-6 * v])
        difference = (np.sum(residuals(x + h)[0] ** 2) - np.sum(residuals(x - h)[0] ** 2)) / 2e-6
        assert 2 * r[0] @ j[0] @ v == pytest.approx(difference, rel=1e-5)


class _Stub:
    """A through-corridor outcome that passes exactly from ``needed`` m upwards."""

    def __init__(self, width, needed, initial):
        self.feasible = width >= needed
        self.status = Status.CONVERGED if self.feasible else Status.INFEASIBLE
        self.duration, self.min_clearance, self.message = 10.0 / width, width - needed, "stub"
        self.motion, self.initial = f"motion at {width}", initial


def test_narrowest_corridor_bisects_to_the_threshold_and_warm_starts_from_the_last_passable_width():
    calls = []

    def solve(width, initial):
        calls.append((width, initial))
        return _Stub(width, 0.5123, initial)

    bounds = manoeuvre.rigid_bounds(F, FP, math.pi / 2)
    res = manoeuvre.narrowest_corridor(F, solve, bounds=bounds, low=0.38, high=0.8, tol=0.002)
    assert res.status is Status.CONVERGED and 0.5123 <= res.width <= 0.5123 + 0.002
    assert calls[0] == (0.8, None)  # the widest first, from the guide
    narrowest_passable = 0.8
    for width, initial in calls[1:]:  # each later solve starts from the narrowest passable width's motion so far
        assert initial == [f"motion at {narrowest_passable}"]
        if width >= 0.5123:
            narrowest_passable = width
    assert [h[0] for h in res.history] == [w for w, _ in calls]
    blocked = manoeuvre.narrowest_corridor(
        F, lambda w, i: _Stub(w, 0.9, i), bounds=bounds, low=0.38, high=0.8, tol=0.01
    )
    assert blocked.status is Status.INFEASIBLE and math.isnan(blocked.width) and "raise high" in blocked.message


def test_rigid_bounds_are_the_rectangle_and_ladder_formulas():
    b = manoeuvre.rigid_bounds(F, FP, math.pi / 2)
    assert b["beam"] == pytest.approx(0.3818, abs=1e-4)  # 1 m x 0.04 m: l <= 2(sqrt2 w - W)
    assert 2 * (math.sqrt(2) * b["beam"] - 0.04) == pytest.approx(1.0)
    a = b["thin_beam"]  # ladder bound with a = b: L = (2 a^(2/3))^(3/2)
    assert (2 * a ** (2 / 3)) ** 1.5 == pytest.approx(1.0)
    assert b["body"] == pytest.approx((0.165 + 0.279) / math.sqrt(2))
    assert all(math.isnan(v) for v in manoeuvre.rigid_bounds(F, FP, math.pi / 3).values())
