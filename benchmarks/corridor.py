"""The narrowest L-shaped hallway the default formation passes, against centreline-following and rigid bounds.

For the default formation (1 m beam, AmigoBot bodies, 0.04 m beam), limits ``WheelLimits(10, 20)`` and a 0.02 m
margin, equal legs and a right angle:

* ``optimised``: :func:`jaxbeam.optimize.narrowest_corridor` — bisection on the fastest collision-free manoeuvre
  (:func:`jaxbeam.optimize.through_corridor`), with its duration there and the history of solves;
* ``centreline``: for each guide corner radius, the narrowest width in which following the centreline with the
  beam tangent to it keeps the same margin (the path does not depend on the width or the speed, so one rollout
  per radius and a bisection on the walls), and the best over radii;
* ``bounds``: what the rigid parts alone need (the beam as a rectangle, as a thin ladder, one robot body).

Run: ``python benchmarks/corridor.py [--tol 0.005] [--backend casadi] [--out docs/benchmark_corridor.json]
[--figure docs/hallway.png] [--figure-only]``. Prints JSON (and writes it to ``--out``); ``--figure`` draws the swept
envelopes of centreline-following and of the optimised manoeuvre in a 0.55 m hallway side by side.
"""

from __future__ import annotations

import argparse
import time

import jax
import matplotlib
import numpy as np
from _common import device_info, emit

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import jaxbeam as jb
from jaxbeam.manoeuvre import hallway_manoeuvre

LEG = 2.5
MARGIN = 0.02
RADII = (0.3, 0.45, 0.6, 0.75, 0.9, 1.05, 1.2)


def centreline_width(formation, footprint, radius, *, low=0.3, high=1.2, tol=1e-3):
    """Narrowest width at which the tangent-beam centreline path (corner radius ``radius``) keeps ``MARGIN``."""
    _, _, guide = hallway_manoeuvre(formation, footprint, np.pi / 2, LEG, radius)
    traj = jb.simulate(formation, guide, jb.speed_profile(guide, 0.3), dt=0.02)
    if float(jb.clearance(formation, traj, jb.hallway(high, leg=LEG), footprint).min) < MARGIN:
        return float("nan")
    while high - low > tol:
        mid = 0.5 * (low + high)
        ok = float(jb.clearance(formation, traj, jb.hallway(mid, leg=LEG), footprint).min) >= MARGIN
        low, high = (low, mid) if ok else (mid, high)
    return high


def hallway_figure(path, width=0.55):
    """Centreline-following (corner radius 0.5 m) against the optimised manoeuvre in a ``width`` hallway."""
    f, fp, hall = jb.Formation(), jb.Footprint(), jb.hallway(width, leg=LEG)
    start, goal = (-1.7, 0.0, 0.0), (0.0, 1.7, np.pi / 2)
    res = jb.optimize.through_corridor(f, hall, start, goal, jb.WheelLimits(10.0, 20.0), footprint=fp, margin=MARGIN)
    centre = jb.track_from_waypoints([start[:2], (0, 0), goal[:2]], 0.5)  # through_corridor's default guide here
    following = jb.simulate(f, centre, jb.speed_profile(centre, 0.3), dt=0.05)
    gap = float(jb.clearance(f, following, hall, fp).min)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    jb.plot.envelope(
        f,
        following,
        hall,
        footprint=fp,
        every=2,
        ax=axes[0],
        title=f"centreline, beam tangent: min clearance {1000 * gap:.0f} mm",
    )
    jb.plot.envelope(
        f,
        res.trajectory,
        hall,
        footprint=fp,
        ax=axes[1],
        title=f"optimised, T = {res.duration:.2f} s: min clearance {1000 * res.min_clearance:.0f} mm",
    )
    for ax in axes:
        ax.set_aspect("equal", adjustable="box")  # fixed limits, equal scale
        ax.set_xlim(-2.6, 0.7)
        ax.set_ylim(-0.7, 2.6)
    fig.suptitle(f"Default formation, AmigoBot bodies, a {width:g} m hallway ({res.status})")
    fig.tight_layout()
    jb.plot.save(fig, path, dpi=110)
    return res


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tol", type=float, default=0.005)
    parser.add_argument("--backend", default="casadi", choices=("casadi", "optax"))
    parser.add_argument("--high", type=float, default=0.65)
    parser.add_argument("--out", default="docs/benchmark_corridor.json")
    parser.add_argument("--figure", default=None, help="also draw the 0.55 m hallway figure here")
    parser.add_argument("--figure-only", action="store_true", help="draw the figure and stop")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    if args.figure:
        hallway_figure(args.figure)
        if args.figure_only:
            return
    f, fp = jb.Formation(), jb.Footprint()
    centre = {f"{r:g}": centreline_width(f, fp, r) for r in RADII}
    best_radius = min(centre, key=lambda r: np.inf if np.isnan(centre[r]) else centre[r])
    tic = time.perf_counter()
    res = jb.optimize.narrowest_corridor(
        f,
        fp,
        limits=jb.WheelLimits(10.0, 20.0),
        margin=MARGIN,
        high=args.high,
        tol=args.tol,
        leg=LEG,
        backend=args.backend,
    )
    wall_s = time.perf_counter() - tic
    out = {
        "what": "narrowest equal-leg right-angled hallway, default formation, AmigoBot bodies, margin 0.02 m",
        "limits": {"max_rate": 10.0, "max_accel": 20.0},
        "optimised": {
            "width_m": res.width,
            "status": str(res.status),
            "duration_s": float(res.result.duration),
            "min_clearance_m": float(res.result.min_clearance),
            "guide_duration_s": float(res.result.guide_duration),
            "history": [
                {"width_m": w, "status": str(s), "duration_s": float(d), "min_clearance_m": float(c)}
                for w, s, d, c in res.history
            ],
            "backend": args.backend,
            "tol_m": args.tol,
            "wall_s": wall_s,
        },
        "centreline": {
            "width_by_radius_m": centre,
            "best_radius_m": float(best_radius),
            "best_width_m": centre[best_radius],
        },
        "bounds_m": res.bounds,
        "lower_bound_m": res.lower_bound,
        "target_m": 0.55,
        "meets_target": bool(res.width <= 0.55),
        "device": device_info(),
    }
    emit(out, args.out)


if __name__ == "__main__":
    main()
