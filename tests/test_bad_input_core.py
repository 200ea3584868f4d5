"""Bad input to the core API: each case names the argument and the value."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb

FORMATION_CASES = [
    (dict(beam_length=0.0), "beam_length"),
    (dict(beam_length=-1.0), "beam_length"),
    (dict(beam_length=float("nan")), "beam_length"),
    (dict(half_track=0.0), "half_track"),
    (dict(half_track=float("inf")), "half_track"),
    (dict(hitch_offset=0.0), "hitch_offset"),
    (dict(hitch_offset=-0.1), "hitch_offset"),
    (dict(wheel_radius=-0.05), "wheel_radius"),
    (dict(attach=(0.5,)), "attach"),
    (dict(attach=(0.2, 0.2)), "coincident"),
    (dict(attach=(0.5, 0.0, 0.0)), "coincident"),
    (dict(attach=(0.8, -0.5)), "off the beam"),
    (dict(attach=(0.5, float("nan"))), "attach"),
    (dict(attach=((0.5, -0.5),)), "attach"),
    (dict(beam_length="long"), "beam_length"),
    (dict(beam_length=1 + 2j), "beam_length"),
    (dict(beam_length=np.array([1.0, 2.0]), half_track=0.09), "half_track"),
]


@pytest.mark.parametrize(("kwargs", "needle"), FORMATION_CASES)
def test_formation_rejects(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        jb.Formation(**kwargs)


def test_error_names_value():
    with pytest.raises(ValueError, match=r"hitch_offset=0\.0.*l3"):
        jb.Formation(hitch_offset=0.0)


@pytest.mark.parametrize(
    ("fn", "args", "needle"),
    [
        (jb.inverse_kinematics, (jnp.zeros(2), jnp.zeros(2), jnp.zeros(3)), "pose"),
        (jb.inverse_kinematics, (jnp.zeros(3), jnp.zeros(3), jnp.zeros(3)), "beta_f"),
        (jb.inverse_kinematics, (jnp.zeros(3), jnp.zeros(2), jnp.zeros((1, 3))), "twist"),
        (jb.forward_kinematics, (jnp.zeros(3), jnp.zeros(2), jnp.zeros(4)), "wheel_rates"),
        (jb.forward_kinematics, (jnp.zeros(3), jnp.zeros(2), jnp.zeros((2, 2), jnp.complex64)), "wheel_rates"),
        (jb.constraint_matrix, (jnp.zeros(8),), "q"),
    ],
)
def test_functions_reject_wrong_shapes(fn, args, needle):
    with pytest.raises(ValueError, match=needle):
        fn(jb.Formation(), *args)


def test_stack_rejects_mixed_robot_counts_and_empty():
    with pytest.raises(ValueError, match="robot counts"):
        jb.stack([jb.Formation(), jb.Formation(attach=(0.5, 0.0, -0.5))])
    with pytest.raises(ValueError, match="empty"):
        jb.stack([])


def test_integer_inputs_are_promoted():
    w, _ = jb.inverse_kinematics(jb.Formation(beam_length=2), [0, 0, 0], [0, 0], [1, 0, 0])
    np.testing.assert_allclose(w, 20.0)
