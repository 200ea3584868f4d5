"""The autodiff no-slip matrix against an independent sympy derivation and the corrected eqs 21–24."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import jaxbeam as jb
from tests.helpers import random_formation


@pytest.fixture(scope="module")
def sympy_constraint_matrix():
    """Eqs 1–20 derived symbolically from the DH matrices as printed (with eq 12 read as T_A2-C2)."""
    x, y, phi, b1, b2 = sp.symbols("x y phi b1 b2")
    alphas = sp.symbols("a11 a21 a12 a22")
    frozen = sp.symbols("f11 f21 f12 f22")  # wheel angle inside rho, held fixed (material point)
    l, l1, l3, r = sp.symbols("l l1 l3 r", positive=True)
    q = [x, y, phi, b1, b2, *alphas]

    def rz(t, px, py, pz):
        return sp.Matrix([[sp.cos(t), -sp.sin(t), 0, px], [sp.sin(t), sp.cos(t), 0, py], [0, 0, 1, pz], [0, 0, 0, 1]])

    def wheel(a, lat):
        return sp.Matrix([[sp.sin(a), sp.cos(a), 0, 0], [0, 0, 1, lat], [sp.cos(a), -sp.sin(a), 0, 0], [0, 0, 0, 1]])

    t0f = rz(phi, x, y, r)
    tha = sp.Matrix([[1, 0, 0, -l3], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    rows = []
    for robot, (beta, side) in enumerate(((b1, l / 2), (b2, -l / 2))):
        for wheel_idx, lat in enumerate((-l1, l1)):
            k = 2 * robot + wheel_idx
            chain = t0f * rz(beta, side, 0, 0) * tha * wheel(alphas[k], lat)
            rho = sp.Matrix([-r * sp.cos(frozen[k]), r * sp.sin(frozen[k]), 0, 1])
            p = chain * rho
            rows.append(p[0, 0])
            rows.append(p[1, 0])
    jac = sp.Matrix(rows).jacobian(q)
    jac = jac.subs(dict(zip(frozen, alphas, strict=True)))
    return sp.lambdify((l, l1, l3, r, *q), jac, "numpy")


def test_autodiff_matrix_equals_sympy(sympy_constraint_matrix):
    rng = np.random.default_rng(1)
    for _ in range(10):
        f = random_formation(rng)
        q = rng.uniform(-3, 3, 9)
        got = np.asarray(jb.constraint_matrix(f, jnp.asarray(q)))
        args = [float(f.beam_length), float(f.half_track), float(f.hitch_offset), float(f.wheel_radius), *q]
        np.testing.assert_allclose(got, np.asarray(sympy_constraint_matrix(*args), float), atol=1e-10)


def test_matrix_equals_corrected_eqs_21_to_24_and_printed_ones_only_at_unit_length():
    rng = np.random.default_rng(2)
    f = jb.Formation(beam_length=1.6, half_track=0.09, hitch_offset=0.1, wheel_radius=0.05)
    pose, beta_f = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 2)
    qdot = rng.uniform(-1, 1, 9)
    a = jb.constraint_matrix(f, jnp.concatenate([jnp.asarray(pose), jnp.asarray(beta_f), jnp.zeros(4)]))
    ours = np.asarray(a @ qdot)
    args = (f, pose, beta_f, qdot[:3], qdot[3:5], qdot[5:].reshape(2, 2))
    np.testing.assert_allclose(np.asarray(jb.paper.no_slip_rows(*args)).ravel(), ours, atol=1e-12)
    printed = np.asarray(jb.paper.no_slip_rows(*args, as_printed=True)).ravel()
    assert np.max(np.abs(printed - ours)) > 1e-3  # "1/2" is wrong for l != 1
    f1 = jb.Formation(beam_length=1.0)
    a1 = jb.constraint_matrix(f1, jnp.concatenate([jnp.asarray(pose), jnp.asarray(beta_f), jnp.zeros(4)]))
    np.testing.assert_allclose(
        np.asarray(jb.paper.no_slip_rows(f1, *args[1:], as_printed=True)).ravel(), np.asarray(a1 @ qdot), atol=1e-12
    )


@pytest.mark.parametrize("n", [2, 3, 5])
def test_matrix_rank_leaves_the_three_beam_degrees_of_freedom(n):
    rng = np.random.default_rng(n)
    f = random_formation(rng, n=n, paper_attach=False)
    q = jnp.asarray(rng.uniform(-1, 1, 3 + 3 * n))
    a = np.asarray(jb.constraint_matrix(f, q))
    assert a.shape == (4 * n, 3 + 3 * n)
    assert np.linalg.matrix_rank(a, tol=1e-9) == 3 * n


def test_slip_velocity_independent_of_wheel_angle():
    f = jb.Formation()
    rng = np.random.default_rng(3)
    pose, bf, tw, bd, w = (jnp.asarray(rng.uniform(-1, 1, s)) for s in ((3,), (2,), (3,), (2,), (2, 2)))
    v0 = jb.slip_velocities(f, pose, bf, tw, bd, w)
    v1 = jb.slip_velocities(f, pose, bf, tw, bd, w, wheel_angles=jnp.asarray(rng.uniform(-3, 3, (2, 2))))
    np.testing.assert_allclose(v0, v1, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3])
def test_contact_columns_equal_the_constraint_matrix_one_state_and_a_batch_of_poses(n):
    """The columns by one JVP per coordinate equal jacfwd's A(q), alone and under vmap over poses (where the
    chain's cos/sin are materialised, jaxbeam.dh.chain_cos_sin)."""
    rng = np.random.default_rng(10 + n)
    f = random_formation(rng, n=n, paper_attach=False)
    poses, betas = jnp.asarray(rng.uniform(-3, 3, (5, 3))), jnp.asarray(rng.uniform(-2, 2, (5, n)))

    def as_matrix(columns):
        """(4n, 3 + 3n) laid out like constraint_matrix: rows (robot, wheel, xy), columns (pose, β (n), α (2n))."""
        a = np.zeros((n, 2, 2, 3 + 3 * n))
        for k, col in enumerate(columns.pose):
            a[..., k] = np.stack(col, -1)
        for i in range(n):
            a[i, :, :, 3 + i] = np.stack(columns.junction, -1)[i]
            for j in range(2):
                a[i, j, :, 3 + n + 2 * i + j] = np.stack(columns.wheel, -1)[i, j]
        return a.reshape(4 * n, 3 + 3 * n)

    batched = jax.jit(jax.vmap(jb.constraints.contact_columns, (None, 0, 0)))(f, poses, betas)
    for b in range(5):
        q = jnp.concatenate([poses[b], betas[b], jnp.zeros(2 * n)])
        expected = np.asarray(jb.constraint_matrix(f, q))
        one = jb.constraints.contact_columns(f, poses[b], betas[b])
        np.testing.assert_allclose(as_matrix(one), expected, atol=1e-12)
        np.testing.assert_allclose(as_matrix(jax.tree.map(lambda x, b=b: x[b], batched)), expected, atol=1e-12)
