"""The paper's closed forms for two robots at ±l/2, transcribed as a test oracle only.

Nothing in the model uses this module; tests and benchmarks compare against it. The functions take the same
arguments as their :mod:`jaxbeam.kinematics` counterparts and ignore ``formation.attach`` (the paper hitches
robot 1 at +l/2 and robot 2 at −l/2).

Defects of the paper, and what is transcribed here:

* eqs 21–24 print "1/2" where the derivation gives l/2 (invisible at the paper's l = 1 m):
  :func:`no_slip_rows` uses l/2 unless ``as_printed=True``;
* eq 12 writes T_A1-C2 for T_A2-C2 (robot 2's wheel C hangs off robot 2's axle); not needed here;
* eqs 27 and 36 (and 28–29) divide by sin φ, so the forward kinematics is undefined at φ = 0 — the paper's own
  start pose; transcribed as printed, they return inf/NaN there;
* eq 27 as printed drops the l3·ω terms that eq 36 keeps (the hitch velocity's x-part is v cos β − l3 ω sin β);
  :func:`forward_kinematics` follows eq 36, which is consistent with eqs 28–29 and 37–38; eq 27 as printed is
  available from :func:`phi_dot_eq27_as_printed`.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "forward_kinematics",
    "forward_kinematics_global",
    "inverse_kinematics",
    "inverse_kinematics_global",
    "no_slip_rows",
    "phi_dot_eq27_as_printed",
]


def _geometry(f):
    return f.beam_length, f.half_track, f.hitch_offset, f.wheel_radius


def no_slip_rows(formation, pose, beta_f, twist, beta_f_dot, wheel_rates, *, as_printed=False):
    """First two rows of eqs 21–24: contact slip velocities, shape (2, 2, 2) like ``slip_velocities``."""
    l, l1, l3, r = _geometry(formation)
    half = 0.5 if as_printed else l / 2
    x_dot, y_dot, phi_dot = twist[0], twist[1], twist[2]
    phi = pose[2]
    rows = []
    for i, side in ((0, 1.0), (1, -1.0)):  # robot 1 at +l/2 (eqs 21-22), robot 2 at -l/2 (eqs 23-24)
        b = phi + beta_f[i]
        c, s = jnp.cos(b), jnp.sin(b)
        bd = beta_f_dot[i]
        a1, a2 = wheel_rates[i, 0], wheel_rates[i, 1]
        wheel_b = jnp.stack(
            [
                x_dot + (c * l1 + s * l3 - side * half * jnp.sin(phi)) * phi_dot + (c * l1 + s * l3) * bd - c * r * a1,
                y_dot + (s * l1 - c * l3 + side * half * jnp.cos(phi)) * phi_dot + (s * l1 - c * l3) * bd - s * r * a1,
            ]
        )
        wheel_c = jnp.stack(
            [
                x_dot - (c * l1 - s * l3 + side * half * jnp.sin(phi)) * phi_dot - (c * l1 - s * l3) * bd - c * r * a2,
                y_dot - (s * l1 + c * l3 - side * half * jnp.cos(phi)) * phi_dot - (s * l1 + c * l3) * bd - s * r * a2,
            ]
        )
        rows.append(jnp.stack([wheel_b, wheel_c]))
    return jnp.stack(rows)


def inverse_kinematics(formation, pose, beta_f, twist):
    """Eqs 39–44 (junction coordinates): ``(wheel_rates (2, 2), beta_f_dot (2,))``."""
    l, l1, l3, r = _geometry(formation)
    x_dot, y_dot, phi_dot = twist[0], twist[1], twist[2]
    phi = pose[2]
    c1, s1 = jnp.cos(phi + beta_f[0]), jnp.sin(phi + beta_f[0])
    c2, s2 = jnp.cos(phi + beta_f[1]), jnp.sin(phi + beta_f[1])
    cb1, sb1 = jnp.cos(beta_f[0]), jnp.sin(beta_f[0])
    cb2, sb2 = jnp.cos(beta_f[1]), jnp.sin(beta_f[1])
    den = 2 * r * l3
    a11 = (
        2 * (l3 * c1 - l1 * s1) * x_dot + 2 * (l1 * c1 + l3 * s1) * y_dot + (l1 * l * cb1 + l3 * l * sb1) * phi_dot
    ) / den  # eq 39
    a21 = (
        2 * (l3 * c1 + l1 * s1) * x_dot - 2 * (l1 * c1 - l3 * s1) * y_dot - (l1 * l * cb1 - l3 * l * sb1) * phi_dot
    ) / den  # eq 40
    a12 = (
        2 * (l3 * c2 - l1 * s2) * x_dot + 2 * (l1 * c2 + l3 * s2) * y_dot - (l1 * l * cb2 + l3 * l * sb2) * phi_dot
    ) / den  # eq 41
    a22 = (
        2 * (l3 * c2 + l1 * s2) * x_dot - 2 * (l1 * c2 - l3 * s2) * y_dot + (l1 * l * cb2 - l3 * l * sb2) * phi_dot
    ) / den  # eq 42
    b1 = (-2 * x_dot * s1 + 2 * y_dot * c1 + l * cb1 * phi_dot) / (2 * l3) - phi_dot  # eq 43
    b2 = (-2 * x_dot * s2 + 2 * y_dot * c2 - l * cb2 * phi_dot) / (2 * l3) - phi_dot  # eq 44
    return jnp.stack([jnp.stack([a11, a21]), jnp.stack([a12, a22])]), jnp.stack([b1, b2])


def inverse_kinematics_global(formation, pose, beta, twist):
    """Eqs 45–50 (global headings β_i): ``(wheel_rates (2, 2), beta_dot (2,))``."""
    l, l1, l3, r = _geometry(formation)
    x_dot, y_dot, phi_dot = twist[0], twist[1], twist[2]
    phi = pose[2]
    den = 2 * r * l3
    out, rates = [], []
    for b, sign in ((beta[0], 1.0), (beta[1], -1.0)):
        c, s = jnp.cos(b), jnp.sin(b)
        cd, sd = jnp.cos(phi - b), jnp.sin(phi - b)
        first = (
            2 * (l3 * c - l1 * s) * x_dot + 2 * (l1 * c + l3 * s) * y_dot + sign * (l1 * l * cd - l3 * l * sd) * phi_dot
        ) / den  # eqs 45, 47
        second = (
            2 * (l3 * c + l1 * s) * x_dot - 2 * (l1 * c - l3 * s) * y_dot - sign * (l1 * l * cd + l3 * l * sd) * phi_dot
        ) / den  # eqs 46, 48
        out.append(jnp.stack([first, second]))
        rates.append((-2 * x_dot * s + 2 * y_dot * c + sign * l * phi_dot * jnp.cos(b - phi)) / (2 * l3))  # 49, 50
    return jnp.stack(out), jnp.stack(rates)


def forward_kinematics_global(formation, pose, beta, wheel_rates):
    """Eqs 34–38 (global headings): ``(twist (3,), beta_dot (2,))``; divides by sin φ (eq 36)."""
    l, l1, l3, r = _geometry(formation)
    phi = pose[2]
    sphi = jnp.sin(phi)
    x_dot = y_dot = phi_dot = 0.0
    beta_dot = []
    for i, sign in ((0, -1.0), (1, 1.0)):
        c, s = jnp.cos(beta[i]), jnp.sin(beta[i])
        a1, a2 = wheel_rates[i, 0], wheel_rates[i, 1]
        x_dot = x_dot + (r * c / 4 - r * l3 * s / (4 * l1)) * a1 + (r * c / 4 + r * l3 * s / (4 * l1)) * a2  # 34
        y_dot = y_dot + (r * s / 4 + r * l3 * c / (4 * l1)) * a1 + (r * s / 4 - r * l3 * c / (4 * l1)) * a2  # 35
        phi_dot = phi_dot + sign * (
            (r * c / (2 * l * sphi) - r * l3 * s / (2 * l1 * l * sphi)) * a1
            + (r * c / (2 * l * sphi) + r * l3 * s / (2 * l1 * l * sphi)) * a2
        )  # 36
        beta_dot.append(r / (2 * l1) * a1 - r / (2 * l1) * a2)  # 37, 38
    return jnp.stack([x_dot, y_dot, phi_dot]), jnp.stack(beta_dot)


def forward_kinematics(formation, pose, beta_f, wheel_rates):
    """Eqs 25, 26, 28, 29 with φ̇ from eq 36 (junction coordinates): ``(twist (3,), beta_f_dot (2,))``.

    Eqs 28–29 are written out as printed; they equal eqs 37–38 minus φ̇ of eq 36.
    """
    l, l1, l3, r = _geometry(formation)
    phi = pose[2]
    sphi = jnp.sin(phi)
    twist, _ = forward_kinematics_global(formation, pose, phi + beta_f, wheel_rates)
    c1, s1 = jnp.cos(phi + beta_f[0]), jnp.sin(phi + beta_f[0])
    c2, s2 = jnp.cos(phi + beta_f[1]), jnp.sin(phi + beta_f[1])
    a11, a21, a12, a22 = wheel_rates[0, 0], wheel_rates[0, 1], wheel_rates[1, 0], wheel_rates[1, 1]
    den = 2 * l1 * l * sphi
    b1 = (
        r * (l * sphi + l1 * c1 - l3 * s1) * a11
        + r * (-l * sphi + l1 * c1 + l3 * s1) * a21
        + r * (-l1 * c2 + l3 * s2) * a12
        + r * (-l1 * c2 - l3 * s2) * a22
    ) / den  # eq 28
    b2 = (
        r * (l1 * c1 - l3 * s1) * a11
        + r * (l1 * c1 + l3 * s1) * a21
        + r * (l * sphi - l1 * c2 + l3 * s2) * a12
        + r * (-l * sphi - l1 * c2 - l3 * s2) * a22
    ) / den  # eq 29
    return twist, jnp.stack([b1, b2])


def phi_dot_eq27_as_printed(formation, pose, beta_f, wheel_rates):
    """Eq 27 exactly as printed (without the l3·ω terms of eq 36); kept to document the discrepancy."""
    l, r = formation.beam_length, formation.wheel_radius
    phi = pose[2]
    c1, c2 = jnp.cos(phi + beta_f[0]), jnp.cos(phi + beta_f[1])
    return r * c2 / (2 * l * jnp.sin(phi)) * (wheel_rates[1, 0] + wheel_rates[1, 1]) - r * c1 / (
        2 * l * jnp.sin(phi)
    ) * (wheel_rates[0, 0] + wheel_rates[0, 1])
