"""Homogeneous transforms of the formation in Denavit–Hartenberg style (paper eqs 1–16).

A transform is held as a 4×4 nested tuple whose entries are either Python numbers (the structural zeros and
ones, kept literal so that the compiler sees only the real arithmetic) or arrays that broadcast against each
other. :func:`compose` and :func:`apply` multiply such transforms and skip literal zeros; :func:`as_matrix`
gives the ordinary ``(..., 4, 4)`` array for printing and for users who build other chains.

Frames (paper Fig. 1): 0 the world; f the beam frame at its centre M; H_i the hitch of robot i on the beam;
A_i its axle centre, l3 behind H_i; B_i / C_i its wheel centres at ∓l1 along the axle; K_i / P_i their floor
contacts. The chain of eqs 9–12 is T_0-Bi = T_0-f · T_f-Hi · T_Hi-Ai · T_Ai-Bi (eq 12 of the paper writes
T_A1-C2 where T_A2-C2 is meant; here each robot's chain uses its own axle frame).
"""

from __future__ import annotations

import math
from functools import reduce

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from jaxbeam._compile import quick_jit
from jaxbeam._numerics import computed_once
from jaxbeam.formation import Formation

__all__ = [
    "Transform",
    "apply",
    "as_matrix",
    "axle_frame",
    "axle_poses",
    "beam_frame",
    "compose",
    "contact_points",
    "chain_cos_sin",
    "contact_vector",
    "cos_sin",
    "dh_transform",
    "hitch_frame",
    "wheel_frame",
    "wheel_frames",
]

Transform = tuple  # 4 rows of 4 entries, each a Python number or an array
_Entry = float | jax.Array


def _is_literal(a, value) -> bool:
    return isinstance(a, (int, float)) and a == value


def _mul(a: _Entry, b: _Entry) -> _Entry:
    if _is_literal(a, 0) or _is_literal(b, 0):
        return 0.0
    if _is_literal(a, 1):
        return b
    if _is_literal(b, 1):
        return a
    return a * b


def _sum(terms) -> _Entry:
    terms = [t for t in terms if not _is_literal(t, 0)]
    return reduce(lambda x, y: x + y, terms) if terms else 0.0


def compose(a: Transform, b: Transform) -> Transform:
    """Matrix product ``a @ b`` of two transforms, skipping literal zeros."""
    return tuple(tuple(_sum(_mul(a[i][k], b[k][j]) for k in range(4)) for j in range(4)) for i in range(4))


def apply(t: Transform, p) -> tuple:
    """Matrix–vector product ``t @ p`` for a homogeneous point ``p`` given as 4 entries."""
    return tuple(_sum(_mul(t[i][k], p[k]) for k in range(4)) for i in range(4))


def as_matrix(t: Transform) -> jax.Array:
    """The transform as an array of shape ``(..., 4, 4)`` (entries broadcast to a common shape)."""
    shape = jnp.broadcast_shapes(*(jnp.shape(e) for row in t for e in row))
    dtype = jnp.result_type(*(e for row in t for e in row))
    rows = [jnp.stack([jnp.broadcast_to(jnp.asarray(e, dtype), shape) for e in row], -1) for row in t]
    return jnp.stack(rows, -2)


def cos_sin(theta):
    """(cos θ, sin θ); a Python number gives Python numbers, so a chain at a known angle (a wheel at α = 0) keeps
    its literal zeros and ones and the compiled program skips them."""
    if isinstance(theta, int | float) and math.isfinite(theta):
        return math.cos(theta), math.sin(theta)
    return jnp.cos(theta), jnp.sin(theta)


def _rotation(c, s, x, y, z) -> Transform:
    return ((c, -s, 0.0, x), (s, c, 0.0, y), (0.0, 0.0, 1.0, z), (0.0, 0.0, 0.0, 1.0))


def _rot_z(theta, x, y, z) -> Transform:
    return _rotation(*cos_sin(theta), x, y, z)


@custom_vmap
def _chain_cos_sin_values(phi, beta_f):
    return cos_sin(phi), cos_sin(beta_f)


@_chain_cos_sin_values.def_vmap
def _chain_cos_sin_batched(axis_size, in_batched, phi, beta_f):
    values = cos_sin(phi), cos_sin(beta_f)
    # a batch of beam poses on XLA:CPU, whose fused loops would recompute them per output element (a GPU's
    # loops recompute cheaply and would pay a kernel for the product computed_once uses)
    if in_batched[0] and jax.default_backend() == "cpu":
        values = computed_once(*values[0]), computed_once(*values[1])
    phi_batched, beta_batched = in_batched
    return values, ((phi_batched, phi_batched), (beta_batched, beta_batched))


