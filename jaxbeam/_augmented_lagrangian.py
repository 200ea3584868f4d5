"""The augmented Lagrangian both free-motion optimisers run with optax (fixed-time tracking, the corridor
manoeuvre): minimise f(x) subject to c(x) ≤ 0 by ``outer`` multiplier updates, each after ``inner`` steps of an
optax optimiser on f + Σ (max(0, λ + ρc)² − λ²) / 2ρ, with ρ growing after each update. Counts may be traced
(one compilation whatever the options)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def minimise(parts, x0, outer, inner, opt, *, growth: float, rho_max: float, step_scale=1.0):
    """x after the augmented-Lagrangian iterations from ``x0``.

    Args:
        parts: ``x -> (objective (), constraints (m,))``, feasible where every constraint is ≤ 0.
        x0: the start. outer, inner: multiplier updates and optimiser steps between them (traced ints allowed).
        opt: an optax ``GradientTransformation`` (restarted after each multiplier update).
        growth, rho_max: ρ (from 10) is multiplied by ``growth`` after each update, up to ``rho_max``.
        step_scale: multiplies each update (per variable: variables on different scales).
    """

    def augmented(x, lam, rho):
        obj, cons = parts(x)
        return obj + jnp.sum(jnp.maximum(0.0, lam + rho * cons) ** 2 - lam**2) / (2 * rho)

    grad = jax.grad(augmented)

    def outer_step(_, state):
        x, lam, rho = state

        def inner_step(_, inner_state):
            x, opt_state = inner_state
            updates, opt_state = opt.update(grad(x, lam, rho), opt_state, x)
            return x + updates * step_scale, opt_state

        x, _ = jax.lax.fori_loop(0, inner, inner_step, (x, opt.init(x)))
        _, cons = parts(x)
        return x, jnp.maximum(0.0, lam + rho * cons), jnp.minimum(rho * growth, rho_max)

    lam0 = jnp.zeros_like(parts(x0)[1])
    x, _, _ = jax.lax.fori_loop(0, outer, outer_step, (x0, lam0, jnp.asarray(10.0, x0.dtype)))
    return x
