"""Hypothesis properties: frame invariance, rigidity, FK∘IK = id, vmap = loop, near-singular samples."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import jaxbeam as jb
from tests.helpers import fk, ik

angles = st.one_of(st.floats(-3.1, 3.1), st.sampled_from([0.0, np.pi / 2, -np.pi / 2, np.pi, 1e-9, -1e-9]))
junction = st.one_of(st.floats(-1.3, 1.3), st.sampled_from([0.0, 1e-9]))
rate = st.floats(-1.0, 1.0)
slip = jax.jit(jb.slip_velocities)  # jitted once: eager calls dispatch (and first compile) every primitive
batched_ik = jax.jit(jax.vmap(jb.inverse_kinematics, in_axes=(0, None, None, None)))


@st.composite
def formations(draw, n=None):
    n = draw(st.integers(2, 5)) if n is None else n
    l = draw(st.floats(0.3, 3.0))
    inner = sorted(draw(st.lists(st.floats(-0.45, 0.45), min_size=n - 2, max_size=n - 2, unique=True)), reverse=True)
    attach = [l / 2] + [x * l for x in inner] + [-l / 2]
    if len(set(np.round(attach, 6))) < n:
        attach = list(np.linspace(l / 2, -l / 2, n))
    return jb.Formation(
        beam_length=l,
        half_track=draw(st.floats(0.03, 0.3)),
        hitch_offset=draw(st.floats(0.02, 0.4)),
        wheel_radius=draw(st.floats(0.02, 0.15)),
        attach=attach,
    )


@st.composite
def scenes(draw):
    f = draw(formations())
    n = f.n_robots
    pose = jnp.array([draw(st.floats(-5, 5)), draw(st.floats(-5, 5)), draw(angles)])
    beta_f = jnp.array([draw(junction) for _ in range(n)])
    twist = jnp.array([draw(rate), draw(rate), draw(rate)])
    return f, pose, beta_f, twist


def _rot(t):
    return jnp.array([[jnp.cos(t), -jnp.sin(t)], [jnp.sin(t), jnp.cos(t)]])


@given(scenes(), st.floats(-3.1, 3.1), st.floats(-10, 10), st.floats(-10, 10))
def test_wheel_rates_invariant_under_world_rotation_and_translation(scene, theta, dx, dy):
    f, pose, beta_f, twist = scene
    w, bd = ik(f, pose, beta_f, twist)
    rot = _rot(theta)
    pose2 = jnp.concatenate([rot @ pose[:2] + jnp.array([dx, dy]), pose[2:] + theta])
    twist2 = jnp.concatenate([rot @ twist[:2], twist[2:]])
    w2, bd2 = ik(f, pose2, beta_f, twist2)
    np.testing.assert_allclose(w2, w, atol=1e-9 * (1 + np.max(np.abs(w))))
    np.testing.assert_allclose(bd2, bd, atol=1e-9 * (1 + np.max(np.abs(bd))))


@given(scenes())
def test_fk_of_ik_is_identity_and_wheels_do_not_slip(scene):
    f, pose, beta_f, twist = scene
    w, bd = ik(f, pose, beta_f, twist)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(bd))
    np.testing.assert_allclose(slip(f, pose, beta_f, twist, bd, w), 0.0, atol=1e-10)
    tw, bd2, res = fk(f, pose, beta_f, w)
    np.testing.assert_allclose(tw, twist, atol=1e-9)
    np.testing.assert_allclose(bd2, bd, atol=1e-8 * (1 + np.max(np.abs(bd))))
    assert 0 <= res < 1e-9


@jax.jit
def _hitch_motion(f, pose, beta_f, twist, beta_f_dot):
    """Hitch points H (n, 2) and their velocities along (twist, β̇_f), by JVP (jitted: one compile per n)."""

    def hitches(pose, beta_f, alpha):
        # hitch H_i = axle centre A_i + l3 · heading, with A_i the midpoint of the two contact points
        p = jb.dh.contact_points(f, pose, beta_f, alpha, jnp.zeros_like(alpha))[..., :2]
        heading = pose[2] + beta_f
        return p.mean(1) + f.hitch_offset * jnp.stack([jnp.cos(heading), jnp.sin(heading)], -1)

    alpha = jnp.zeros((f.n_robots, 2))
    return jax.jvp(hitches, (pose, beta_f, alpha), (twist, beta_f_dot, jnp.zeros_like(alpha)))


@given(scenes())
def test_rigidity_hitch_distances_stay_constant(scene):
    """d/dt |H_i − H_k|² = 0 along the motion the IK commands (robots' hitches move with the beam)."""
    f, pose, beta_f, twist = scene
    _, bd = ik(f, pose, beta_f, twist)
    h, hdot = _hitch_motion(f, pose, beta_f, twist, bd)
    d = h[:, None, :] - h[None, :, :]
    ddot = hdot[:, None, :] - hdot[None, :, :]
    np.testing.assert_allclose(jnp.sum(d * ddot, -1), 0.0, atol=1e-9)


@given(st.lists(formations(n=3), min_size=2, max_size=4), scenes())
def test_vmap_over_formations_equals_loop(fs, scene):
    _, pose, _, twist = scene
    beta_f = jnp.array([0.1, -0.2, 0.3])
    batch = jb.stack(fs)
    wb, bdb = batched_ik(batch, pose, beta_f, twist)
    for i, f in enumerate(fs):
        w, bd = ik(f, pose, beta_f, twist)
        np.testing.assert_allclose(wb[i], w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bdb[i], bd, rtol=1e-12, atol=1e-12)


@given(scenes())
def test_float32_results_close_to_float64_and_finite(scene):
    f, pose, beta_f, twist = scene
    f32 = jax.tree.map(lambda x: x.astype(jnp.float32), f)
    w64, bd64 = ik(f, pose, beta_f, twist)
    w32, bd32 = ik(f32, pose.astype(jnp.float32), beta_f.astype(jnp.float32), twist.astype(jnp.float32))
    assert w32.dtype == jnp.float32 and np.all(np.isfinite(w32)) and np.all(np.isfinite(bd32))
    scale = 1 + float(jnp.max(jnp.abs(w64)))
    np.testing.assert_allclose(w32, w64, atol=2e-4 * scale)
    np.testing.assert_allclose(bd32, bd64, atol=2e-4 * (1 + float(jnp.max(jnp.abs(bd64)))))
    tw32, _, res32 = fk(f32, pose.astype(jnp.float32), beta_f.astype(jnp.float32), w32)
    assert np.all(np.isfinite(tw32)) and np.isfinite(res32)
    np.testing.assert_allclose(tw32, twist, atol=2e-4 * scale)
