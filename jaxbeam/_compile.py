"""How jaxbeam's latency-bound programs are compiled: XLA:CPU's classic emitters, which compile faster.

A single rollout, an emulation, a path table or a figure's track samples run once or a few times, so their
first call is mostly XLA's compile. XLA:CPU's MLIR fusion emitters (its default) compile those programs about
twice as slowly as the classic emitters (the paper's rollout with jerks: 4.3–4.8 s against 1.8–2.8 s on a 2-core
CPU) for a run time within ~20 % (0.105 against 0.125 s); ``benchmarks/compile_flags.py`` measures both. The
throughput-bound programs — :func:`jaxbeam.sweep`'s batch, the Monte Carlo, the batched optimiser — keep XLA's
default. The option names an XLA debug flag that other backends ignore.
"""

from __future__ import annotations

import functools

import jax
from jax._src import core as _jax_core

QUICK_COMPILE = {"xla_cpu_use_fusion_emitters": False}


def _top_level() -> bool:
    """True outside any trace. JAX accepts compiler options only on a top-level jit: a call from inside the
    caller's jit/vmap/grad is inlined into the caller's program, compiled with the caller's options.
    ``trace_state_clean`` is JAX-internal; without it every call takes the plain path."""
    clean = getattr(_jax_core, "trace_state_clean", None)
    return bool(clean()) if clean is not None else False


def quick_jit(fun=None, **jit_kwargs):
    """``jax.jit`` compiled with :data:`QUICK_COMPILE` when called at top level, plain ``jax.jit`` (inlined) when
    called inside a trace. Usable as ``@quick_jit`` or ``@quick_jit(static_argnames=...)``; the result has
    ``lower`` (the top-level program's), ``_cache_size`` and ``__wrapped__`` like a jitted function."""
    if fun is None:
        return functools.partial(quick_jit, **jit_kwargs)
    quick = jax.jit(fun, compiler_options=QUICK_COMPILE, **jit_kwargs)
    plain = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        return (quick if _top_level() else plain)(*args, **kwargs)

    call.lower = quick.lower
    call._cache_size = lambda: quick._cache_size() + plain._cache_size()
    return call
