"""The fixed-step integrators: the unrolled tableau step against each integrator's own step, and which tableaus
count as explicit Runge–Kutta ones."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxbeam import integrators
from jaxbeam.integrators import RK4, Euler, Heun


def _rates(t, y):
    """A nonlinear, time-dependent ODE on a pytree state (a vector and a matrix)."""
    u, m = y
    return (jnp.sin(t) * u - 0.3 * u**2 + m[:, 0], jnp.cos(3 * t) * m - u[:, None] * m**2)


@pytest.mark.parametrize("integrator", [Euler(), Heun(), RK4()], ids=lambda i: type(i).__name__)
def test_tableau_step_is_the_integrators_own_step(integrator):
    """Stage i of the unrolled tableau step is told its index; it evaluates at t + c_i·dt and must give the step of
    the integrator's hand-written ``step`` to round-off (a wrong weight or stage time is O(dt^2) off)."""
    tableau = integrators.explicit_tableau(integrator)
    t, dt = 0.7, 0.1
    y = (jnp.array([0.3, -1.2, 0.8]), jnp.array([[0.5, -0.1], [1.1, 0.2], [-0.4, 0.9]]))
    stage_times = []

    def stage(i, yi):
        stage_times.append(tableau[2][i])
        return _rates(t + tableau[2][i] * dt, yi)

    got = integrators.tableau_step(tableau, stage, y, dt, _rates(t, y))
    want = integrator.step(_rates, t, y, dt)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    assert stage_times == list(tableau[2][1:])  # each stage after the first, once, in order


def test_explicit_tableau_only_for_explicit_methods_starting_at_the_step():
    assert integrators.explicit_tableau(RK4()) == RK4.tableau
    assert integrators.explicit_tableau(Euler()) == (((0.0,),), (1.0,), (0.0,))

    @dataclasses.dataclass(frozen=True)
    class Custom:
        tableau: tuple

        def step(self, fn, t, y, dt):
            return y

    implicit_midpoint = (((0.5,),), (1.0,), (0.5,))
    late_start = (((0.0, 0.0), (1.0, 0.0)), (0.5, 0.5), (0.5, 1.0))
    ragged = (((0.0,), (1.0, 0.0)), (0.5, 0.5), (0.0, 1.0))
    for tableau in (implicit_midpoint, late_start, ragged):
        assert integrators.explicit_tableau(Custom(tableau)) is None, tableau
    assert integrators.explicit_tableau(object()) is None  # a step-only integrator runs by its step