def chain_cos_sin(phi, beta_f):
    """(cos φ, sin φ) and (cos β_if, sin β_if) for the chain of eqs 1–12, each computed once.

    Under ``jax.vmap`` over beam poses (φ batched) on the CPU the values are materialised
    (:func:`jaxbeam._numerics.computed_once`): XLA's CPU compiler otherwise fuses the transcendentals into every
    loop that reads them and evaluates them per (robot, wheel) element, which made a batch of kinematics several
    times slower than the paper's closed form. With φ shared by the batch (a rollout over formations along one
    motion) recomputing β's is cheaper than materialising it, and nothing changes. The JVP reuses the values
    (d cos = −sin·dθ, d sin = cos·dθ) instead of evaluating new transcendentals.

    Args:
        phi: beam heading φ, rad, scalar. beta_f: junction angles β_if, rad, shape (n,) or broadcastable.

    Returns:
        ``((cos φ, sin φ), (cos β_f, sin β_f))``.
    """
    # integer angles become floats first: a custom JVP would otherwise get float0 tangents for them
    phi, beta_f = (jnp.asarray(a, jnp.result_type(a, 1.0)) for a in (phi, beta_f))
    return _chain_cos_sin(phi, beta_f)


@jax.custom_jvp
def _chain_cos_sin(phi, beta_f):
    return _chain_cos_sin_values(phi, beta_f)


@_chain_cos_sin.defjvp
def _chain_cos_sin_jvp(primals, tangents):
    ((c_phi, s_phi), (c_beta, s_beta)) = values = _chain_cos_sin(*primals)
    d_phi, d_beta = tangents
    return values, ((-s_phi * d_phi, c_phi * d_phi), (-s_beta * d_beta, c_beta * d_beta))


def dh_transform(theta, d, a, alpha) -> Transform:
    """Standard DH link transform Rz(θ)·Tz(d)·Tx(a)·Rx(α), for building other chains.

    Args:
        theta: joint angle θ about z, rad. d: offset along z, m. a: length along x, m. alpha: twist α about x,
            rad. Any broadcastable shapes.

    Returns:
        A transform (use :func:`as_matrix` for the 4×4 array).
    """
    ct, st, ca, sa = jnp.cos(theta), jnp.sin(theta), jnp.cos(alpha), jnp.sin(alpha)
    return (
        (ct, -st * ca, st * sa, a * ct),
        (st, ct * ca, -ct * sa, a * st),
        (0.0, sa, ca, d),
        (0.0, 0.0, 0.0, 1.0),
    )


def _unpack_pose(pose):
    return pose if isinstance(pose, tuple) else (pose[..., 0], pose[..., 1], pose[..., 2])


def beam_frame(pose, wheel_radius) -> Transform:
    """T_0-f, eq 1: the beam frame at M in the world; the beam lies at wheel-centre height r.

    Args:
        pose: (x_M, y_M, φ), an array of shape (..., 3) or a tuple of three (so that a derivative in one of them
            alone keeps the others' tangents symbolic zeros), metres and rad. wheel_radius: r, metres.
    """
    x, y, phi = _unpack_pose(pose)
    return _rot_z(phi, x, y, wheel_radius)


def hitch_frame(beta_f, attach) -> Transform:
    """T_f-Hi, eqs 2–3: hitch frame of robot i, at ``attach`` along the beam, turned by the junction angle β_if."""
    return _rot_z(beta_f, attach, 0.0, 0.0)


