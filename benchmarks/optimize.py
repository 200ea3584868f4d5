"""Time-optimal profiles: duration and solve time per backend vs toppra, same process, over a grid of limits;
duration vs spans on adaptive and uniform breaks; a second track; CasADi at 500 spans; batched optax over 256
formations vs 256 sequential toppra solves.

The C2 gap is measured against toppra converged in its grid: toppra's time falls as its grid refines (16.780,
16.774, 16.770, 16.769 s at 500, 1000, 2000, 4000 points on the default course at 14 rad/s, 10 rad/s²; 13.00 →
12.90 s on the waypoint track), so its 500-point time is no lower bound. Reported: over toppra at 4000 points
("_over_toppra_fine") and over its Richardson limit 2·T(4000) − T(2000) ("_over_toppra_limit").

Solver set-up (CasADi's symbolic NLP build, XLA compilation) is reported apart from solve time.
Run: ``python benchmarks/optimize.py [--batch 256] [--cpu-devices N] [--repeats 5]``. Prints JSON. The batched
comparison alternates the two ``--repeats`` times and reports medians (these machines' load drifts).
``--cpu-devices N`` (default: every core) splits the CPU into N XLA devices
(``--xla_force_host_platform_device_count``), over which the batched optax solve spreads its formations, as it
would over several GPUs; ``--cpu-devices 1`` measures one device.
toppra runs sequentially on one core either way; single-formation solves use one device.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from _cpu_devices import split_cpu

if __name__ == "__main__":
    split_cpu(sys.argv[1:])

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import device_info, emit  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam import optimize as opt  # noqa: E402
from jaxbeam.path import path_table, toppra_lower_bound  # noqa: E402

TARGETS = {
    "casadi_first_call_fresh_process_max_s": 3.0,
    "optax_first_call_fresh_process_max_s": 2.0,
    "casadi_500_spans_warm_max_s": 0.5,
    "c2_over_toppra_at_default_max": 0.002,
    "backends_max_difference": 0.002,
    "batched_optax_over_sequential_toppra_max": 0.25,
}

FIRST_CALL = """
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jaxbeam as jb
backend, spans = sys.argv[1], int(sys.argv[2])
track, f, limits = jb.corner_track(), jb.Formation(), jb.WheelLimits(10.0, 20.0)
t0 = time.perf_counter()
res = jb.optimize.time_optimal(f, track, limits, backend=backend, spans=spans)
print(time.perf_counter() - t0, float(res.duration))
"""


def first_call_fresh_process(backend: str, spans: int) -> float:
    """``time_optimal`` as the first call of a fresh process (imports not timed; persistent cache off)."""
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "XLA_FLAGS")}
    cmd = [sys.executable, "-c", FIRST_CALL, backend, str(spans)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
    return float(out.stdout.split()[-2])


def toppra_solve(table, limits, grid=500):
    t0 = time.perf_counter()
    duration = toppra_lower_bound(table, limits, grid=grid)
    return duration, time.perf_counter() - t0


def toppra_converged(table, limits) -> dict:
    """toppra at 2000 and 4000 grid points and the Richardson limit of its first-order convergence."""
    coarse, fine = (toppra_lower_bound(table, limits, grid=g) for g in (2000, 4000))
    return {"toppra_fine_s": fine, "toppra_limit_s": 2 * fine - coarse}


def gaps(duration, reference) -> dict:
    return {
        "over_toppra_fine": duration / reference["toppra_fine_s"] - 1,
        "over_toppra_limit": duration / reference["toppra_limit_s"] - 1,
    }


WAYPOINTS = [[0.0, 0.0], [2.0, 0.0], [2.5, 1.5], [0.5, 2.5]]  # a second track: three turns of 0.4 m radius


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--spans", "--intervals", type=int, default=200, dest="spans", help="spline spans")
    parser.add_argument("--cpu-devices", type=int, default=os.cpu_count() or 1, help="XLA CPU devices (batch)")
    parser.add_argument("--repeats", type=int, default=5, help="alternating batch timings (medians reported)")
    parser.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)
    track = jb.corner_track()
    f = jb.Formation()
    table = path_table(f, track)
    # the JSON keys keep the names of the recorded runs in docs/benchmark_optimize*.json ("intervals" = spans)
    out = {"benchmark": "optimize", **device_info(), "intervals": args.spans, "grid": [], "targets": TARGETS}
    out["first_call_fresh_process_s"] = {
        "casadi_500_spans": [first_call_fresh_process("casadi", 500) for _ in range(2)],
        f"optax_{args.spans}_spans": [first_call_fresh_process("optax", args.spans) for _ in range(2)],
    }
    warm = {}
    for backend in ("casadi", "optax"):  # set-up: build / compile once
        t0 = time.perf_counter()
        opt.time_optimal(f, track, jb.WheelLimits(10.0, 20.0), backend=backend, spans=args.spans)
        warm[backend] = time.perf_counter() - t0
    out["first_call_s"] = warm
    for rate in (6.0, 10.0, 14.0):
        for accel in (10.0, 20.0):
            limits = jb.WheelLimits(rate, accel)
            row = {"max_rate": rate, "max_accel": accel}
            row["toppra_s"], row["toppra_solve_s"] = toppra_solve(table, limits)
            row.update(toppra_converged(table, limits))
            for backend in ("casadi", "optax"):
                res = opt.time_optimal(f, track, limits, backend=backend, spans=args.spans)
                row[f"{backend}_s"], row[f"{backend}_solve_s"] = float(res.duration), res.solve_time_s
                row[f"{backend}_over_toppra"] = float(res.duration) / row["toppra_s"] - 1
                row.update({f"{backend}_{k}": v for k, v in gaps(float(res.duration), row).items()})
            res = opt.time_optimal(f, track, limits, backend="casadi", spans=args.spans, knot_placement="uniform")
            row.update({f"casadi_uniform_{k}": v for k, v in gaps(float(res.duration), row).items()})
            row["optax_over_casadi"] = row["optax_s"] / row["casadi_s"] - 1
            out["grid"].append(row)
    out["duration_vs_spans"] = []  # the tightest case of the grid
    limits = jb.WheelLimits(14.0, 10.0)
    reference = toppra_converged(table, limits)
    for spans in (60, 120, 200, 500):
        for placement in ("adaptive", "uniform"):
            row = {"spans": spans, "knot_placement": placement, **reference}
            for backend in ("casadi", "optax"):
                res = opt.time_optimal(f, track, limits, backend=backend, spans=spans, knot_placement=placement)
                row[f"{backend}_s"], row[f"{backend}_solve_s"] = float(res.duration), res.solve_time_s
                row.update({f"{backend}_{k}": v for k, v in gaps(float(res.duration), reference).items()})
            out["duration_vs_spans"].append(row)
    out["waypoint_track"] = []
    other = jb.track_from_waypoints(WAYPOINTS, 0.4)
    other_table = path_table(f, other)
    for limits in (jb.WheelLimits(14.0, 10.0), jb.WheelLimits(8.0, 20.0)):
        row = {"max_rate": limits.max_rate, "max_accel": limits.max_accel, **toppra_converged(other_table, limits)}
        row["toppra_500_s"] = toppra_solve(other_table, limits)[0]
        for backend in ("casadi", "optax"):
            res = opt.time_optimal(f, other, limits, backend=backend, spans=args.spans)
            row[f"{backend}_s"] = float(res.duration)
            row.update({f"{backend}_{k}": v for k, v in gaps(float(res.duration), row).items()})
        out["waypoint_track"].append(row)
    limits = jb.WheelLimits(10.0, 20.0)
    opt.time_optimal(f, track, limits, backend="casadi", spans=500)  # build the 500-span NLP
    res = opt.time_optimal(f, track, limits, backend="casadi", spans=500)
    t0 = time.perf_counter()
    res = opt.time_optimal(f, track, limits, backend="casadi", spans=500)
    out["casadi_500_intervals"] = {
        "solve_s": res.solve_time_s,
        "wall_s": time.perf_counter() - t0,
        "duration_s": float(res.duration),
        "over_toppra": float(res.duration) / toppra_solve(table, limits)[0] - 1,
        "over_toppra_fine": float(res.duration) / toppra_converged(table, limits)["toppra_fine_s"] - 1,
    }
    hs = np.linspace(0.05, 0.3, args.batch)
    fs = jb.stack([jb.Formation(hitch_offset=h) for h in hs])
    batch_tables = path_table(fs, track)
    tables = [jax.tree.map(lambda x, i=i: x[i], batch_tables) for i in range(args.batch)]
    t0 = time.perf_counter()
    same = jb.stack([jb.Formation()] * args.batch)
    opt.time_optimal(same, track, limits, backend="optax", spans=args.spans)
    first = time.perf_counter() - t0
    opt.time_optimal(same, track, limits, backend="optax", spans=args.spans, knot_placement="uniform")
    runs = []  # alternate the two, so that the machine's drifting load falls on both alike
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        top = [toppra_solve(t, limits) for t in tables]
        toppra_s = time.perf_counter() - t0
        even = opt.time_optimal(fs, track, limits, backend="optax", spans=args.spans, knot_placement="uniform")
        res = opt.time_optimal(fs, track, limits, backend="optax", spans=args.spans)
        runs.append(
            {"toppra_sequential_s": toppra_s, "optax_solve_s": res.solve_time_s, "optax_uniform_s": even.solve_time_s}
        )
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    out["batched"] = {
        "batch": args.batch,
        "devices": jax.device_count(),
        "optax_steps_mean": float(np.mean(res.iterations)),
        "optax_first_call_s": first,
        **med,
        "optax_over_toppra_time": med["optax_solve_s"] / med["toppra_sequential_s"],
        "optax_uniform_over_toppra_time": med["optax_uniform_s"] / med["toppra_sequential_s"],
        "optax_uniform_steps_mean": float(np.mean(even.iterations)),
        "runs": runs,
        "max_optax_over_toppra": float(np.max(np.asarray(res.duration) / np.array([t[0] for t in top]) - 1)),
    }
    over = [r[f"{b}_over_toppra_fine"] for r in out["grid"] for b in ("casadi", "optax")]
    out["c2_over_toppra_at_default"] = max(over)  # over toppra at 4000 points
    out["c2_over_toppra_at_default_min"] = min(over)  # never below: ≥ 0 up to toppra's own convergence
    out["c2_over_toppra_limit_min"] = min(r[f"{b}_over_toppra_limit"] for r in out["grid"] for b in ("casadi", "optax"))
    out["backends_max_difference"] = max(abs(r["optax_over_casadi"]) for r in out["grid"])
    emit(out, args.out)


if __name__ == "__main__":
    main()
