"""Sweep grids: the Cartesian product of formation geometries as one batch, and its results as tables.

:func:`grid` builds a batched :class:`~jaxbeam.formation.Formation` from values of its scalar fields
(``beam_length``, ``half_track``, ``hitch_offset``, ``wheel_radius``), in the order of
:func:`itertools.product` over the axes as given (the last axis varies fastest), and keeps the axes, so that
:func:`jaxbeam.sweep` results turn into columns (:meth:`Grid.table`, :meth:`Grid.to_dataframe`) or back into
arrays of the grid's shape for heatmaps (:meth:`Grid.reshape`).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks
from jaxbeam.formation import Formation
from jaxbeam.metrics import Metrics

__all__ = ["AXES", "Grid", "grid"]

#: The formation fields a grid may vary (``attach`` is not gridded; see :func:`grid`).
AXES = ("beam_length", "half_track", "hitch_offset", "wheel_radius")


@dataclasses.dataclass(frozen=True, eq=False)
class Grid:
    """A grid of formations: B = prod(shape) geometries, row b the b-th combination of the axes.

    Attributes:
        formations: the batched :class:`~jaxbeam.formation.Formation` (leading axis B), e.g. for
            :func:`jaxbeam.sweep`.
        axes: gridded field name → (len,) values, in the order given to :func:`grid`.
        shape: the length of each axis, in that order (``math.prod(shape) == B``).
        columns: every scalar field (``beam_length``, ``half_track``, ``hitch_offset``, ``wheel_radius``) →
            (B,) value of each formation, metres.
    """

    formations: Formation
    axes: dict[str, np.ndarray]
    shape: tuple[int, ...]
    columns: dict[str, np.ndarray]

    @property
    def size(self) -> int:
        """The number of formations B."""
        return int(np.prod(self.shape))

    def table(self, metrics: Metrics | None = None) -> dict[str, np.ndarray]:
        """Columns of the grid: the geometry (:attr:`columns`) then every field of ``metrics``, each (B,).

        Args:
            metrics: optional :class:`jaxbeam.Metrics` / :class:`jaxbeam.SweepMetrics` of the B formations (from
                :func:`jaxbeam.sweep` of :attr:`formations`), in their field order. NaN and inf stay float NaN
                and inf; boolean fields stay bool.

        Returns:
            dict name → numpy (B,) array.
        """
        out = {name: values.copy() for name, values in self.columns.items()}
        if metrics is None:
            return out
        if not isinstance(metrics, Metrics):
            raise ValueError(
                f"metrics={_checks.describe(metrics)} must be jaxbeam Metrics (the result of jb.sweep) or None"
            )
        for field in dataclasses.fields(metrics):
            values = np.asarray(getattr(metrics, field.name))
            if values.shape != (self.size,):
                raise ValueError(
                    f"metrics.{field.name} has shape {values.shape}; expected ({self.size},), one value per "
                    "formation of this grid (sweep grid.formations)"
                )
            out[field.name] = values.astype(bool if values.dtype == bool else np.float64)
        return out

    def to_dataframe(self, metrics: Metrics | None = None):
        """:meth:`table` as a ``pandas.DataFrame`` (pandas is optional: ImportError naming the pip command)."""
        try:
            import pandas as pd  # optional dependency, imported only when asked for
        except ImportError as err:
            raise ImportError("Grid.to_dataframe needs pandas; install it with: python -m pip install pandas") from err
        return pd.DataFrame(self.table(metrics))

    def reshape(self, values):
        """``values`` with leading axis B reshaped to ``shape + values.shape[1:]`` (for heatmaps).

        Args:
            values: an array (B, ...) or a pytree of them (e.g. a whole :class:`jaxbeam.SweepMetrics`).

        Returns:
            The same structure with numpy arrays of shape ``shape + trailing``: ``out[i, j]`` is the formation
            with ``axes[0][i]``, ``axes[1][j]``.
        """

        def one(x):
            x = np.asarray(x)
            if x.ndim == 0 or x.shape[0] != self.size:
                raise ValueError(
                    f"values has shape {x.shape}; expected a leading axis of {self.size} (one per formation)"
                )
            return x.reshape(self.shape + x.shape[1:])

        return jax.tree.map(one, values)


def _axis(name: str, values) -> np.ndarray:
    """One axis' values as a float array, checked: 1-D, non-empty, finite, > 0, distinct."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"grid: {name}={values!r} is not a sequence of numbers; give e.g. {name}=[0.1, 0.2]") from err
    if arr.ndim != 1:
        raise ValueError(f"grid: {name} has shape {arr.shape}; give a 1-D sequence of values, e.g. {name}=[0.1, 0.2]")
    if arr.size == 0:
        raise ValueError(f"grid: {name} is empty; give at least one value")
    bad = ~np.isfinite(arr) | (arr <= 0)
    if np.any(bad):
        raise ValueError(f"grid: {name} has the invalid value {float(arr[bad][0])!r}; give finite values > 0 (metres)")
    unique, counts = np.unique(arr, return_counts=True)
    if np.any(counts > 1):
        raise ValueError(f"grid: {name} repeats the value {float(unique[counts > 1][0])!r}; give distinct values")
    return arr


