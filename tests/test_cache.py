"""The persistent compilation cache the command line turns on: where it lives, how it is turned off, that it fills."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest

import jaxbeam as jb
from jaxbeam import cache
from jaxbeam.cli import main


def test_cache_directory_comes_from_the_environment_in_order(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    assert cache.default_cache_dir() is None  # the user's own JAX cache setting wins
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.default_cache_dir() == tmp_path / "xdg" / "jaxbeam" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache.default_cache_dir() == Path.home() / ".cache" / "jaxbeam" / "xla"
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "mine"))
    assert cache.default_cache_dir() == tmp_path / "mine"
    for off in ("off", "0", "", "OFF", "false"):
        monkeypatch.setenv(cache.CACHE_ENV, off)
        assert cache.default_cache_dir() is None


def test_off_leaves_jax_configuration_alone_and_bad_input_is_named(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    before = jax.config.jax_compilation_cache_dir
    assert jb.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == before
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="cannot create the compilation cache directory.*JAXBEAM_CACHE_DIR"):
        jb.enable_compilation_cache(blocker / "below")
    with pytest.raises(ValueError, match="min_compile_time_s=-1"):
        jb.enable_compilation_cache(tmp_path / "c", min_compile_time_s=-1)
    assert jax.config.jax_compilation_cache_dir == before


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    """Run in fresh processes (JAX opens its cache once per process): the first fills the directory from
    JAXBEAM_CACHE_DIR, the second compiles nothing new and reports cache hits."""
    script = textwrap.dedent(
        """
        import logging, jax, jax.numpy as jnp
        import jaxbeam as jb
        print("dir", jb.enable_compilation_cache())
        hits = []
        class Hits(logging.Handler):
            def emit(self, record):
                if "cache hit" in record.getMessage().lower():
                    hits.append(record.getMessage())
        logging.getLogger("jax._src.compiler").addHandler(Hits())
        logging.getLogger("jax._src.compiler").setLevel(logging.DEBUG)
        jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.arange(7.0)))
        print("hits", len(hits))
        """
    )
    env = {**os.environ, cache.CACHE_ENV: str(tmp_path / "xla")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    runs = [subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert f"dir {tmp_path / 'xla'}" in run.stdout
    entries = sorted(p.name for p in (tmp_path / "xla").iterdir())
    assert entries, "the first process stored nothing"
    assert "hits 0" in runs[0].stdout and "hits 0" not in runs[1].stdout


def test_a_cache_that_cannot_be_made_is_a_warning_on_the_command_line(monkeypatch, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "below"))
    assert main(["config", "--example"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jaxbeam config: warning: compilation cache off: cannot create")
