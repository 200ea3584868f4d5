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
from jaxbeam._compile import quick_jit
from jaxbeam._pytree import serializable_namedtuple
from jaxbeam.dh import apply, contact_points, contact_vector, robot_chain
from jaxbeam.formation import Formation

__all__ = [
    "ContactColumns",
    "VelocityBasis",
    "constraint_matrix",
    "contact_columns",
    "slip_velocities",
    "velocity_basis",
]


def _planar_contacts(formation, pose, beta_f, wheel_angles, material_angles):
    return contact_points(formation, pose, beta_f, wheel_angles, material_angles)[..., :2]


@serializable_namedtuple
class ContactColumns(NamedTuple):
    """World (x, y) velocity of every wheel's material contact point per unit generalised rate.

    Each field is a pair ``(vx, vy)`` of arrays (n, 2) (robot, wheel B/C); together they are the columns of
    A(q) (eqs 21–24) without the structural zeros: a robot's contacts move only with its own β̇_if, a contact
    only with its own α̇.

    Attributes:
        pose: three pairs, per unit ẋ_M, ẏ_M, φ̇ (m/s per m/s, m/s per rad/s).
        junction: per unit β̇_if of the wheel's own robot, m/s per rad/s.
        wheel: per unit α̇ of the wheel itself, m/s per rad/s.
    """

    pose: tuple
    junction: tuple
    wheel: tuple

    def velocity(self, twist, beta_f_dot, wheel_rates):
        """Contact velocities (vx, vy), each (n, 2), of the rates (twist (3,), β̇_f (n,), α̇ (n, 2))."""
        beta_f_dot = jnp.asarray(beta_f_dot)[:, None]
        return tuple(
            sum(col[a] * twist[k] for k, col in enumerate(self.pose))
            + self.junction[a] * beta_f_dot
            + self.wheel[a] * wheel_rates
            for a in range(2)
        )


def contact_columns(formation: Formation, pose, beta_f) -> ContactColumns:
    """The contact-velocity columns of A(q) at (pose, β_f), by forward-mode AD of the DH chain.

    One ``jax.jvp`` per kind of coordinate — x_M, y_M, φ, all β_if at once (a tangent of ones: each robot's
    contacts depend only on its own β_if) and all α at once — each differentiating the chain in that coordinate
    alone, so the other coordinates' tangents are symbolic zeros and the compiled program holds only the
    arithmetic each column needs (a single linearisation pushed along unit vectors multiplies by those zeros).
    The wheel angles do not matter (the contact of a round wheel is always at its bottom) and are taken as 0.

    Args:
        formation: one formation. pose: (x_M, y_M, φ), shape (3,). beta_f: β_if, shape (n,), rad.

    Returns:
        :class:`ContactColumns`, every entry an array (n, 2).
    """
    n = formation.n_robots
    dtype = jnp.result_type(pose, beta_f)

    def chain(x, y, phi, beta_f, wheel_angles):
        p = contact_vector(0.0, formation.wheel_radius)  # the material point at the bottom, ρ at α = 0
        for t in reversed(robot_chain(formation, (x, y, phi), beta_f, wheel_angles)):
            p = apply(t, p)
        return tuple(jnp.broadcast_to(e, (n, 2)) for e in p[:2])

    # α = 0 as a Python number keeps the wheel frame's literal zeros; only the wheel column needs it traced
    coordinates = (pose[0], pose[1], pose[2], beta_f, 0.0)

    def column(k):
        at = jnp.zeros((n, 2), dtype) if k == 4 else coordinates[k]

        def along(value):
            return chain(*coordinates[:k], value, *coordinates[k + 1 :])

        return jax.jvp(along, (at,), (jnp.ones_like(at),))[1]

    return ContactColumns(tuple(column(k) for k in range(3)), column(3), column(4))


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


@serializable_namedtuple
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
    """The columns of A(q) grouped by kind, stacked as arrays (:func:`contact_columns` keeps them apart).

    Because each robot's contacts depend only on its own β_if and each contact only on its own α, one tangent
    of ones gives all junction columns at once and another all wheel columns: 5 JVPs for any n.

    Args:
        formation: the geometry. pose: (3,). beta_f: (n,).
        pose_tangents: (k, 3) pose directions to push; default the identity (ẋ_M, ẏ_M, φ̇ columns).

    Returns:
        A :class:`VelocityBasis` whose ``pose`` field has shape (n, 2, 2, k).
    """
    n = formation.n_robots
    (pose, beta_f) = _checks.shapes(pose=(pose, (3,)), beta_f=(beta_f, (n,)))
    columns = contact_columns(formation, pose, beta_f)
    if pose_tangents is None:
        pose_tangents = jnp.eye(3, dtype=pose.dtype)
    zero_beta, zero_alpha = jnp.zeros_like(beta_f), jnp.zeros((n, 2), pose.dtype)
    pose_cols = jnp.stack(
        [jnp.stack(columns.velocity(t, zero_beta, zero_alpha), -1) for t in jnp.asarray(pose_tangents)], -1
    )
    return VelocityBasis(pose_cols, jnp.stack(columns.junction, -1), jnp.stack(columns.wheel, -1))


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
    (q,) = _checks.shapes(q=(q, (3 + 3 * formation.n_robots,)))
    return _constraint_matrix(formation, q)


@quick_jit
def _constraint_matrix(formation, q):
    """:func:`constraint_matrix` unchecked, one program (eagerly, ``jacfwd`` compiles one per operation)."""
    n = formation.n_robots
    material = q[3 + n :].reshape(n, 2)

    def contacts(q):
        pose, beta_f, alpha = q[:3], q[3 : 3 + n], q[3 + n :].reshape(n, 2)
        return _planar_contacts(formation, pose, beta_f, alpha, material).reshape(-1)

    return jax.jacfwd(contacts)(q)