def grid(base: Formation | None = None, **axes) -> Grid:
    """The Cartesian product of formation geometries, as one batch with its axes.

    Args:
        base: the formation every field not gridded comes from (default ``jb.Formation()``); one formation.
            Its ``attach`` is not gridded: it is scaled with the beam length, ``attach · l / l_base``, so each
            hitch keeps its relative place along the beam (the default ±l/2 stays at the ends).
        **axes: one or more of ``beam_length``, ``half_track``, ``hitch_offset``, ``wheel_radius`` → a 1-D
            sequence of distinct, finite values > 0 in metres. Keyword order is axis order.

    Returns:
        A :class:`Grid` of B = prod(len of each axis) formations in :func:`itertools.product` order (the last
        axis varies fastest), in the base formation's float dtype; ``formations`` equals
        ``jb.stack([...])`` of the formations one by one.

    Example:
        >>> import numpy as np
        >>> g = grid(hitch_offset=np.linspace(0.05, 0.3, 6), half_track=[0.06, 0.09])
        >>> g.shape, g.formations.batch_shape, g.axes["half_track"].tolist()
        ((6, 2), (12,), [0.06, 0.09])
    """
    base = Formation() if base is None else base
    if not isinstance(base, Formation):
        raise ValueError(f"grid: base={_checks.describe(base)} must be a jaxbeam Formation or None")
    if base.batch_shape != ():
        raise ValueError(f"grid: base is a batch of shape {base.batch_shape}; give one Formation")
    unknown = [name for name in axes if name not in AXES]
    if unknown:
        raise ValueError(f"grid: unknown axis {unknown[0]!r}; valid axes are {', '.join(AXES)}")
    if not axes:
        raise ValueError(f"grid: no axes; give at least one of {', '.join(AXES)} as a sequence of values")
    values = {name: _axis(name, v) for name, v in axes.items()}
    shape = tuple(v.size for v in values.values())
    combos = np.array(list(itertools.product(*values.values())), dtype=np.float64).reshape(-1, len(values))
    b = combos.shape[0]
    columns = {}
    for name in AXES:
        if name in values:
            columns[name] = combos[:, list(values).index(name)]
        else:
            columns[name] = np.full(b, float(getattr(base, name)))
    dtype = jnp.result_type(base.beam_length)
    attach = np.asarray(base.attach, np.float64)[None, :] * (columns["beam_length"] / float(base.beam_length))[:, None]
    formations = Formation(
        **{name: jnp.asarray(columns[name], dtype) for name in AXES}, attach=jnp.asarray(attach, dtype)
    )
    columns = {name: np.asarray(getattr(formations, name)) for name in AXES}  # in the batch's own dtype
    return Grid(formations=formations, axes=values, shape=shape, columns=columns)
