"""The geometry of a beam formation: ``Formation``, a frozen pytree of parameters.

A formation is ``n >= 2`` two-wheeled (differential-drive) robots hitched through revolute joints at points
H_i along one rigid beam of length l. Every float field is a pytree leaf, so a batch of formations is a
``Formation`` whose leaves carry a leading batch axis (see :func:`stack`) and can be ``jax.vmap``-ed and
differentiated. The number of robots is the static last axis of ``attach``.

Defaults (documented choices, see the README's "Defaults" section):

* ``beam_length = 1.0`` m — the paper's l (§5).
* ``half_track = 0.091`` m — AmigoBot half wheel track l1 from ARIA odometry (1/DiffConvFactor, 0.011).
* ``hitch_offset = 0.10`` m — our choice for l3 (the paper gives none): about a third of the AmigoBot's
  0.33 m length, hitch ahead of the axle.
* ``wheel_radius = 0.05`` m — AmigoBot wheel radius r (community model).
* ``attach = (+l/2, -l/2)`` — the paper's hitch points, robot 1 at +l/2.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam._compile import array_namespace, device_array
from jaxbeam._pytree import pytree_dataclass

__all__ = ["Formation", "stack"]

_SCALARS = ("beam_length", "half_track", "hitch_offset", "wheel_radius")
_MEANING = {
    "beam_length": "the beam length l in metres",
    "half_track": "half the wheel track l1 in metres (axle centre A to each wheel)",
    "hitch_offset": "the distance l3 in metres from the axle centre A forward to the hitch H",
    "wheel_radius": "the wheel radius r in metres",
}


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _as_float_array(name: str, value):
    try:
        arr = np.asarray(value)
    except Exception as err:  # noqa: BLE001 - report any conversion failure the same way
        raise ValueError(f"Formation: {name}={value!r} is not a number or array of numbers") from err
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"Formation: {name}={value!r} is not a number or array of numbers")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"Formation: {name}={value!r} is complex; give a real number")
    if isinstance(value, jax.Array) and jnp.issubdtype(value.dtype, jnp.floating):
        return value
    # NumPy in the dtype JAX will store (float64 is float32 without x64): checked, then lifted (device_array)
    return arr.astype(jax.dtypes.canonicalize_dtype(arr.dtype) if np.issubdtype(arr.dtype, np.floating) else float)


def _validate(f: Formation) -> None:
    """Checks a concrete formation; raises ValueError naming the field, its value and the fix."""
    batch_shape = np.shape(f.beam_length)
    for name in _SCALARS:
        v = np.asarray(getattr(f, name))
        if v.shape != batch_shape:
            raise ValueError(
                f"Formation: {name} has shape {v.shape} but beam_length has shape {batch_shape}; "
                "give one number per formation (a batch shares one leading shape)"
            )
        bad = ~np.isfinite(v) | (v <= 0)
        if np.any(bad):
            bad_value = float(v[bad].flat[0] if v.ndim else v)
            fix = "a finite number > 0"
            if name == "hitch_offset":
                fix += " (the inverse kinematics divide by l3; hitch points behind the axle are not modelled)"
            raise ValueError(f"Formation: {name}={bad_value!r} is invalid; {name} is {_MEANING[name]}, give {fix}")
    a = np.asarray(f.attach)
    if a.ndim != len(batch_shape) + 1 or a.shape[:-1] != batch_shape:
        raise ValueError(
            f"Formation: attach has shape {a.shape}; expected {batch_shape + ('n',)} "
            "(one signed position per robot along the beam, in metres from its centre M)"
        )
    n = a.shape[-1]
    if n < 2:
        raise ValueError(f"Formation: attach={a.tolist()} describes {n} robot(s); a beam formation needs >= 2 robots")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"Formation: attach={a.tolist()} contains NaN or inf; give finite positions in metres")
    half = np.asarray(f.beam_length)[..., None] / 2
    tol = 1e-9 * np.maximum(half, 1.0)
    if np.any(np.abs(a) > half + tol):
        raise ValueError(
            f"Formation: attach={a.tolist()} has points off the beam; each must lie in [-l/2, l/2] = "
            f"[{-half.max():g}, {half.max():g}] m"
        )
    gaps = np.abs(a[..., :, None] - a[..., None, :])
    if np.any(np.where(np.eye(n, dtype=bool), np.inf, gaps) < 1e-9):
        raise ValueError(
            f"Formation: attach={a.tolist()} has coincident hitch points; give {n} distinct positions along the beam"
        )


@pytree_dataclass
class Formation:
    """Geometry of n robots hitched to one rigid beam (paper Fig. 1), a pytree of float arrays.

    Args:
        beam_length: l in the paper, metres; shape () or a batch shape (B,).
        half_track: l1, metres from the axle centre A_i to each wheel centre B_i / C_i.
        hitch_offset: l3, metres from the axle centre A_i forward to the hitch point H_i (> 0).
        wheel_radius: r, metres.
        attach: signed positions of the hitch points H_i along the beam axis from its centre M, metres,
            shape (n,) (or (B, n) for a batch). Default (+l/2, -l/2): robot 1 at the beam's front end.

    Built from concrete values it is validated at once (``ValueError`` names the field and the value).
    Inside ``jit``/``vmap``/``grad`` the fields are tracers and are not checked.

    Example:
        >>> import jaxbeam as jb
        >>> f = jb.Formation(beam_length=1.0, half_track=0.09, hitch_offset=0.10, wheel_radius=0.05)
        >>> f.n_robots
        2
    """

    beam_length: jax.Array = 1.0
    half_track: jax.Array = 0.091
    hitch_offset: jax.Array = 0.10
    wheel_radius: jax.Array = 0.05
    attach: jax.Array | None = None

    def __post_init__(self):
        traced = any(_is_traced(getattr(self, k)) for k in _SCALARS + ("attach",))
        converted = {}
        for name in _SCALARS:
            value = getattr(self, name)
            converted[name] = jnp.asarray(value) if traced else _as_float_array(name, value)
        if self.attach is None:
            xp = jnp if traced else np  # concrete: NumPy, no program compiled per shape
            half = xp.asarray(converted["beam_length"]) / 2
            converted["attach"] = xp.stack([half, -half], axis=-1)
        else:
            converted["attach"] = jnp.asarray(self.attach) if traced else _as_float_array("attach", self.attach)
        for name, value in converted.items():
            object.__setattr__(self, name, value)
        if not traced:  # inside jit/vmap/grad the values are unknown now; shapes are checked by the functions
            _validate(self)
            for name, value in converted.items():  # checked concrete values, lifted (a constant inside a trace)
                object.__setattr__(self, name, device_array(value))

    @property
    def n_robots(self) -> int:
        """Number of robots n (static: the last axis of ``attach``)."""
        return int(jnp.shape(self.attach)[-1])

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch shape, () for a single formation."""
        return tuple(jnp.shape(self.beam_length))


def stack(formations: Sequence[Formation]) -> Formation:
    """Stacks formations with the same number of robots into one batched ``Formation`` (leading axis B).

    Example:
        >>> import jax, jaxbeam as jb
        >>> fb = jb.stack([jb.Formation(hitch_offset=h) for h in (0.1, 0.2)])
        >>> fb.batch_shape
        (2,)
    """
    formations = list(formations)
    if not formations:
        raise ValueError("stack: formations is empty; give at least one Formation")
    counts = {f.n_robots for f in formations}
    if len(counts) != 1:
        raise ValueError(f"stack: formations have different robot counts {sorted(counts)}; batch equal counts")
    return jax.tree.map(_stacked, *formations)


def _stacked(*xs):
    """The leaves stacked on a new leading axis; concrete ones by NumPy (no program compiled per shape)."""
    xp = array_namespace(*xs)
    return device_array(xp.stack([xp.asarray(x) for x in xs]))
