"""Persistent caches for jaxbeam's programs: a second process skips XLA's compile and, for the programs a first
call is mostly made of, the trace as well.

The command line turns it on (:func:`enable_compilation_cache`); in a notebook call it once, before the first
rollout. The directory is, in order: the ``directory`` argument; the environment variable ``JAXBEAM_CACHE_DIR``
(``off``, ``0`` or empty turns the cache off: nothing is changed); none when JAX's own
``JAX_COMPILATION_CACHE_DIR`` is set (JAX then uses that); ``$XDG_CACHE_HOME/jaxbeam/xla``;
``~/.cache/jaxbeam/xla``. Entries are keyed by the program, the JAX/XLA versions and the device, so a stale entry
is never used; the directory may be deleted at any time. The test suite sets ``JAXBEAM_CACHE_DIR=off`` (its own
cache is configured by tests/conftest.py), so the command line leaves JAX's configuration alone there.

JAX's cache is keyed by the lowered program, so a second process still traces and lowers every program before
it finds the compiled one: the paper's rollout traces in 0.47 s and lowers in 0.15 s, and then loads in 0.24 s
(2-core CPU). :func:`enable_compilation_cache` therefore also turns on jaxbeam's *trace cache*, in the
subdirectory ``jaxbeam-traces``: a top-level call of a program built with ``quick_jit(..., persist=True)``,
``batch_jit(..., persist=True)`` or ``persistent_jit`` (the rollout and the emulator, :func:`jaxbeam.assess`'s
metrics, a sweep's batch, the path table, the phase-plane start and the optax backend's breaks and solver) stores
its traced and lowered program (a :mod:`jax.export` artefact: StableHLO, no Python code) on its first call, and
later processes call that instead of tracing. Measured in second processes (2-core CPU, side by side with the
compilation cache alone): a notebook's first ``jb.simulate`` of the paper scenario 1.02–1.11 s → 0.58–0.60 s and
``jb.emulate`` 0.33–0.35 s → 0.19–0.20 s; ``jaxbeam optimize`` 5.3 s → 3.1–3.3 s with optax and 4.1–4.6 s →
3.3 s with CasADi; ``jaxbeam sweep`` (20 formations) 5.5–5.7 s → 4.5–5.0 s. Calling a stored program still
lowers a small wrapper, and JAX then loads its LAPACK kernels (SciPy, ~0.15 s once a process).

An entry is keyed by the program's name, its static arguments, the structure, shapes and dtypes of the others, JAX's
tracing configuration, the versions of JAX, jaxlib, NumPy, optax and the device, and a digest of jaxbeam's own
source, so an edited jaxbeam, another JAX or optax or another shape never meets a stale entry; a process whose
jaxbeam files change after its import stores and loads nothing. A call whose arguments hold a class from outside
jaxbeam (a user's own motion or integrator), that runs under ``jax.disable_jit``, on several devices or with arrays
off the default device is traced as usual, and so is a program whose outputs are weakly typed.
``JAXBEAM_TRACE_CACHE=off`` (or ``traces=False``) keeps the compilation cache alone: do so in a process that
patches jaxbeam's own functions, whose Python a stored program never runs. The entries are small (~50 kB); the
directory may be deleted at any time.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import os
import tempfile
from pathlib import Path

import jax
from jax import export

from jaxbeam._pytree import serializable

__all__ = ["CACHE_ENV", "TRACES", "TRACE_ENV", "default_cache_dir", "enable_compilation_cache", "trace_directory"]

CACHE_ENV = "JAXBEAM_CACHE_DIR"
TRACE_ENV = "JAXBEAM_TRACE_CACHE"  # off: the compilation cache alone
TRACES = "jaxbeam-traces"  # the trace cache's subdirectory of the compilation cache's directory
_OFF = ("", "0", "off", "false", "no")
_FORMAT = "1"  # the layout of an entry's key: bump when it changes
_traces: Path | None = None  # the trace cache's directory, once enable_compilation_cache has set it


def default_cache_dir() -> Path | None:
    """The cache directory the environment asks for (see the module docstring); None when it is turned off, when
    JAX's own ``JAX_COMPILATION_CACHE_DIR`` is set (the user's JAX configuration wins) or when there is no home
    directory to put it in."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = Path.home() / ".cache"
        except RuntimeError:  # no home directory known
            return None
    return Path(base) / "jaxbeam" / "xla"


