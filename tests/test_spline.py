"""The C2 speed spline on any breaks: every matrix against SciPy's BSpline (the independent reference), NumPy and
JAX alike, batch-invariant, and the exact profile it becomes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from jaxbeam import _spline

SPANS = 15


@pytest.fixture(scope="module")
def breaks():
    """Strongly non-uniform breaks: spans from ~0.002 to ~0.2 of [0, 1]."""
    inner = np.sort(np.random.default_rng(1).uniform(0, 1, SPANS - 1) ** 3)
    return np.concatenate([[0.0], inner, [1.0]])


def _reference(breaks):
    """SciPy's B-splines on the same clamped knots: every function (columns), boundary ones included."""
    return BSpline(_spline.knots(breaks), np.eye(breaks.size + 2), _spline.DEGREE)


def test_basis_matrices_equal_scipy_on_nonuniform_breaks(breaks):
    tau = np.sort(np.concatenate([np.random.default_rng(2).uniform(0, 1, 60), breaks]))  # the breaks themselves too
    basis = _spline.basis_at(breaks, tau)
    ref = _reference(breaks)
    free = slice(_spline.DEGREE, -_spline.DEGREE)
    expected = {
        "B0": ref(tau),
        "B1": ref.derivative(1)(tau),
        "B2": ref.derivative(2)(tau),
        "S": ref.antiderivative()(tau),
    }
    for name, value in expected.items():
        np.testing.assert_allclose(getattr(basis, name), value[:, free], rtol=1e-10, atol=1e-10 * np.abs(value).max())
    np.testing.assert_allclose(basis.w, ref.antiderivative()(1.0)[free], rtol=1e-13)
    np.testing.assert_allclose(_spline.free_integrals(breaks), basis.w, rtol=1e-13)
    assert basis.spans == SPANS and basis.n_free == SPANS - 3


def test_uniform_breaks_reproduce_the_uniform_spline():
    basis = _spline.basis(12, 3)
    tau = _spline.span_points(12, 3)
    np.testing.assert_array_equal(basis.tau, tau)
    np.testing.assert_allclose(basis.B0, _spline.values(12, tau)[:, 3:-3], atol=1e-14)  # the motions' spline
    np.testing.assert_allclose(
        _spline.greville(12), np.convolve(_spline.knots(12)[1:-1], np.ones(3) / 3, "valid")[3:-3]
    )


@pytest.mark.parametrize("spans, degree", [(1, 1), (3, 2), (12, 3), (7, 5)])
def test_uniform_basis_values_equal_scipy(spans, degree):
    tau = np.concatenate([np.random.default_rng(3).uniform(0, 1, 50), np.linspace(0, 1, spans + 1)])  # ends too
    t = np.concatenate([[0.0] * degree, np.linspace(0.0, 1.0, spans + 1), [1.0] * degree])
    expected = BSpline.design_matrix(tau, t, degree).toarray()
    np.testing.assert_allclose(_spline.values(spans, tau, degree), expected, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match=r"tau must be points \(P,\) in \[0, 1\]"):
        _spline.values(spans, np.array([0.5, 1.2]), degree)


def test_coarser_grids_are_bitwise_points_of_finer_ones(breaks):
    assert np.isin(_spline.span_points(breaks, 2), _spline.span_points(breaks, 10)).all()
    assert np.isin(_spline.span_points(breaks, 1), _spline.span_points(breaks, 3)).all()


def test_local_basis_equals_the_dense_one_traced_and_batched(breaks):
    """The span-local JAX basis (built from traced breaks) at the same points as the NumPy one, alone, under jit
    and vmap; a row of a batch equals the formation alone bit for bit."""
    c = jnp.asarray(np.random.default_rng(3).uniform(0.2, 1.0, SPANS - 3))
    dense = _spline.basis_at(breaks, _spline.span_points(breaks, 7)[:-1])
    local = jax.jit(lambda b: _spline.local_basis(b, 7))(jnp.asarray(breaks))
    for got, name in zip(local.evaluate(c), ("S", "B0", "B1", "B2"), strict=True):
        ref = getattr(dense, name) @ np.asarray(c)
        np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())
    np.testing.assert_allclose(local.w, dense.w, rtol=1e-13)
    other = np.concatenate([[0.0], np.sort(np.random.default_rng(4).uniform(0, 1, SPANS - 1)), [1.0]])
    batch = jax.jit(jax.vmap(lambda b: _spline.local_basis(b, 7)))(jnp.asarray(np.stack([breaks, other])))
    for one, many in zip(local, batch, strict=True):
        np.testing.assert_array_equal(one, many[0])


def test_local_basis_selects_points(breaks):
    local = _spline.local_basis(breaks, 5)
    index = jnp.asarray(np.random.default_rng(5).integers(0, 5, (SPANS, 2)))
    picked = local.select(index)
    c = jnp.asarray(np.random.default_rng(6).uniform(0.2, 1.0, SPANS - 3))
    whole = [x.reshape(SPANS, 5) for x in local.evaluate(c)]
    for got, full in zip(picked.evaluate(c), whole, strict=True):
        np.testing.assert_allclose(got.reshape(SPANS, 2), jnp.take_along_axis(full, index, 1), rtol=1e-14, atol=1e-14)


def test_profile_is_the_exact_antiderivative(breaks):
    c = np.random.default_rng(7).uniform(0.2, 1.0, SPANS - 3)
    duration = 2.5
    profile = _spline.to_profile(breaks, c, duration)
    spline = BSpline(_spline.knots(breaks), np.concatenate([[0.0] * 3, c, [0.0] * 3]), 3)
    t = np.linspace(0.0, duration, 77)
    s, v, a = (np.asarray(x) for x in profile.at(jnp.asarray(t)))
    np.testing.assert_allclose(s, duration * spline.antiderivative()(t / duration), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(v, spline(t / duration), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a, spline.derivative()(t / duration) / duration, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(profile.knots, breaks * duration)
    batched = _spline.to_profile(np.stack([breaks, breaks]), np.stack([c, 2 * c]), np.array([duration, duration]))
    np.testing.assert_allclose(batched.coeffs[1], 2 * np.asarray(profile.coeffs), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(
    "bad",
    [
        5,
        [0.0, 0.5, 1.0],
        [0.0, 0.2, 0.1, 0.4, 0.6, 0.8, 0.9, 1.0],
        [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0],
        [0.0, 0.2, np.nan, 0.4, 0.6, 0.8, 0.9, 1.0],
        [0.0, 0.2, 0.3, 0.4, 0.6, 0.8, 0.9, np.inf],
        [[0, 1]],
    ],
)
def test_invalid_breaks_are_named(bad):
    with pytest.raises(ValueError, match="spans|breaks"):
        _spline.as_breaks(bad)
