"""JAX's persistent compilation cache for jaxbeam's programs: a second process skips XLA's compile.

The command line turns it on (:func:`enable_compilation_cache`); in a notebook call it once, before the first
rollout. The directory is, in order: the ``directory`` argument; the environment variable ``JAXBEAM_CACHE_DIR``
(``off``, ``0`` or empty turns the cache off: nothing is changed); none when JAX's own
``JAX_COMPILATION_CACHE_DIR`` is set (JAX then uses that); ``$XDG_CACHE_HOME/jaxbeam/xla``;
``~/.cache/jaxbeam/xla``. Entries are keyed by the program, the JAX/XLA versions and the device, so a stale entry
is never used; the directory may be deleted at any time. The test suite sets ``JAXBEAM_CACHE_DIR=off`` (its own
cache is configured by tests/conftest.py), so the command line leaves JAX's configuration alone there.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["CACHE_ENV", "default_cache_dir", "enable_compilation_cache"]

CACHE_ENV = "JAXBEAM_CACHE_DIR"
_OFF = ("", "0", "off", "false", "no")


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


def enable_compilation_cache(directory: str | os.PathLike | None = None, *, min_compile_time_s: float = 0.0):
    """Turns on JAX's persistent compilation cache, so programs compiled once are loaded by later processes.

    Call it before the first compilation of the process (JAX opens the cache then).

    Args:
        directory: where to keep the compiled programs (created if missing); default :func:`default_cache_dir`.
        min_compile_time_s: programs that compiled faster than this are not stored (default 0: every program; storing a
            trivial program costs about what compiling it does).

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
    return path