def axle_frame(hitch_offset) -> Transform:
    """T_Hi-Ai, eq 4: the axle centre A_i lies l3 = ``hitch_offset`` behind the hitch H_i."""
    return ((1.0, 0.0, 0.0, -hitch_offset), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def axle_poses(formation: Formation, pose, beta_f):
    """Every robot's axle centre A_i in the world and its heading, from T_0-Ai = T_0-f · T_f-Hi · T_Hi-Ai (eqs 1–4).

    Args:
        formation: one formation. pose: (x_M, y_M, φ), shape (3,). beta_f: junction angles β_if, shape (n,), rad.

    Returns:
        ``(axle, heading)``: A_i, shape (n, 2), m; the unit heading (cos β_i, sin β_i), shape (n, 2), with the
        global heading β_i = φ + β_if (eqs 30–31).
    """
    chain = compose(
        compose(beam_frame(pose, formation.wheel_radius), hitch_frame(beta_f, formation.attach)),
        axle_frame(formation.hitch_offset),
    )
    n = jnp.shape(beta_f)
    axle = jnp.stack([jnp.broadcast_to(chain[0][3], n), jnp.broadcast_to(chain[1][3], n)], -1)
    heading = jnp.stack([jnp.broadcast_to(chain[0][0], n), jnp.broadcast_to(chain[1][0], n)], -1)
    return axle, heading


def wheel_frame(alpha, lateral) -> Transform:
    """T_Ai-Bi / T_Ai-Ci, eqs 5–8: wheel centre at ``lateral`` (−l1 for B, +l1 for C), turned by α about the axle."""
    c, s = cos_sin(alpha)
    return ((s, c, 0.0, 0.0), (0.0, 0.0, 1.0, lateral), (c, -s, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def contact_vector(alpha, wheel_radius) -> tuple:
    """ρ_K / ρ_P, eqs 13–16: the wheel's floor contact in its wheel frame, (−r cos α, r sin α, 0, 1)."""
    c, s = cos_sin(alpha)
    return (-wheel_radius * c, wheel_radius * s, 0.0, 1.0)


def robot_chain(formation: Formation, pose, beta_f, wheel_angles):
    """The four transforms of eqs 9–12, with entries broadcasting over (robot, wheel) = (n, 2).

    ``pose`` is an array (3,) or a tuple (x_M, y_M, φ) (see :func:`beam_frame`); ``wheel_angles`` (n, 2) or a
    Python number for all wheels (0.0 keeps the wheel frames' literal zeros).
    """
    l1 = formation.half_track
    lateral = jnp.stack([-l1, l1])  # column 0 = wheel B at −l1, column 1 = wheel C at +l1
    x, y, phi = _unpack_pose(pose)
    (c_phi, s_phi), (c_beta, s_beta) = chain_cos_sin(phi, beta_f)
    return (
        _rotation(c_phi, s_phi, x, y, formation.wheel_radius),  # T_0-f, eq 1 (beam_frame)
        _rotation(c_beta[:, None], s_beta[:, None], formation.attach[:, None], 0.0, 0.0),  # T_f-Hi (hitch_frame)
        axle_frame(formation.hitch_offset),
        wheel_frame(wheel_angles, lateral),
    )


def wheel_frames(formation: Formation, pose, beta_f, wheel_angles) -> jax.Array:
    """T_0-Bi and T_0-Ci (eqs 9–12) for every robot.

    Args:
        formation: the geometry (one formation; ``vmap`` for a batch).
        pose: (x_M, y_M, φ), shape (3,). beta_f: junction angles β_if, shape (n,), rad.
        wheel_angles: α_ji, shape (n, 2), rad; column 0 wheel B (α_1i), column 1 wheel C (α_2i).

    Returns:
        Array (n, 2, 4, 4) of wheel-centre frames in the world.
    """
    return _wheel_frames(formation, pose, beta_f, wheel_angles)


@quick_jit
def _wheel_frames(formation, pose, beta_f, wheel_angles):
    """:func:`wheel_frames` as one program (called eagerly, as in a notebook, each operation would compile one)."""
    return as_matrix(reduce(compose, robot_chain(formation, pose, beta_f, wheel_angles)))


def contact_points(formation: Formation, pose, beta_f, wheel_angles, material_angles=None) -> jax.Array:
    """World position of each wheel's contact point, T_0-Bi · ρ_K (eqs 9–16), evaluated right to left.

    Args:
        formation: the geometry. pose: (3,). beta_f: (n,). wheel_angles: α in the chain, (n, 2).
        material_angles: α inside ρ, (n, 2); default ``wheel_angles``. Holding it fixed while ``wheel_angles``
            varies follows one material point of the rim, which is what the no-slip condition constrains.

    Returns:
        Array (n, 2, 3): (x, y, z) in metres of the contact of wheel B (column 0) and C (column 1).
    """
    if material_angles is None:
        material_angles = wheel_angles
    p = contact_vector(material_angles, formation.wheel_radius)
    for t in reversed(robot_chain(formation, pose, beta_f, wheel_angles)):
        p = apply(t, p)
    shape = (formation.n_robots, 2)
    return jnp.stack([jnp.broadcast_to(jnp.asarray(e), shape) for e in p[:3]], -1)
