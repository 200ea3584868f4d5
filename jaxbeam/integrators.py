"""Fixed-step integrators, chosen by static configuration (hashable objects, not traced values).

Each has ``step(fn, t, y, dt, first=None) -> y_next`` for a pytree state ``y`` and ``fn(t, y) -> dy/dt`` of the
same structure (``first``: ``fn(t, y)`` when the caller has it already), and its ``order`` (global error
O(dt^order)). Stages at the same time get the same ``t`` object, so ``fn`` may share work between them.

Each also has its Butcher ``tableau`` (a, b, c): :func:`scanned_step` runs the same method as a ``lax.scan`` over
its stages, so that ``fn`` is compiled once per step instead of once per stage: what a step map that is
differentiated (``jax.jacfwd`` of the control plant) needs, where the unrolled stages cost 5× the compile time.
:func:`tableau_step` runs it unrolled with the stages numbered, for a caller that evaluates what depends on time at
every stage time of a step at once (the rollout's motion: one vectorised evaluation instead of one per stage time).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import operator

import jax
import jax.numpy as jnp

__all__ = ["RK4", "Euler", "Heun", "explicit_tableau", "resolve", "scanned_step", "tableau_step"]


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


def explicit_tableau(integrator):
    """The Butcher tableau ``(a, b, c)`` of an explicit Runge–Kutta ``integrator`` whose first stage is at the step's
    start (c_0 = 0 and ``a`` strictly lower triangular), as nested tuples of Python floats; None for an integrator
    without one (a user's with ``step`` only), which callers then run by its ``step``."""
    tableau = getattr(integrator, "tableau", None)
    if tableau is None:
        return None
    a, b, c = (tuple(part) for part in tableau)
    a = tuple(tuple(float(x) for x in row) for row in a)
    explicit = len(a) == len(b) == len(c) and all(len(row) == len(b) and not any(row[i:]) for i, row in enumerate(a))
    return (a, tuple(float(x) for x in b), tuple(float(x) for x in c)) if explicit and c[0] == 0 else None


def tableau_step(tableau, fn, y, dt, first):
    """One step of the explicit Runge–Kutta method of ``tableau`` (:func:`explicit_tableau`), its stages unrolled,
    for a pytree state ``y``: the same method as the integrator's ``step`` up to round-off.

    Args:
        tableau: ``(a, b, c)`` of Python floats. fn: ``fn(i, y_i) -> dy/dt`` at stage i ≥ 1, whose time
            t + c_i·dt the caller knows from ``c`` (so it can evaluate whatever depends on time for every stage
            at once, before the step). y: the state at t. dt: the step. first: ``fn`` at stage 0 (t, ``y``).

    Returns:
        The state at t + dt. Zero coefficients add nothing to the program.
    """
    a, b, _ = tableau

    def combine(weights, ks):  # y + dt · Σ_j w_j k_j over the nonzero weights
        terms = [(w, k) for w, k in zip(weights, ks, strict=True) if w]
        if not terms:
            return y

        def weighted_sum(*leaves):
            scaled = [leaf if w == 1 else w * leaf for (w, _), leaf in zip(terms, leaves, strict=True)]
            return functools.reduce(operator.add, scaled)

        return _axpy(dt, jax.tree.map(weighted_sum, *(k for _, k in terms)), y)

    ks = [first]
    for i in range(1, len(b)):
        ks.append(fn(i, combine(a[i][:i], ks)))
    return combine(b, ks)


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
