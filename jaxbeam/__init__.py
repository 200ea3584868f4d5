"""jaxbeam: differentiable kinematics of differential-drive robot formations carrying a rigid beam.

The public surface, in the order data flows through it:
formation → dh → constraints → kinematics → track/profile → rollout → batch → optimize → plot/cli.
"""

from jaxbeam import dh, optimize, paper, path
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
from jaxbeam.profile import Profile, speed_profile
from jaxbeam.rollout import Emulation, State, Trajectory, beam_motion, emulate, simulate
from jaxbeam.safety import Assessment, assess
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
    "Profile",
    "State",
    "Straight",
    "SweepMetrics",
    "Track",
    "Trajectory",
    "WheelLimits",
    "assess",
    "beam_motion",
    "corner_track",
    "emulate",
    "make_track",
    "simulate",
    "speed_profile",
    "sweep",
    "VelocityBasis",
    "constraint_matrix",
    "dh",
    "forward_kinematics",
    "forward_kinematics_global",
    "global_to_junction",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "junction_to_global",
    "optimize",
    "paper",
    "path",
    "slip_velocities",
    "stack",
    "velocity_basis",
]
