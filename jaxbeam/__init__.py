"""jaxbeam: differentiable kinematics of differential-drive robot formations carrying a rigid beam.

The public surface, in the order data flows through it:
formation → dh → constraints → kinematics.
"""

from jaxbeam import dh, paper
from jaxbeam.constraints import VelocityBasis, constraint_matrix, slip_velocities, velocity_basis
from jaxbeam.formation import Formation, stack
from jaxbeam.kinematics import (
    forward_kinematics,
    forward_kinematics_global,
    global_to_junction,
    inverse_kinematics,
    inverse_kinematics_global,
    junction_to_global,
)

__version__ = "0.1.0"

__all__ = [
    "Formation",
    "VelocityBasis",
    "constraint_matrix",
    "dh",
    "forward_kinematics",
    "forward_kinematics_global",
    "global_to_junction",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "junction_to_global",
    "paper",
    "slip_velocities",
    "stack",
    "velocity_basis",
]
