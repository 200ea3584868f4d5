"""How jaxbeam's latency-bound programs are compiled: XLA:CPU's classic emitters at LLVM optimisation level 0.

A single rollout, an emulation, a path table, the optimiser's start or a figure's track samples run once or a
few times, so their first call is mostly XLA's compile. Two XLA:CPU options trade run time for compile time there
(``benchmarks/compile_flags.py`` measures them side by side, fresh processes, empty compilation cache; the paper's
rollout with jerks on a 2-core CPU):

* the classic emitters instead of XLA:CPU's MLIR fusion emitters (its default): compile 3.9 s against 6.9 s, run
  time equal within noise;
* LLVM's backend optimisation level 0 on top: compile 3.0 s, run 0.068 s against 0.051 s.

So the first call costs ~2.9 s less than with XLA's defaults, and a program run a thousand times would lose ~17 s
to the slower code. Programs that run for seconds take the classic emitters alone (:data:`LOOP_COMPILE`,
:func:`loop_jit`): the augmented-Lagrangian loops through the rollout (the manoeuvre's, fixed-time tracking's)
and the IPOPT callbacks of :mod:`jaxbeam._casadi_jax` (whose Jacobians the manoeuvre's untangling evaluates as
well). On the README's manoeuvre example (fresh process, empty cache, 2-core CPU, XLA's default flags otherwise,
with the untangling then still by Adam) XLA's compile fell from 106.8 s to 67.8 s and the whole call from 165.5 s
to 119.6 s, with the same run time and the same duration to 1e-8 (with level 0 as well the run time grew by half).
:func:`jaxbeam.sweep`'s batch, the Monte Carlo and the optax backend's programs over more than :data:`QUICK_BATCH`
formations (:func:`batch_jit`) keep XLA's defaults (a 4096-formation sweep ran 19.4–22.9 s with the classic
emitters against 21.3–21.7 s: no clear gain to trade for the million-formation benchmark), as does any call from
inside a trace, compiled with the caller's options. The options name XLA debug flags that other backends ignore.

Eager JAX compiles every operation it runs outside a trace as a program of its own, once per shape and dtype
(10–80 ms each on a 2-core CPU, lowered again in every process even when the persistent cache holds it), and an
eager ``lax.scan`` once per call. So concrete values reach the device by :func:`device_array` (``jax.device_put``,
not ``jnp.asarray``), set-up arithmetic on concrete values is NumPy, and the public functions a user calls eagerly
run as one :func:`quick_jit` program (``assess``, ``clearance``, ``footprint_polygons``, ``constraint_matrix``,
``dh.wheel_frames``, ``control.plant_step``, ``SplineMotion.from_controls``, …). Arithmetic cheap enough for the
host is written once over the array namespace (:func:`array_namespace`) and runs in NumPy when nothing is traced:
track and piecewise-polynomial evaluations, the path-table lookup, the CasADi backend's limit rows, and the
samples and re-checks of at most :data:`QUICK_BATCH` profiles (:func:`on_host`, :func:`host_rows`); a first
CasADi call at 500 spans compiled 7 programs and now 2, 3.1–3.3 s → 2.4–2.7 s. Counted from JAX's compile log in
fresh processes (``tests/test_compile.py`` keeps the first), with the lowering and compile times that log gives:
``jaxbeam simulate`` compiled 73 programs, 63 of them one-operation ones, and now 10; building, simulating,
emulating and assessing the paper's scenario in a script 56 (50) and now 7. The first ``assess`` of a rollout took
1.7–2.0 s and now 0.29–0.31 s, the first ``clearance`` 7.8 s and now 0.9–1.0 s (``benchmarks/rollout.py``). The
notebooks' kernels (small mode): 01 117 (4.8 s) → 50 (2.0 s, 31 of them in its own cells), 05 382 (~28 s) → 20
(0.9 s), 06 112 (14.0 s, eight eager scans of ``plant_step`` at 0.7 s each and one of a batch's reference rollouts
at 3.0 s) → 55 (2.7 s, 23 in its own cells). The one-program versions cost compiles of their own, so the
notebooks' tests gained less (side by side, empty caches, 2026-12-21): 01 10.2 s → 9.1–9.5 s, 05 65–69 s →
59–62 s, 06 39–48 s → 39–50 s (in one process with the suite's XLA flags 43.1–43.9 s → 38.7–41.4 s).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax._src import core as _jax_core

from jaxbeam import cache

QUICK_COMPILE = {"xla_cpu_use_fusion_emitters": False, "xla_backend_optimization_level": 0}
LOOP_COMPILE = {"xla_cpu_use_fusion_emitters": False}  # the classic emitters alone: LLVM optimises as usual


def device_array(x, dtype=None) -> jax.Array:
    """``jnp.asarray(x, dtype)`` without a compiled program when ``x`` is a concrete NumPy or Python value.

    JAX 0.10's ``jnp.asarray`` lifts a NumPy array or a Python number by an eager ``stage`` primitive (or a
    ``convert_element_type`` when ``dtype`` is given): one small XLA program per shape and dtype, 10–60 ms each on
    a 2-core CPU, lowered again in every process even when the persistent cache holds it. ``jax.device_put``
    transfers the same value with the same dtype and weak type (canonicalised as ``jnp.asarray`` does: float64
    becomes float32 without x64). Arrays, tracers and anything else (lists of arrays) go to ``jnp.asarray``.
    """
    if isinstance(x, np.ndarray | np.generic | int | float | bool):
        return jax.device_put(x if dtype is None else np.asarray(x, dtype))
    return jnp.asarray(x, dtype)


def array_namespace(*arrays):
    """``numpy`` when every leaf of ``arrays`` (arrays, numbers, lists or pytrees of them) is concrete,
    ``jax.numpy`` when any is a tracer: set-up arithmetic written once runs on the host for concrete values (no
    program compiled per operation and shape) and inside a caller's trace otherwise. Wrap a NumPy result in
    :func:`device_array` to hand it back as a JAX array."""
    return jnp if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(arrays)) else np


def top_level() -> bool:
    """True outside any trace. JAX accepts compiler options only on a top-level jit: a call from inside the
    caller's jit/vmap/grad is inlined into the caller's program, compiled with the caller's options.
    ``trace_state_clean`` is JAX-internal; without it every call takes the plain path."""
    clean = getattr(_jax_core, "trace_state_clean", None)
    return bool(clean()) if clean is not None else False


def quick_jit(fun=None, *, options=QUICK_COMPILE, persist: bool = False, **jit_kwargs):
    """``jax.jit`` compiled with ``options`` (:data:`QUICK_COMPILE` by default) when called at top level, plain
    ``jax.jit`` (inlined) when called inside a trace. Usable as ``@quick_jit`` or
    ``@quick_jit(static_argnames=...)``; the result has ``lower`` (the top-level program's), ``_cache_size`` and
    ``__wrapped__`` like a jitted function. ``persist=True``: a top-level call goes through the trace cache
    while :func:`jaxbeam.enable_compilation_cache` has it on (:func:`jaxbeam.cache.call_persisted`): a later
    process neither traces nor lowers it."""
    if fun is None:
        return functools.partial(quick_jit, options=options, persist=persist, **jit_kwargs)
    quick = jax.jit(fun, compiler_options=options, **jit_kwargs)
    plain = jax.jit(fun, **jit_kwargs)
    static = _persistable(persist, jit_kwargs)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if not top_level():
            return plain(*args, **kwargs)
        if persist:
            return cache.call_persisted(fun, quick, static, options, args, kwargs)
        return quick(*args, **kwargs)

    call.lower = quick.lower
    call._cache_size = lambda: quick._cache_size() + plain._cache_size()
    return call


def _persistable(persist: bool, jit_kwargs) -> tuple[str, ...]:
    """The static argument names of a program going through the trace cache (``static_argnames`` is the only
    ``jax.jit`` option it handles)."""
    if persist and set(jit_kwargs) - {"static_argnames"}:
        raise TypeError(f"persist=True takes static_argnames only, not {sorted(jit_kwargs)}")
    names = jit_kwargs.get("static_argnames", ())
    return (names,) if isinstance(names, str) else tuple(names)


def loop_jit(fun=None, **jit_kwargs):
    """:func:`quick_jit` with :data:`LOOP_COMPILE`: for programs that run long enough for LLVM's optimisation to
    pay (the manoeuvre's augmented Lagrangian through the rollout, its IPOPT callbacks)."""
    return quick_jit(fun, options=LOOP_COMPILE, **jit_kwargs)


def persistent_jit(fun=None, **jit_kwargs):
    """:func:`quick_jit` with XLA's default options and ``persist=True``: for programs that run long enough to
    want LLVM's optimisation (a sweep's batch) and go through the trace cache at top level."""
    return quick_jit(fun, options={}, persist=True, **jit_kwargs)


QUICK_BATCH = 8  # a batch of up to this many rows compiles with QUICK_COMPILE (see batch_jit)
CACHE_GROUP = 32  # rows a batch program vmaps at a time over per-formation work (see grouped)


def grouped(fun, group: int = CACHE_GROUP):
    """``jax.vmap(fun)`` over the leading axis of every argument, computed ``group`` rows at a time (``lax.map``).

    Vmapped over a whole large batch, per-formation arrays of ~2 000 stations leave the CPU's cache: on 256
    formations (2-core CPU) the phase plane took 175 ms vmapped over all and 72 ms 32 at a time (82 ms 4 at a
    time, 114 ms one at a time), the returned profiles' re-check 94 ms and 39 ms. A program bound by its loop's
    steps wants the whole batch instead (the path table's rollout: 1.04 s vmapped over 256, 1.14 s 64 at a time)."""

    def mapped(*args):
        return jax.lax.map(lambda row: fun(*row), args, batch_size=group)

    return mapped


def batch_jit(fun=None, *, persist: bool = False, **jit_kwargs):
    """``jax.jit`` whose top-level program is compiled with :data:`QUICK_COMPILE` for a batch of at most
    :data:`QUICK_BATCH` rows (the leading axis of the first argument's first leaf) and with XLA's defaults for a
    larger one; plain ``jax.jit`` (inlined) inside a trace. Usable as ``@batch_jit`` or
    ``@batch_jit(static_argnames=...)``, with ``lower`` (the quick program's), ``_cache_size`` and ``__wrapped__``.

    A few formations are latency-bound (the compile is most of the first call) and a batch throughput-bound. The
    optax backend's loop (one formation's first solve compiled 7.0 s and ran 0.2 s with XLA's defaults; the quick
    options save ~3 s of that compile and cost up to ~1.8× the run time) and, around it, the batch's knot
    placement and profile samples (64 formations at 200 spans, 2-core CPU: 110 ms and 60 ms a call with the quick
    options, 46 ms and 18 ms with XLA's defaults).
    """
    if fun is None:
        return functools.partial(batch_jit, persist=persist, **jit_kwargs)
    quick = jax.jit(fun, compiler_options=QUICK_COMPILE, **jit_kwargs)
    default = jax.jit(fun, **jit_kwargs)
    static = _persistable(persist, jit_kwargs)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if not top_level():
            return default(*args, **kwargs)
        leaves = jax.tree.leaves(args[0])
        rows = np.shape(leaves[0])[0] if leaves and np.ndim(leaves[0]) else 1
        jitted, options = (quick, QUICK_COMPILE) if rows <= QUICK_BATCH else (default, {})
        if persist:
            return cache.call_persisted(fun, jitted, static, options, args, kwargs)
        return jitted(*args, **kwargs)

    call.lower = quick.lower
    call.quick, call.default = quick, default  # the two top-level programs (tests count their compiles)
    call._cache_size = lambda: quick._cache_size() + default._cache_size()
    return call


def bucket(n: int, shortest: int, per_octave: int = 1) -> int:
    """The padded size of ``n`` rows (samples, pieces, formations): the smallest m·2^k ≥ max(n, ``shortest``) with
    ``per_octave`` ≤ m < 2·``per_octave`` (``per_octave`` a power of two): 1 gives the next power of two (at most
    2× the rows), 4 the series 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, … (at most 1.25× them). Sizes in one bucket
    share every compiled program they enter."""
    n = max(int(n), int(shortest), 1)
    spare = int(per_octave).bit_length() - 1  # per_octave = 2^spare
    step = 1 << max(0, n.bit_length() - 1 - spare)
    return -(-n // step) * step


def on_host(rows: int, *trees) -> bool:
    """Whether ``rows`` rows of the pytrees ``trees`` are better computed one by one in NumPy (:func:`host_rows`)
    than by a :func:`batch_jit` program: at top level, every leaf concrete, at most :data:`QUICK_BATCH` rows. A
    quick program's first call costs ~0.1–0.2 s of tracing, lowering and compiling (in every process: the
    persistent cache still lowers), against a few milliseconds of host arithmetic a row."""
    return top_level() and int(rows) <= QUICK_BATCH and array_namespace(trees) is np


def host_rows(fun, batched):
    """``fun(*row)`` for each row of the tuple of pytrees ``batched`` (leading axis), as NumPy, the results (a
    pytree of arrays) stacked along a new leading axis: a small batch on the host (see :func:`on_host`)."""
    batched = jax.tree.map(np.asarray, tuple(batched))
    count = jax.tree.leaves(batched)[0].shape[0]
    outs = [fun(*jax.tree.map(lambda x, i=i: x[i], batched)) for i in range(count)]
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *outs)
