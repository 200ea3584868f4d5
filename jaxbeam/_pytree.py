"""One pytree mechanism for every parameter/state dataclass in jaxbeam.

``pytree_dataclass`` makes a frozen dataclass whose fields are pytree children, except those listed as
``static`` (hashable configuration, part of the tree structure). Unflattening bypasses ``__init__`` so that
validation in ``__post_init__`` runs only when a user builds an object, never when JAX rebuilds one from
tracers, shapes or sentinels (``jax.tree.map(jnp.shape, formation)`` works). Each class is also registered for
:mod:`jax.export`'s serialisation (its static fields as JSON), so a program taking or returning it can be stored
by the trace cache (:mod:`jaxbeam.cache`); ``serializable_namedtuple`` does the same for jaxbeam's NamedTuples.
"""

from __future__ import annotations

import dataclasses
import json

import jax
from jax import export


def pytree_dataclass(cls=None, *, static: tuple[str, ...] = ()):
    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        names = tuple(f.name for f in dataclasses.fields(cls))
        children = tuple(n for n in names if n not in static)
        statics = tuple(n for n in names if n in static)

        def flatten_with_keys(obj):
            kids = tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in children)
            return kids, tuple(getattr(obj, n) for n in statics)

        def flatten(obj):
            return tuple(getattr(obj, n) for n in children), tuple(getattr(obj, n) for n in statics)

        def unflatten(aux, kids):
            obj = object.__new__(cls)
            for n, v in zip(children, kids, strict=True):
                object.__setattr__(obj, n, v)
            for n, v in zip(statics, aux, strict=True):
                object.__setattr__(obj, n, v)
            return obj

        jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
        _register_serialization(cls)
        return cls

    return wrap if cls is None else wrap(cls)


_REGISTERED: dict[str, type] = {}  # serialised name → the class registered under it (this process)


def serializable(cls) -> bool:
    """Whether ``cls`` is registered for :mod:`jax.export`'s serialisation as itself: a class of a reloaded
    module is not (its name still belongs to the class it replaced), so a program taking it is never stored."""
    return _REGISTERED.get(f"{cls.__module__}.{cls.__qualname__}") is cls


def _static_to_json(aux) -> bytes:
    return json.dumps(list(aux), allow_nan=True).encode()  # TypeError for a value JSON cannot hold: not stored


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _static_from_json(data: bytes) -> tuple:
    """The static fields back, JSON's lists as the tuples they were (a static field is hashable: never a list)."""
    return tuple(_tuples(v) for v in json.loads(data))


def _register(register, cls, **kwargs) -> None:
    name = f"{cls.__module__}.{cls.__qualname__}"
    if register is None or name in _REGISTERED:
        return
    try:
        register(cls, serialized_name=name, **kwargs)
    except ValueError:  # taken outside this registry: leave it unregistered
        return
    _REGISTERED[name] = cls


def _register_serialization(cls) -> None:
    """Registers ``cls`` with :func:`jax.export.register_pytree_node_serialization` under its qualified name; a
    JAX without it, or a name registered already (a module reloaded in a notebook), leaves it unregistered: a
    program taking it is then traced in every process."""
    _register(
        getattr(export, "register_pytree_node_serialization", None),
        cls,
        serialize_auxdata=_static_to_json,
        deserialize_auxdata=_static_from_json,
    )


def serializable_namedtuple(cls):
    """Registers the NamedTuple ``cls`` (a pytree already) for :mod:`jax.export`'s serialisation under its
    qualified name, so a program taking or returning it can be stored by the trace cache; as for
    :func:`_register_serialization`, a JAX without it or a name taken leaves it unregistered."""
    _register(getattr(export, "register_namedtuple_serialization", None), cls)
    return cls
