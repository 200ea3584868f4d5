"""The bad-input matrix across the public API: one row per mistake, each with its exact error type and a
message that names the argument. (The CLI and TOML mistakes: test_cli.py; optimiser options: test_optimize.py.)"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb

F = jb.Formation()
TRACK = jb.make_track([jb.Straight(0.5), jb.Corner(0.5, 1.0, 0.2)])
PROF = jb.speed_profile(TRACK, 0.2, max_accel=0.2)
BATCH = jb.stack([F, F])
NAN, INF = math.nan, math.inf


def _formation(**kwargs):
    return lambda: jb.Formation(**kwargs)


def _track(*segments, **kwargs):
    return lambda: jb.make_track(list(segments), **kwargs)


def _profile(**kwargs):
    return lambda: jb.speed_profile(TRACK, **{"peak_speed": 0.2, **kwargs})


def _one_sample():
    traj = jb.simulate(F, TRACK, PROF, dt=0.1)
    return jax.tree.map(lambda x: x[:1], traj)


def _rows():
    z3, z2, z22 = jnp.zeros(3), jnp.zeros(2), jnp.zeros((2, 2))
    ik, fk = jb.inverse_kinematics, jb.forward_kinematics
    return [
        # (id, callable, exact exception type, regex that names the argument)
        ("formation beam_length 0", _formation(beam_length=0.0), ValueError, "beam_length=0.0"),
        ("formation beam_length negative", _formation(beam_length=-1.0), ValueError, "beam_length=-1.0"),
        ("formation beam_length NaN", _formation(beam_length=NAN), ValueError, "beam_length=nan"),
        ("formation beam_length string", _formation(beam_length="long"), ValueError, "beam_length='long'"),
        ("formation beam_length complex", _formation(beam_length=1 + 2j), ValueError, "beam_length=.*complex"),
        ("formation half_track 0", _formation(half_track=0.0), ValueError, "half_track=0.0"),
        ("formation half_track inf", _formation(half_track=INF), ValueError, "half_track=inf"),
        ("formation hitch_offset 0", _formation(hitch_offset=0.0), ValueError, "hitch_offset=0.0"),
        ("formation hitch_offset negative", _formation(hitch_offset=-0.1), ValueError, "hitch_offset=-0.1"),
        ("formation wheel_radius negative", _formation(wheel_radius=-0.05), ValueError, "wheel_radius=-0.05"),
        ("formation wheel_radius inf", _formation(wheel_radius=INF), ValueError, "wheel_radius=inf"),
        (
            "formation batch shapes differ",
            _formation(beam_length=np.array([1.0, 2.0]), half_track=0.09),
            ValueError,
            "half_track has shape",
        ),
        ("formation one robot", _formation(attach=(0.5,)), ValueError, r"attach=\[0.5\] describes 1 robot"),
        ("formation attach 2-D", _formation(attach=((0.5, -0.5),)), ValueError, "attach has shape"),
        ("formation attach NaN", _formation(attach=(0.5, NAN)), ValueError, "attach=.*NaN"),
        ("formation off the beam", _formation(attach=(0.8, -0.5)), ValueError, "attach=.*off the beam"),
        ("formation two coincident", _formation(attach=(0.2, 0.2)), ValueError, "attach=.*coincident"),
        ("formation three, two coincident", _formation(attach=(0.5, 0.0, 0.0)), ValueError, "attach=.*coincident"),
        ("stack empty", lambda: jb.stack([]), ValueError, "formations is empty"),
        (
            "stack robot counts differ",
            lambda: jb.stack([F, jb.Formation(attach=(0.5, 0.0, -0.5))]),
            ValueError,
            "formations have different robot counts",
        ),
        ("ik pose 2 entries", lambda: ik(F, z2, z2, z3), ValueError, "pose has shape"),
        ("ik beta_f for 3 robots", lambda: ik(F, z3, z3, z3), ValueError, "beta_f has shape"),
        ("ik twist batched", lambda: ik(F, z3, z2, jnp.zeros((4, 3))), ValueError, "twist has shape"),
        ("ik string pose", lambda: ik(F, "origin", z2, z3), ValueError, "pose='origin'"),
        ("ik complex twist", lambda: ik(F, z3, z2, z3.astype(complex)), ValueError, "twist has dtype complex"),
        ("fk wheel_rates flat", lambda: fk(F, z3, z2, jnp.zeros(4)), ValueError, "wheel_rates has shape"),
        ("fk wheel_rates 3 columns", lambda: fk(F, z3, z2, jnp.zeros((2, 3))), ValueError, "wheel_rates has shape"),
        ("fk complex wheel_rates", lambda: fk(F, z3, z2, z22.astype(jnp.complex64)), ValueError, "wheel_rates has"),
        ("slip beta_f_dot", lambda: jb.slip_velocities(F, z3, z2, z3, z3, z22), ValueError, "beta_f_dot has shape"),
        ("constraint q length", lambda: jb.constraint_matrix(F, jnp.zeros(7)), ValueError, "q has shape"),
        ("track empty", _track(), ValueError, "segments is empty"),
        ("track straight 0", _track(jb.Straight(0.0)), ValueError, r"segments\[0\].length=0.0"),
        ("track straight negative", _track(jb.Straight(-1.0)), ValueError, r"segments\[0\].length=-1.0"),
        ("track straight NaN", _track(jb.Straight(NAN)), ValueError, r"segments\[0\].length=nan"),
        ("track radius 0", _track(jb.Straight(1.0), jb.Corner(0.0, 1.0)), ValueError, r"segments\[1\].radius=0.0"),
        ("track radius negative", _track(jb.Corner(-1.0, 1.0)), ValueError, r"segments\[0\].radius=-1.0"),
        ("track angle 0", _track(jb.Corner(1.0, 0.0)), ValueError, r"segments\[0\].angle=0.0"),
        ("track transitions overlap", _track(jb.Corner(1.0, 0.2, 0.5)), ValueError, r"segments\[0\]: .*overlap"),
        ("track not a segment", _track("straight"), ValueError, r"segments\[0\]='straight' is not a Straight"),
        ("track start 2 entries", _track(jb.Straight(1.0), start=(0, 0)), ValueError, "start="),
        ("track start NaN", _track(jb.Straight(1.0), start=(0, NAN, 0)), ValueError, "start="),
        ("profile peak_speed 0", _profile(peak_speed=0.0), ValueError, "peak_speed=0.0"),
        ("profile peak_speed negative", _profile(peak_speed=-0.2), ValueError, "peak_speed=-0.2"),
        ("profile peak_speed NaN", _profile(peak_speed=NAN), ValueError, "peak_speed=nan"),
        ("profile max_accel 0", _profile(max_accel=0.0), ValueError, "max_accel=0.0"),
        ("profile max_accel inf", _profile(max_accel=INF), ValueError, "max_accel=inf"),
        ("profile corner_speed above peak", _profile(corner_speed=0.5), ValueError, "corner_speed=0.5 m/s exceeds"),
        ("profile corner_speed negative", _profile(corner_speed=-0.1), ValueError, "corner_speed=-0.1"),
        ("simulate dt 0", lambda: jb.simulate(F, TRACK, PROF, dt=0.0), ValueError, "dt=0.0"),
        ("simulate dt negative", lambda: jb.simulate(F, TRACK, PROF, dt=-0.01), ValueError, "dt=-0.01"),
        ("simulate dt NaN", lambda: jb.simulate(F, TRACK, PROF, dt=NAN), ValueError, "dt=nan"),
        ("simulate beta_f0 shape", lambda: jb.simulate(F, TRACK, PROF, beta_f0=z3), ValueError, "beta_f0"),
        (
            "simulate unknown integrator",
            lambda: jb.simulate(F, TRACK, PROF, integrator="leapfrog"),
            ValueError,
            "integrator",
        ),
        ("simulate batch", lambda: jb.simulate(BATCH, TRACK, PROF), ValueError, "batch"),
        ("sweep single formation", lambda: jb.sweep(F, TRACK, PROF), ValueError, "batched Formation"),
        ("sweep dt negative", lambda: jb.sweep(BATCH, TRACK, PROF, dt=-1.0), ValueError, "dt=-1.0"),
        ("sweep beta_f0 shape", lambda: jb.sweep(BATCH, TRACK, PROF, beta_f0=jnp.zeros((3, 2))), ValueError, "beta_f0"),
        ("sweep limits tuple", lambda: jb.sweep(BATCH, TRACK, PROF, limits=(1.0, 2.0)), ValueError, "limits"),
        ("emulate one sample", lambda: jb.emulate(F, _one_sample()), ValueError, "traj"),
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
    ]


ROWS = _rows()


@pytest.mark.parametrize(("case", "fn", "exc", "needle"), ROWS, ids=[r[0] for r in ROWS])
def test_bad_input_row(case, fn, exc, needle):
    with pytest.raises(exc, match=needle) as err:
        fn()
    assert type(err.value) is exc, f"{case}: {type(err.value).__name__} is a subclass of {exc.__name__}"


def test_error_names_value():
    with pytest.raises(ValueError, match=r"hitch_offset=0\.0.*l3"):
        jb.Formation(hitch_offset=0.0)


def test_nan_inputs_propagate_and_are_flagged():
    """NaN in traced inputs is not an error (values are unknown under jit); it propagates and is flagged."""
    w, bd = jb.inverse_kinematics(F, jnp.array([0.0, 0.0, jnp.nan]), jnp.zeros(2), jnp.array([0.1, 0.0, 0.0]))
    assert np.all(np.isnan(np.asarray(w)))
    traj = jb.simulate(F, TRACK, PROF, dt=0.1, beta_f0=jnp.array([jnp.nan, 0.0]))
    assert jb.assess(F, traj).finite is False
    # one sweep (one compilation) checks both flags: NaN is not finite, and never within limits
    m = jb.sweep(
        BATCH, TRACK, PROF, dt=0.1, limits=jb.WheelLimits(100, 100), beta_f0=jnp.array([[0.0, 0.0], [jnp.nan, 0.0]])
    )
    assert np.asarray(m.finite).tolist() == [True, False]
    assert np.asarray(m.within_limits).tolist() == [True, False]