def enable_compilation_cache(
    directory: str | os.PathLike | None = None, *, min_compile_time_s: float = 0.0, traces: bool | None = None
):
    """Turns on JAX's persistent compilation cache and jaxbeam's trace cache beside it, so programs compiled (and,
    for jaxbeam's main programs, traced) once are loaded by later processes.

    Call it before the first compilation of the process (JAX opens the cache then).

    Args:
        directory: where to keep the compiled programs (created if missing); default :func:`default_cache_dir`.
        min_compile_time_s: programs that compiled faster than this are not stored (default 0: every program; storing a
            trivial program costs about what compiling it does).
        traces: also turn on the trace cache (see the module docstring); default True unless the environment
            variable ``JAXBEAM_TRACE_CACHE`` is ``off`` (``0``, ``false``, ``no``). Leave it off in a process that
            patches jaxbeam's own functions: a stored program never runs their Python.

    Returns:
        The directory in use, or None when the environment turns the cache off (``JAXBEAM_CACHE_DIR=off``) and
        no ``directory`` is given: JAX's configuration is then left as it was.

    Raises:
        ValueError: the directory cannot be created (the message names it and the variable to set).
    """
    path = default_cache_dir() if directory is None else Path(directory).expanduser()
    if path is None:
        return None
    if not isinstance(min_compile_time_s, int | float) or min_compile_time_s < 0:
        raise ValueError(f"min_compile_time_s={min_compile_time_s!r} must be a number of seconds >= 0")
    if traces is None:
        traces = os.environ.get(TRACE_ENV, "on").strip().lower() not in _OFF[1:]
    elif not isinstance(traces, bool):
        raise ValueError(f"traces={traces!r} must be True, False or None (the environment's {TRACE_ENV})")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(
            f"cannot create the compilation cache directory {str(path)!r} ({err.strerror}); set {CACHE_ENV} to a "
            f"writable directory, or {CACHE_ENV}=off"
        ) from None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    global _traces
    _traces = path / TRACES if traces else None
    return path


def trace_directory() -> Path | None:
    """The trace cache's directory (see the module docstring), or None while it is off: until
    :func:`enable_compilation_cache` has turned the caches on in this process."""
    return _traces


# --- the trace cache -------------------------------------------------------------------------------------------


def _source_digest() -> str:
    """A digest of every module of the installed jaxbeam (read from disk)."""
    digest = hashlib.sha256()
    for source in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    return digest.hexdigest()


_IMPORTED_SOURCE = _source_digest()  # when jaxbeam was imported: the code this process runs


def _source_unchanged() -> bool:
    """jaxbeam's files still read as they did when it was imported. An editable install edited since (or a
    module reloaded after an edit) runs code the digest does not describe: the trace cache then stays off."""
    return _source_digest() == _IMPORTED_SOURCE


