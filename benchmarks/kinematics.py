"""IK and FK throughput: the autodiff DH model vs the paper's closed forms (eqs 39–44, 25–29), jit(vmap).

Both dtypes: float32 here and float64 in a subprocess (``jax_enable_x64`` must be set before JAX starts). Within
one dtype the autodiff and closed-form programs run side by side in one process, taking turns round after round
(:func:`_common.time_side_by_side`), so their ratio compares them under the same load. Compile time is reported
apart from run time.

Run: ``python benchmarks/kinematics.py [--batch 4096] [--out docs/benchmark_kinematics.json]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

TARGETS = {"ik_ratio_min": 0.8, "fk_ratio_min": 0.6}


def measure(batch: int) -> dict:
    """One dtype (whatever ``jax_enable_x64`` is in this process): throughput, ratios, agreement."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from _common import device_info, time_side_by_side

    import jaxbeam as jb

    rng = np.random.default_rng(0)
    f = jb.Formation()
    pose = jnp.asarray(rng.uniform(-1, 1, (batch, 3)))
    beta_f = jnp.asarray(rng.uniform(-1, 1, (batch, 2)))
    twist = jnp.asarray(rng.uniform(-1, 1, (batch, 3)))
    results = {"batch": batch, **device_info()}
    t0 = time.perf_counter()
    ik = jax.jit(jax.vmap(jb.inverse_kinematics, in_axes=(None, 0, 0, 0)))
    wheel_rates, _ = jax.block_until_ready(ik(f, pose, beta_f, twist))
    results["ik_first_call_s"] = time.perf_counter() - t0
    for kind, (autodiff, closed_form), arg in (
        ("ik", (jb.inverse_kinematics, jb.paper.inverse_kinematics), twist),
        ("fk", (jb.forward_kinematics, jb.paper.forward_kinematics), wheel_rates),
    ):
        fns = {
            "autodiff": jax.jit(jax.vmap(autodiff, in_axes=(None, 0, 0, 0))),
            "closed_form": jax.jit(jax.vmap(closed_form, in_axes=(None, 0, 0, 0))),
        }
        timing = time_side_by_side(fns, f, pose, beta_f, arg)
        for row in timing.values():
            row["evals_per_s"] = batch / row["run_s"]
        a, b = (fns[k](f, pose, beta_f, arg) for k in ("autodiff", "closed_form"))
        n_compared = 2  # IK: (wheel rates, β̇_f); FK: (twist, β̇_f) — the closed form has no residual
        pairs = zip(a[:n_compared], b[:n_compared], strict=True)
        timing["max_abs_difference"] = max(float(jnp.max(jnp.abs(x - y))) for x, y in pairs)
        timing["ratio_autodiff_over_closed_form"] = (
            timing["autodiff"]["evals_per_s"] / timing["closed_form"]["evals_per_s"]
        )
        timing["target_ratio_min"] = TARGETS[f"{kind}_ratio_min"]
        results[kind] = timing
    return results


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=4096)
    parser.add_argument("--one-dtype", choices=("float32", "float64"), help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.one_dtype:
        import jax

        jax.config.update("jax_enable_x64", args.one_dtype == "float64")
        print(json.dumps(measure(args.batch)))
        return
    results = {"benchmark": "kinematics", "batch": args.batch, "targets": TARGETS}
    for dtype in ("float32", "float64"):
        cmd = [sys.executable, __file__, "--batch", str(args.batch), "--one-dtype", dtype]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=Path(__file__).parent)
        results[dtype] = json.loads(out.stdout.strip().splitlines()[-1])
    results["meets_targets"] = all(
        results[d][k]["ratio_autodiff_over_closed_form"] >= TARGETS[f"{k}_ratio_min"]
        for d in ("float32", "float64")
        for k in ("ik", "fk")
    )
    from _common import emit  # here: _common imports jax, which this parent process keeps out of its dtype choice

    emit(results, args.out)


if __name__ == "__main__":
    main()
