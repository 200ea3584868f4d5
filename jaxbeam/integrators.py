"""Fixed-step integrators, chosen by static configuration (hashable objects, not traced values).

Each has ``step(fn, t, y, dt, first=None) -> y_next`` for a pytree state ``y`` and ``fn(t, y) -> dy/dt`` of the
same structure (``first``: ``fn(t, y)`` when the caller has it already), and its ``order`` (global error
O(dt^order)). Stages at the same time get the same ``t`` object, so ``fn`` may share work between them.

Each also has its Butcher ``tableau`` (a, b, c): :func:`scanned_step` runs the same method as a ``lax.scan`` over
its stages, so that ``fn`` is compiled once per step instead of once per stage: what a step map that is
differentiated (``jax.jacfwd`` of the control plant) needs, where the unrolled stages cost 5× the compile time.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax
import jax.numpy as jnp

__all__ = ["RK4", "Euler", "Heun", "resolve", "scanned_step"]


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


@dataclasses.dataclass(frozen=True)
class Euler:
    """Explicit Euler, order 1."""

    order: int = 1
    tableau = (((0.0,),), (1.0,), (0.0,))

    def step(self, fn, t, y, dt, first=None):
        return _axpy(dt, fn(t, y) if first is None else first, y)


@dataclasses.dataclass(frozen=True)
class Heun:
    """Heun's method (explicit trapezoid), order 2."""

    order: int = 2
    tableau = (((0.0, 0.0), (1.0, 0.0)), (0.5, 0.5), (0.0, 1.0))

    def step(self, fn, t, y, dt, first=None):
        k1 = fn(t, y) if first is None else first
        k2 = fn(t + dt, _axpy(dt, k1, y))
        return jax.tree.map(lambda yi, a, b: yi + dt / 2 * (a + b), y, k1, k2)


@dataclasses.dataclass(frozen=True)
class RK4:
    """The classical 4-stage Runge–Kutta method, order 4 (the default)."""

    order: int = 4
    tableau = (
        ((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
        (1 / 6, 1 / 3, 1 / 3, 1 / 6),
        (0.0, 0.5, 0.5, 1.0),
    )

    def step(self, fn, t, y, dt, first=None):
        k1 = fn(t, y) if first is None else first
        mid = t + dt / 2
        k2 = fn(mid, _axpy(dt / 2, k1, y))
        k3 = fn(mid, _axpy(dt / 2, k2, y))
        k4 = fn(t + dt, _axpy(dt, k3, y))
        return jax.tree.map(lambda yi, a, b, c, d: yi + dt / 6 * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4)


def scanned_step(integrator, fn, t, y, dt, first=None):
    """One step of an explicit Runge–Kutta ``integrator`` (with a ``tableau``) for an array state ``y`` (d,), its
    stages in a ``lax.scan``: the same arithmetic as ``integrator.step`` up to round-off, with ``fn`` traced once
    (``first``: ``fn(t, y)`` when the caller has it; the scan then runs the remaining stages)."""
    a, b, c = (jnp.asarray(v, y.dtype) for v in integrator.tableau)

    def stage(k, i):
        return k.at[i].set(fn(t + c[i] * dt, y + dt * (a[i] @ k))), None

    k = jnp.zeros((b.shape[0],) + y.shape, y.dtype)
    if first is not None:
        k = k.at[0].set(first)
    k, _ = jax.lax.scan(stage, k, jnp.arange(0 if first is None else 1, b.shape[0]))
    return y + dt * (b @ k)


def step(integrator, fn, t, y, dt, first):
    """``integrator.step`` given the first stage ``first = fn(t, y)`` where the integrator takes it (a user's
    integrator with the plain ``step(fn, t, y, dt)`` recomputes it)."""
    if "first" in inspect.signature(integrator.step).parameters:
        return integrator.step(fn, t, y, dt, first=first)
    return integrator.step(fn, t, y, dt)


_BY_NAME = {"euler": Euler(), "heun": Heun(), "rk4": RK4()}


def resolve(integrator):
    """An integrator object from itself or its name (``"rk4"``, ``"heun"``, ``"euler"``)."""
    if isinstance(integrator, str):
        try:
            return _BY_NAME[integrator.lower()]
        except KeyError:
            raise ValueError(f"integrator={integrator!r} is unknown; choose one of {sorted(_BY_NAME)}") from None
    if not hasattr(integrator, "step"):
        raise ValueError(f"integrator={integrator!r} has no step(fn, t, y, dt) method")
    return integrator
