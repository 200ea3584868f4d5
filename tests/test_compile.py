"""jaxbeam._compile: concrete values reach the device without a program of their own."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbeam._compile import QUICK_BATCH, batch_jit, device_array

VALUES = [np.arange(3.0), np.arange(3), np.float32([1, 2]), 1.0, 2, True, np.float64(1.5), np.zeros((2, 2), bool)]


@pytest.mark.parametrize("dtype", [None, float, np.float32, np.int32])
@pytest.mark.parametrize("value", VALUES, ids=lambda v: type(v).__name__ + str(np.shape(v)))
def test_device_array_is_jnp_asarray(value, dtype):
    want, got = jnp.asarray(value, dtype), device_array(value, dtype)
    assert isinstance(got, jax.Array)
    assert (got.dtype, got.weak_type, got.shape) == (want.dtype, want.weak_type, want.shape)
    np.testing.assert_array_equal(got, want)


def test_batch_jit_compiles_a_few_rows_quickly_and_a_batch_with_xlas_defaults():
    """The leading axis of the first argument's first leaf picks the program; inside a trace it is inlined."""
    double = batch_jit(lambda tree, scale: jax.tree.map(lambda x: scale * x, tree))
    for rows in (1, QUICK_BATCH, QUICK_BATCH + 1, 4 * QUICK_BATCH):
        tree = {"a": np.arange(rows * 3.0).reshape(rows, 3), "b": np.ones(rows)}
        np.testing.assert_array_equal(double(tree, 2.0)["a"], 2 * tree["a"])
    assert (double.quick._cache_size(), double.default._cache_size()) == (2, 2)  # one program per shape
    np.testing.assert_array_equal(double(1.5, 2.0), 3.0)  # a scalar is one row
    assert double.quick._cache_size() == 3
    inlined = jax.jit(lambda x: double({"a": x}, 3.0)["a"])(jnp.ones((2 * QUICK_BATCH, 2)))
    np.testing.assert_array_equal(inlined, 3.0)
    assert (double.quick._cache_size(), double.default._cache_size()) == (3, 2)  # inlined: no program of its own


def test_device_array_passes_arrays_and_tracers_to_jnp_asarray():
    x = jnp.arange(3.0)
    assert device_array(x) is x
    assert jax.jit(lambda t: device_array(t, jnp.float32))(x).dtype == jnp.float32


# Every program a fresh process compiles (lowers: the persistent cache still lowers) while it builds the paper's
# scenario, runs and emulates it, assesses it against limits, measures its clearance in a hallway, builds a free
# motion and steps the plant. Eager jax.numpy on concrete values would add one program per operation and shape
# (stage, convert_element_type, stack, true_divide, reduce_max, ...), and an eager lax.scan one per call.
_SCENARIO = """
import json, logging, re, jax, numpy as np
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_log_compiles", True)
names = []
class Names(logging.Handler):
    def emit(self, record):
        found = re.match(r"Finished jaxpr to MLIR module conversion jit\\((\\w+)\\)", record.getMessage())
        if found:
            names.append(found.group(1))
logger = logging.getLogger("jax._src.dispatch")
logger.addHandler(Names())
logger.propagate = False
import jaxbeam as jb
f, batch = jb.Formation(), jb.Formation(beam_length=[1.0, 1.2], half_track=[0.09] * 2, hitch_offset=[0.1] * 2,
                                        wheel_radius=[0.05] * 2)
track = jb.corner_track()
other = jb.make_track([jb.Straight(1.0), jb.Corner(0.8, 1.0, 0.3)])
profile = jb.speed_profile(track, peak_speed=0.2)
lengths = float(track.length), float(other.length)
traj = jb.simulate(f, track, profile, dt=0.01)
emulation = jb.emulate(f, traj)
limits = jb.WheelLimits(max_rate=8.0, max_accel=4.0)
report = jb.assess(f, traj, emulation, limits=limits)
hall = jb.hallway(1.2)
pose, beta_f, rates = (np.asarray(x) for x in (traj.pose, traj.beta_f, traj.wheel_rates))  # sliced by NumPy
bodies = jb.footprint_polygons(f, pose[:50], beta_f[:50])
space = jb.clearance(f, traj, hall)
free = jb.SplineMotion.rest_to_rest([0.0, 0.0, 0.0], [1.0, 0.5, 0.3], [[0.3, 0.1, 0.1], [0.6, 0.3, 0.2]], 4.0)
steps = [jb.control.plant_step(f, pose[k], beta_f[k], rates[k], 0.01) for k in (10, 20)]
print(json.dumps(names))
"""
OWN = {"_evaluate", "_ik_rollout", "_leading", "_emulation", "_padded", "_reduced"}  # jaxbeam's compiled cores
OWN |= {"_polygons", "_clearance", "_rest_controls", "_spline_pieces", "_plant_step"}


def test_building_running_and_assessing_a_scenario_compiles_only_jaxbeams_programs():
    out = subprocess.run([sys.executable, "-c", _SCENARIO], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    names = json.loads(out.stdout.strip().splitlines()[-1])
    assert {"_ik_rollout", "_reduced", "_clearance", "_plant_step"} <= set(names)  # the log was read
    assert set(names) <= OWN, f"eager programs: {sorted(set(names) - OWN)}"
    assert names.count("_plant_step") == 1  # a second step at other values reuses the program
