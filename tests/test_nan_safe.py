"""jax.grad exactly at the singular or degenerate configurations the model meets stays finite."""

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb


def _finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree))


@pytest.mark.parametrize("phi", [0.0, np.pi, -np.pi, 2 * np.pi, np.pi / 2])
@pytest.mark.parametrize("beta", [0.0, np.pi / 2])
def test_kinematics_gradients_at_multiples_of_pi_and_aligned_robots(phi, beta):
    pose, beta_f = jnp.array([0.0, 0.0, phi]), jnp.full(2, beta)  # robots exactly aligned with each other

    def loss(pose, beta_f, twist, l3):
        f = jb.Formation(hitch_offset=l3)
        w, bd = jb.inverse_kinematics(f, pose, beta_f, twist)
        tw, bd2, res = jb.forward_kinematics(f, pose, beta_f, w)
        return jnp.sum(w**2) + jnp.sum(bd) + jnp.sum(tw) + res + jnp.sum(bd2)

    for twist in (jnp.zeros(3), jnp.array([0.2, 0.0, 0.0])):  # at rest and straight ahead (residual exactly 0)
        assert _finite(jax.grad(loss, argnums=(0, 1, 2, 3))(pose, beta_f, twist, 0.1))


def test_rollout_gradients_on_straights_and_at_zero_speed():
    """One jitted reverse-mode gradient through the rollout and the emulator, from the geometry and a world
    translation: wheel rates on straight pieces (κ = 0) and wheel rates and accelerations at zero speed (t = 0), the
    emulator's drift exactly 0 and its FK residual exactly 0 at t = 0 (a norm and a sqrt at 0: a plain
    jnp.linalg.norm or jnp.sqrt there turns this red). Euler steps and a short course keep the program small; the
    singular places are the same for every integrator."""
    track = jb.make_track([jb.Straight(0.2), jb.Corner(0.3, 0.8, 0.2), jb.Straight(0.2)])  # kappa = 0 pieces
    prof = jb.speed_profile(track, 0.2, max_accel=0.2)

    @jax.jit
    @partial(jax.grad, argnums=(0, 1, 2))
    def loss(l3, l1, shift):
        f = jb.Formation(hitch_offset=l3, half_track=l1)
        traj = jb.simulate(f, track, prof, dt=0.2, integrator="euler")
        peak = jnp.max(jnp.abs(traj.wheel_rates)) + jnp.sum(traj.wheel_rates[0]) + jnp.sum(traj.wheel_accel[0])
        moved = dataclasses.replace(traj, pose=traj.pose.at[:, :2].add(shift))  # the drift is translation invariant
        emu = jb.emulate(f, moved, integrator="euler")
        return peak + emu.drift[0] + emu.residual[0]  # a sum is finite iff every term is

    assert _finite(loss(0.1, 0.09, jnp.zeros(2)))


def test_profile_and_track_gradients_at_rest_and_joins():
    track = jb.corner_track()
    prof = jb.speed_profile(track)
    for t in (0.0, float(prof.knots[1]), float(prof.duration)):
        assert _finite(jax.grad(lambda t: prof.at(t)[1])(t))
        assert _finite(jax.grad(jax.grad(lambda t: prof.at(t)[0]))(t))
    for s in (0.0, float(track.piece_starts[1]), float(track.length)):
        assert _finite(jax.grad(lambda s: jnp.sum(track.position(s)) + track.heading(s))(s))
