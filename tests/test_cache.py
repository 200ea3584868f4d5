"""The persistent compilation cache the command line turns on: where it lives, how it is turned off, that it fills."""

import collections
import functools
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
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


# --- the trace cache -----------------------------------------------------------------------------------------------

TRACED = textwrap.dedent(
    """
    import sys, jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxbeam as jb
    rollout = sys.modules["jaxbeam.rollout"]  # the module (jb.rollout is the function)
    directory = sys.argv[1]
    if directory != "off":
        jb.enable_compilation_cache(directory)
    traced = []
    for name in ("_ik_source", "scan_samples"):  # run only while a rollout or an emulation is traced
        original = getattr(rollout, name)
        setattr(rollout, name, lambda *a, _f=original, _n=name, **k: (traced.append(_n), _f(*a, **k))[1])
    track = jb.make_track([jb.Straight(0.4), jb.Corner(0.5, 1.2, 0.2)])
    f = jb.Formation(beam_length=0.8)
    traj = jb.simulate(f, track, jb.speed_profile(track, 0.3), 0.1, integrator=sys.argv[2])
    emu = jb.emulate(f, traj, integrator=sys.argv[2])
    np.savez(sys.argv[3], *jax.tree.leaves((traj, emu)))
    print("traced", sorted(set(traced)))
    """
)


def _traced(tmp_path, directory, integrator, name):
    out = subprocess.run(
        [sys.executable, "-c", TRACED, str(directory), integrator, str(tmp_path / name)],
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    leaves = np.load(tmp_path / f"{name}.npz")
    return out.stdout.strip().splitlines()[-1], [leaves[k] for k in sorted(leaves, key=lambda k: int(k[4:]))]


def test_a_second_process_calls_the_stored_trace_and_gets_the_same_numbers(tmp_path):
    """Fresh processes: the first stores the rollout's and the emulation's traces, the second traces neither and
    returns the same bits as a process without any cache; another integrator is another entry, and an entry that
    does not load (truncated) is traced anew and replaced."""
    directory = tmp_path / "caches"
    traces = directory / cache.TRACES
    first, stored = _traced(tmp_path, directory, "rk4", "first")
    assert first == "traced ['_ik_source', 'scan_samples']"
    entries = sorted(traces.iterdir())
    assert len(entries) == 2 and all(p.suffix == ".exported" for p in entries)
    second, loaded = _traced(tmp_path, directory, "rk4", "second")
    assert second == "traced []"
    plain, reference = _traced(tmp_path, "off", "rk4", "plain")
    assert plain == "traced ['_ik_source', 'scan_samples']"
    for a, b, c in zip(stored, loaded, reference, strict=True):
        assert a.dtype == b.dtype == c.dtype and np.array_equal(a, c, equal_nan=True)
        assert np.array_equal(b, c, equal_nan=True)
    heun, _ = _traced(tmp_path, directory, "heun", "heun")
    assert heun == "traced ['_ik_source', 'scan_samples']"  # the integrator is part of the key
    assert len(list(traces.iterdir())) == 4
    big = max(entries, key=lambda p: p.stat().st_size)  # the rollout's: the larger program
    big.write_bytes(big.read_bytes()[:100])
    again, repaired = _traced(tmp_path, directory, "rk4", "again")
    assert again == "traced ['_ik_source', 'scan_samples']"  # the rollout's entry: traced anew
    assert big.stat().st_size > 100
    for a, c in zip(repaired, reference, strict=True):
        assert np.array_equal(a, c, equal_nan=True)


OPTIMISED = textwrap.dedent(
    """
    import sys, jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxbeam as jb
    from jaxbeam import _optax_backend, batch, metrics, path
    jb.enable_compilation_cache(sys.argv[1])
    traced = []
    for module, name in [(_optax_backend, "_solve_pool"), (_optax_backend, "planned_breaks"), (path, "rollout_steps"),
                         (metrics, "sample_metrics"), (batch, "_metrics_one")]:  # run only while a program is traced
        original = getattr(module, name)
        setattr(module, name, lambda *a, _f=original, _n=name, **k: (traced.append(_n), _f(*a, **k))[1])
    track = jb.make_track([jb.Straight(0.4), jb.Corner(0.5, 1.2, 0.2)])
    f, limits = jb.Formation(beam_length=0.8), jb.WheelLimits(8.0, 16.0)
    result = jb.optimize.time_optimal(f, track, limits, backend="optax", spans=12)
    traj = jb.simulate(f, track, result.profile, 0.1)
    report = jb.assess(f, traj, limits=limits)
    swept = jb.sweep(jb.stack([f, jb.Formation(beam_length=0.9)]), track, result.profile, dt=0.1, limits=limits)
    np.savez(sys.argv[2], *jax.tree.leaves((result.profile, report.metrics, swept)))
    print("traced", sorted(set(traced)))
    """
)


def test_the_optimiser_assess_and_sweep_programs_are_stored_and_called_in_a_second_process(tmp_path):
    """The path table, the optax backend's breaks and solver, assess's metrics and a sweep's batch: stored by the
    first process, called by the second without a trace (none of their bodies runs), none replaced, the same
    numbers."""
    directory = tmp_path / "caches"
    runs, inodes = [], []
    for name in ("first", "second"):
        out = subprocess.run(
            [sys.executable, "-c", OPTIMISED, str(directory), str(tmp_path / name)], capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr[-3000:]
        runs.append(out.stdout.strip().splitlines()[-1])
        inodes.append({p.name: p.stat().st_ino for p in (directory / cache.TRACES).iterdir()})
    assert runs[0] == "traced ['_metrics_one', '_solve_pool', 'planned_breaks', 'rollout_steps', 'sample_metrics']"
    assert runs[1] == "traced []"
    assert inodes[1] == inodes[0] and len(inodes[0]) >= 5  # loaded, not traced anew and replaced
    first, second = (np.load(tmp_path / f"{name}.npz") for name in ("first", "second"))
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])


