"""How jaxbeam's latency-bound programs are compiled: XLA:CPU's classic emitters at LLVM optimisation level 0.

A single rollout, an emulation, a path table, the optimiser's start or a figure's track samples run once or a
few times, so their first call is mostly XLA's compile. Two XLA:CPU options trade run time for compile time there
(``benchmarks/compile_flags.py`` measures them side by side, fresh processes, empty compilation cache; the paper's
rollout with jerks on a 2-core CPU):

* the classic emitters instead of XLA:CPU's MLIR fusion emitters (its default): compile 3.9 s against 6.9 s, run
  time equal within noise;
* LLVM's backend optimisation level 0 on top: compile 3.0 s, run 0.068 s against 0.051 s.

So the first call costs ~2.9 s less than with XLA's defaults, and a program run a thousand times would lose ~17 s
to the slower code: those — :func:`jaxbeam.sweep`'s batch, the Monte Carlo, the optax loop over more than
``_optax_backend.QUICK_BATCH`` formations — keep XLA's defaults (or the caller's: a call from inside a trace is
compiled with the caller's options). The options name XLA debug flags that other backends ignore.
"""

from __future__ import annotations

import functools

import jax
from jax._src import core as _jax_core

QUICK_COMPILE = {"xla_cpu_use_fusion_emitters": False, "xla_backend_optimization_level": 0}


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
