"""IPOPT on JAX rows: the answer of a small NLP with a known solution, and one compilation for every solve of the
same row function whatever its data (the data are arguments, not constants baked into the program)."""

import jax.numpy as jnp
import numpy as np

from jaxbeam import _casadi_jax


def _rows(x, target, cap):
    """min |x − target|² subject to x0 + x1 ≤ cap: the objective, then the one row."""
    return jnp.stack([jnp.sum((x - target) ** 2), x[0] + x[1]])


def _projection(target, cap):
    """The solution: the target itself when it is feasible, else its projection onto x0 + x1 = cap."""
    excess = max(0.0, target.sum() - cap)
    return target - excess / 2


def test_solves_with_new_data_on_one_compilation():
    for target, cap in ((np.array([2.0, 1.0]), 1.0), (np.array([0.5, -3.0]), 4.0), (np.array([3.0, 3.0]), -2.0)):
        x, status, iterations = _casadi_jax.ipopt(
            "projection", _rows, np.zeros(2), [-np.inf], [cap], args=(jnp.asarray(target), jnp.asarray(cap)),
            options={"tol": 1e-10},
        )  # fmt: skip
        assert status == "Solve_Succeeded" and iterations > 0
        np.testing.assert_allclose(x, _projection(target, cap), atol=1e-6)
    jacobian, values = _casadi_jax.programs(_rows)
    assert jacobian._cache_size() == 1 and values._cache_size() == 1  # three solves, one program each


def test_batched_programs_equal_the_programs_row_by_row():
    """``batched=True`` maps over x and the first argument's leaves, sharing the others (the optax manoeuvre's
    untangling evaluates a batch of formations this way)."""
    xs, targets, cap = np.array([[0.3, -1.0], [2.0, 0.5]]), np.array([[2.0, 1.0], [0.5, -3.0]]), jnp.asarray(1.5)
    jacobian, values = _casadi_jax.programs(_rows, batched=True)
    j_batch, v_batch = jacobian(jnp.asarray(xs), (jnp.asarray(targets), cap))
    one_jacobian, one_values = _casadi_jax.programs(_rows)
    for b in range(2):
        j, v = one_jacobian(jnp.asarray(xs[b]), args=(jnp.asarray(targets[b]), cap))
        np.testing.assert_allclose(j_batch[b], j, rtol=1e-15)
        np.testing.assert_allclose(v_batch[b], v, rtol=1e-15)
        np.testing.assert_allclose(values(jnp.asarray(xs), (jnp.asarray(targets), cap))[b], v, rtol=1e-15)
    np.testing.assert_allclose(j_batch[1], [[2 * (2.0 - 0.5), 2 * (0.5 + 3.0)], [1.0, 1.0]])  # 2(x - target), then 1s
