"""Inverse and forward kinematics of an n-robot beam formation (paper §4, eqs 25–50, generalised).

Both solve the no-slip system of :mod:`jaxbeam.constraints` whose columns come from automatic
differentiation of the DH chain; nothing here is a transcribed closed form. Per robot the system is tiny and
is solved in closed form (no batched LAPACK calls), so ``jit(vmap(...))`` over thousands of states compiles to
plain fused arithmetic.

Conventions: ``pose = (x_M, y_M, φ)`` (m, m, rad); ``beta_f`` (n,) are the junction angles β_if, the robots'
headings relative to the beam (global heading β_i = φ + β_if, eqs 30–31); ``twist = (ẋ_M, ẏ_M, φ̇)``;
``wheel_rates`` (n, 2) are α̇ in rad/s, column 0 the wheel B at −l1 (α_1i), column 1 the wheel C at +l1 (α_2i);
positive α̇ rolls the robot forward.

The two solvers check their arguments and call a jitted core (inlined into a caller's trace; an eager call
compiles one program per shape instead of one per operation).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxbeam import _checks
from jaxbeam._compile import quick_jit
from jaxbeam._numerics import safe_sqrt
from jaxbeam.constraints import contact_columns
from jaxbeam.formation import Formation

__all__ = [
    "forward_kinematics",
    "forward_kinematics_global",
    "global_to_junction",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "junction_to_global",
]


def inverse_kinematics(formation: Formation, pose, beta_f, twist):
    """Wheel rates and junction-angle rates that move the beam with a given twist (eqs 39–44, n robots).

    For each robot the four no-slip equations (two wheels × world x, y) in its three unknowns
    (β̇_if, α̇_1i, α̇_2i) are consistent and have rank 3 when l3 ≠ 0; they are solved exactly: the lateral
    part (perpendicular to each wheel's rolling direction) gives β̇_if, the rolling part each α̇.

    Args:
        formation: the geometry (l, l1, l3, r, attach; one formation — ``vmap`` for a batch).
        pose: (x_M, y_M, φ), shape (3,), m and rad.
        beta_f: junction angles β_if, shape (n,), rad.
        twist: (ẋ_M, ẏ_M, φ̇), shape (3,), m/s and rad/s.

    Returns:
        ``(wheel_rates, beta_f_dot)``: α̇, shape (n, 2), rad/s; β̇_if, shape (n,), rad/s.

    Example:
        >>> import jax.numpy as jnp, jaxbeam as jb
        >>> w, bd = jb.inverse_kinematics(jb.Formation(), jnp.zeros(3), jnp.zeros(2), jnp.array([0.2, 0., 0.]))
        >>> w.round(3).tolist()
        [[4.0, 4.0], [4.0, 4.0]]
    """
    n = formation.n_robots
    pose, beta_f, twist = _checks.shapes(pose=(pose, (3,)), beta_f=(beta_f, (n,)), twist=(twist, (3,)))
    return _inverse_kinematics(formation, pose, beta_f, twist)


@quick_jit
def _inverse_kinematics(formation, pose, beta_f, twist):
    columns = contact_columns(formation, pose, beta_f)
    # what β̇ and α̇ must cancel at each contact, (n, 2) each
    bx, by = (-sum(col[a] * twist[k] for k, col in enumerate(columns.pose)) for a in range(2))
    gx, gy = columns.junction
    ax, ay = columns.wheel
    aa = ax * ax + ay * ay
    g_perp, b_perp = gx * ay - gy * ax, bx * ay - by * ax  # components across each wheel's rolling direction
    num, den = g_perp * b_perp / aa, g_perp * g_perp / aa
    beta_f_dot = (num[:, 0] + num[:, 1]) / (den[:, 0] + den[:, 1])
    rhs_x, rhs_y = bx - gx * beta_f_dot[:, None], by - gy * beta_f_dot[:, None]
    wheel_rates = (ax * rhs_x + ay * rhs_y) / aa
    return wheel_rates, beta_f_dot


def _solve3(m, rhs):
    """Cramer's rule for a 3×3 system given as nested lists of scalars; plain arithmetic, no LAPACK."""

    def det(c0, c1, c2):
        return (
            c0[0] * (c1[1] * c2[2] - c1[2] * c2[1])
            - c1[0] * (c0[1] * c2[2] - c0[2] * c2[1])
            + c2[0] * (c0[1] * c1[2] - c0[2] * c1[1])
        )

    cols = [[m[i][j] for i in range(3)] for j in range(3)]
    d = det(*cols)
    return [det(*[rhs if j == k else cols[j] for j in range(3)]) / d for k in range(3)]


def _robot_dot(u, v):
    """Dot product of two robots' stacked (wheel, xy) 4-vectors given as (x, y) pairs of (n, 2): → (n,)."""
    p = u[0] * v[0] + u[1] * v[1]
    return p[:, 0] + p[:, 1]


def _minus_along(u, g, coef):
    return (u[0] - g[0] * coef[:, None], u[1] - g[1] * coef[:, None])


def forward_kinematics(formation: Formation, pose, beta_f, wheel_rates):
    """Beam twist and junction-angle rates produced by given wheel rates (eqs 25–29 / 34–38, n robots).

    The 4n no-slip equations in the 3 + n unknowns (twist, β̇_f) are over-determined: a rigid beam has 3
    degrees of freedom but the wheels give 2n rates. A compatible set (e.g. from :func:`inverse_kinematics`)
    is reproduced exactly with ``residual ≈ 0``. An incompatible set — one that would stretch or bend the beam —
    gets the least-squares solution minimising the total squared slip velocity of all contact points, and
    ``residual`` = the root-sum-square of those slip velocities (m/s, > 0). Unlike the paper's eqs 27/36, which
    divide by sin φ, this is finite and exact at φ = 0.

    Args:
        formation: the geometry. pose: (3,). beta_f: β_if, (n,), rad.
        wheel_rates: α̇, shape (n, 2), rad/s (column 0 wheel B, column 1 wheel C).

    Returns:
        ``(twist, beta_f_dot, residual)``: (ẋ_M, ẏ_M, φ̇) shape (3,); β̇_if shape (n,); scalar ≥ 0 in m/s.
    """
    n = formation.n_robots
    pose, beta_f, wheel_rates = _checks.shapes(
        pose=(pose, (3,)), beta_f=(beta_f, (n,)), wheel_rates=(wheel_rates, (n, 2))
    )
    return _forward_kinematics(formation, pose, beta_f, wheel_rates)


def _over_robots(v):
    """Sum over the leading robot axis as a chain of adds (a reduction would end XLA's fused loop there)."""
    return sum(v[i] for i in range(v.shape[0]))


@quick_jit
def _forward_kinematics(formation, pose, beta_f, wheel_rates):
    columns = contact_columns(formation, pose, beta_f)
    jac, g = columns.pose, columns.junction  # per unit ẋ_M, ẏ_M, φ̇; per unit β̇_if
    c = (columns.wheel[0] * wheel_rates, columns.wheel[1] * wheel_rates)  # what the given wheel rates do
    gg = _robot_dot(g, g)
    # Eliminate β̇_if per robot: project each robot's 4 equations orthogonally to its junction column.
    jac_p = [_minus_along(j, g, _robot_dot(g, j) / gg) for j in jac]
    c_p = _minus_along(c, g, _robot_dot(g, c) / gg)
    normal = [[None] * 3 for _ in range(3)]
    for k in range(3):
        for m in range(k, 3):  # symmetric
            normal[k][m] = normal[m][k] = _over_robots(_robot_dot(jac_p[k], jac_p[m]))
    rhs = [-_over_robots(_robot_dot(jac_p[k], c_p)) for k in range(3)]
    twist = _solve3(normal, rhs)
    moved = tuple(c[a] + sum(jac[k][a] * twist[k] for k in range(3)) for a in range(2))
    beta_f_dot = -_robot_dot(g, moved) / gg
    slip = _minus_along(moved, g, -beta_f_dot)
    return jnp.stack(twist), beta_f_dot, safe_sqrt(_over_robots(_robot_dot(slip, slip)))


def junction_to_global(pose, beta_f):
    """Global robot headings β_i = φ + β_if (eqs 30–31); for rates pass the twist: β̇_i = φ̇ + β̇_if (32–33)."""
    return jnp.asarray(pose)[..., 2, None] + beta_f


def global_to_junction(pose, beta):
    """Junction angles β_if = β_i − φ, the inverse of :func:`junction_to_global`."""
    return beta - jnp.asarray(pose)[..., 2, None]


def inverse_kinematics_global(formation: Formation, pose, beta, twist):
    """Eqs 45–50: :func:`inverse_kinematics` with global headings β_i in and global rates β̇_i out.

    Returns:
        ``(wheel_rates, beta_dot)``: (n, 2) and (n,) rad/s.
    """
    wheel_rates, beta_f_dot = inverse_kinematics(formation, pose, global_to_junction(pose, beta), twist)
    return wheel_rates, junction_to_global(twist, beta_f_dot)


def forward_kinematics_global(formation: Formation, pose, beta, wheel_rates):
    """Eqs 34–38: :func:`forward_kinematics` with global headings β_i in and global rates β̇_i out.

    Returns:
        ``(twist, beta_dot, residual)``.
    """
    twist, beta_f_dot, residual = forward_kinematics(formation, pose, global_to_junction(pose, beta), wheel_rates)
    return twist, junction_to_global(twist, beta_f_dot), residual
