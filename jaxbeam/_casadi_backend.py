"""CasADi/IPOPT backend of :func:`jaxbeam.optimize.time_optimal`.

The NLP is built from the same pieces as the JAX backend: the spline basis matrices, the chain rule
:func:`~jaxbeam._time_scaling.wheel_derivatives` (the same function, here on CasADi symbols) and the path table
g, g', g'' computed by the JAX model, looked up as :func:`jaxbeam.path.interpolate` does (cell k = ⌊s/Δs⌋,
value + slope·(s/Δs − k), clamped to the table) by a gather from the table's cells, so the NLP and the JAX
re-check agree to round-off. Variables are x = (c, T, s_p): the spline coefficients, the duration and the path
positions at the check points, chained by s_{p+1} = s_p + T·(ΔS_p c) so every row is sparse (about 20 non-zeros
per check point). The table's cells, its station step and the limits are the NLP's parameters, so one solver per
set of breaks and check points (and table size, wheel count, limit kinds, IPOPT options) is built once and reused
by later solves in the process, whatever the formation, track or limit values (:func:`_solver`): on uniform or
given breaks always; adaptive breaks are placed per problem, so there a solver is reused only for the same problem.

The limits are semi-infinite (they must hold at every τ), so the check points are refined by an exchange
method: after each solve the limits are re-checked on the final re-check's points (10 a span, more on coarse
grids), points where one is exceeded by more than ``refine_tol`` are added, and IPOPT re-solves from the
previous optimum. The first solve, on the start's check points, stops at :data:`LOOSE_TOL`: they are nearly
always refined, and its last ~10 iterations to IPOPT's 1e-10 would polish an optimum about to move (when its
re-check adds nothing, IPOPT goes on from there on the same points to its own ``tol``). Later rounds solve to
``tol``: stopping those loose too changed which points were added, and one case (500 spans, limits (14, 10))
ended 1.7e-4 slower. Warm solves of the default course at 500 spans: 63 → 53 iterations, 0.68–0.74 s →
0.57–0.66 s (3 alternating pairs of processes, 2-core CPU); eight cases at 60–500 spans (jerk and speed limits,
three robots, a waypoint track) 601 → 555 iterations, durations equal to ≤ 6e-7 relative either way (the added
points differ); nine random problems (2–4 robots, waypoint tracks, 80–120 spans) the same durations to 1e-12 in
−5 to +9 iterations each.

A check point has limit rows only for the wheels that can bind there (:func:`_station_binding`: on a straight
every wheel's rate is the same, on an arc one wheel's binds), not for all 2·n: 3 204 rows instead of 8 008 at 500
spans on the default course; for eight robots 3.4 a table station instead of 32. The exchange covers that choice as
well: a wheel left out that exceeds its limit at a check point gets its row, and IPOPT re-solves. The optimum is
the every-wheel NLP's (tests/test_optimize.py); warm solves at 500 spans took 1.1–1.2 s instead of 1.9–2.0 s.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict

import casadi as ca
import numpy as np

from jaxbeam._status import Status
from jaxbeam._time_scaling import point_violations, recheck_basis, wheel_derivatives

_STATUS = {
    "Solve_Succeeded": Status.CONVERGED,
    "Solved_To_Acceptable_Level": Status.CONVERGED,
    "Maximum_Iterations_Exceeded": Status.MAX_ITERATIONS,
    "Maximum_CpuTime_Exceeded": Status.MAX_ITERATIONS,
}


def _sparse(matrix):
    """A B-spline basis matrix (few non-zeros a row) as a sparse CasADi DM. Round-off entries are dropped: a
    difference of antiderivatives is exactly zero outside the elements' supports but not in floating point,
    and keeping those made the chain rows dense (270 k Jacobian non-zeros instead of 10 k at 500 spans)."""
    rows, cols = np.nonzero(np.abs(matrix) > 1e-12 * np.max(np.abs(matrix)))
    return ca.DM.triplet(rows.tolist(), cols.tolist(), matrix[rows, cols].tolist(), *matrix.shape)


def _gain_lookup(s, cells, ds, stations, rows, table_rows):
    """:func:`jaxbeam.path.interpolate` on CasADi symbols: the gains of table rows ``rows`` at path positions ``s``.

    ``s`` (p, 1) and each of ``rows`` (p, 1) or scalar: the table row (kind · wheels + wheel) looked up at each
    position. ``cells`` (2·table_rows·(stations − 1),) is :func:`_cells`' layout: station k's value of row r at
    k + K·r and its slope to station k + 1 at k + K·(table_rows + r), K = stations − 1. The cell index is piecewise
    constant in s, so the derivatives are the slope/Δs (and 0 in second order), as for the JAX table. Returns one
    (p, 1) expression per entry of ``rows``."""
    cell_count = stations - 1
    x = ca.fmin(ca.fmax(s / ds, 0.0), stations - 1.0)
    k = ca.fmin(ca.floor(x), stations - 2.0)
    return [cells[k + cell_count * r] + cells[k + cell_count * (table_rows + r)] * (x - k) for r in rows]


def _cells(table, kinds):
    """The parameter vector of :func:`_gain_lookup`: (value, slope) × (kind, wheel) rows × cells of the table's
    g, g′[, g″] (the first ``kinds``)."""
    values = _values(table, kinds)
    return np.concatenate([values[:, :-1].ravel(), np.diff(values, axis=1).ravel()])


def _values(table, kinds):
    """The table's g, g′[, g″] as (kind · wheels + wheel, station) rows."""
    stations = np.shape(table.s)[0]
    return np.concatenate(
        [np.asarray(v, float).reshape(stations, -1).T for v in (table.g, table.dg, table.ddg)[:kinds]]
    )


