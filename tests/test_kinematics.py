"""IK and FK against the paper's closed forms, identities, n robots, gradients, float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxbeam as jb
from tests.helpers import fk, ik, random_formation, random_state


def test_ik_equals_eqs_39_to_50():
    rng = np.random.default_rng(10)
    for _ in range(20):
        f = random_formation(rng)
        pose, beta_f, twist = random_state(rng)
        w, bd = ik(f, pose, beta_f, twist)
        wp, bdp = jb.paper.inverse_kinematics(f, pose, beta_f, twist)
        np.testing.assert_allclose(w, wp, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(bd, bdp, rtol=1e-10, atol=1e-10)
        beta = jb.junction_to_global(pose, beta_f)
        wg, bdg = jb.inverse_kinematics_global(f, pose, beta, twist)
        wpg, bdpg = jb.paper.inverse_kinematics_global(f, pose, beta, twist)
        np.testing.assert_allclose(wg, wpg, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(bdg, bdpg, rtol=1e-10, atol=1e-10)


def test_fk_equals_eqs_25_to_38_away_from_sin_phi_zero():
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 20:
        f = random_formation(rng)
        pose, beta_f, twist = random_state(rng)
        if abs(np.sin(pose[2])) <= 0.1:
            continue
        w, _ = ik(f, pose, beta_f, twist)
        tw, bd, res = fk(f, pose, beta_f, w)
        tp, bdp = jb.paper.forward_kinematics(f, pose, beta_f, w)
        np.testing.assert_allclose(tw, tp, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(bd, bdp, rtol=1e-9, atol=1e-10)
        beta = jb.junction_to_global(pose, beta_f)
        tg, bdg, _ = jb.forward_kinematics_global(f, pose, beta, w)
        tpg, bdpg = jb.paper.forward_kinematics_global(f, pose, beta, w)
        np.testing.assert_allclose(tg, tpg, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(bdg, bdpg, rtol=1e-9, atol=1e-10)
        assert res < 1e-12
        checked += 1


def test_eq_27_as_printed_misses_the_hitch_terms():
    f = jb.Formation(hitch_offset=0.15)
    pose, beta_f, twist = jnp.array([0.0, 0.0, 0.8]), jnp.array([0.4, -0.3]), jnp.array([0.2, 0.1, 0.3])
    w, _ = ik(f, pose, beta_f, twist)
    assert abs(jb.paper.phi_dot_eq27_as_printed(f, pose, beta_f, w) - twist[2]) > 1e-2
    assert abs(jb.paper.forward_kinematics(f, pose, beta_f, w)[0][2] - twist[2]) < 1e-12


def test_fk_is_finite_and_exact_at_phi_zero_where_the_paper_divides_by_zero():
    f = jb.Formation()
    pose, beta_f = jnp.zeros(3), jnp.array([0.2, -0.1])
    twist = jnp.array([0.2, 0.05, 0.1])
    w, bd = ik(f, pose, beta_f, twist)
    tw, bd2, res = fk(f, pose, beta_f, w)
    np.testing.assert_allclose(tw, twist, atol=1e-13)
    np.testing.assert_allclose(bd2, bd, atol=1e-12)
    assert res < 1e-12
    with np.errstate(all="ignore"):
        paper_twist = np.asarray(jb.paper.forward_kinematics(f, pose, beta_f, w)[0])
    assert not np.isfinite(paper_twist[2])


def test_incompatible_wheel_set_gets_least_squares_and_positive_residual():
    rng = np.random.default_rng(12)
    f = jb.Formation()
    pose, beta_f, twist = random_state(rng)
    w, _ = ik(f, pose, beta_f, twist)
    w_bad = w.at[0, 0].add(0.5)
    tw, bd, res = fk(f, pose, beta_f, w_bad)
    assert res > 1e-3
    # the least-squares optimality: the slip is orthogonal to every unknown's column
    slip = jb.slip_velocities(f, pose, beta_f, tw, bd, w_bad)
    np.testing.assert_allclose(jnp.sqrt(jnp.sum(slip**2)), res, rtol=1e-10)

    def total_slip(u):
        s = jb.slip_velocities(f, pose, beta_f, u[:3], u[3:], w_bad)
        return jnp.sum(s**2)

    np.testing.assert_allclose(jax.grad(total_slip)(jnp.concatenate([tw, bd])), 0.0, atol=1e-12)


@pytest.mark.parametrize("n", [3, 4])
def test_n_robots_hitch_velocity_equals_rigid_beam(n):
    """Each robot, driven as a unicycle by its wheel rates, moves its hitch exactly with the rigid beam."""
    rng = np.random.default_rng(20 + n)
    f = random_formation(rng, n=n, paper_attach=False)
    pose, beta_f, twist = random_state(rng, n)
    w, bd = ik(f, pose, beta_f, twist)
    r, l1, l3 = f.wheel_radius, f.half_track, f.hitch_offset
    heading = pose[2] + beta_f
    speed = r * (w[:, 0] + w[:, 1]) / 2
    omega = r * (w[:, 0] - w[:, 1]) / (2 * l1)  # wheel B on the right
    e, n_ = jnp.stack([jnp.cos(heading), jnp.sin(heading)], -1), jnp.stack([-jnp.sin(heading), jnp.cos(heading)], -1)
    v_hitch_robot = speed[:, None] * e + (omega * l3)[:, None] * n_
    beam_normal = jnp.array([-jnp.sin(pose[2]), jnp.cos(pose[2])])
    v_hitch_beam = twist[:2] + twist[2] * f.attach[:, None] * beam_normal
    np.testing.assert_allclose(v_hitch_robot, v_hitch_beam, atol=1e-12)
    np.testing.assert_allclose(omega, twist[2] + bd, atol=1e-12)
    tw, bd2, res = fk(f, pose, beta_f, w)
    np.testing.assert_allclose(tw, twist, atol=1e-12)
    assert res < 1e-12


def test_three_robots_with_end_points_only_reduce_to_two():
    """The middle robot changes nothing for the end robots: their rates equal the 2-robot paper formation's."""
    f2 = jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=0.2, wheel_radius=0.04)
    f3 = jb.Formation(beam_length=1.2, half_track=0.1, hitch_offset=0.2, wheel_radius=0.04, attach=(0.6, 0.1, -0.6))
    pose, twist = jnp.array([1.0, 2.0, 0.3]), jnp.array([0.1, 0.2, -0.4])
    w3, _ = ik(f3, pose, jnp.array([0.1, 0.0, -0.2]), twist)
    wp, _ = jb.paper.inverse_kinematics(f2, pose, jnp.array([0.1, -0.2]), twist)
    np.testing.assert_allclose(w3[jnp.array([0, 2])], wp, atol=1e-12)


