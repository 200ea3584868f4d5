"""Compile time and run time of the suite's typical programs with and without XLA:CPU's MLIR fusion emitters, and
without them at LLVM optimisation level 0.

The test suite sets ``--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0`` (tests/conftest.py),
and jaxbeam's latency-bound programs compile with the same two options (jaxbeam/_compile.py), because their cost is
mostly compiling. This benchmark backs that choice: for each setting, fresh processes (XLA flags are read once per
process), interleaved, each compiling three programs with an empty compilation cache — a tiny eager operation,
the default-course rollout with jerks, and a 16-formation sweep with a jerk limit — and timing one run of each.
Reports the median over repeats, compile time apart from run time.

Run: ``python benchmarks/compile_flags.py [--repeats 3]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from _common import emit

CHILD = r"""
import json, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import jaxbeam as jb
from jaxbeam.batch import _sweep_batch
from jaxbeam.integrators import RK4
from jaxbeam.limits import TracedLimits
from jaxbeam.rollout import _ik_rollout, initial_angles

def timed(lowered, *args):
    t0 = time.perf_counter(); compiled = lowered.compile(); compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    t0 = time.perf_counter(); jax.block_until_ready(compiled(*args)); return compile_s, time.perf_counter() - t0

out = {}
t0 = time.perf_counter()
for n in range(4, 24):
    jnp.sin(jnp.ones(n + 100)).block_until_ready()
out["eager_op_ms"] = (time.perf_counter() - t0) / 20 * 1e3
track, f = jb.corner_track(), jb.Formation()
profile = jb.speed_profile(track, 0.2)
motion, beta_f0, dt = jb.PathMotion(track, profile), initial_angles(f, None), jnp.asarray(0.05)
args = (f, motion, beta_f0, dt)
plain = jax.jit(_ik_rollout, static_argnames=("n_steps", "integrator", "order"))  # the scan; XLA_FLAGS alone
out["rollout_compile_s"], out["rollout_run_s"] = timed(plain.lower(*args, 1070, RK4(), 2), *args)
fs = jb.stack([jb.Formation(hitch_offset=0.05 + 0.02 * i) for i in range(16)])
limits = TracedLimits.of(jb.WheelLimits(6.0, 20.0, 50.0), jnp.float64)
args = (fs, track, profile, jnp.zeros((16, 2)), dt, limits)
lowered = _sweep_batch.lower(*args, n_steps=1070, integrator=RK4(), jerk=True, profile_batched=False)
out["sweep_compile_s"], out["sweep_run_s"] = timed(lowered, *args)
print(json.dumps(out))
"""

SETTINGS = {
    "default": "",
    "no_fusion_emitters": "--xla_cpu_use_fusion_emitters=false",
    "no_fusion_emitters_O0": "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = {name: [] for name in SETTINGS}
    for _ in range(args.repeats):
        for name, flags in SETTINGS.items():  # interleaved: machine noise hits both settings alike
            env = {**os.environ, "XLA_FLAGS": flags, "JAX_COMPILATION_CACHE_DIR": "", "JAX_PLATFORMS": "cpu"}
            done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
            runs[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
    median = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for name, rs in runs.items()}
    ratios = {
        f"{name}_over_default": {k: median[name][k] / median["default"][k] for k in median["default"]}
        for name in SETTINGS
        if name != "default"
    }
    emit({"repeats": args.repeats, "settings": SETTINGS, "median": median, **ratios})


if __name__ == "__main__":
    main()
