"""jaxbeam: differentiable kinematics of differential-drive robot formations carrying a rigid beam.

The public surface, in the order data flows through it: formation → dh → constraints → kinematics →
track/profile/motion → rollout → metrics/sweep → optimize → plot/cli. ``jb.paper`` holds the paper's closed
forms as printed: a test oracle, not part of the model.
"""

from jaxbeam import dh, optimize, path
from jaxbeam import paper as paper  # the oracle: reachable as jb.paper, not in __all__
from jaxbeam.batch import SweepMetrics, sweep
from jaxbeam.constraints import VelocityBasis, constraint_matrix, slip_velocities, velocity_basis
from jaxbeam.formation import Formation, stack
from jaxbeam.integrators import RK4, Euler, Heun
from jaxbeam.kinematics import (
    forward_kinematics,
    forward_kinematics_global,
    global_to_junction,
    inverse_kinematics,
    inverse_kinematics_global,
    junction_to_global,
)
from jaxbeam.limits import WheelLimits
from jaxbeam.metrics import Assessment, Metrics, assess
from jaxbeam.motion import Motion, PathMotion, SplineMotion, beam_motion
from jaxbeam.profile import Profile, speed_profile
from jaxbeam.rollout import Emulation, State, Trajectory, emulate, rollout, simulate
from jaxbeam.track import Corner, Straight, Track, corner_track, make_track

__version__ = "0.1.0"

__all__ = [
    "RK4",
    "Assessment",
    "Corner",
    "Emulation",
    "Euler",
    "Formation",
    "Heun",
    "Metrics",
    "Motion",
    "PathMotion",
    "Profile",
    "SplineMotion",
    "State",
    "Straight",
    "SweepMetrics",
    "Track",
    "Trajectory",
    "VelocityBasis",
    "WheelLimits",
    "assess",
    "beam_motion",
    "constraint_matrix",
    "corner_track",
    "dh",
    "emulate",
    "forward_kinematics",
    "forward_kinematics_global",
    "global_to_junction",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "junction_to_global",
    "make_track",
    "optimize",
    "path",
    "rollout",
    "simulate",
    "slip_velocities",
    "speed_profile",
    "stack",
    "sweep",
    "velocity_basis",
]