def _geometry_fn(fn):
    def wrapped(l, l1, l3, r, pose, beta_f, x):
        f = jb.Formation(
            beam_length=l, half_track=l1, hitch_offset=l3, wheel_radius=r, attach=jnp.stack([l / 2, -l / 2])
        )
        return fn(f, pose, beta_f, x)

    return wrapped


def test_check_grads_through_ik_and_fk():
    """Second order in each mode (forward over forward, reverse over reverse), each against finite differences.
    The mixed orders would check the same second derivatives again at twice the compile time (64 s → 43 s)."""
    args_ik = (1.0, 0.09, 0.1, 0.05, jnp.array([0.1, 0.2, 0.7]), jnp.array([0.3, -0.2]), jnp.array([0.2, 0.1, 0.3]))
    w = jnp.array([[3.0, 4.5], [4.0, 3.2]])
    args_fk = (*args_ik[:6], w)
    for fn, args in ((jb.inverse_kinematics, args_ik), (jb.forward_kinematics, args_fk)):
        for mode in ("fwd", "rev"):
            check_grads(_geometry_fn(fn), args, order=2, modes=(mode,), eps=1e-5)


def test_gradients_finite_at_phi_zero_beta_zero():
    zero3, zero2 = jnp.zeros(3), jnp.zeros(2)
    w = jnp.full((2, 2), 4.0)  # straight-ahead compatible rates: residual exactly 0

    def loss(pose, beta_f, w, l3):
        g = jb.Formation(hitch_offset=l3)
        tw, bd, res = jb.forward_kinematics(g, pose, beta_f, w)
        wi, bdi = jb.inverse_kinematics(g, pose, beta_f, tw)
        return jnp.sum(tw**2) + jnp.sum(bd**2) + res + jnp.sum(wi**2) + jnp.sum(bdi**2)

    grads = jax.grad(loss, argnums=(0, 1, 2, 3))(zero3, zero2, w, 0.1)
    for g in grads:
        assert np.all(np.isfinite(np.asarray(g)))


def test_vmap_over_formations_equals_loop():
    rng = np.random.default_rng(30)
    fs = [random_formation(rng) for _ in range(5)]
    batch = jb.stack(fs)
    pose, beta_f, twist = random_state(rng)
    wb, bdb = jax.vmap(jb.inverse_kinematics, in_axes=(0, None, None, None))(batch, pose, beta_f, twist)
    for i, f in enumerate(fs):
        w, bd = ik(f, pose, beta_f, twist)
        np.testing.assert_allclose(wb[i], w, atol=1e-13)
        np.testing.assert_allclose(bdb[i], bd, atol=1e-13)


def test_float32_smoke_path():
    f32 = jb.Formation(
        beam_length=np.float32(1.0),
        half_track=np.float32(0.09),
        hitch_offset=np.float32(0.1),
        wheel_radius=np.float32(0.05),
    )
    pose = jnp.array([0.1, 0.2, 0.4], jnp.float32)
    beta_f, twist = jnp.array([0.2, -0.1], jnp.float32), jnp.array([0.2, 0.0, 0.2], jnp.float32)
    w, bd = jax.jit(jb.inverse_kinematics)(f32, pose, beta_f, twist)
    assert w.dtype == jnp.float32 and bd.dtype == jnp.float32
    w64, bd64 = ik(jb.Formation(half_track=0.09), pose.astype(float), beta_f.astype(float), twist.astype(float))
    np.testing.assert_allclose(w, w64, rtol=1e-5, atol=1e-5)
    tw, bd2, res = jax.jit(jb.forward_kinematics)(f32, pose, beta_f, w)
    assert tw.dtype == jnp.float32
    np.testing.assert_allclose(tw, twist, atol=1e-5)
    assert res < 1e-5


def test_integer_inputs_are_promoted():
    w, _ = jb.inverse_kinematics(jb.Formation(beam_length=2), [0, 0, 0], [0, 0], [1, 0, 0])
    np.testing.assert_allclose(w, 20.0)
