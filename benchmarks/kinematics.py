"""IK throughput: autodiff DH model vs the paper's closed form (eqs 39–44), same process, jit(vmap).

Run: ``python benchmarks/kinematics.py [--batch 4096] [--x64]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import device_info, emit, time_jitted


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=4096)
    parser.add_argument("--x64", action="store_true", help="float64 (default float32)")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_x64", args.x64)
    import jaxbeam as jb

    rng = np.random.default_rng(0)
    b = args.batch
    f = jb.Formation()
    pose = jnp.asarray(rng.uniform(-1, 1, (b, 3)))
    beta_f = jnp.asarray(rng.uniform(-1, 1, (b, 2)))
    twist = jnp.asarray(rng.uniform(-1, 1, (b, 3)))
    results = {"benchmark": "inverse_kinematics", "batch": b, **device_info()}
    t0 = time.perf_counter()
    first_ad = jax.jit(jax.vmap(jb.inverse_kinematics, in_axes=(None, 0, 0, 0)))
    jax.block_until_ready(first_ad(f, pose, beta_f, twist))
    results["autodiff_first_call_s"] = time.perf_counter() - t0
    for name, fn in (("autodiff", jb.inverse_kinematics), ("closed_form", jb.paper.inverse_kinematics)):
        jitted = jax.jit(jax.vmap(fn, in_axes=(None, 0, 0, 0)))
        compile_s, first_s, run_s = time_jitted(jitted, f, pose, beta_f, twist)
        results[name] = {"compile_s": compile_s, "run_s": run_s, "evals_per_s": b / run_s}
    w_ad, _ = jax.jit(jax.vmap(jb.inverse_kinematics, in_axes=(None, 0, 0, 0)))(f, pose, beta_f, twist)
    w_cf, _ = jax.jit(jax.vmap(jb.paper.inverse_kinematics, in_axes=(None, 0, 0, 0)))(f, pose, beta_f, twist)
    results["max_abs_difference"] = float(jnp.max(jnp.abs(w_ad - w_cf)))
    results["ratio_autodiff_over_closed_form"] = (
        results["autodiff"]["evals_per_s"] / results["closed_form"]["evals_per_s"]
    )
    wheel_rates = w_ad
    for name, fn in (("fk_autodiff", jb.forward_kinematics), ("fk_closed_form", jb.paper.forward_kinematics)):
        jitted = jax.jit(jax.vmap(fn, in_axes=(None, 0, 0, 0)))
        compile_s, first_s, run_s = time_jitted(jitted, f, pose, beta_f, wheel_rates)
        results[name] = {"compile_s": compile_s, "run_s": run_s, "evals_per_s": b / run_s}
    results["fk_ratio_autodiff_over_closed_form"] = (
        results["fk_autodiff"]["evals_per_s"] / results["fk_closed_form"]["evals_per_s"]
    )
    results["targets"] = {"ratio_min": 0.5, "first_call_max_s": 2.0}
    emit(results)


if __name__ == "__main__":
    main()