Pair = collections.namedtuple("Pair", "a b")


def _program(formation, x, integrator, order=2):
    return x * formation.beam_length * order


def test_an_entry_is_keyed_by_everything_a_trace_depends_on(monkeypatch):
    """The key changes with the static arguments, the shapes, the dtypes, the tree structure and jaxbeam's source;
    a call holding a class from outside jaxbeam is not stored (its code is not in the digest)."""
    f, x = jb.Formation(), np.zeros(3)

    def key(*args, **kwargs):
        found = cache._entry_key(_program, ("integrator", "order"), args, kwargs)
        return None if found is None else found[0]

    base = key(f, x, jb.RK4())
    assert base == key(f, np.ones(3), jb.RK4(), order=2)  # the values are not part of the key
    others = [
        key(f, x, jb.Heun()),
        key(f, x, jb.RK4(), 1),
        key(f, np.zeros(4), jb.RK4()),
        key(f, np.zeros(3, np.float32), jb.RK4()),
        key(f, (x,), jb.RK4()),
        key(jb.Formation(attach=(0.5, 0.0, -0.5)), x, jb.RK4()),
    ]
    assert None not in others and len({base, *others}) == 1 + len(others)

    class Mine:  # a user's integrator: not a jaxbeam dataclass
        order = 4

        def step(self, *args):
            raise NotImplementedError

    assert key(f, x, Mine()) is None
    assert key(f, {"mine": Mine}, jb.RK4()) is None  # a leaf JAX cannot describe: the jitted call says why
    assert key(f, SimpleNamespace(a=1), jb.RK4()) is None
    assert key(f, Pair(x, x), jb.RK4()) is None  # a node type from outside jaxbeam
    assert key(f, (x, x), jb.RK4()) is not None
    monkeypatch.setattr(cache, "_IMPORTED_SOURCE", "an edited jaxbeam")
    assert key(f, x, jb.RK4()) not in (None, base)
    assert cache._entry_key(functools.partial(_program, f), ("integrator",), (x, jb.RK4()), {}) is None