def _nlp(basis, stations, wheels, kinds, rows):
    """The NLP on ``basis``' check points with parameters (table cells, station step Δs, limits (kinds,)).

    Its limit rows are those of ``rows``: flat indices of (kind, point, wheel), ascending, of the wheels that can
    bind there (:func:`_binding_wheels`), not every wheel at every point. On a straight every wheel's row is the
    same, and on an arc one wheel's rate binds: all 2·n wheels' rows made 8 008 limit rows at 500 spans, in a KKT
    system with 2 499 others, and most were duplicates or dominated.

    Returns ``(nlp, n_eq, n_ineq)``: rows s_0 = 0 and the chain (n_eq), then the limit rows in ``rows``' order,
    each in [-1, 1] (n_ineq)."""
    m, p = basis.n_free, basis.tau.size
    x = ca.MX.sym("x", m + 1 + p)
    cells = ca.MX.sym("cells", 2 * kinds * wheels * (stations - 1))
    ds, limit = ca.MX.sym("ds"), ca.MX.sym("limit", kinds)
    c, duration, s = x[:m], x[m], x[m + 1 :]
    kind, point, wheel = np.unravel_index(rows, (kinds, p, wheels))
    ineq = []
    for k in range(kinds):
        at, wheel_k = point[kind == k].tolist(), wheel[kind == k]
        if not at:
            continue
        v = ca.mtimes(_sparse(basis.B0[at]), c)
        a = ca.mtimes(_sparse(basis.B1[at]), c) / duration
        j = ca.mtimes(_sparse(basis.B2[at]), c) / duration**2 if k == 2 else None
        table_rows = [ca.DM(wheel_k + wheels * i) for i in range(k + 1)]
        g, dg, ddg = (*_gain_lookup(s[at], cells, ds, stations, table_rows, kinds * wheels), 0.0, 0.0)[:3]
        ineq.append(wheel_derivatives(g, dg, ddg, v, a, j)[k] / limit[k])
    chain = s[1:] - s[:-1] - duration * ca.mtimes(_sparse(np.diff(basis.S, axis=0)), c)
    eq = ca.vertcat(s[0], chain)
    ineq = ca.vertcat(*ineq)
    nlp = {"x": x, "p": ca.vertcat(cells, ds, limit), "f": duration, "g": ca.densify(ca.vertcat(eq, ineq))}
    return nlp, eq.shape[0], ineq.shape[0]


def _wheel_rows(values, ds, s, c, duration, basis, limits):
    """Every wheel's normalised rows (kinds, points, wheels) at path positions ``s`` (the NLP's own s_p), in
    NumPy, with the NLP's lookup (:func:`_gain_lookup`)."""
    kinds, stations = len(limits), values.shape[1]
    x = np.clip(s / ds, 0.0, stations - 1.0)
    k = np.minimum(np.floor(x), stations - 2.0).astype(int)
    gains = (values[:, k] + (values[:, k + 1] - values[:, k]) * (x - k)).reshape(kinds, -1, s.size)
    v, a = basis.B0 @ c, basis.B1 @ c / duration
    j = basis.B2 @ c / duration**2 if kinds == 3 else None
    rows = wheel_derivatives(*gains, *([None] * (3 - kinds)), v, a, j)[:kinds]
    return np.stack([r.T / lim for r, lim in zip(rows, limits, strict=True)])


