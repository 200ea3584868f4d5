"""jaxbeam: differentiable kinematics of differential-drive robot formations carrying a rigid beam.

The public surface, in the order data flows through it: formation → dh → constraints → kinematics →
track/profile/motion → rollout → geometry (footprints, corridors, clearance) → metrics/sweep (grid) → optimize /
control (``jb.control``: LQR from autodiff, disturbances, Monte Carlo) →
commands/plot/cli. ``jb.plot`` and ``jb.optimize`` are imported on first use: ``import jaxbeam`` imports neither
matplotlib nor optax and CasADi (0.16 s of a 0.73 s import on a 2-core CPU, paid by every rollout, sweep and
``jaxbeam simulate`` that optimises nothing).
``jb.paper`` holds the paper's closed forms as printed: a test oracle, not part of the model.
"""

import importlib

from jaxbeam import control, dh, path
from jaxbeam import paper as paper  # the oracle: reachable as jb.paper, not in __all__
from jaxbeam.batch import SweepMetrics, sweep
from jaxbeam.cache import enable_compilation_cache
from jaxbeam.commands import Commands, export_commands
from jaxbeam.constraints import VelocityBasis, constraint_matrix, slip_velocities, velocity_basis
from jaxbeam.formation import Formation, stack
from jaxbeam.geometry import Clearance, Corridor, Footprint, clearance, corridor, footprint_polygons, hallway
from jaxbeam.grid import Grid, grid
from jaxbeam.integrators import RK4, Euler, Heun
from jaxbeam.kinematics import (
    forward_kinematics,
    forward_kinematics_global,
    global_to_junction,
    inverse_kinematics,
    inverse_kinematics_global,
    junction_to_global,
)
from jaxbeam.limits import LimitReport, LimitWarning, WheelLimits, limit_report
from jaxbeam.metrics import Assessment, Metrics, assess, limit_summary
from jaxbeam.motion import Motion, PathMotion, SplineMotion, beam_motion
from jaxbeam.profile import Profile, speed_profile
from jaxbeam.rollout import Emulation, State, Trajectory, emulate, rollout, simulate
from jaxbeam.track import (
    Corner,
    Straight,
    Track,
    TrackFit,
    corner_track,
    make_track,
    track_from_file,
    track_from_samples,
    track_from_waypoints,
)

__version__ = "0.1.0"


_ON_FIRST_USE = ("optimize", "plot")  # matplotlib (import time, backends); optax and CasADi (import time)


def __getattr__(name):
    """``jb.plot`` and ``jb.optimize``, imported on first use (see the module docstring)."""
    if name in _ON_FIRST_USE:
        module = importlib.import_module(f"jaxbeam.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'jaxbeam' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_ON_FIRST_USE})


__all__ = [
    "Assessment",
    "Clearance",
    "Commands",
    "Corner",
    "Corridor",
    "Emulation",
    "Euler",
    "Footprint",
    "Formation",
    "Grid",
    "Heun",
    "LimitReport",
    "LimitWarning",
    "Metrics",
    "Motion",
    "PathMotion",
    "Profile",
    "RK4",
    "SplineMotion",
    "State",
    "Straight",
    "SweepMetrics",
    "Track",
    "TrackFit",
    "Trajectory",
    "VelocityBasis",
    "WheelLimits",
    "assess",
    "beam_motion",
    "clearance",
    "constraint_matrix",
    "control",
    "corner_track",
    "corridor",
    "dh",
    "emulate",
    "enable_compilation_cache",
    "export_commands",
    "footprint_polygons",
    "forward_kinematics",
    "forward_kinematics_global",
    "global_to_junction",
    "grid",
    "hallway",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "junction_to_global",
    "limit_report",
    "limit_summary",
    "make_track",
    "optimize",
    "path",
    "plot",
    "rollout",
    "simulate",
    "slip_velocities",
    "speed_profile",
    "stack",
    "sweep",
    "track_from_file",
    "track_from_samples",
    "track_from_waypoints",
    "velocity_basis",
]
