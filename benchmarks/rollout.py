"""Rollout throughput and sweep memory.

Throughput: formation-steps/s of ``jit(vmap(scan(RK4 step)))`` along the default course for B in {1, 64, 4096}
with (a) the autodiff DH model, (b) the paper's closed form (eqs 39–44) in JAX, (c) the closed form vectorised
in numpy — same integrator (RK4 on β_f), same commanded motion, same process. Compile time is reported apart.

Memory: peak resident memory of ``jaxbeam.sweep`` (IK rollout + FK emulator + metrics, nothing stored per step)
in fresh subprocesses for several (batch, steps); it must grow with the batch, not with the steps.

First calls, in fresh processes (three), compile included: ``jb.simulate`` of the paper's scenario,
``jb.assess`` of it against limits it breaks and ``jb.clearance`` of it in a 1.2 m hallway, then the next
``jb.simulate`` with another ``dt`` (a step count in the same length bucket reuses the rollout's program), one on
another track of the same size bucket, ``jb.sweep`` of 100 formations then of 110 (the same batch bucket), and
``jb.simulate`` of the optimiser's 100-span profile then of its 120-span one (the same piece bucket).

Run: ``python benchmarks/rollout.py [--x64] [--steps 2000] [--memory-full] [--out FILE]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import device_info, emit, time_side_by_side

MEMORY_SCRIPT = """
import json, sys, threading, time
import jax, jax.numpy as jnp, numpy as np
import jaxbeam as jb
from jaxbeam.batch import _sweep_batch
from jaxbeam.integrators import RK4

def rss_mb():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmRSS")) / 1024

b, steps = int(sys.argv[1]), int(sys.argv[2])
track = jb.corner_track()
prof = jb.speed_profile(track)
h = np.linspace(0.05, 0.3, b)
fs = jb.Formation(beam_length=np.ones(b), half_track=np.full(b, 0.091), hitch_offset=h,
                  wheel_radius=np.full(b, 0.05), attach=np.tile([0.5, -0.5], (b, 1)))
beta0 = jnp.zeros((b, 2), fs.beam_length.dtype)
dt = jnp.asarray(0.01, fs.beam_length.dtype)
compiled = _sweep_batch.lower(fs, track, prof, beta0, dt, None, n_steps=steps, integrator=RK4(),
                              jerk=False, profile_batched=False).compile()
mem = compiled.memory_analysis()
base = rss_mb()
peak = [base]
done = threading.Event()
def sample():
    while not done.is_set():
        peak[0] = max(peak[0], rss_mb())
        time.sleep(0.01)
thread = threading.Thread(target=sample)
thread.start()
t0 = time.perf_counter()
m = jax.block_until_ready(jb.sweep(fs, track, prof, dt=0.01, n_steps=steps))
wall = time.perf_counter() - t0
done.set()
thread.join()
print(json.dumps({"batch": b, "steps": steps, "wall_s": wall, "rss_growth_during_sweep_mb": peak[0] - base,
                  "xla_temp_mb": mem.temp_size_in_bytes / 2**20,
                  "xla_args_plus_outputs_mb": (mem.argument_size_in_bytes + mem.output_size_in_bytes) / 2**20}))