DIRECTIONS = 64  # sampled directions of (ṡ², s̈) in _station_binding, and 4× as many of (ṡ³, ṡ·s̈, s⃛)


def _directions(dimension):
    """Unit directions spread over the half-space of the first coordinate ≥ 0 (ṡ ≥ 0): :data:`DIRECTIONS`
    angles of a half circle, or a Fibonacci lattice of 4·:data:`DIRECTIONS` points on a half sphere."""
    if dimension == 2:
        angle = np.linspace(-np.pi / 2, np.pi / 2, DIRECTIONS)
        return np.stack([np.cos(angle), np.sin(angle)], -1)
    i = np.arange(4 * DIRECTIONS) + 0.5
    x = i / i.size  # uniform in [0, 1]: the half sphere's area is uniform in its height
    azimuth = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - x**2)
    return np.stack([x, r * np.cos(azimuth), r * np.sin(azimuth)], -1)


def _station_binding(values, wheels, kinds):
    """Which wheels can bind each kind at each table station: (kinds, stations, wheels) booleans.

    A kind's row is linear in its monomials of the path motion, with the wheel's gains as coefficients: the rate
    g·ṡ, the acceleration (g′, g)·(ṡ², s̈), the jerk (g″, 3g′, g)·(ṡ³, ṡ·s̈, s⃛). With ṡ ≥ 0 the monomials
    range over a half-space, and a wheel can bind only if its |row| is the largest for some direction there:
    the rate's largest |g|, and for the other kinds the wheels largest on one of :func:`_directions`. (A wheel
    largest only between two sampled directions is left out, and added by the re-check where it exceeds.)"""
    stations = values.shape[1]
    gains = values.reshape(kinds, wheels, stations)
    binding = np.zeros((kinds, stations, wheels), bool)
    binding[0, np.arange(stations), np.argmax(np.abs(gains[0]), axis=0)] = True
    for k in range(1, kinds):
        coefficients = np.stack([gains[1], gains[0]] if k == 1 else [gains[2], 3 * gains[1], gains[0]], -1)
        # in the monomials' units, rounded so that wheels equal to round-off (a straight's g′ ≈ ±1e-17) tie and
        # the first of them is the one kept
        unit = np.round(coefficients / (np.max(np.abs(coefficients), axis=(0, 1)) + 1e-300), 9)
        largest = np.argmax(np.abs(np.einsum("wsm,dm->dsw", unit, _directions(k + 1))), axis=-1)
        binding[k, np.arange(stations)[None, :], largest] = True
    return binding


def _binding_wheels(binding, ds, s):
    """The (kind, point, wheel) mask of the wheels that can bind at check points at path positions ``s`` (P,),
    in τ order: those of :func:`_station_binding` at any station from the previous point's cell to the next
    point's (a point moves as the solve shifts the motion; a wheel that binds farther off is added by the
    re-check, :func:`solve`)."""
    stations = binding.shape[1]
    cell = np.clip(np.floor(s / ds), 0, stations - 1).astype(int)
    lo = np.concatenate([cell[:1], cell[:-1]])
    hi = np.minimum(np.concatenate([cell[1:], cell[-1:]]) + 1, stations - 1)
    counts = np.concatenate([np.zeros_like(binding[:, :1], int), np.cumsum(binding, axis=1)], axis=1)
    return counts[:, hi + 1] - counts[:, lo] > 0


CACHED_SOLVERS = 8  # a solve uses 1 + its refinement rounds; at 500 spans each holds ~12 MB once it has run
_CACHE = threading.local()  # per thread: a solver's stats() belong to its last call, so threads never share one


def _solver(basis, stations, wheels, kinds, rows, ipopt):
    """The IPOPT solver of :func:`_nlp` and its ``(n_eq, n_ineq)``, built once per key and kept for later solves
    (least recently used dropped first): repeated solves (a second call, design loops, sweeps over limits) meet the
    same check points again, and the table and limits are parameters."""
    if not hasattr(_CACHE, "solvers"):
        _CACHE.solvers = OrderedDict()
    cache = _CACHE.solvers
    key = (
        basis.breaks.tobytes(),
        basis.tau.tobytes(),
        rows.tobytes(),
        stations,
        wheels,
        kinds,
        repr(sorted(ipopt.items())),
    )
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    nlp, n_eq, n_ineq = _nlp(basis, stations, wheels, kinds, rows)
    cache[key] = ca.nlpsol("time_optimal", "ipopt", nlp, {"ipopt": ipopt, "print_time": False}), n_eq, n_ineq
    if len(cache) > CACHED_SOLVERS:
        cache.popitem(last=False)
    return cache[key]


