"""jaxbeam.formation: the fields a Formation stores, built concretely, under a trace, and stacked."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb


def test_concrete_fields_are_arrays_of_the_default_float():
    f = jb.Formation(beam_length=2, half_track=np.float32(0.1), attach=[1, 0, -1])
    for name in ("beam_length", "hitch_offset", "wheel_radius", "attach"):
        value = getattr(f, name)
        assert isinstance(value, jax.Array) and value.dtype == jnp.float64 and not value.weak_type, name
    assert f.half_track.dtype == jnp.float32  # a float dtype given is kept
    np.testing.assert_array_equal(f.attach, [1.0, 0.0, -1.0])
    np.testing.assert_array_equal(jb.Formation(beam_length=1.4).attach, [0.7, -0.7])


def test_built_from_python_numbers_inside_jit_and_stacked():
    """The defaults and Python numbers inside a trace are constants (checked as NumPy before they are lifted), so
    a formation can be built, stacked and used inside ``jit`` from a traced field and literal others."""

    @jax.jit
    def offsets(h):
        batch = jb.stack([jb.Formation(hitch_offset=h), jb.Formation(beam_length=1.2)])
        return batch.hitch_offset, batch.attach

    hitch, attach = offsets(0.3)
    np.testing.assert_array_equal(hitch, [0.3, 0.1])
    np.testing.assert_array_equal(attach, [[0.5, -0.5], [0.6, -0.6]])
    with pytest.raises(ValueError, match="beam_length=-1.0 is invalid"):
        jax.jit(lambda h: jb.Formation(beam_length=-1.0).hitch_offset + h)(0.0)  # a literal is still checked


def test_stack_of_concrete_formations_equals_jnp_stack():
    fs = [jb.Formation(hitch_offset=h, attach=(0.5, 0.1, -0.5)) for h in (0.1, 0.2, 0.15)]
    batch = jb.stack(fs)
    want = jax.tree.map(lambda *xs: jnp.stack(xs), *fs)
    for got, expected in zip(jax.tree.leaves(batch), jax.tree.leaves(want), strict=True):
        assert isinstance(got, jax.Array) and got.dtype == expected.dtype and got.shape == expected.shape
        np.testing.assert_array_equal(got, expected)
