"""Timing helpers shared by the benchmarks: compile time apart from run time, min of repeats, JSON out."""

from __future__ import annotations

import json
import os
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


def time_side_by_side(fns: dict, *args, rounds: int = 15, number: int = 5) -> dict:
    """Compiles each jitted function of ``fns`` on ``args``, then times them in alternation.

    The machine's load drifts, so the functions take turns round after round and each keeps its best round: a
    ratio of two such minima compares the two under the same conditions.

    Returns:
        ``{name: {"compile_s", "first_call_s", "run_s"}}`` with ``run_s`` the best mean over ``number`` calls.
    """
    compiled, out = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        compiled[name] = fn.lower(*args).compile()
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(compiled[name](*args))
        out[name] = {"compile_s": compile_s, "first_call_s": time.perf_counter() - t0, "run_s": float("inf")}
    for _ in range(rounds):
        for name, fn in compiled.items():
            t0 = time.perf_counter()
            for _ in range(number):
                result = fn(*args)
            jax.block_until_ready(result)
            out[name]["run_s"] = min(out[name]["run_s"], (time.perf_counter() - t0) / number)
    return out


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


def emit(result: dict, out=None) -> str:
    """Prints the result as JSON, writes it to the file ``out`` too when given (through a temporary renamed onto
    it, so an interrupted run leaves the old file whole), and returns the text."""
    text = json.dumps(result, indent=2, sort_keys=True)
    print(text)
    if out:
        with open(f"{out}.tmp", "w") as fh:
            fh.write(text + "\n")
        os.replace(f"{out}.tmp", out)
    return text
