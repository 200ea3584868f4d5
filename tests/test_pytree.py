"""The one pytree mechanism: frozen dataclasses whose static fields are tree structure, registered for
jax.export's serialisation under their qualified names (the trace cache), a reloaded class refused."""

import jax
import numpy as np
from jax import export

from jaxbeam import _pytree
from jaxbeam._pytree import pytree_dataclass, serializable


@pytree_dataclass(static=("mode", "sizes"))
class Box:
    value: jax.Array
    mode: str = "a"
    sizes: tuple = (1, 2)


def test_a_dataclass_round_trips_through_an_exported_program():
    box = Box(np.arange(3.0), "b", (4, (5, 6)))
    exported = export.deserialize(export.export(jax.jit(lambda b: Box(b.value * 2, b.mode, b.sizes)))(box).serialize())
    out = exported.call(box)
    assert isinstance(out, Box) and (out.mode, out.sizes) == ("b", (4, (5, 6)))  # JSON's lists back as tuples
    np.testing.assert_array_equal(out.value, [0.0, 2.0, 4.0])
    assert serializable(Box)


def test_a_class_redefined_under_a_taken_name_is_not_serializable():
    """As after importlib.reload: the name still belongs to the first class, so programs taking the new one are
    never stored (they would be rebuilt with the old class and refuse the new one's values)."""

    class Again:
        value: jax.Array

    Again.__name__ = Again.__qualname__ = "Box"  # the same qualified name, as a reloaded module's class has
    again = pytree_dataclass(Again)
    assert _pytree._REGISTERED[f"{Box.__module__}.Box"] is Box
    assert serializable(Box) and not serializable(again)