@functools.cache
def _versions() -> tuple[str, ...]:
    """The versions of everything a trace runs (optax's transformations, NumPy's constants, JAX itself)."""
    found = []
    for name in ("jax", "jaxlib", "numpy", "optax", "ml_dtypes"):
        try:
            found.append(f"{name}=={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            found.append(f"{name} missing")
    return tuple(found)


def _tracing_configuration() -> str:
    """JAX's configuration that changes what a trace gives (x64, dtype promotion, matmul precision, …): the values
    JAX's own jit cache is keyed by, less any object without a stable repr. Empty when JAX does not say."""
    try:
        from jax._src import config as jax_config  # noqa: PLC0415 - internal; absent: the key says less

        values = jax_config.trace_context()
    except (ImportError, AttributeError):
        return ""
    return repr([repr(v) for v in values if " at 0x" not in repr(v)])


def _environment() -> str:
    device = jax.devices()[0]
    return repr((_FORMAT, _versions(), device.platform, device.client.platform_version, device.device_kind))


def _storable_here(leaves) -> bool:
    """One device, jit not disabled (``jax.disable_jit`` runs the Python body, which a stored program skips), no
    default device of the user's and every array on the default device: a program is exported for one device."""
    if jax.device_count() != 1 or jax.config.jax_disable_jit or jax.config.jax_default_device is not None:
        return False
    device = jax.devices()[0]
    return all(x.devices() == {device} for x in leaves if isinstance(x, jax.Array))


def _ours(value) -> bool:
    """A value whose repr says all a trace depends on: a Python scalar or string, or a jaxbeam dataclass."""
    if value is None or isinstance(value, bool | int | float | str):
        return True
    module = type(value).__module__ or ""
    return dataclasses.is_dataclass(value) and (module == "jaxbeam" or module.startswith("jaxbeam."))


def _node_types_ours(treedef) -> bool:
    """Every node of ``treedef`` is a builtin container or a jaxbeam class registered for serialisation as itself
    (a class of a reloaded module is not: its name still belongs to the class it replaced)."""
    data = treedef.node_data()
    if data is not None and (data[0].__module__ or "") != "builtins" and not serializable(data[0]):
        return False
    return all(_node_types_ours(child) for child in treedef.children())


_signature = functools.cache(inspect.signature)


@functools.cache
def _parameters(fun) -> tuple[str, ...] | None:
    """The names of ``fun``'s parameters in order; None when it takes ``*args`` or ``**kwargs``."""
    params = _signature(fun).parameters.values()
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    if any(p.kind not in named for p in params):
        return None
    return tuple(p.name for p in params)


def _entry_key(fun, static_argnames, args, kwargs):
    """``(key, static, dynamic_names, dynamic)``: the entry's key, the static arguments and the others, or None
    when this call cannot be stored (a function without a qualified name, a class from outside jaxbeam, an
    argument JAX cannot describe, a JAX without the APIs used)."""
    name = f"{getattr(fun, '__module__', None)}.{getattr(fun, '__qualname__', None)}"
    if "None" in name.split(".") or not inspect.isfunction(fun) or not hasattr(jax, "typeof"):
        return None
    names = _parameters(fun)
    if names is None:
        return None
    try:
        bound = _signature(fun).bind(*args, **kwargs)
    except TypeError:
        return None  # the jitted call raises the usual error
    bound.apply_defaults()
    static = {n: bound.arguments[n] for n in names if n in static_argnames}
    dynamic_names = tuple(n for n in names if n not in static_argnames)
    dynamic = tuple(bound.arguments[n] for n in dynamic_names)
    if not all(_ours(v) for v in static.values()):
        return None
    leaves, treedef = jax.tree.flatten(dynamic)
    if not _node_types_ours(treedef) or not _storable_here(leaves):
        return None
    try:
        avals = [str(jax.typeof(x)) for x in leaves]
    except TypeError:
        return None
    material = repr(
        (
            _environment(),
            _IMPORTED_SOURCE,
            _tracing_configuration(),
            name,
            sorted((n, type(v).__qualname__, repr(v)) for n, v in static.items()),
            str(treedef),
            avals,
        )
    )
    return hashlib.sha256(material.encode()).hexdigest(), static, dynamic_names, dynamic


_calls: dict = {}  # (function, entry key, compiler options) → the stored program's jitted call, or _UNSTORABLE
_UNSTORABLE = object()  # a program this process calls as jitted: jax.export refused it, or its first call failed
_called: set = set()  # slots whose stored program has run once


def _load(path: Path):
    try:
        return export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # noqa: BLE001 - missing, truncated, from another version: traced anew and overwritten
        return None


def _store(path: Path, exported) -> None:
    """Writes the entry atomically; a cache that cannot be written (read-only, full) is left as it is."""
    try:
        blob = exported.serialize()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(blob)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except Exception:  # noqa: BLE001 - a tree that does not serialise, an OSError: this call still runs
        return


def _exported(fun, static, dynamic_names, dynamic, path: Path):
    """The program for ``path``: loaded, or exported now and stored; None when it cannot be (jaxbeam's source has
    changed since its import, jax.export refuses it, or its outputs are weakly typed, which a stored program would
    not keep)."""
    if not _source_unchanged():  # the code this process runs may not be the code the digest describes
        return None
    exported = _load(path)
    if exported is not None:
        return exported

    def closed(*values):
        return fun(**dict(zip(dynamic_names, values, strict=True)), **static)

    try:
        exported = export.export(jax.jit(closed))(*dynamic)
    except Exception:  # noqa: BLE001 - not exportable; a user's error is raised again by the jitted call
        return None
    if any(getattr(aval, "weak_type", False) for aval in exported.out_avals):
        return None
    _store(path, exported)
    return exported


def call_persisted(fun, jitted, static_argnames, compiler_options, args, kwargs):
    """``jitted(*args, **kwargs)`` through the trace cache (see the module docstring) while it is on.

    ``jitted`` is ``jax.jit(fun, static_argnames=static_argnames, compiler_options=compiler_options)``; it runs
    the call when the trace cache is off, when the call cannot be stored (several devices, ``jax.disable_jit``,
    a class from outside jaxbeam, …) or when jaxbeam's source has changed since it was imported. Otherwise the
    program is the stored one (loaded once a process) or, on the first call of its key, exported here, stored
    and called; if its first call fails, the process calls ``jitted`` for it from then on.
    """
    directory = _traces
    keyed = None if directory is None else _entry_key(fun, static_argnames, args, kwargs)
    if keyed is None:
        return jitted(*args, **kwargs)
    key, static, dynamic_names, dynamic = keyed
    slot = (fun, key, repr(sorted(compiler_options.items())))
    call = _calls.get(slot)
    if call is None:
        exported = _exported(fun, static, dynamic_names, dynamic, directory / f"{key}.exported")
        call = _UNSTORABLE if exported is None else jax.jit(exported.call, compiler_options=compiler_options)
        _calls[slot] = call
    if call is _UNSTORABLE:
        return jitted(*args, **kwargs)
    if slot in _called:
        return call(*dynamic)
    try:
        result = call(*dynamic)
    except Exception:  # noqa: BLE001 - a stored program that does not fit after all: traced as usual
        _calls[slot] = _UNSTORABLE
        return jitted(*args, **kwargs)
    _called.add(slot)
    return result
