"""DH transforms (eqs 1–16) against plain numpy matrix products."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

import jaxbeam as jb
from jaxbeam import dh


def _rz(t, x, y, z):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])


def test_dh_transform_matches_rz_tz_tx_rx():
    theta, d, a, alpha = 0.3, 0.2, -0.5, 1.1
    tz = np.eye(4)
    tz[2, 3] = d
    tx = np.eye(4)
    tx[0, 3] = a
    c, s = np.cos(alpha), np.sin(alpha)
    rx = np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])
    expected = _rz(theta, 0, 0, 0) @ tz @ tx @ rx
    np.testing.assert_allclose(dh.as_matrix(dh.dh_transform(theta, d, a, alpha)), expected, atol=1e-14)


def test_compose_and_apply_equal_matrix_products():
    t1 = dh.dh_transform(0.2, 0.1, 0.4, -0.3)
    t2 = dh.wheel_frame(0.7, -0.09)
    np.testing.assert_allclose(dh.as_matrix(dh.compose(t1, t2)), dh.as_matrix(t1) @ dh.as_matrix(t2), atol=1e-14)
    p = (0.1, -0.2, 0.3, 1.0)
    np.testing.assert_allclose(jnp.stack(dh.apply(t1, p)), dh.as_matrix(t1) @ np.array(p), atol=1e-14)


def test_wheel_frames_follow_eqs_9_to_12():
    f = jb.Formation(beam_length=1.4, half_track=0.08, hitch_offset=0.12, wheel_radius=0.05)
    pose, beta_f = np.array([0.5, -0.3, 0.4]), np.array([0.2, -0.6])
    alpha = np.array([[0.1, 0.2], [0.3, 0.4]])
    frames = np.asarray(dh.wheel_frames(f, pose, beta_f, alpha))
    t0f = _rz(pose[2], pose[0], pose[1], 0.05)
    for i, a_i in enumerate((0.7, -0.7)):
        tfh = _rz(beta_f[i], a_i, 0, 0)
        tha = np.eye(4)
        tha[0, 3] = -0.12
        for j, lateral in enumerate((-0.08, 0.08)):
            c, s = np.cos(alpha[i, j]), np.sin(alpha[i, j])
            tab = np.array([[s, c, 0, 0], [0, 0, 1, lateral], [c, -s, 0, 0], [0, 0, 0, 1.0]])
            np.testing.assert_allclose(frames[i, j], t0f @ tfh @ tha @ tab, atol=1e-14)
            rho = np.array([-0.05 * c, 0.05 * s, 0, 1])
            contact = (t0f @ tfh @ tha @ tab @ rho)[:3]
            got = dh.contact_points(f, pose, beta_f, alpha)[i, j]
            np.testing.assert_allclose(got, contact, atol=1e-14)
            assert abs(got[2]) < 1e-14  # the contact lies on the floor


def test_wheel_b_is_on_the_right():
    f = jb.Formation()
    p = dh.contact_points(f, jnp.zeros(3), jnp.zeros(2), jnp.zeros((2, 2)))
    # heading +x, y to the left: wheel B (column 0) at y = -l1, wheel C at +l1
    np.testing.assert_allclose(p[0, :, 1], [-0.091, 0.091], atol=1e-15)
    np.testing.assert_allclose(p[:, 0, 0], [0.5 - 0.1, -0.5 - 0.1], atol=1e-15)


def test_chain_cos_sin_is_exact_alone_and_batched_with_derivatives_of_every_order():
    rng = np.random.default_rng(4)
    phi, beta = jnp.asarray(rng.uniform(-4, 4, 7)), jnp.asarray(rng.uniform(-4, 4, (7, 3)))
    for batched in (False, True):  # φ batched: the materialised path (computed_once)
        fn = jax.jit(jax.vmap(dh.chain_cos_sin, (0 if batched else None, 0)))
        (c_phi, s_phi), (c_beta, s_beta) = fn(phi if batched else phi[0], beta)
        np.testing.assert_array_equal(c_beta, jnp.cos(beta))
        np.testing.assert_array_equal(s_beta, jnp.sin(beta))
        np.testing.assert_array_equal(c_phi, jnp.cos(phi if batched else phi[0]) * jnp.ones(7))
        np.testing.assert_array_equal(s_phi, jnp.sin(phi if batched else phi[0]) * jnp.ones(7))

    def flat(p, b):
        (cp, sp), (cb, sb) = jax.vmap(dh.chain_cos_sin)(p, b)
        return jnp.concatenate([cp, sp, cb.ravel(), sb.ravel()])

    check_grads(flat, (phi, beta), order=3, modes=("fwd", "rev"))
    assert dh.cos_sin(0.0) == (1.0, 0.0)  # a Python angle keeps the chain's literal zeros


def test_integer_angles_and_infinite_python_angles_are_accepted():
    """Integer junction angles differentiate (no float0 tangents reach the custom JVP); an infinite Python angle
    gives NaN like jnp.cos, not a math domain error."""
    f = jb.Formation()
    grad = jax.grad(lambda p: dh.contact_points(f, p, jnp.zeros(2, int), jnp.zeros((2, 2))).sum())(
        jnp.array([0.0, 0.0, 0.3])
    )
    assert bool(jnp.all(jnp.isfinite(grad)))
    assert all(bool(jnp.isnan(v)) for v in dh.cos_sin(float("inf")))
