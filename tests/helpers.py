"""Shared strategies and jitted entry points (jitted once per process so tests do not recompile)."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb

ik = jax.jit(jb.inverse_kinematics)
fk = jax.jit(jb.forward_kinematics)


def random_formation(rng, n=2, paper_attach=True):
    l = rng.uniform(0.5, 2.0)
    if paper_attach and n == 2:
        attach = None
    else:
        attach = np.sort(rng.uniform(-l / 2, l / 2, n))[::-1]
        attach[0], attach[-1] = l / 2, -l / 2
    return jb.Formation(
        beam_length=l,
        half_track=rng.uniform(0.05, 0.2),
        hitch_offset=rng.uniform(0.03, 0.3),
        wheel_radius=rng.uniform(0.02, 0.1),
        attach=attach,
    )


def random_state(rng, n=2):
    pose = jnp.asarray(rng.uniform(-2, 2, 3))
    beta_f = jnp.asarray(rng.uniform(-1.2, 1.2, n))
    twist = jnp.asarray(rng.uniform(-0.5, 0.5, 3))
    return pose, beta_f, twist