LOOSE_TOL = 3e-6  # IPOPT's tol for a solve whose check points may still be refined (see the module docstring)

_WARM = {  # re-solves after adding check points start near the previous optimum (saves ~15% of iterations)
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-6,
}


def _with_points(basis, dense, adding):
    """``basis`` and the points of ``dense`` where the mask ``adding`` holds, in τ order: their matrices' rows,
    each of which depends on its own τ only, so this equals ``jaxbeam._spline.basis_at`` on the union of the points
    without rebuilding the spline's matrices (~50 ms a refinement round at 500 spans)."""
    tau = np.concatenate([basis.tau, dense.tau[adding]])
    order = np.argsort(tau, kind="stable")
    rows = {k: np.concatenate([getattr(basis, k), getattr(dense, k)[adding]])[order] for k in ("S", "B0", "B1", "B2")}
    return dataclasses.replace(basis, tau=tau[order], **rows)


def _carry_multipliers(old_tau, new_tau, lam_g, lam_x, n_eq, m, old_rows, new_rows, kinds, wheels):
    """Maps IPOPT's multipliers from the old check points and limit rows (flat (kind, point, wheel) indices,
    ascending) to the refined ones, which hold the old (new rows start at 0; a chain row split in two keeps its
    multiplier in both halves, since their sum is the old row)."""
    at = np.searchsorted(new_tau, old_tau)
    kind, point, wheel = np.unravel_index(old_rows, (kinds, old_tau.size, wheels))
    moved = np.ravel_multi_index((kind, at[point], wheel), (kinds, new_tau.size, wheels))
    new_ineq = np.zeros(new_rows.size)
    new_ineq[np.searchsorted(new_rows, moved)] = lam_g[n_eq:]
    containing = np.clip(np.searchsorted(old_tau, new_tau[:-1], side="right") - 1, 0, old_tau.size - 2)
    eq = np.concatenate([lam_g[:1], lam_g[1:n_eq][containing]])
    new_x = np.zeros(m + 1 + new_tau.size)
    new_x[: m + 1] = lam_x[: m + 1]
    new_x[m + 1 + at] = lam_x[m + 1 :]
    return {"lam_g0": np.concatenate([eq, new_ineq]), "lam_x0": new_x}


OPTIONS = ("ipopt", "max_iter", "refine", "refine_tol")
QAMD_SPANS = 300  # from this many spans on, MUMPS orders the KKT matrix by QAMD (see solve)


def check_options(options):
    """Unknown option keys are an error naming the valid ones (they would be silently ignored)."""
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"options={unknown} are not casadi options; choose from {list(OPTIONS)}")