"""


def make_rollout(ik, track, profile, dt, n_steps):
    """jit(vmap(scan)) over formations: RK4 on β_f with wheel rates from ``ik``; carries the peak |α̇|."""
    import jaxbeam as jb

    integrator = jb.RK4()

    def one(formation):
        def deriv(t, beta_f):
            pose, twist = jb.beam_motion(track, profile, t)
            return ik(formation, pose, beta_f, twist)[1]

        def body(carry, k):
            beta_f, peak = carry
            t = k * dt
            pose, twist = jb.beam_motion(track, profile, t)
            w, _ = ik(formation, pose, beta_f, twist)
            return (integrator.step(deriv, t, beta_f, dt), jnp.maximum(peak, jnp.max(jnp.abs(w)))), None

        zero = jnp.zeros((), formation.beam_length.dtype)
        (_, peak), _ = jax.lax.scan(body, (jnp.zeros(2, zero.dtype), zero), jnp.arange(n_steps, dtype=zero.dtype))
        return peak

    return jax.jit(jax.vmap(one))


def numpy_rollout(formation_np, poses, twists, dt):
    """The closed form (eqs 39–44) in numpy over the batch, RK4 in a Python loop over steps."""
    l, l1, l3, r = formation_np

    def ik(pose, beta_f, twist):
        phi = pose[2]
        xd, yd, pd = twist
        out_w, out_b = [], []
        for i, sign in ((0, 1.0), (1, -1.0)):
            b = phi + beta_f[:, i]
            c, s = np.cos(b), np.sin(b)
            cb, sb = np.cos(beta_f[:, i]), np.sin(beta_f[:, i])
            den = 2 * r * l3
            w1 = (
                2 * (l3 * c - l1 * s) * xd + 2 * (l1 * c + l3 * s) * yd + sign * (l1 * l * cb + l3 * l * sb) * pd
            ) / den
            w2 = (
                2 * (l3 * c + l1 * s) * xd - 2 * (l1 * c - l3 * s) * yd - sign * (l1 * l * cb - l3 * l * sb) * pd
            ) / den
            out_w.append((w1, w2))
            out_b.append((-2 * xd * s + 2 * yd * c + sign * l * cb * pd) / (2 * l3) - pd)
        return out_w, np.stack(out_b, -1)

    bsz = l.shape[0]
    beta = np.zeros((bsz, 2))
    peak = np.zeros(bsz)
    for k in range(poses.shape[0]):
        p0, pm, p1 = poses[k]
        t0, tm, t1 = twists[k]
        w, k1 = ik(p0, beta, t0)
        peak = np.maximum(peak, np.max(np.abs(np.stack([np.stack(x, -1) for x in w], 1)), axis=(1, 2)))
        _, k2 = ik(pm, beta + dt / 2 * k1, tm)
        _, k3 = ik(pm, beta + dt / 2 * k2, tm)
        _, k4 = ik(p1, beta + dt * k3, t1)
        beta = beta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return peak


FIRST_SIMULATE = """
import json, sys, time
import jax
import numpy as np
jax.config.update("jax_enable_x64", sys.argv[1] == "1")
import jaxbeam as jb
track = jb.corner_track()
profile = jb.speed_profile(track)
out = {}
def timed(name, fn):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    out[name] = time.perf_counter() - t0
traj = []
timed("first", lambda: traj.append(jb.simulate(jb.Formation(), track, profile, dt=0.01)) or traj[0].wheel_rates)
# the first calls a user makes on that result: checked against limits it breaks (the report locates the excess),
# and measured in a hallway
tight = jb.WheelLimits(4.0, 4.0)
timed("assess_first", lambda: jb.assess(jb.Formation(), traj[0], limits=tight).metrics.peak_wheel_rate)
timed("clearance_first", lambda: jb.clearance(jb.Formation(), traj[0], jb.hallway(1.2)).min)
limits = jb.WheelLimits(10.0, 20.0)
timed("new_dt", lambda: jb.simulate(jb.Formation(), track, profile, dt=0.012).wheel_rates)  # the same length bucket
# another corner radius and straight length: a track of the same size bucket
other = jb.corner_track([jb.Straight(2.5), jb.Corner(0.8, np.pi / 2), jb.Straight(2.5), jb.Corner(0.8, -np.pi / 2),
                         jb.Straight(2.5)])
timed("new_track", lambda: jb.simulate(jb.Formation(), other, jb.speed_profile(other), dt=0.01).wheel_rates)
def batch(b):
    return jb.stack([jb.Formation(hitch_offset=h) for h in np.linspace(0.05, 0.3, b)])
