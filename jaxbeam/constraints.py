"""No-slip constraints by automatic differentiation of the DH chain (paper eqs 17–24).

The velocity of the material point of wheel j of robot i that touches the floor is v = Ṫ_0-Bi · ρ (eqs 17–20):
the time derivative of the chain with the wheel angle inside ρ held fixed. It is obtained here with ``jax.jvp``
of :func:`jaxbeam.dh.contact_points`, never from a hand-derived formula. Rolling without longitudinal or lateral
slip sets every such velocity to zero, which is the linear system A(q)·q̇ = 0 of eqs 21–24 with generalised
coordinates

    q = (x_M, y_M, φ, β_1f … β_nf, α_11, α_21, α_12, α_22, …)       # 3 + 3n entries

(wheel angles robot by robot, wheel B before wheel C). Rows of A are ordered robot by robot, wheel B then C,
world x then y: for n = 2 they are the first two rows of eqs 21, 22, 23, 24 in turn (whose third and fourth
rows vanish identically in planar motion). The paper prints "1/2" in eqs 21–24 where the derivation gives l/2.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxbeam import _checks
from jaxbeam.dh import apply, contact_points, contact_vector, robot_chain
from jaxbeam.formation import Formation

__all__ = ["VelocityBasis", "constraint_matrix", "contact_rates", "slip_velocities", "velocity_basis"]


def _planar_contacts(formation, pose, beta_f, wheel_angles, material_angles):
    return contact_points(formation, pose, beta_f, wheel_angles, material_angles)[..., :2]


def contact_rates(formation: Formation, pose, beta_f):
    """Linearises the contact points at (pose, β_f) and returns the map from rates to contact velocities.

    The returned ``push(twist, beta_f_dot, wheel_rates) -> (vx, vy)`` gives the world x and y velocity of
    every wheel's material contact point, each an array (n, 2), by forward-mode AD of the DH chain. The
    wheel angles do not matter (the contact of a round wheel is always at its bottom) and are taken as 0.
    Keeping x and y apart, and the tiny per-robot systems in plain arithmetic, lets XLA fuse everything.
    """
    n = formation.n_robots
    dtype = jnp.result_type(pose, beta_f)
    alpha = jnp.zeros((n, 2), dtype)

    def chain(pose, beta_f, wheel_angles):
        p = contact_vector(alpha, formation.wheel_radius)
        for t in reversed(robot_chain(formation, pose, beta_f, wheel_angles)):
            p = apply(t, p)
        return tuple(jnp.broadcast_to(e, (n, 2)) for e in p[:2])

    _, push = jax.linearize(chain, pose, beta_f, alpha)
    return push


def slip_velocities(formation: Formation, pose, beta_f, twist, beta_f_dot, wheel_rates, wheel_angles=None):
    """Velocity of each wheel's material contact point (eqs 17–20); zero when the wheels roll without slip.

    Args:
        formation: the geometry. pose: (x_M, y_M, φ), (3,). beta_f: β_if, (n,), rad.
        twist: (ẋ_M, ẏ_M, φ̇), (3,), m/s and rad/s. beta_f_dot: β̇_if, (n,), rad/s.
        wheel_rates: α̇_ji, (n, 2), rad/s (column 0 wheel B, column 1 wheel C).
        wheel_angles: α_ji, (n, 2); the result does not depend on them (default zeros).

    Returns:
        Array (n, 2, 2): world (x, y) velocity in m/s of the contact of wheel B and C of each robot.
    """
    n = formation.n_robots
    pose, beta_f, twist, beta_f_dot, wheel_rates = _checks.shapes(
        pose=(pose, (3,)),
        beta_f=(beta_f, (n,)),
        twist=(twist, (3,)),
        beta_f_dot=(beta_f_dot, (n,)),
        wheel_rates=(wheel_rates, (n, 2)),
    )
    if wheel_angles is None:
        wheel_angles = jnp.zeros_like(wheel_rates)

    def chain(pose, beta_f, alpha):
        return _planar_contacts(formation, pose, beta_f, alpha, wheel_angles)

    return jax.jvp(chain, (pose, beta_f, wheel_angles), (twist, beta_f_dot, wheel_rates))[1]


class VelocityBasis(NamedTuple):
    """Contact-point velocities per unit generalised rate, the columns of A(q) grouped by kind.

    Attributes:
        pose: (n, 2, 2, 3) — contact velocity (x, y) of every wheel per unit ẋ_M, ẏ_M, φ̇.
        junction: (n, 2, 2) — per unit β̇_if of the wheel's own robot (other robots' columns are zero).
        wheel: (n, 2, 2) — per unit α̇ of the wheel itself (other wheels' columns are zero).
    """

    pose: jax.Array
    junction: jax.Array
    wheel: jax.Array


def velocity_basis(formation: Formation, pose, beta_f, *, pose_tangents=None) -> VelocityBasis:
    """The columns of A(q) grouped by kind, from one linearisation pushed along the needed directions.

    Because each robot's contacts depend only on its own β_if and each contact only on its own α, one tangent
    of ones gives all junction columns at once and another all wheel columns: 2 + (pose directions) JVPs
    for any n.

    Args:
        formation: the geometry. pose: (3,). beta_f: (n,).
        pose_tangents: (k, 3) pose directions to push; default the identity (ẋ_M, ẏ_M, φ̇ columns).

    Returns:
        A :class:`VelocityBasis` whose ``pose`` field has shape (n, 2, 2, k).
    """
    n = formation.n_robots
    (pose, beta_f) = _checks.shapes(pose=(pose, (3,)), beta_f=(beta_f, (n,)))
    push = contact_rates(formation, pose, beta_f)
    zero_pose, zero_beta, zero_alpha = jnp.zeros_like(pose), jnp.zeros_like(beta_f), jnp.zeros((n, 2), pose.dtype)
    if pose_tangents is None:
        pose_tangents = jnp.eye(3, dtype=pose.dtype)
    pose_cols = jnp.stack([jnp.stack(push(t, zero_beta, zero_alpha), -1) for t in pose_tangents], -1)
    junction = jnp.stack(push(zero_pose, jnp.ones_like(beta_f), zero_alpha), -1)
    wheel = jnp.stack(push(zero_pose, zero_beta, jnp.ones_like(zero_alpha)), -1)
    return VelocityBasis(pose_cols, junction, wheel)


def constraint_matrix(formation: Formation, q) -> jax.Array:
    """A(q) of the no-slip system A(q)·q̇ = 0 (corrected eqs 21–24), by ``jax.jacfwd`` of the DH chain.

    Args:
        formation: the geometry (n robots).
        q: generalised coordinates, shape (3 + 3n,): (x_M, y_M, φ, β_f (n), α (n·2, robot-major, B then C)).

    Returns:
        Array (4n, 3 + 3n): rows robot-major, wheel B then C, world x then y.

    Example:
        >>> import jax.numpy as jnp, jaxbeam as jb
        >>> jb.constraint_matrix(jb.Formation(), jnp.zeros(9)).shape
        (8, 9)
    """
    n = formation.n_robots
    (q,) = _checks.shapes(q=(q, (3 + 3 * n,)))
    material = q[3 + n :].reshape(n, 2)

    def contacts(q):
        pose, beta_f, alpha = q[:3], q[3 : 3 + n], q[3 + n :].reshape(n, 2)
        return _planar_contacts(formation, pose, beta_f, alpha, material).reshape(-1)

    return jax.jacfwd(contacts)(q)
