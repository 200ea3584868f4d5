"""The augmented Lagrangian both free-motion optimisers run with optax (fixed-time tracking, the corridor
manoeuvre): minimise f(x) subject to c(x) ≤ 0 by ``outer`` multiplier updates, each after ``inner`` steps of an
optax optimiser on f + Σ (max(0, λ + ρc)² − λ²) / 2ρ, with ρ growing after each update. Counts may be traced
(one compilation whatever the options)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def minimise(parts, x0, outer, inner, opt, *, growth: float, rho_max: float, step_scale=1.0):
    """x after the augmented-Lagrangian iterations from ``x0``.

    One loop of ``outer · inner`` steps, each one evaluation of ``parts`` and one pull-back: the constraints
    that give a multiplier update (after every ``inner`` steps) are those of the step's own evaluation, and the
    step's gradient f' + Σ max(0, λ + ρc)·c' is the pull-back of (1, max(0, λ + ρc)) with the updated
    multipliers. So the compiled program holds the objective once forwards and once backwards (a gradient and a
    separate evaluation for the update would hold it twice forwards).

    Args:
        parts: ``x -> (objective (), constraints (m,))``, feasible where every constraint is ≤ 0.
        x0: the start. outer, inner: multiplier updates and optimiser steps between them (traced ints allowed).
        opt: an optax ``GradientTransformation`` (restarted after each multiplier update).
        growth, rho_max: ρ (from 10) is multiplied by ``growth`` after each update, up to ``rho_max``.
        step_scale: multiplies each update (per variable: variables on different scales).
    """
    cons_shape = jax.eval_shape(parts, x0)[1]

    def step(k, state):
        x, lam, rho, opt_state = state
        (obj, cons), pull = jax.vjp(parts, x)
        update = (k > 0) & (k % jnp.maximum(inner, 1) == 0)  # after every `inner` steps, at this step's x
        lam = jnp.where(update, jnp.maximum(0.0, lam + rho * cons), lam)
        rho = jnp.where(update, jnp.minimum(rho * growth, rho_max), rho)
        opt_state = jax.tree.map(lambda fresh, s: jnp.where(update, fresh, s), opt.init(x), opt_state)
        (gradient,) = pull((jnp.ones_like(obj), jnp.maximum(0.0, lam + rho * cons)))
        updates, opt_state = opt.update(gradient, opt_state, x)
        return x + updates * step_scale, lam, rho, opt_state

    state = (x0, jnp.zeros(cons_shape.shape, cons_shape.dtype), jnp.asarray(10.0, x0.dtype), opt.init(x0))
    return jax.lax.fori_loop(0, outer * inner, step, state)[0]
