"""IPOPT on a nonlinear program evaluated by JAX: the objective, the constraint rows and their Jacobians are
jitted JAX functions of the flat variables that CasADi calls back (what fixed-time tracking and the corridor
manoeuvre hand to IPOPT, with a limited-memory Hessian)."""

from __future__ import annotations

import functools

import casadi as ca
import jax
import numpy as np

from jaxbeam._compile import device_array, loop_jit


class _JaxCallback(ca.Callback):
    """A JAX function of the flat variables as a CasADi function, with an optional Jacobian callback."""

    def __init__(self, name, n_in, rows, cols, fn, jac=None):
        ca.Callback.__init__(self)
        self.n_in, self.rows, self.cols, self.fn, self.jac = n_in, rows, cols, fn, jac
        self.construct(name, {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_in, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.rows, self.cols)

    def eval(self, arg):
        return [np.asarray(self.fn(np.asarray(arg[0]).ravel()), float)]

    def has_jacobian(self):
        return self.jac is not None

    def get_jacobian(self, name, inames, onames, opts):
        x, out = ca.MX.sym("x", self.n_in), ca.MX.sym("out", self.rows, self.cols)
        return ca.Function(name, [x, out], [self.jac(x)], inames, onames)


class LastPoint:
    """Memoises a jitted function of the flat variables at the last point asked for (IPOPT asks for the
    objective and the constraints, or their Jacobians, at the same point)."""

    def __init__(self, fn):
        self.fn, self.key, self.value = fn, None, None

    def __call__(self, x):
        x = np.asarray(x, float).ravel()
        if self.key is None or not np.array_equal(self.key, x):
            # NumPy copies: IPOPT's callbacks slice them, and a slice of a JAX array compiles a program
            self.key, self.value = x.copy(), jax.tree.map(np.asarray, self.fn(device_array(x)))
        return self.value


@functools.lru_cache(maxsize=32)
def programs(stacked, batched: bool = False):
    """The jitted ``(Jacobian and values, values)`` of a row function ``stacked(x, *args)``, one pair per function:
    its data come in ``args`` (a pytree, traced), so repeated solves (a bisection over corridor widths, design
    loops) reuse one compilation per shape, in this process and through the persistent cache.

    Called as ``jacobian(x, args=args) -> (J (1 + m, n), values (1 + m,))`` and ``values(x, args=args)``, the way
    :func:`ipopt` calls them (the manoeuvre's untangling evaluates the same programs). ``batched=True`` gives the
    programs ``jax.vmap``-ed over a leading axis of ``x`` and of every leaf of ``args[0]`` (the other args shared),
    called positionally: ``jacobian(x (B, n), args)``.
    """

    def both(x, args):
        return (stacked(x, *args),) * 2

    def values(x, args):
        return stacked(x, *args)

    jac = jax.jacfwd(both, has_aux=True)
    if not batched:
        return loop_jit(jac), loop_jit(values)  # the Jacobian is evaluated at every iteration

    def over_batch(fn):
        def batched_fn(x, args):
            return jax.vmap(fn, in_axes=(0, (0,) + (None,) * (len(args) - 1)))(x, args)

        return loop_jit(batched_fn)

    return over_batch(jac), over_batch(values)


def ipopt(name, stacked, x0, lbg, ubg, *, args=(), lbx=None, ubx=None, options=None, one_program=False):
    """Solves min stacked(x)[0] s.t. lbg ≤ stacked(x)[1:] ≤ ubg, lbx ≤ x ≤ ubx with IPOPT.

    Args:
        stacked: a module-level JAX function ``stacked(x, *args)`` of the flat variables (n,) giving the objective
            and the constraint rows in one vector (1 + m,); its Jacobian is ``jax.jacfwd``'s (one JVP per variable,
            fewer than the rows). Its programs are compiled once per shape (:func:`programs`), so it should not
            close over data: pass them in ``args``. x0: the start (n,). args: the data of ``stacked`` (a tuple of
            pytrees). one_program: compile one program that gives the values with the Jacobian (fewer
            compilations; each evaluation pays for the Jacobian) instead of two.
        options: IPOPT options over ours (limited-memory Hessian, quiet, tol 1e-6).

    Returns:
        ``(x (n,), IPOPT's return status string, iteration count)``.
    """
    x0 = np.asarray(x0, float).ravel()
    n = x0.size
    jac_program, value_program = programs(stacked)
    jac = LastPoint(functools.partial(jac_program, args=tuple(args)))
    value = (lambda x: jac(x)[1]) if one_program else LastPoint(functools.partial(value_program, args=tuple(args)))
    m = int(value(x0).shape[0]) - 1
    jac_f = _JaxCallback(f"{name}_df", n, 1, n, lambda x: jac(x)[0][:1])
    jac_g = _JaxCallback(f"{name}_dg", n, m, n, lambda x: jac(x)[0][1:])
    f = _JaxCallback(f"{name}_f", n, 1, 1, lambda x: value(x)[:1], jac_f)
    g = _JaxCallback(f"{name}_g", n, m, 1, lambda x: value(x)[1:], jac_g)
    x = ca.MX.sym("x", n)
    opts = {"hessian_approximation": "limited-memory", "print_level": 0, "sb": "yes", "tol": 1e-6, **(options or {})}
    solver = ca.nlpsol(name, "ipopt", {"x": x, "f": f(x), "g": g(x)}, {"ipopt": opts, "print_time": False})
    bounds = {"lbg": np.asarray(lbg, float), "ubg": np.asarray(ubg, float)}
    if lbx is not None:
        bounds["lbx"] = np.asarray(lbx, float)
    if ubx is not None:
        bounds["ubx"] = np.asarray(ubx, float)
    sol = solver(x0=x0, **bounds)
    stats = solver.stats()
    return np.asarray(sol["x"]).ravel(), stats.get("return_status", "unknown"), int(stats.get("iter_count", 0))