timed("sweep_first", lambda: jb.sweep(batch(100), track, profile, dt=0.05, limits=limits).peak_wheel_rate)
timed("sweep_new_batch", lambda: jb.sweep(batch(110), track, profile, dt=0.05, limits=limits).peak_wheel_rate)
# the optimiser's profiles of 100 and then 120 spans (the same piece bucket, 128): untimed solves, timed rollouts
optimised = {n: jb.optimize.time_optimal(jb.Formation(), track, limits, "casadi", spans=n).profile for n in (100, 120)}
timed("optimised_first", lambda: jb.simulate(jb.Formation(), track, optimised[100], dt=0.01).wheel_rates)
timed("optimised_new_spans", lambda: jb.simulate(jb.Formation(), track, optimised[120], dt=0.01).wheel_rates)
print(json.dumps(out))
"""


def first_calls(x64: bool) -> dict:
    """In a fresh process (JAX's persistent compilation cache off), compile included, imports not: the first
    ``jb.simulate`` (paper course, dt 0.01 s), ``jb.assess`` and ``jb.clearance`` of its result; the next at dt
    0.012 s (another step count in the same length bucket: no new rollout program); one on another track of the
    same size bucket (corner radius 0.8 m, straights 2.5 m); the first ``jb.sweep`` of 100 formations (dt 0.05 s)
    and then one of 110 (the same batch bucket); a ``jb.simulate`` of the optimiser's 100-span profile and then of
    its 120-span one (the same piece bucket)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    out = subprocess.run(
        [sys.executable, "-c", FIRST_SIMULATE, "1" if x64 else "0"], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--x64", action="store_true")
    parser.add_argument("--steps", type=int, default=2000, help="steps per throughput rollout")
    parser.add_argument("--memory-full", action="store_true", help="also run the 100 000 x 2 000 sweep (minutes)")
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_x64", args.x64)
    import jaxbeam as jb

    track = jb.corner_track()
    profile = jb.speed_profile(track)
    dt, n = 0.01, args.steps
    results = {"benchmark": "rollout", "steps": n, "dt": dt, "integrator": "rk4", **device_info(), "throughput": {}}
    for b in (1, 64, 4096):
        h = np.linspace(0.05, 0.3, b)
        fs = jb.Formation(
            beam_length=np.ones(b),
            half_track=np.full(b, 0.091),
            hitch_offset=h,
            wheel_radius=np.full(b, 0.05),
            attach=np.tile([0.5, -0.5], (b, 1)),
        )
        fns = {
            "autodiff": make_rollout(jb.inverse_kinematics, track, profile, dt, n),
            "closed_form_jax": make_rollout(jb.paper.inverse_kinematics, track, profile, dt, n),
        }
        row = time_side_by_side(fns, fs, rounds=3, number=1)  # alternating: the same load on both
        peaks = {name: np.asarray(fn(fs)) for name, fn in fns.items()}
        for r in row.values():
            r["formation_steps_per_s"] = b * n / r["run_s"]
        ts = np.arange(n) * dt
        stage = jnp.asarray(np.stack([ts, ts + dt / 2, ts + dt], 1))
        poses, twists = jax.vmap(jax.vmap(lambda t: jb.beam_motion(track, profile, t)))(stage)
        poses = np.moveaxis(np.asarray(poses, float), -1, 2)[..., None].repeat(b, -1)
        twists = np.moveaxis(np.asarray(twists, float), -1, 2)[..., None].repeat(b, -1)
        geom = (np.ones(b), np.full(b, 0.091), h, np.full(b, 0.05))
        t0 = time.perf_counter()
        peaks["numpy"] = numpy_rollout(geom, poses, twists, dt)
        run_np = time.perf_counter() - t0
        row["closed_form_numpy"] = {"run_s": run_np, "formation_steps_per_s": b * n / run_np}
        row["ratio_autodiff_over_closed_form_jax"] = (
            row["autodiff"]["formation_steps_per_s"] / row["closed_form_jax"]["formation_steps_per_s"]
        )
        row["max_peak_difference"] = float(max(np.max(np.abs(peaks["autodiff"] - peaks[k])) for k in peaks))
        results["throughput"][str(b)] = row
    calls = [first_calls(args.x64) for _ in range(3)]
    names = {
        "first": "simulate_first_call_fresh_process_s",
        "assess_first": "assess_first_call_s",
        "clearance_first": "clearance_first_call_s",
        "new_dt": "simulate_new_dt_after_first_call_s",
        "new_track": "simulate_new_track_after_first_call_s",
        "sweep_first": "sweep_100_first_call_s",
        "sweep_new_batch": "sweep_110_after_100_s",
        "optimised_first": "simulate_100_span_profile_first_s",
        "optimised_new_spans": "simulate_120_span_profile_after_100_s",
    }
    for key, name in names.items():
        results[name] = [call[key] for call in calls]
    if not args.skip_memory:
        configs = [(10_000, 200), (10_000, 2_000), (100_000, 200)]
        if args.memory_full:
            configs.append((100_000, 2_000))
        mem = []
        for b, steps in configs:
            out = subprocess.run(
                [sys.executable, "-c", MEMORY_SCRIPT, str(b), str(steps)], capture_output=True, text=True, check=True
            )
            mem.append(json.loads(out.stdout.strip().splitlines()[-1]))
        results["sweep_memory"] = mem
    results["targets"] = {"simulate_first_call_fresh_process_max_s": 1.5}
    results["simulate_first_call_fresh_process_min_s"] = min(results["simulate_first_call_fresh_process_s"])
    emit(results, args.out)


if __name__ == "__main__":
    main()
