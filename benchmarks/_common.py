"""Timing helpers shared by the benchmarks: compile time apart from run time, min of repeats, JSON out."""

from __future__ import annotations

import json
import platform
import sys
import time

import jax


def time_jitted(fn, *args, repeats: int = 7, number: int = 5):
    """Returns (compile_s, first_call_s, best_run_s) of a jitted ``fn``; runs are ``block_until_ready``."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    first_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            out = compiled(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / number)
    return compile_s, first_s, best


def device_info() -> dict:
    d = jax.devices()[0]
    return {
        "device": d.device_kind,
        "platform": d.platform,
        "n_devices": jax.device_count(),
        "jax": jax.__version__,
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "x64": bool(jax.config.jax_enable_x64),
    }


def emit(result: dict) -> None:
    print(json.dumps(result, indent=2, sort_keys=True))