def test_without_the_caches_a_persisted_program_is_the_jitted_one(monkeypatch):
    monkeypatch.setattr(cache, "_traces", None)
    calls = []

    def jitted(*args, **kwargs):
        calls.append((args, kwargs))
        return "jitted"

    assert cache.call_persisted(_program, jitted, ("integrator",), {}, (1, 2), {"integrator": 3}) == "jitted"
    assert calls == [((1, 2), {"integrator": 3})]


def _weak(x):
    return x * 2.0


def _strong(x):
    return x * 2.0


@pytest.fixture
def traces(tmp_path, monkeypatch):
    """The trace cache on in this process, in a temporary directory, with nothing of it kept afterwards."""
    monkeypatch.setattr(cache, "_traces", tmp_path / cache.TRACES)
    monkeypatch.setattr(cache, "_calls", {})
    monkeypatch.setattr(cache, "_called", set())
    return tmp_path / cache.TRACES


def _recording(fun, calls):
    jitted = jax.jit(fun)

    def call(*args, **kwargs):
        calls.append(args)
        return jitted(*args, **kwargs)

    return call


def test_what_is_never_stored_runs_as_jitted(traces, monkeypatch):
    """Weakly typed outputs (a stored program would not keep them), jax.disable_jit (the Python must run) and a
    jaxbeam whose files changed after its import (the code may not be what the digest says): the jitted call,
    nothing stored."""
    calls = []
    assert float(cache.call_persisted(_weak, _recording(_weak, calls), (), {}, (1.5,), {})) == 3.0
    assert calls == [(1.5,)] and not traces.exists()  # traced for the export, then called as jitted
    with jax.disable_jit():
        calls.clear()
        cache.call_persisted(_strong, _recording(_strong, calls), (), {}, (np.ones(2),), {})
        assert len(calls) == 1 and not traces.exists()
    monkeypatch.setattr(cache, "_IMPORTED_SOURCE", "the source before an edit")
    calls.clear()
    cache.call_persisted(_strong, _recording(_strong, calls), (), {}, (np.ones(2),), {})
    assert len(calls) == 1 and not traces.exists()
    monkeypatch.undo()


def test_a_stored_program_is_called_and_one_that_fails_falls_back(traces, monkeypatch):
    calls = []
    out = cache.call_persisted(_strong, _recording(_strong, calls), (), {}, (np.ones(2),), {})
    np.testing.assert_array_equal(out, [2.0, 2.0])
    assert calls == [] and len(list(traces.iterdir())) == 1  # exported, stored, called: never the jitted one
    monkeypatch.setattr(cache, "_calls", {})
    monkeypatch.setattr(cache, "_called", set())
    wrong = jax.export.export(jax.jit(lambda a, b: a + b))(np.ones(2), np.ones(2))  # two arguments, not one
    monkeypatch.setattr(cache, "_exported", lambda *a: wrong)
    out = cache.call_persisted(_strong, _recording(_strong, calls), (), {}, (np.ones(2),), {})
    np.testing.assert_array_equal(out, [2.0, 2.0])
    assert len(calls) == 1 and list(cache._calls.values()) == [cache._UNSTORABLE]


def test_traces_can_be_turned_off_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "_traces", None)
    monkeypatch.setenv(cache.TRACE_ENV, "off")
    assert cache.enable_compilation_cache(tmp_path / "a") == tmp_path / "a" and cache.trace_directory() is None
    monkeypatch.delenv(cache.TRACE_ENV)
    cache.enable_compilation_cache(tmp_path / "b", traces=False)
    assert cache.trace_directory() is None
    cache.enable_compilation_cache(tmp_path / "c")
    assert cache.trace_directory() == tmp_path / "c" / cache.TRACES
    with pytest.raises(ValueError, match="traces='yes' must be True, False or None"):
        cache.enable_compilation_cache(tmp_path / "d", traces="yes")
