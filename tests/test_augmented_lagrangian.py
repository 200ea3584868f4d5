"""The augmented Lagrangian of the free-motion optimisers: the one-loop form equals the textbook loops written out
here (outer multiplier updates after inner optax steps on the augmented objective), and it reaches the KKT
point of a small convex problem."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbeam._augmented_lagrangian import minimise


def _parts(x):
    """min (x0 − 2)² + (x1 − 1)² subject to x0 + x1 ≤ 1 and x0 ≥ 0.2 (the optimum: (1, 0), the first active)."""
    return (x[0] - 2.0) ** 2 + (x[1] - 1.0) ** 2, jnp.stack([x[0] + x[1] - 1.0, 0.2 - x[0]])


def _textbook(parts, x0, outer, inner, opt, growth, rho_max, step_scale):
    def augmented(x, lam, rho):
        obj, cons = parts(x)
        return obj + jnp.sum(jnp.maximum(0.0, lam + rho * cons) ** 2 - lam**2) / (2 * rho)

    x, lam, rho = x0, jnp.zeros(2), 10.0
    for _ in range(outer):
        state = opt.init(x)
        for _ in range(inner):
            updates, state = opt.update(jax.grad(augmented)(x, lam, rho), state, x)
            x = x + updates * step_scale
        lam, rho = jnp.maximum(0.0, lam + rho * parts(x)[1]), min(rho * growth, rho_max)
    return x


def test_one_loop_equals_the_textbook_loops_and_reaches_the_kkt_point():
    x0, scale = jnp.array([0.0, 0.0]), jnp.array([1.0, 0.5])
    opt = optax.adam(0.05)
    run = jax.jit(
        lambda x, outer, inner: minimise(_parts, x, outer, inner, opt, growth=3.0, rho_max=100.0, step_scale=scale)
    )
    for outer, inner in ((1, 5), (3, 7)):
        expected = _textbook(_parts, x0, outer, inner, opt, 3.0, 100.0, scale)
        np.testing.assert_allclose(run(x0, outer, inner), expected, rtol=1e-12, atol=1e-14)
    x = run(x0, 12, 300)  # counts are traced: the same program
    assert run._cache_size() == 1
    np.testing.assert_allclose(x, [1.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(run(x0, 0, 300), x0)  # no outer iteration: the start
