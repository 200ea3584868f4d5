"""Backends against each other and against toppra on more geometries, tracks and limits than the default course:
two tracks x {2 robots, high limits, a jerk limit, 3 robots}, 120 spline spans on the default (adaptive) breaks.
Prints JSON; toppra at 500 and at 4000 grid points (its time falls as its grid refines).

Run: ``python benchmarks/optimize_cases.py``.
"""

from __future__ import annotations

import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import device_info, emit  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam import optimize as opt  # noqa: E402
from jaxbeam.path import path_table, toppra_lower_bound  # noqa: E402

TRACKS = {
    "corner": jb.corner_track(),
    "tight": jb.make_track(
        [jb.Straight(0.5), jb.Corner(0.4, np.pi / 2, 0.2), jb.Straight(0.3), jb.Corner(0.5, -np.pi / 2, 0.2)]
        + [jb.Straight(0.4)]
    ),
}
CASES = {
    "2 robots": (jb.Formation(), jb.WheelLimits(10.0, 20.0)),
    "high limits": (jb.Formation(), jb.WheelLimits(100.0, 400.0)),
    "jerk limit": (jb.Formation(), jb.WheelLimits(10.0, 20.0, max_jerk=60.0)),
    "3 robots": (jb.Formation(beam_length=1.2, attach=np.array([0.6, 0.0, -0.6])), jb.WheelLimits(8.0, 15.0)),
}


def main():
    rows = []
    for track_name, track in TRACKS.items():
        for case, (f, limits) in CASES.items():
            row = {"track": track_name, "case": case}
            for backend in ("casadi", "optax"):
                t0 = time.perf_counter()
                res = opt.time_optimal(f, track, limits, backend=backend, spans=120)
                row[backend] = {
                    "duration_s": float(res.duration),
                    "status": str(res.status),
                    "max_violation": float(res.max_violation),
                    "wall_s": time.perf_counter() - t0,
                }
            row["optax_over_casadi"] = row["optax"]["duration_s"] / row["casadi"]["duration_s"] - 1
            if limits.max_jerk is None:
                table = path_table(f, track)
                bound, fine = toppra_lower_bound(table, limits), toppra_lower_bound(table, limits, grid=4000)
                row["toppra_s"], row["toppra_fine_s"] = bound, fine  # 500 and 4000 grid points (converged)
                row["casadi_over_toppra"] = row["casadi"]["duration_s"] / bound - 1
                row["casadi_over_toppra_fine"] = row["casadi"]["duration_s"] / fine - 1
                row["optax_over_toppra_fine"] = row["optax"]["duration_s"] / fine - 1
            rows.append(row)
    emit({"benchmark": "optimize_cases", **device_info(), "cases": rows})


if __name__ == "__main__":
    main()
