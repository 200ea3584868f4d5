"""jaxbeam._piecewise: the piece index by comparison with every knot and by binary search, the evaluation on
either side of the switch between them, and concrete evaluation on the host against the traced one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbeam._piecewise import COMPARE_ALL_MAX, _evaluate, evaluate, padded, piece_index


def _reference_index(knots, t):
    """NumPy's: the last knot ≤ t, clamped to the first piece and to the last piece that starts before the end."""
    k = np.searchsorted(knots, t, side="right") - 1
    last = max(int(np.sum(knots[:-1] < knots[-1])) - 1, 0)
    return np.clip(k, 0, last)


@pytest.mark.parametrize("pieces", [5, 8, 200])
def test_piece_index_is_the_same_by_comparison_and_by_binary_search(pieces):
    """Few times or few knots compare with every knot, many times against many knots search: the index is
    NumPy's either way, at the knots themselves, outside the range and on the zero-length padded pieces."""
    rng = np.random.default_rng(pieces)
    knots = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 1.0, pieces))])
    padded_knots = np.asarray(padded(knots, np.zeros((pieces, 2)))[0])
    for k in (knots, padded_knots):
        inside = np.sort(rng.uniform(-0.5, k[-1] + 0.5, 3000))
        times = np.concatenate([inside, k, [k[-1]] * 3])  # every knot, and the end again
        # below the switch (compared with every knot): some knots, the end, points inside and outside the range
        few = np.concatenate([k[:: max(1, k.size // 16)], [k[-1], -0.5, k[-1] + 0.5], inside[:: inside.size // 16]])
        assert few.size * k.size <= COMPARE_ALL_MAX < times.size * k.size
        grid = times[: times.size // 2 * 2].reshape(2, -1)  # any shape of times
        for t in (few, times, grid):
            np.testing.assert_array_equal(piece_index(jnp.asarray(k), jnp.asarray(t)), _reference_index(k, t))


def test_evaluation_on_either_side_of_the_switch_is_the_same():
    """A profile sampled at few times (compared with every knot) and at many (searched) gives the same values."""
    rng = np.random.default_rng(3)
    knots = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 1.0, 300))])
    coeffs = rng.normal(size=(300, 5))
    t = np.sort(rng.uniform(0.0, knots[-1], 2000))
    many = evaluate(jnp.asarray(knots), jnp.asarray(coeffs), jnp.asarray(t), 3)
    assert t.size * knots.size > COMPARE_ALL_MAX >= 20 * knots.size
    for i in range(0, t.size, 100):
        few = evaluate(jnp.asarray(knots), jnp.asarray(coeffs), jnp.asarray(t[i : i + 20]), 3)
        for a, b in zip(few, many, strict=True):
            np.testing.assert_array_equal(a, b[i : i + 20])


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_concrete_evaluation_on_the_host_equals_the_traced_one(dtype):
    """Concrete knots, coefficients and times are evaluated in NumPy (no program compiled per shape): the values
    are the traced evaluation's, in its dtype, as JAX arrays, on padded pieces and outside the range too; float64
    times with float32 knots promote as in JAX."""
    rng = np.random.default_rng(5)
    knots = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 1.0, 11))])
    coeffs = rng.normal(size=(11, 5, 2))
    knots, coeffs = padded(knots, coeffs)  # 16 pieces, 5 of them zero-length
    knots, coeffs = jnp.asarray(knots, dtype), jnp.asarray(coeffs, dtype)
    t = np.concatenate([[-1.0], np.sort(rng.uniform(0.0, float(knots[-1]), 40)), np.asarray(knots), [99.0]])
    t = t.astype(dtype)
    programs = _evaluate._cache_size()
    host = evaluate(knots, coeffs, t, 3)
    assert _evaluate._cache_size() == programs  # on the host: nothing compiled
    traced = jax.jit(lambda k, c, t: evaluate(k, c, t, 3))(knots, coeffs, jnp.asarray(t))
    for a, b in zip(host, traced, strict=True):
        assert isinstance(a, jax.Array) and a.dtype == dtype and a.shape == (t.size, 2)
        scale = float(jnp.max(jnp.abs(b))) + 1.0
        np.testing.assert_allclose(a, b, rtol=0, atol=scale * 8 * float(jnp.finfo(dtype).eps))
    assert float(jnp.max(jnp.abs(host[1][0]))) == 0.0 and float(jnp.max(jnp.abs(host[3][-1]))) == 0.0  # at rest
    assert evaluate(knots, coeffs, t.astype(np.float64), 1)[0].dtype == jnp.float64  # JAX's promotion (x64 on)
    listed = jax.jit(lambda x: evaluate(knots, coeffs, [x, t[5]], 1))(t[3])  # a tracer in a list: traced
    np.testing.assert_allclose(listed[1], host[1][np.array([3, 5])], rtol=0, atol=8 * float(jnp.finfo(dtype).eps))
