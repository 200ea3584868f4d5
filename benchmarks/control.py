"""Closed-loop control: LQR gain computation time and Monte Carlo throughput on the default course.

Gains: ``jb.control.lqr`` for the default formation on the paper's course (dt = 0.01 s, 5347 samples): the
reference rollout, the ``jax.jacfwd`` linearisation at every sample and the backward Riccati scan. The first call
(compile included) and the best of repeated calls are reported apart.

Monte Carlo: ``jb.control.monte_carlo`` of ``--runs`` runs (default 1000) × the default course with a 1 % radius
error, random radii (σ 0.5 %), motor noise (σ 0.1 rad/s) and sensor noise, in chunks of ``--chunk`` runs: the first
chunk (compile included) and the steady rate (runs/s, run-steps/s) after it. The issue's acceptance numbers (1 cm
forward, 5 cm and 0.2 rad in reverse) are re-measured on the way and printed with the timings.

Run: ``python benchmarks/control.py [--runs 1000] [--chunk 250] [--float32]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
from _common import device_info, emit


def _timed(fn):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--chunk", type=int, default=250)
    parser.add_argument("--float32", action="store_true", help="single precision (default: x64)")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", not args.float32)
    import jaxbeam as jb
    from jaxbeam import control

    track = jb.corner_track()
    profile = jb.speed_profile(track, peak_speed=0.2)
    f, dt = jb.Formation(), 0.01
    result = {"device": device_info(), "dt_s": dt, "course_duration_s": float(profile.duration)}
    dist = control.Disturbance(wheel_radius_scale=jnp.array([[1.01, 1.0], [1.0, 1.0]]))
    key = jax.random.key(0)
    for facing in ("forward", "backward"):
        motion = jb.PathMotion(track, profile, facing=facing)

        def gains(motion=motion):
            return control.lqr(f, motion, dt=dt)

        def run(controller, motion=motion):
            return control.closed_loop(f, motion, controller, dist, dt, key)

        ctrl, gains_first = _timed(gains)
        gains_warm = min(_timed(gains)[1] for _ in range(3))
        closed, run_first = _timed(lambda ctrl=ctrl, run=run: run(ctrl))
        run_warm = min(_timed(lambda ctrl=ctrl, run=run: run(ctrl))[1] for _ in range(3))
        open_loop = run(None)
        result[f"lqr_{facing}"] = {
            "samples": int(ctrl.reference.t.shape[0]),
            "gains_first_call_s": gains_first,
            "gains_warm_s": gains_warm,
            "closed_loop_first_call_s": run_first,
            "closed_loop_warm_s": run_warm,
            "closed_max_error_m": float(closed.max_error),
            "closed_max_beta_error_rad": float(closed.max_beta_error),
            "open_final_error_m": float(open_loop.final_error),
            "open_jackknife": bool(open_loop.jackknife),
            "target": "forward: closed <= 0.01 m, open >= 10x; backward: closed <= 0.05 m and 0.2 rad, open jackknifes",
        }
    motion = jb.PathMotion(track, profile)
    ctrl = control.lqr(f, motion, dt=dt)
    noisy = control.Disturbance(
        wheel_radius_scale=jnp.array([[1.01, 1.0], [1.0, 1.0]]),
        radius_noise=0.005,
        rate_noise=0.1,
        pose_noise=jnp.array([0.001, 0.001, 0.001]),
        beta_noise=0.005,
    )
    chunk = min(args.chunk, args.runs)

    def monte_carlo(n, seed):
        return control.monte_carlo(f, motion, ctrl, noisy, n=n, key=jax.random.key(seed), chunk_size=chunk)

    _, first_chunk = _timed(lambda: monte_carlo(chunk, 9))
    mc, total = _timed(lambda: monte_carlo(args.runs, 1))
    steps = int(ctrl.reference.t.shape[0])
    q = mc.quantiles((0.5, 0.95, 0.99))
    result["monte_carlo"] = {
        "runs": args.runs,
        "chunk": chunk,
        "steps_per_run": steps,
        "first_chunk_s_compile_included": first_chunk,
        "total_s_warm": total,
        "runs_per_s": args.runs / total,
        "run_steps_per_s": args.runs * steps / total,
        "max_error_m_q50_q95_q99": q["max_error"].tolist(),
        "max_beta_error_rad_q50_q95_q99": q["max_beta_error"].tolist(),
        "jackknife_rate": float(mc.jackknife_rate()),
    }
    result["x64"] = not args.float32
    emit(result)


if __name__ == "__main__":
    main()
