"""The bad-input matrix across the public API: one row per mistake, each with its exact error type and a
message that names the argument. (Formation and kinematics rows: test_bad_input_core.py; tracks and profiles:
test_track_profile.py; the CLI and TOML: test_cli.py; limits and optimiser: test_optimize.py.)"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb

F = jb.Formation()
TRACK = jb.make_track([jb.Straight(0.5), jb.Corner(0.5, 1.0, 0.2)])
PROF = jb.speed_profile(TRACK, 0.2, max_accel=0.2)
BATCH = jb.stack([F, F])


def _rows():
    z3, z2, z22 = jnp.zeros(3), jnp.zeros(2), jnp.zeros((2, 2))
    return [
        # (id, callable, exception, needle in message)
        ("ik pose 2 entries", lambda: jb.inverse_kinematics(F, z2, z2, z3), ValueError, "pose"),
        ("ik beta_f for 3 robots", lambda: jb.inverse_kinematics(F, z3, z3, z3), ValueError, "beta_f"),
        ("ik twist batched", lambda: jb.inverse_kinematics(F, z3, z2, jnp.zeros((4, 3))), ValueError, "twist"),
        ("ik string pose", lambda: jb.inverse_kinematics(F, "origin", z2, z3), ValueError, "pose"),
        ("ik complex twist", lambda: jb.inverse_kinematics(F, z3, z2, z3.astype(complex)), ValueError, "twist"),
        ("fk wheel_rates flat", lambda: jb.forward_kinematics(F, z3, z2, jnp.zeros(4)), ValueError, "wheel_rates"),
        (
            "fk wheel_rates 3 cols",
            lambda: jb.forward_kinematics(F, z3, z2, jnp.zeros((2, 3))),
            ValueError,
            "wheel_rates",
        ),
        ("slip beta_f_dot", lambda: jb.slip_velocities(F, z3, z2, z3, z3, z22), ValueError, "beta_f_dot"),
        ("constraint q length", lambda: jb.constraint_matrix(F, jnp.zeros(7)), ValueError, "q"),
        ("formation one robot", lambda: jb.Formation(attach=(0.5,)), ValueError, "attach"),
        ("formation hitch 0", lambda: jb.Formation(hitch_offset=0.0), ValueError, "hitch_offset"),
        ("formation inf radius", lambda: jb.Formation(wheel_radius=math.inf), ValueError, "wheel_radius"),
        ("formation coincident", lambda: jb.Formation(attach=(0.1, 0.1, -0.5)), ValueError, "coincident"),
        ("formation off beam", lambda: jb.Formation(attach=(0.5, -0.7)), ValueError, "off the beam"),
        ("track empty", lambda: jb.make_track([]), ValueError, "empty"),
        ("track zero length", lambda: jb.make_track([jb.Straight(0.0)]), ValueError, "length"),
        ("track radius 0", lambda: jb.make_track([jb.Corner(0.0, 1.0)]), ValueError, "radius"),
        ("track transitions overlap", lambda: jb.make_track([jb.Corner(0.3, 0.5, 0.4)]), ValueError, "overlap"),
        ("track bad start", lambda: jb.make_track([jb.Straight(1.0)], start=(0, 0)), ValueError, "start"),
        ("track NaN start", lambda: jb.make_track([jb.Straight(1.0)], start=(0, math.nan, 0)), ValueError, "start"),
        ("profile speed 0", lambda: jb.speed_profile(TRACK, 0.0), ValueError, "peak_speed"),
        ("profile accel inf", lambda: jb.speed_profile(TRACK, 0.2, max_accel=math.inf), ValueError, "max_accel"),
        ("simulate dt 0", lambda: jb.simulate(F, TRACK, PROF, dt=0.0), ValueError, "dt"),
        ("simulate dt NaN", lambda: jb.simulate(F, TRACK, PROF, dt=math.nan), ValueError, "dt"),
        ("simulate beta_f0 shape", lambda: jb.simulate(F, TRACK, PROF, beta_f0=jnp.zeros(3)), ValueError, "beta_f0"),
        (
            "simulate unknown integrator",
            lambda: jb.simulate(F, TRACK, PROF, integrator="ab2"),
            ValueError,
            "integrator",
        ),
        ("simulate batch", lambda: jb.simulate(BATCH, TRACK, PROF), ValueError, "batch"),
        ("sweep single formation", lambda: jb.sweep(F, TRACK, PROF), ValueError, "formations"),
        ("sweep dt negative", lambda: jb.sweep(BATCH, TRACK, PROF, dt=-1.0), ValueError, "dt"),
        ("sweep beta_f0 shape", lambda: jb.sweep(BATCH, TRACK, PROF, beta_f0=jnp.zeros((3, 2))), ValueError, "beta_f0"),
        ("sweep limits tuple", lambda: jb.sweep(BATCH, TRACK, PROF, limits=(1, 2)), ValueError, "limits"),
        ("limits rate 0", lambda: jb.WheelLimits(0.0, 1.0), ValueError, "max_rate"),
        ("limits jerk negative", lambda: jb.WheelLimits(1.0, 1.0, -2.0), ValueError, "max_jerk"),
        (
            "optimize backend",
            lambda: jb.optimize.time_optimal(F, TRACK, jb.WheelLimits(5, 5), backend="x"),
            ValueError,
            "backend",
        ),
        (
            "optimize track type",
            lambda: jb.optimize.time_optimal(F, "corner", jb.WheelLimits(5, 5)),
            ValueError,
            "track",
        ),
        ("stack empty", lambda: jb.stack([]), ValueError, "empty"),
        ("emulate one sample", lambda: jb.emulate(F, _one_sample()), ValueError, "traj"),
    ]


def _one_sample():
    traj = jb.simulate(F, TRACK, PROF, dt=0.1, n_steps=1)
    return type(traj)(*[getattr(traj, k)[:1] for k in traj.__dataclass_fields__])


ROWS = _rows()


@pytest.mark.parametrize(("case", "fn", "exc", "needle"), ROWS, ids=[r[0] for r in ROWS])
def test_bad_input_row(case, fn, exc, needle):
    with pytest.raises(exc, match=needle):
        fn()


def test_nan_inputs_propagate_and_are_flagged():
    """NaN in traced inputs is not an error (values are unknown under jit); it propagates and is flagged."""
    w, bd = jb.inverse_kinematics(F, jnp.array([0.0, 0.0, jnp.nan]), jnp.zeros(2), jnp.array([0.1, 0.0, 0.0]))
    assert np.all(np.isnan(np.asarray(w)))
    traj = jb.simulate(F, TRACK, PROF, dt=0.1, beta_f0=jnp.array([jnp.nan, 0.0]))
    assert jb.assess(F, traj).finite is False
    m = jb.sweep(BATCH, TRACK, PROF, dt=0.1, beta_f0=jnp.array([[0.0, 0.0], [jnp.nan, 0.0]]))
    assert np.asarray(m.finite).tolist() == [True, False]
    m2 = jb.sweep(
        BATCH, TRACK, PROF, dt=0.1, limits=jb.WheelLimits(100, 100), beta_f0=jnp.array([[0.0, 0.0], [jnp.nan, 0.0]])
    )
    assert np.asarray(m2.within_limits).tolist() == [True, False]


def test_matrix_size():
    assert len(ROWS) >= 35
