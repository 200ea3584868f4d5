"""CasADi/IPOPT backend of :func:`jaxbeam.optimize.time_optimal`.

The NLP is built from the same pieces as the JAX backend: the spline basis matrices and the path table
g, g', g'' computed by the JAX model. Variables are x = (c, T, s_p): the spline coefficients, the duration and
the path positions at the check points, chained by s_{p+1} = s_p + T·(ΔS_p c) so every row is sparse.

The gains enter linearised about the previous iterate's positions s̄_p (g(s) ≈ g(s̄) + g'(s̄)(s − s̄), likewise
g' and g''), passed as NLP parameters; IPOPT re-solves with updated s̄ inside a trust region until the
positions stop moving. At that fixed point the linearisation is exact to first order, so it satisfies the KKT
conditions of the original problem. The symbolic NLP is built once per (grid, robots, jerk) and cached.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "converged",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Maximum_CpuTime_Exceeded": "max_iterations",
}


def _sparse(matrix):
    """A B-spline basis matrix (few non-zeros a row) as a sparse CasADi DM."""
    rows, cols = np.nonzero(np.abs(matrix) > 0)
    return ca.DM.triplet(rows.tolist(), cols.tolist(), matrix[rows, cols].tolist(), *matrix.shape)


@functools.lru_cache(maxsize=16)
def _build(basis, wheels: int, jerk: bool, max_iter: int, ipopt_items: tuple):
    m, p = basis.n_free, basis.tau.size
    x = ca.SX.sym("x", m + 1 + p)
    c, duration, s = x[:m], x[m], x[m + 1 :]
    par = ca.SX.sym("par", 3 + p + 4 * wheels * p)
    rate, accel, jmax = par[0], par[1], par[2]
    sbar = par[3 : 3 + p].T
    g0, g1, g2, g3 = (
        ca.reshape(par[3 + p + k * wheels * p : 3 + p + (k + 1) * wheels * p], wheels, p) for k in range(4)
    )
    shift = ca.repmat(s.T - sbar, wheels, 1)
    g, dg, ddg = g0 + g1 * shift, g1 + g2 * shift, g2 + g3 * shift
    v = ca.repmat(ca.mtimes(_sparse(basis.B0), c).T, wheels, 1)
    a = ca.repmat((ca.mtimes(_sparse(basis.B1), c) / duration).T, wheels, 1)
    kinds = [g * v / rate, (dg * v**2 + g * a) / accel]
    if jerk:
        jr = ca.repmat((ca.mtimes(_sparse(basis.B2), c) / duration**2).T, wheels, 1)
        kinds.append((ddg * v**3 + 3 * dg * v * a + g * jr) / jmax)
    ineq = ca.vertcat(*[ca.reshape(k, -1, 1) for k in kinds])  # (kind, point, wheel), each in [-1, 1]
    chain = s[1:] - s[:-1] - duration * ca.mtimes(_sparse(np.diff(basis.S, axis=0)), c)
    eq = ca.vertcat(s[0], chain)
    opts = {
        "print_level": 0,
        "tol": 1e-10,
        "acceptable_tol": 1e-7,
        "max_iter": max_iter,
        "sb": "yes",
        "mu_strategy": "adaptive",
        "warm_start_init_point": "yes",
        **dict(ipopt_items),
    }
    nlp = {"x": x, "p": par, "f": duration, "g": ca.densify(ca.vertcat(eq, ineq))}
    solver = ca.nlpsol("time_optimal", "ipopt", nlp, {"ipopt": opts, "print_time": False})
    return solver, eq.shape[0], ineq.shape[0]


def solve(table, basis, length, limits, c0, d0, options):
    """Returns (c, T, multipliers in constraint_rows order, iterations, status, message)."""
    jerk = limits.max_jerk is not None
    wheels = int(np.prod(np.shape(table.g)[1:]))
    ipopt_items = tuple(sorted(options.get("ipopt", {}).items()))
    solver, n_eq, n_ineq = _build(basis, wheels, jerk, int(options.get("max_iter", 300)), ipopt_items)
    m, p = basis.n_free, basis.tau.size
    ss = np.asarray(table.s, float)
    tabs = [np.asarray(v, float).reshape(ss.size, wheels) for v in (table.g, table.dg, table.ddg)]
    tabs.append(np.gradient(tabs[2], ss, axis=0))  # g''' only linearises the jerk rows' gains
    radius = float(options.get("trust_region", 0.5))
    x = np.concatenate([c0, [d0], d0 * basis.S @ c0])
    lam_x = lam_g = None
    iterations, raw = 0, "unknown"
    for _ in range(int(options.get("outer", 30))):
        sbar = np.clip(x[m + 1 :], 0.0, length)
        gains = [np.stack([np.interp(sbar, ss, t[:, w]) for w in range(wheels)]) for t in tabs]
        par = np.concatenate(
            [[limits.max_rate, limits.max_accel, limits.max_jerk or 1.0], sbar, *[gk.ravel(order="F") for gk in gains]]
        )
        lbx = np.concatenate([np.zeros(m), [1e-6], np.maximum(sbar - radius, 0.0)])
        ubx = np.concatenate([np.full(m + 1, np.inf), np.minimum(sbar + radius, length)])
        lbx[m + p], ubx[m + p] = length, length  # the last check point is the track's end
        warm = {} if lam_g is None else {"lam_x0": lam_x, "lam_g0": lam_g}
        sol = solver(
            x0=x,
            p=par,
            lbx=lbx,
            ubx=ubx,
            lbg=np.concatenate([np.zeros(n_eq), -np.ones(n_ineq)]),
            ubg=np.concatenate([np.zeros(n_eq), np.ones(n_ineq)]),
            **warm,
        )
        stats = solver.stats()
        raw = stats.get("return_status", "unknown")
        iterations += int(stats.get("iter_count", 0))
        x_new = np.asarray(sol["x"]).ravel()
        lam_x, lam_g = sol["lam_x"], sol["lam_g"]
        moved = float(np.max(np.abs(x_new[m + 1 :] - sbar)))
        x = x_new
        if _STATUS.get(raw) != "converged" or moved < 1e-9 * max(length, 1.0):
            break
    status = _STATUS.get(raw, "failed")
    if status == "converged" and moved >= 1e-6 * max(length, 1.0):
        status, raw = "max_iterations", f"positions still moving by {moved:.2e} m after the outer iterations"
    message = "IPOPT converged" if status == "converged" else f"IPOPT did not converge: {raw}"
    lam = np.asarray(lam_g).ravel()[n_eq:]
    lam = np.stack([np.maximum(lam, 0.0), np.maximum(-lam, 0.0)], -1).reshape(-1)  # as constraint_rows orders
    return x[:m], float(x[m]), lam, iterations, status, message