def solve(table, basis, length, limits, c0, d0, options):
    """Returns (c, T, multipliers in constraint_rows order on the final basis, iterations, status, message,
    final basis); ``options`` checked by :func:`check_options`."""
    ss = np.asarray(table.s, float)
    ds = ss[1] - ss[0]
    wheels = int(np.prod(np.shape(table.g)[1:]))
    kinds = 2 if limits.max_jerk is None else 3
    limit_values = np.asarray([limits.max_rate, limits.max_accel, limits.max_jerk][:kinds], float)
    values = _values(table, kinds)
    binding = _station_binding(values, wheels, kinds)
    table_parameters = np.concatenate([_cells(table, kinds), [ds], limit_values])
    ipopt = {
        "print_level": 0,
        "tol": 1e-10,
        "acceptable_tol": 1e-7,
        "max_iter": int(options.get("max_iter", 300)),
        "sb": "yes",
        "mu_strategy": "adaptive",
        # MUMPS's QAMD ordering (dense-row detection: the duration T enters every chain and acceleration row) on
        # large grids: warm solves at 500 spans 3.1-4.1 s -> 2.3-3.5 s, 350 spans ~8 % faster, the same iterates to
        # 1e-11; at 200 spans a wash and at 60 AMD's default was faster (measured in alternating pairs)
        **({"mumps_pivot_order": 6} if basis.breaks.size - 1 >= QAMD_SPANS else {}),
        **dict(options.get("ipopt", {})),
    }
    dense = recheck_basis(basis.breaks)  # refine on the points of the final re-check
    tol = float(options.get("refine_tol", 1e-4))
    c, duration = np.asarray(c0, float), float(d0)
    iterations, raw, warm = 0, "unknown", {}
    rounds = int(options.get("refine", 5))
    kept = _binding_wheels(binding, ds, np.clip(duration * basis.S @ c, 0.0, length))  # the NLP's limit rows
    loose_tol = max(LOOSE_TOL, float(ipopt["tol"]))
    loose = {"tol": loose_tol, "acceptable_tol": max(loose_tol, float(ipopt["acceptable_tol"]))}
    round_, refining = 0, rounds > 0  # refining: the first solve, whose check points are still the start's
    while True:
        rows = np.flatnonzero(kept)
        settings = {**ipopt, **(_WARM if warm else {}), **(loose if refining else {})}
        solver, n_eq, n_ineq = _solver(basis, ss.size, wheels, kinds, rows, settings)
        m, p = basis.n_free, basis.tau.size
        s0 = np.clip(duration * basis.S @ c, 0.0, length)
        lbx = np.concatenate([np.zeros(m), [1e-6], np.zeros(p)])
        # a path-speed limit bounds the spline's coefficients: v is their convex combination, so v ≤ max_speed
        top = np.inf if limits.max_speed is None else float(limits.max_speed)
        ubx = np.concatenate([np.full(m, top), [np.inf], np.full(p, length)])
        lbx[m + p] = length  # the last check point is the track's end
        sol = solver(
            x0=np.concatenate([c, [duration], s0]),
            p=table_parameters,
            lbx=lbx,
            ubx=ubx,
            lbg=np.concatenate([np.zeros(n_eq), -np.ones(n_ineq)]),
            ubg=np.concatenate([np.zeros(n_eq), np.ones(n_ineq)]),
            **warm,
        )
        stats = solver.stats()
        raw = stats.get("return_status", "unknown")
        iterations += int(stats.get("iter_count", 0))
        x = np.asarray(sol["x"]).ravel()
        c, duration, lam_g = x[:m], float(x[m]), np.asarray(sol["lam_g"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        if _STATUS.get(raw) is not Status.CONVERGED or round_ == rounds:  # the multipliers belong to this basis
            break
        # a wheel left out of the rows that exceeds its limit at a check point: re-solve with its row
        missing = (np.abs(_wheel_rows(values, ds, x[m + 1 :], c, duration, basis, limit_values)) - 1.0 > tol) & ~kept
        excess = point_violations(c, duration, table, dense, limits)
        adding = (excess > tol) & ~np.isin(dense.tau, basis.tau)
        if not (adding.any() or missing.any()):
            if not refining:
                break
            refining = False  # these points are final: finish on them at IPOPT's own tolerance, from here
            warm = {"lam_g0": lam_g, "lam_x0": lam_x}
            continue
        new = _with_points(basis, dense, adding)
        grown = np.zeros((kinds, new.tau.size, wheels), bool)
        grown[:, np.searchsorted(new.tau, basis.tau)] = kept | missing
        kept = grown | _binding_wheels(binding, ds, np.clip(duration * new.S @ c, 0.0, length))
        warm = _carry_multipliers(basis.tau, new.tau, lam_g, lam_x, n_eq, m, rows, np.flatnonzero(kept), kinds, wheels)
        basis, round_, refining = new, round_ + 1, False
    status = _STATUS.get(raw, Status.FAILED)
    if status is Status.CONVERGED:
        message = "IPOPT converged"
    elif status is Status.MAX_ITERATIONS:
        message = (
            f"IPOPT did not converge ({raw} after {iterations} iterations); the profile is time-scaled to hold every "
            "limit but may be slower than the optimum: raise options['max_iter']"
        )
    else:
        message = f"IPOPT did not converge ({raw}): {status.advice}"
    lam = np.zeros(kinds * basis.tau.size * wheels)  # the rows left out are inactive: their multipliers are 0
    lam[rows] = lam_g[n_eq:]
    lam = np.stack([np.maximum(lam, 0.0), np.maximum(-lam, 0.0)], -1).reshape(-1)  # as constraint_rows orders
    return c, duration, lam, iterations, status, message, basis
