"""The bad-input matrix across the public API: one row per mistake, each with its exact error type and a
message that names the argument. (The CLI and TOML mistakes: test_cli.py.)"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import tracking
from jaxbeam.path import path_table

F = jb.Formation()
TRACK = jb.make_track([jb.Straight(0.5), jb.Corner(0.5, 1.0, 0.2)])
PROF = jb.speed_profile(TRACK, 0.2, max_accel=0.2)
BATCH = jb.stack([F, F])
MOTION = jb.PathMotion(TRACK, PROF)
BACKWARD = jb.PathMotion(TRACK, PROF, facing="backward")
L = jb.WheelLimits(5, 5)
WAYPOINTS = jb.track_from_waypoints
LEG = [[0, 0], [1, 0], [1, 1]]
NAN, INF = math.nan, math.inf
opt = jb.optimize
ctl = jb.control


def _deprecated(fn):
    def call():
        with pytest.warns(DeprecationWarning, match="spans"):
            return fn()

    return call


def _tracking(**kwargs):
    args = {"optimal_profile": PROF, **kwargs}
    return tracking.fixed_time(F, TRACK, L, 1.0, **args)


def _through(**kwargs):
    args = {"formation": F, "corridor": jb.hallway(0.6), "start": (-1.7, 0, 0), "goal": (0, 1.7, np.pi / 2)}
    args = {**args, "limits": jb.WheelLimits(10.0, 20.0), **kwargs}
    return opt.through_corridor(**args)


def _lqr():
    return ctl.lqr(F, MOTION, 0.1)


def _lqr_batch():
    return ctl.lqr(BATCH, MOTION, 0.1)


def _closed(**kwargs):
    args = {"formation": F, "motion": MOTION, "controller": _lqr(), "dt": 0.1, **kwargs}
    return ctl.closed_loop(**args)


def _mc():
    return ctl.MonteCarlo(*(jnp.zeros(2),) * 6)


def _formation(**kwargs):
    return lambda: jb.Formation(**kwargs)


def _track(*segments, **kwargs):
    return lambda: jb.make_track(list(segments), **kwargs)


def _profile(**kwargs):
    return lambda: jb.speed_profile(TRACK, **{"peak_speed": 0.2, **kwargs})


def _one_sample(n=1):
    traj = jb.simulate(F, TRACK, PROF, dt=0.1)
    return jax.tree.map(lambda x: x[:n], traj)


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
        ("sweep track type", lambda: jb.sweep(BATCH, "corner", PROF), ValueError, "track="),
        ("sweep profile type", lambda: jb.sweep(BATCH, TRACK, (0.2, 0.1)), ValueError, "profile="),
        ("sweep chunk_size 0", lambda: jb.sweep(BATCH, TRACK, PROF, chunk_size=0), ValueError, "chunk_size=0"),
        ("sweep n_steps fractional", lambda: jb.sweep(BATCH, TRACK, PROF, n_steps=2.5), ValueError, "n_steps=2.5"),
        ("rollout motion type", lambda: jb.rollout(F, TRACK), ValueError, "motion=.*Motion"),
        ("rollout formation type", lambda: jb.rollout("f", MOTION), ValueError, "formation="),
        ("rollout batch", lambda: jb.rollout(BATCH, MOTION), ValueError, "batch"),
        ("rollout n_steps 0", lambda: jb.rollout(F, MOTION, n_steps=0), ValueError, "n_steps=0"),
        ("rollout n_steps bool", lambda: jb.rollout(F, MOTION, n_steps=True), ValueError, "n_steps=True"),
        ("path motion track type", lambda: jb.PathMotion("corner", PROF), ValueError, "track="),
        ("path motion profile type", lambda: jb.PathMotion(TRACK, 0.2), ValueError, "profile="),
        (
            "spline controls too few",
            lambda: jb.SplineMotion.from_controls(jnp.zeros((4, 3)), 1.0),
            ValueError,
            "controls",
        ),
        (
            "spline controls width",
            lambda: jb.SplineMotion.from_controls(jnp.zeros((9, 2)), 1.0),
            ValueError,
            "controls",
        ),
        (
            "spline start shape",
            lambda: jb.SplineMotion.rest_to_rest(z2, z3, jnp.zeros((2, 3)), 1.0),
            ValueError,
            "start",
        ),
        ("emulate not a trajectory", lambda: jb.emulate(F, {"t": z3}), ValueError, "traj="),
        ("assess limits tuple", lambda: jb.assess(F, _one_sample(2), limits=(1.0, 2.0)), ValueError, "limits="),
        ("limits max_rate zero", lambda: jb.WheelLimits(max_rate=0.0, max_accel=1.0), ValueError, "max_rate"),
        ("limits max_accel negative", lambda: jb.WheelLimits(max_rate=1.0, max_accel=-1.0), ValueError, "max_accel"),
        ("limits max_jerk zero", lambda: jb.WheelLimits(1.0, 1.0, max_jerk=0.0), ValueError, "max_jerk"),
        ("limits max_jerk negative", lambda: jb.WheelLimits(1.0, 1.0, -2.0), ValueError, "max_jerk"),
        ("limits max_rate nan", lambda: jb.WheelLimits(max_rate=NAN, max_accel=1.0), ValueError, "max_rate"),
        ("optimize backend", lambda: opt.time_optimal(F, TRACK, L, backend="x"), ValueError, "backend"),
        ("optimize track type", lambda: opt.time_optimal(F, "corner", L), ValueError, "Track"),
        ("optimize limits type", lambda: opt.time_optimal(F, TRACK, (8.0, 12.0)), ValueError, "WheelLimits"),
        ("optimize formation type", lambda: opt.time_optimal("f", TRACK, L), ValueError, "Formation"),
        ("optimize spans too few", lambda: opt.time_optimal(F, TRACK, L, spans=3), ValueError, "spans"),
        ("optimize spans not whole", lambda: opt.time_optimal(F, TRACK, L, spans=60.5), ValueError, "spans"),
        (
            "optimize spans and intervals",
            lambda: opt.time_optimal(F, TRACK, L, spans=60, intervals=60),
            ValueError,
            "intervals",
        ),
        (
            "optimize intervals too few",
            _deprecated(lambda: opt.time_optimal(F, TRACK, L, intervals=3)),
            ValueError,
            "spans",
        ),
        ("optimize batch on casadi", lambda: opt.time_optimal(BATCH, TRACK, L, backend="casadi"), ValueError, "optax"),
        (
            "optimize points_per_span",
            lambda: opt.time_optimal(F, TRACK, L, points_per_span=0),
            ValueError,
            "points_per_span",
        ),
        ("optimize table_points", lambda: opt.time_optimal(F, TRACK, L, table_points=2), ValueError, "table_points"),
        ("path_table points", lambda: path_table(F, TRACK, points=2), ValueError, "points=2"),
        ("path_table jerk", lambda: path_table(F, TRACK, jerk="no"), ValueError, "jerk='no'"),
        (
            "optimize knot placement",
            lambda: opt.time_optimal(F, TRACK, L, knot_placement="even"),
            ValueError,
            "adaptive",
        ),
        (
            "optimize breaks not increasing",
            lambda: opt.time_optimal(F, TRACK, L, knot_placement=[0, 0.3, 0.2, 0.5, 0.6, 0.8, 0.9, 1]),
            ValueError,
            "strictly increasing",
        ),
        (
            "optimize breaks vs spans",
            lambda: opt.time_optimal(F, TRACK, L, spans=60, knot_placement=np.linspace(0, 1, 41)),
            ValueError,
            "spans=60",
        ),
        (
            "optimize breaks batch size",
            lambda: opt.time_optimal(BATCH, TRACK, L, "optax", knot_placement=np.tile(np.linspace(0, 1, 201), (5, 1))),
            ValueError,
            "formation",
        ),
        (
            "optimize batch of breaks on casadi",
            lambda: opt.time_optimal(F, TRACK, L, knot_placement=np.tile(np.linspace(0, 1, 41), (2, 1))),
            ValueError,
            "optax",
        ),
        ("optimize progress", lambda: opt.time_optimal(F, TRACK, L, progress="bar"), ValueError, "progress"),
        (
            "optimize options type",
            lambda: opt.time_optimal(F, TRACK, L, options=[("max_iter", 3)]),
            ValueError,
            "options",
        ),
        (
            "optimize optax option typo",
            lambda: opt.time_optimal(F, TRACK, L, "optax", options={"max_step": 3}),
            ValueError,
            "max_step.*choose from",
        ),
        (
            "optimize casadi option typo",
            lambda: opt.time_optimal(F, TRACK, L, "casadi", options={"maxiter": 3}),
            ValueError,
            "maxiter.*choose from",
        ),
        ("optax chunk 0", lambda: opt.time_optimal(F, TRACK, L, "optax", options={"chunk": 0}), ValueError, "chunk"),
        ("optax lr nan", lambda: opt.time_optimal(F, TRACK, L, "optax", options={"lr": NAN}), ValueError, "lr"),
        (
            "optax t_end above t_start",
            lambda: opt.time_optimal(F, TRACK, L, "optax", options={"t_end": 1.0}),
            ValueError,
            "t_end",
        ),
        (
            "optax active_points 0",
            lambda: opt.time_optimal(F, TRACK, L, "optax", options={"active_points": 0}),
            ValueError,
            "active_points",
        ),
        (
            "optax patience not whole",
            lambda: opt.time_optimal(F, TRACK, L, "optax", options={"patience": 1.5}),
            ValueError,
            "patience",
        ),
        (
            "optax max_steps negative",
            lambda: opt.time_optimal(F, TRACK, L, "optax", options={"max_steps": -1}),
            ValueError,
            "max_steps",
        ),
        ("stretch not a result", lambda: opt.stretch("res", 1.0), ValueError, "OptimizeResult"),
        ("duration_gradient not a result", lambda: opt.duration_gradient(None), ValueError, "OptimizeResult"),
        ("design field", lambda: opt.design(F, TRACK, L, field="attach", bounds=(0, 1)), ValueError, "field"),
        ("design bounds order", lambda: opt.design(F, TRACK, L, bounds=(0.3, 0.1)), ValueError, "bounds"),
        ("design steps", lambda: opt.design(F, TRACK, L, bounds=(0.1, 0.3), steps=-1), ValueError, "steps"),
        (
            "design spans and intervals",
            lambda: opt.design(F, TRACK, L, bounds=(0.1, 0.3), spans=60, intervals=60),
            ValueError,
            "intervals",
        ),
        ("design progress", lambda: opt.design(F, TRACK, L, bounds=(0.1, 0.3), progress=3), ValueError, "progress"),
        ("fixed_time backend", lambda: opt.fixed_time(F, TRACK, L, 5.0, backend="scipy"), ValueError, "backend"),
        ("fixed_time duration", lambda: opt.fixed_time(F, TRACK, L, -1.0), ValueError, "duration"),
        ("fixed_time spans", lambda: opt.fixed_time(F, TRACK, L, 5.0, spans=2.5), ValueError, "spans"),
        ("tracking profile type", lambda: _tracking(optimal_profile="fast"), ValueError, "optimal_profile"),
        ("tracking n_steps 0", lambda: _tracking(n_steps=0), ValueError, "n_steps=0"),
        ("tracking spans 0", lambda: _tracking(spans=0), ValueError, "spans=0"),
        ("tracking option typo", lambda: _tracking(options={"outr": 3}), ValueError, "outr.*choose from"),
        ("tracking casadi option", lambda: _tracking(backend="casadi", options={"lr": 0.1}), ValueError, "lr"),
        ("waypoints shape", lambda: WAYPOINTS(np.zeros((3, 3)), 0.5), ValueError, "points has shape"),
        ("waypoints one point", lambda: WAYPOINTS([[0, 0]], 0.5), ValueError, "K >= 2"),
        ("waypoints repeated", lambda: WAYPOINTS([[0, 0], [0, 0], [1, 0]], 0.5), ValueError, "repeats"),
        ("waypoints radius 0", lambda: WAYPOINTS(LEG, 0.0), ValueError, "radius="),
        (
            "waypoints radii count",
            lambda: WAYPOINTS(LEG, [0.2, 0.3]),
            ValueError,
            "one per",
        ),
        (
            "waypoints radius too big",
            lambda: WAYPOINTS(LEG, 0.8),
            ValueError,
            "does not fit",
        ),
        ("waypoints U-turn", lambda: WAYPOINTS([[0, 0], [1, 0], [0, 0]], 0.2), ValueError, "U-turn"),
        (
            "waypoints ramp too long",
            lambda: WAYPOINTS([[0, 0], [5, 0], [5, 5]], 0.5, transition=2.0),
            ValueError,
            "longer than",
        ),
        ("samples shape", lambda: jb.track_from_samples(np.zeros((5, 3))), ValueError, "xy has shape"),
        ("samples NaN", lambda: jb.track_from_samples([[0, 0], [1, NAN], [2, 0]]), ValueError, "finite samples"),
        ("samples too few", lambda: jb.track_from_samples([[0, 0], [0, 0], [1, 0]]), ValueError, "3 distinct"),
        ("samples smoothing", lambda: jb.track_from_samples(LEG, smoothing=-1.0), ValueError, "smoothing=-1.0"),
        ("path file missing", lambda: jb.track_from_file("no/such/path.csv"), ValueError, "does not exist"),
        ("corridor empty", lambda: jb.Corridor([]), ValueError, "non-empty list of polylines"),
        ("corridor wall 3 columns", lambda: jb.Corridor([np.zeros((3, 3))]), ValueError, r"walls\[0\] has shape"),
        ("corridor wall one point", lambda: jb.Corridor([np.zeros((1, 2))]), ValueError, "K >= 2"),
        ("corridor wall NaN", lambda: jb.Corridor([[[0, 0], [NAN, 1]]]), ValueError, "non-finite"),
        ("corridor repeated point", lambda: jb.Corridor([[[0, 0], [1, 1], [1, 1]]]), ValueError, "repeats point 1"),
        ("corridor wall strings", lambda: jb.Corridor([["a", "b"]]), ValueError, "not an array of numbers"),
        ("footprint body_length 0", lambda: jb.Footprint(body_length=0.0), ValueError, "body_length=0.0"),
        ("footprint beam_width negative", lambda: jb.Footprint(beam_width=-1.0), ValueError, "beam_width=-1.0"),
        ("footprint body_offset inf", lambda: jb.Footprint(body_offset=INF), ValueError, "body_offset=inf"),
        ("corridor width 0", lambda: jb.corridor(TRACK, 0.0), ValueError, "width=0.0"),
        ("corridor track type", lambda: jb.corridor("track", 1.0), ValueError, "must be a jaxbeam Track"),
        ("hallway angle", lambda: jb.hallway(0.6, angle=4.0), ValueError, "angle=4.0"),
        ("hallway corner", lambda: jb.hallway(0.6, corner=(0, 0, 0)), ValueError, "corner="),
        ("footprint_polygons beta_f", lambda: jb.footprint_polygons(F, z3, z3), ValueError, r"beta_f \(3,\)"),
        ("clearance traj type", lambda: jb.clearance(F, object(), jb.hallway(1.0)), ValueError, "has no t"),
        ("clearance corridor type", lambda: jb.clearance(F, None, "walls"), ValueError, "must be a jaxbeam Corridor"),
        ("corridor start shape", lambda: _through(start=(0, 0)), ValueError, r"start=\(0, 0\) is invalid"),
        ("corridor goal NaN", lambda: _through(goal=(0, 1.7, NAN)), ValueError, "goal=.*finite pose"),
        ("corridor start in a wall", lambda: _through(start=(-1.7, 0.2, 0)), ValueError, "start=.*0.02 m.*away from"),
        ("corridor guide elsewhere", lambda: _through(guide=WAYPOINTS(LEG, 0.3)), ValueError, "guide starts at"),
        ("corridor guide type", lambda: _through(guide="centreline"), ValueError, "guide=.*must be a jaxbeam Track"),
        ("corridor type", lambda: _through(corridor=TRACK), ValueError, "corridor=.*must be a jaxbeam Corridor"),
        ("corridor margin", lambda: _through(margin=-0.01), ValueError, "margin=-0.01"),
        ("corridor beta_bound", lambda: _through(beta_bound=3.5), ValueError, "beta_bound=3.5"),
        ("corridor backend", lambda: _through(backend="ipopt"), ValueError, "backend='ipopt'"),
        ("corridor options", lambda: _through(options={"steps": 3}), ValueError, r"options=\['steps'\]"),
        ("corridor spans", lambda: _through(spans=3), ValueError, "spans=3 is too few"),
        ("corridor n_steps", lambda: _through(n_steps=0), ValueError, "n_steps=0"),
        ("corridor options type", lambda: _through(options=[("max_iter", 3)]), ValueError, "options=.*must be a dict"),
        (
            "corridor option value",
            lambda: _through(options={"max_iter": "many"}),
            ValueError,
            "options\\['max_iter'\\]",
        ),
        ("corridor option lr", lambda: _through(options={"lr": -1.0}), ValueError, "options\\['lr'\\]"),
        ("corridor same place", lambda: _through(goal=(-1.7, 0, 1.0)), ValueError, "share a position.*guide="),
        ("corridor batch casadi", lambda: _through(formation=BATCH), ValueError, "batch of 2.*backend='optax'"),
        ("corridor no accel", lambda: _through(limits=jb.WheelLimits(10.0)), ValueError, "max_accel"),
        ("corridor footprint", lambda: _through(footprint="amigobot"), ValueError, "footprint=.*Footprint"),
        ("narrowest bracket", lambda: opt.narrowest_corridor(F, low=0.7, high=0.6), ValueError, "low=0.7"),
        ("narrowest high", lambda: opt.narrowest_corridor(F, high=0.35), ValueError, "high=0.35 m is below"),
        ("narrowest backend", lambda: opt.narrowest_corridor(F, backend="x"), ValueError, "backend='x'"),
        ("narrowest angle", lambda: opt.narrowest_corridor(F, angle=np.pi), ValueError, "angle="),
        ("narrowest batch", lambda: opt.narrowest_corridor(BATCH), ValueError, "one jaxbeam Formation"),
        ("narrowest leg", lambda: opt.narrowest_corridor(F, leg=1.0), ValueError, "leg=1 m is too short"),
        ("facing unknown", lambda: jb.PathMotion(TRACK, PROF, facing="reverse"), ValueError, "facing='reverse'"),
        ("backward beta_f0", lambda: jb.rollout(F, BACKWARD, 0.1, beta_f0=z2), ValueError, "beta_f0=.*facing='back"),
        ("disturbance scale 0", lambda: ctl.Disturbance(wheel_radius_scale=0.0), ValueError, "wheel_radius_scale="),
        ("disturbance scale shape", lambda: ctl.Disturbance(wheel_radius_scale=z3), ValueError, r"shape \(3,\)"),
        ("disturbance noise negative", lambda: ctl.Disturbance(rate_noise=-0.1), ValueError, "rate_noise=-0.1"),
        ("disturbance noise NaN", lambda: ctl.Disturbance(pose_noise=NAN), ValueError, "pose_noise=nan"),
        ("disturbance offset shape", lambda: ctl.Disturbance(initial_offset=z2), ValueError, "initial_offset has"),
        ("disturbance saturate", lambda: ctl.Disturbance(saturate=5.0), ValueError, "saturate=5.0"),
        ("disturbance robots", lambda: _closed(disturbance=ctl.Disturbance(beta_noise=z3)), ValueError, "beta_noise"),
        ("lqr q shape", lambda: ctl.lqr(F, MOTION, 0.1, q=z2), ValueError, r"q has shape \(2,\)"),
        ("lqr q negative", lambda: ctl.lqr(F, MOTION, 0.1, q=-jnp.ones(5)), ValueError, "q has a negative"),
        ("lqr r singular", lambda: ctl.lqr(F, MOTION, 0.1, r=jnp.zeros(4)), ValueError, "r must be positive"),
        ("lqr dt", lambda: ctl.lqr(F, MOTION, 0.0), ValueError, "dt=0.0"),
        ("lqr motion", lambda: ctl.lqr(F, TRACK, 0.1), ValueError, "motion=.*must be a jaxbeam Motion"),
        ("kanayama gain", lambda: ctl.kanayama(F, MOTION, 0.1, k_y=-1.0), ValueError, "k_y=-1.0"),
        ("closed_loop controller", lambda: _closed(controller="lqr"), ValueError, "controller='lqr'"),
        ("closed_loop dt", lambda: _closed(dt=0.05), ValueError, "built for dt=0.1 but dt=0.05"),
        ("closed_loop key", lambda: _closed(key=3), ValueError, "key=3 must be one JAX random key"),
        ("closed_loop batch", lambda: _closed(formation=BATCH), ValueError, "formation is a batch"),
        ("closed_loop other motion", lambda: _closed(motion=BACKWARD, n_steps=3), ValueError, "covers .* steps"),
        ("monte_carlo n", lambda: ctl.monte_carlo(F, MOTION, None, n=0), ValueError, "n=0"),
        (
            "monte_carlo batch ctrl",
            lambda: ctl.monte_carlo(BATCH, MOTION, _lqr(), n=1),
            ValueError,
            "for one formation",
        ),
        ("mc quantiles", lambda: _mc().quantiles((0.5, 2.0)), ValueError, r"q=\[0.5, 2.0\]"),
        ("closed_loop facing", lambda: _closed(motion=BACKWARD), ValueError, "facing 'forward' but motion faces"),
        ("closed_loop batched ctrl", lambda: _closed(controller=_lqr_batch()), ValueError, "batch of formations"),
        ("closed_loop keys", lambda: _closed(key=jax.random.split(jax.random.key(0))), ValueError, "one JAX random"),
        ("monte_carlo controller", lambda: ctl.monte_carlo(F, MOTION, "lqr", n=1), ValueError, "controller='lqr'"),
        ("monte_carlo devices", lambda: ctl.monte_carlo(F, MOTION, None, n=1, devices=[]), ValueError, r"devices=\[\]"),
        ("backward n_steps short", lambda: jb.rollout(F, BACKWARD, 0.1, n_steps=3), ValueError, "n_steps=3 at dt"),
        ("plant_step dt", lambda: ctl.plant_step(F, z3, z2, z22, 0.0), ValueError, "dt=0.0"),
        ("plant_step batch", lambda: ctl.plant_step(BATCH, z3, z2, z22, 0.1), ValueError, "formation is a batch"),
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
