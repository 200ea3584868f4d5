"""Shared strategies and jitted entry points (jitted once per process so tests do not recompile)."""

import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb

ik = jax.jit(jb.inverse_kinematics)
fk = jax.jit(jb.forward_kinematics)

_LOWERED = []  # one entry per program JAX lowers in this process (the persistent cache still lowers)


def _count_lowering(event, duration, **kwargs):
    if event.endswith("jaxpr_to_mlir_module_duration"):
        _LOWERED.append(event)


jax.monitoring.register_event_duration_secs_listener(_count_lowering)


def lowered_programs() -> int:
    """How many programs this process has lowered so far: a difference of two calls counts what ran between."""
    return len(_LOWERED)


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


def cut_profile(profile, piece, cuts):
    """The same s(t) with piece ``piece`` cut at its local times ``cuts`` (0 < u < 1): more pieces, each a
    polynomial in its own normalised time (s(u) = Σ c_j u^j on [a, b] is Σ_i v^i Σ_j c_j C(j, i) a^(j−i) h^i)."""
    knots, coeffs = np.asarray(profile.knots), np.asarray(profile.coeffs)
    bounds = np.concatenate([[0.0], cuts, [1.0]])
    degree = coeffs.shape[1] - 1
    binom = np.array([[math.comb(j, i) for i in range(degree + 1)] for j in range(degree + 1)], float)
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        power = a ** np.clip(np.subtract.outer(np.arange(degree + 1), np.arange(degree + 1)), 0, None)
        pieces.append((coeffs[piece] @ (binom * power)) * (b - a) ** np.arange(degree + 1))
    t0, t1 = knots[piece], knots[piece + 1]
    new_knots = np.concatenate([knots[: piece + 1], t0 + (t1 - t0) * np.asarray(cuts), knots[piece + 1 :]])
    new_coeffs = np.concatenate([coeffs[:piece], np.stack(pieces), coeffs[piece + 1 :]])
    return jb.Profile(jnp.asarray(new_knots), jnp.asarray(new_coeffs))
