"""Strict test configuration: float64 numerics, deterministic hypothesis profile, shared jitted functions."""

import os
import pathlib

# A persistent XLA compilation cache shared by the test workers, the notebook kernels and the child processes the
# tests start (all inherit the environment): most of the suite's time is compiling, and many programs repeat.
_CACHE = pathlib.Path(__file__).resolve().parent.parent / ".jax_cache"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")  # 0.5 measured 455-460 s, 0.1 426 s
# The command line turns on its own cache in the user's cache folder (jaxbeam.cache); in tests it leaves the one above
# alone, unless a test asks for it (tests/test_cache.py).
os.environ["JAXBEAM_CACHE_DIR"] = "off"
# XLA:CPU's MLIR fusion emitters compile the suite's programs ~35% slower than the classic emitters, at equal run
# time, and LLVM at optimisation level 0 compiles ~25% faster again for ~1.2-1.8x the run time
# (benchmarks/compile_flags.py measures all three side by side); the suite is mostly compiling: 1356 s -> 1106 s on
# one slow day of this 2-core machine. Test processes only.
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=false".strip()
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ['XLA_FLAGS']} --xla_backend_optimization_level=0"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import hypothesis  # noqa: E402

hypothesis.settings.register_profile(
    "ci",
    max_examples=25,
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[hypothesis.HealthCheck.too_slow],
)
hypothesis.settings.register_profile("dev", max_examples=60, deadline=None)
hypothesis.settings.load_profile("ci" if os.environ.get("CI") else "dev")


# Shared scenarios, built once per session: every rollout compiles once per (track shape, n_steps), so tests that
# can use the same course and step share one compilation.
import pytest  # noqa: E402

import jaxbeam as jb  # noqa: E402


@pytest.fixture(scope="session")
def course():
    """The paper's default corner course and its default profile (peak 0.2 m/s)."""
    track = jb.corner_track()
    return track, jb.speed_profile(track, peak_speed=0.2)


@pytest.fixture(scope="session")
def paper_run(course):
    """The default formation on the default course at dt = 0.01 s, and its emulation."""
    track, profile = course
    f = jb.Formation()
    traj = jb.simulate(f, track, profile, dt=0.01)
    return f, traj, jb.emulate(f, traj)


@pytest.fixture(scope="session")
def short_course():
    """A short track (straight, a 69° left corner, straight) for cheap rollouts at dt = 0.05 s."""
    track = jb.make_track([jb.Straight(0.5), jb.Corner(0.6, 1.2, 0.3), jb.Straight(0.3)])
    return track, jb.speed_profile(track, 0.25, max_accel=0.2)


# The longest units first, so that two workers finish together (longest-processing-time-first scheduling), by
# their measured times (s, one clean-clone run): test_manoeuvre 127, test_optimize 114, test_cli 87, notebook 04
# 56, test_batch 57, test_tracking 55, notebook 05 38, test_control 38, test_docs 32, test_kinematics 30, notebook
# 06 30, test_plot 29, test_rollout 27, test_track 25; every other unit takes under 16 s. Notebook 04 comes right
# after test_tracking, so that it usually starts once test_tracking has ended: the notebook solves test_tracking's
# problems on its shapes, whose compilations the persistent cache then holds (measured: cell 2 12.9 -> 8.3 s, and
# cell 8 loads the tracking solve). This order holds only with pytest-xdist's --no-loadscope-reorder
# (pyproject.toml's addopts): by default xdist hands out the units with the most tests first, which ran the
# notebooks last and left one worker idle for the final 50 s.
_FIRST = (  # a module, or a notebook test by the start of its id
    "test_manoeuvre",
    "test_optimize",
    "test_cli",
    "test_tracking",
    "test_notebooks::test_notebook_runs[04",
    "test_batch",
    "test_notebooks::test_notebook_runs[05",
    "test_control",
    "test_docs",
    "test_kinematics",
    "test_notebooks::test_notebook_runs[06",
    "test_plot",
    "test_rollout",
    "test_track",
)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist, a module's tests stay on one worker (they share its fixtures and compilations), except
    the notebooks, which have none and are the longest tests: each may run on whichever worker is free. The
    longest units are handed out first."""
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] != "test_notebooks":
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))

    def rank(item):  # a module by its name (a substring would also match test names, e.g. test_cli's test_optimize_*)
        module = item.module.__name__.rsplit(".", 1)[-1]
        name = f"{module}::{item.name}"
        return next(
            (i for i, key in enumerate(_FIRST) if key == module or ("::" in key and name.startswith(key))), len(_FIRST)
        )

    items.sort(key=rank)  # stable: collection order within a unit and among the rest
