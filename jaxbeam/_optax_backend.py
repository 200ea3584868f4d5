"""optax backend of :func:`jaxbeam.optimize.time_optimal`: an exact time-scaling penalty minimised with Adam.

Any speed shape c ≥ 0 becomes feasible when slowed by k(c) = max over the limit rows of
(|rate|/max_rate, (|accel|/max_accel)^½, (|jerk|/max_jerk)^⅓), since rates scale with 1/k, accelerations with
1/k² and jerks with 1/k³. So the time-optimal problem is the unconstrained, scale-invariant

    minimise  T(c)·k(c),   T(c) = L/(w·c),

whose limits enter as a penalty that is exact (no tuning weight): the max is smoothed by a log-sum-exp whose
temperature anneals towards 0, and its softmax weights converge to the active limits' multipliers. Adam runs
in one ``lax.scan``, jit-compiled once and ``vmap``-ed over a batch of formations (each with its own path table).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam.optimize import constraint_rows


def log_scaled_duration(c, table, basis, limits, length, temperature):
    """log(T(c)·k_τ(c)) with the smoothed max k_τ (≥ the exact k; equal as τ → 0)."""
    duration = length / (jnp.asarray(basis.w) @ c)
    rows = (constraint_rows(c, duration, table, basis, limits) + 1.0).reshape(-1, 2)[:, 0]
    kinds = rows.reshape(3 if limits.max_jerk is not None else 2, -1)
    logs = jnp.concatenate([0.5 * jnp.log(kinds[i] ** 2 + 1e-30) / (i + 1) for i in range(kinds.shape[0])])
    return jnp.log(duration) + temperature * jax.nn.logsumexp(logs / temperature)


@partial(jax.jit, static_argnames=("basis", "limits", "steps"))
def _solve_one(table, c0, length, lr, t_start, t_end, *, basis, limits, steps):
    c0 = c0 / jnp.mean(c0)  # the objective is scale-invariant: work at unit mean speed
    temps = jnp.geomspace(t_start, t_end, steps)
    grad = jax.grad(log_scaled_duration)
    opt = optax.adam(optax.cosine_decay_schedule(lr, steps, alpha=0.05))

    def step(state, temperature):
        c, opt_state = state
        updates, opt_state = opt.update(grad(c, table, basis, limits, length, temperature), opt_state, c)
        c = optax.projections.projection_non_negative(optax.apply_updates(c, updates))
        return (c / jnp.mean(c), opt_state), None

    (c, _), _ = jax.lax.scan(step, (c0, opt.init(c0)), temps)
    value = log_scaled_duration(c, table, basis, limits, length, t_end)
    return c, length / (jnp.asarray(basis.w) @ c), value


def solve(table, basis, length, limits, guesses, batched, options):
    steps = int(options.get("steps", 3000))
    lr, t_start, t_end = (
        float(options.get("lr", 0.01)),
        float(options.get("t_start", 0.05)),
        float(options.get("t_end", 2e-4)),
    )
    c0 = jnp.asarray(np.stack([g[0] for g in guesses]))
    run = partial(_solve_one, basis=basis, limits=limits, steps=steps)
    args = (length, lr, t_start, t_end)
    if not batched:  # one formation runs as a batch of one: the same compiled code as any batch
        table = jax.tree.map(lambda x: x[None], table)
    c, duration, value = jax.vmap(run, in_axes=(0, 0, None, None, None, None))(table, c0, *args)
    if not batched:
        c, duration, value = c[0], duration[0], value[0]
    c, duration, value = (np.asarray(x) for x in (c, duration, value))
    ok = np.atleast_1d(np.isfinite(value) & np.all(np.isfinite(np.atleast_2d(c)), axis=-1))
    status = tuple("converged" if o else "failed" for o in ok)
    message = tuple(
        f"Adam finished {steps} steps on the time-scaling penalty" if o else "the optax solve produced NaN/inf"
        for o in ok
    )
    if batched:
        return c, duration, None, steps, status, message
    return c, float(duration), None, steps, status[0], message[0]
