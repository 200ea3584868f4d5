"""Figures of the paper (Figs 3–8), optimiser results and sweep heatmaps with matplotlib.

Every figure function returns ``(fig, ax)``: a bare :class:`matplotlib.figure.Figure` (no pyplot state, so it
works headless and under any backend, and importing this module never switches the user's backend) or, given
``ax=``, the user's own axes and ``ax.figure``. ``style=`` (a dict of rcParams or a matplotlib style name) is
applied while the figure is drawn. Labels are mathtext (``$\\dot\\alpha_{B1}$``, ``$\\beta_{1f}$``); "Fig. N"
appears only where the caller says the scenario is the paper's. The writers (:func:`save`, :func:`paper_figures`,
:func:`optimisation_figures`, :func:`animate`) write every file atomically, as PNG, SVG or PDF at ``dpi``.

Geometry drawn to scale: the beam as a 0.04 m wide bar of length l centred on M, each robot as an AmigoBot body
(0.33 m × 0.279 m) centred on its axle centre A_i, its wheels (2r long, 0.025 m wide) at ∓l1 along the axle, the
hitches H_i as dots. H_i and A_i come from the DH chain of :mod:`jaxbeam.dh` (eqs 1–4).
"""

from __future__ import annotations

import contextlib
import numbers
import os
import pickle
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

import jax.numpy as jnp
import matplotlib
import matplotlib.style
import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from PIL import Image

from jaxbeam import _figure_helper, dh, geometry
from jaxbeam._compile import device_array, quick_jit
from jaxbeam._io import atomic_path, commit, temporary_beside

__all__ = [
    "PendingFigures",
    "animate",
    "beam_rate",
    "envelope",
    "error_histogram",
    "heatmap",
    "junction_angles",
    "optimisation_figures",
    "paper_figures",
    "save",
    "speed",
    "tracking_error",
    "trajectory",
    "wheel_rates",
]

_FOOTPRINT = geometry.Footprint()  # the bodies drawn: the same AmigoBot defaults as the clearance model
WHEEL_WIDTH = 0.025  # m, drawing only (the model's wheels are discs)
FORMATS = ("png", "svg", "pdf")
_LINE_SIZE, _PLAN_SIZE, _HEAT_SIZE = (6.4, 3.4), (6.4, 5.2), (6.4, 4.8)  # inches
_METADATA = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None}}  # reproducible files


# --- arguments -------------------------------------------------------------------------------------------------


def _check_fmt(fmt) -> str:
    if fmt not in FORMATS:
        raise ValueError(f"fmt={fmt!r} is not supported; give 'png', 'svg' or 'pdf'")
    return fmt


def _check_dpi(dpi) -> int:
    if isinstance(dpi, bool) or not isinstance(dpi, numbers.Integral) or dpi <= 0:
        raise ValueError(f"dpi={dpi!r} is invalid; give a positive whole number of dots per inch (default 200)")
    return int(dpi)


def _check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name}={value!r} is invalid; give a whole number >= {minimum}")
    return int(value)


def _style(style):
    """A context applying ``style`` (None, a matplotlib style name or a dict of rcParams) while drawing."""
    if style is None:
        return contextlib.nullcontext()
    if isinstance(style, str):
        if style not in matplotlib.style.available and style != "default":
            raise ValueError(f"style={style!r} is not a matplotlib style; give one of matplotlib.style.available")
        return matplotlib.style.context(style)
    if isinstance(style, Mapping):
        bad = [k for k in style if k not in matplotlib.rcParams]
        if bad:
            raise ValueError(f"style has unknown rcParams {bad}; give keys of matplotlib.rcParams")
        return matplotlib.rc_context(rc=dict(style))
    raise ValueError(f"style={style!r} is invalid; give None, a matplotlib style name or a dict of rcParams")


def _field(traj, name: str, who: str) -> np.ndarray:
    if not hasattr(traj, name):
        raise ValueError(f"{who}: traj has no {name!r}; give a jb.Trajectory (an Emulation holds poses only)")
    return np.asarray(getattr(traj, name))


def _axes(ax, figsize):
    """``(fig, ax)``: the given axes and their figure, or a new pyplot-free figure with constrained layout."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _decorate(ax, xlabel, ylabel, title):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)


# --- geometry (from the DH chain) ------------------------------------------------------------------------------


def _poses(formation, traj, who: str):
    """pose (N, 3), beta_f (N, n) as numpy arrays, checked against ``formation``."""
    pose, beta = _field(traj, "pose", who), _field(traj, "beta_f", who)
    if pose.ndim != 2 or pose.shape[1] != 3 or beta.shape[:1] != pose.shape[:1] or beta.ndim != 2:
        raise ValueError(f"{who}: traj has pose {pose.shape} and beta_f {beta.shape}; expected (N, 3) and (N, n)")
    if formation is not None:
        if formation.batch_shape != ():
            raise ValueError(f"{who}: formation is a batch {formation.batch_shape}; give one formation")
        if beta.shape[1] != formation.n_robots:
            raise ValueError(
                f"{who}: traj has {beta.shape[1]} junction angles but the formation {formation.n_robots} robots; "
                "give the formation the trajectory was computed for"
            )
    return pose, beta


@quick_jit
def _frames(formation, pose, beta_f):
    t_hitch = dh.compose(
        dh.beam_frame(pose[:, None, :], formation.wheel_radius), dh.hitch_frame(beta_f, formation.attach)
    )
    t_axle = dh.compose(t_hitch, dh.axle_frame(formation.hitch_offset))

    def pair(a, b):
        return jnp.stack(jnp.broadcast_arrays(a, b), -1)

    return pair(t_hitch[0][3], t_hitch[1][3]), pair(t_axle[0][3], t_axle[1][3]), pair(t_hitch[0][0], t_hitch[1][0])


def _robot_frames(formation, pose, beta_f):
    """Hitch H_i, axle centre A_i and heading e_i = (cos, sin)(φ + β_if) of every robot: each (N, n, 2), m.

    H_i = M + attach_i·e_φ and A_i = H_i − l3·e_i, read off T_0-Hi and T_0-Ai of the DH chain (eqs 1–4), in
    one compiled call per shape.
    """
    return tuple(np.asarray(a) for a in _frames(formation, device_array(pose), device_array(beta_f)))


def _rectangle(centre, e, length, width):
    """Corners (..., 4, 2) of a rectangle centred at ``centre`` (..., 2), long side along the unit ``e``."""
    n = np.stack([-e[..., 1], e[..., 0]], -1)
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    return np.stack([centre + a * length / 2 * e + b * width / 2 * n for a, b in signs], -2)


def _shapes(formation, pose, hitch, axle, heading, footprint=_FOOTPRINT):
    """Outlines at one sample: beam (4, 2), bodies (n, 4, 2), wheels (n, 2, 4, 2) (B at −l1, C at +l1), the
    bodies and beam sized and placed by ``footprint`` (a :class:`~jaxbeam.Footprint`)."""
    e_beam = np.array([np.cos(pose[2]), np.sin(pose[2])])
    beam = _rectangle(pose[:2], e_beam, float(formation.beam_length), float(footprint.beam_width))
    centre = axle + float(footprint.body_offset) * heading
    bodies = _rectangle(centre, heading, float(footprint.body_length), float(footprint.body_width))
    left = np.stack([-heading[:, 1], heading[:, 0]], -1)
    l1, r = float(formation.half_track), float(formation.wheel_radius)
    centres = axle[:, None, :] + np.array([-l1, l1])[None, :, None] * left[:, None, :]
    wheels = _rectangle(centres, np.broadcast_to(heading[:, None, :], centres.shape), 2 * r, WHEEL_WIDTH)
    return beam, bodies, wheels


class _Snapshot:
    """The patches of one formation pose (beam, bodies, wheels, hitch dots), movable with :meth:`pose`."""

    def __init__(self, ax, n, alpha=0.35):
        self.bodies = [
            ax.add_patch(Polygon(np.zeros((4, 2)), fc=f"C{i}", ec=f"C{i}", alpha=alpha, zorder=3, gid="body"))
            for i in range(n)
        ]
        self.wheels = [ax.add_patch(Polygon(np.zeros((4, 2)), fc="0.15", zorder=4, gid="wheel")) for _ in range(2 * n)]
        self.beam = ax.add_patch(Polygon(np.zeros((4, 2)), fc="saddlebrown", alpha=0.85, zorder=5, gid="beam"))
        (self.hitches,) = ax.plot([], [], "o", color="k", ms=3, zorder=6, gid="hitch")

    def pose(self, beam, bodies, wheels, hitch):
        self.beam.set_xy(beam)
        for patch, xy in zip(self.bodies, bodies, strict=True):
            patch.set_xy(xy)
        for patch, xy in zip(self.wheels, wheels.reshape(-1, 4, 2), strict=True):
            patch.set_xy(xy)
        self.hitches.set_data(hitch[:, 0], hitch[:, 1])
        return [self.beam, *self.bodies, *self.wheels, self.hitches]


def _track_xy(track, samples=600):
    return np.asarray(track.position(np.linspace(0.0, float(track.length), samples)))


# --- figures ---------------------------------------------------------------------------------------------------


def trajectory(
    formation, traj, *, track=None, snapshots: int = 5, corridor=None, footprint=None, ax=None, style=None, title=None
):
    """The plan view: the track, the path of M, each robot's own path and formation snapshots to scale.

    Args:
        formation: the :class:`~jaxbeam.Formation` (one, not a batch); ``None`` draws M's path only.
        traj: a :class:`~jaxbeam.Trajectory` or :class:`~jaxbeam.Emulation` (pose (N, 3), beta_f (N, n)).
        track: optional :class:`~jaxbeam.Track`, drawn as a wide grey band.
        snapshots: formation poses drawn, evenly spaced in time from the first to the last sample (default 5;
            0 draws none). corridor: walls to draw (gid "wall"). footprint: the bodies' sizes and placement in
            the snapshots (default :class:`~jaxbeam.Footprint`, AmigoBot).
        ax: axes to draw into (default: a new figure). style: rcParams dict or style name (default: none).
        title: default "Trajectory of M and the robots"; "" for none.

    Returns:
        ``(fig, ax)``. Path lines carry gid "path" (M first, then robot 1..n: their axle centres A_i, in m);
        snapshot patches gid "beam", "body" and "wheel". Axes in metres, equal aspect.

    Example:
        >>> fig, ax = jb.plot.trajectory(f, traj, track=track, style={"font.size": 8})
        >>> jb.plot.save(fig, "trajectory.pdf")  # doctest: +SKIP
    """
    pose, beta = _poses(formation, traj, "trajectory")
    snapshots = _check_count("snapshots", snapshots, 0)
    footprint = _check_space(corridor, footprint)
    with _style(style):
        fig, ax = _axes(ax, _PLAN_SIZE)
        if track is not None:
            xy = _track_xy(track)
            ax.plot(xy[:, 0], xy[:, 1], color="0.85", lw=6, solid_capstyle="butt", zorder=1, label="track")
        if corridor is not None:
            _walls(ax, corridor)
        ax.plot(pose[:, 0], pose[:, 1], color="k", lw=1.2, zorder=2, label="$M$", gid="path")
        if formation is not None:
            hitch, axle, heading = _robot_frames(formation, pose, beta)
            for i in range(beta.shape[1]):
                label = f"robot {i + 1} (axle centre $A_{{{i + 1}}}$)"
                ax.plot(axle[:, i, 0], axle[:, i, 1], color=f"C{i}", lw=1.0, zorder=2, label=label, gid="path")
            idx = np.unique(np.round(np.linspace(0, pose.shape[0] - 1, snapshots)).astype(int)) if snapshots else []
            for k in idx:
                shapes = _shapes(formation, pose[k], hitch[k], axle[k], heading[k], footprint)
                _Snapshot(ax, beta.shape[1]).pose(*shapes, hitch[k])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        _decorate(ax, "$x$ [m]", "$y$ [m]", "Trajectory of M and the robots" if title is None else title)
    return fig, ax


def envelope(formation, traj, corridor, *, footprint=None, every: int = 1, ax=None, style=None, title=None):
    """The swept envelope over the walls: every body (robots and beam, to scale) at every ``every``-th sample,
    the path of M, the walls, and the body and wall where the clearance is least.

    Args:
        formation: one :class:`~jaxbeam.Formation`. traj: a :class:`~jaxbeam.Trajectory` (pose, beta_f, t).
        corridor: the :class:`~jaxbeam.Corridor`. footprint: the bodies (default :class:`~jaxbeam.Footprint`).
        every: draw every ``every``-th sample (default 1: all). ax, style: as for :func:`trajectory`.
        title: default "Swept envelope: min clearance … mm at t = … s"; "" for none.

    Returns:
        ``(fig, ax)``. Walls carry gid "wall", the envelope (a PolyCollection of the bodies) gid "envelope", the
        closest body gid "closest".
    """
    every = _check_count("every", every, 1)
    c = geometry.clearance(formation, traj, corridor, footprint)
    polys = np.asarray(geometry.footprint_polygons(formation, traj.pose, traj.beta_f, footprint))
    k, body = int(c.index), int(c.body)
    with _style(style):
        fig, ax = _axes(ax, _PLAN_SIZE)
        swept = PolyCollection(
            polys[::every].reshape(-1, 4, 2), facecolors="0.8", edgecolors="none", zorder=1, gid="envelope"
        )
        ax.add_collection(swept)
        _walls(ax, corridor)
        pose = np.asarray(traj.pose)
        ax.plot(pose[:, 0], pose[:, 1], color="C0", lw=1.0, zorder=2, label="$M$")
        closest = Polygon(polys[k, body], closed=True, fill=False, edgecolor="C3", lw=1.4, zorder=4, gid="closest")
        ax.add_patch(closest)
        closest.set_label("closest body")
        ax.autoscale_view()
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        default = f"Swept envelope: min clearance {1000 * float(c.min):.0f} mm at $t$ = {float(c.time):.2f} s"
        _decorate(ax, "$x$ [m]", "$y$ [m]", default if title is None else title)
    return fig, ax


def _lines(t, series, *, ylabel, title, ax, style, hlines=()):
    with _style(style):
        fig, ax = _axes(ax, _LINE_SIZE)
        for label, y in series:
            ax.plot(t, y, label=label)
        for value, label in hlines:
            for sign in (1, -1) if value > 0 else (1,):
                ax.axhline(sign * value, color="r", ls="--", lw=1, label=label if sign > 0 else None)
        ax.grid(alpha=0.3)
        if len(series) + len(hlines) > 1:
            ax.legend(fontsize="small")
        _decorate(ax, "$t$ [s]", ylabel, title)
    return fig, ax


def speed(traj, *, limit=None, ax=None, style=None, title=None):
    """Speed of M over time (the paper's Fig. 4). ``limit``: an optional path-speed limit line, m/s.

    Returns ``(fig, ax)``; ``title`` default "Speed of M" ("" for none); ``ax``/``style`` as for :func:`trajectory`.
    """
    hlines = [(float(limit), f"limit {float(limit):g} m/s")] if limit is not None else []
    return _lines(
        _field(traj, "t", "speed"),
        [("$v_M$", _field(traj, "speed", "speed"))],
        ylabel="$v_M$ [m/s]",
        title="Speed of M" if title is None else title,
        ax=ax,
        style=style,
        hlines=hlines,
    )


def beam_rate(traj, *, ax=None, style=None, title=None):
    """Angular velocity φ̇ of the beam over time (the paper's Fig. 5). Returns ``(fig, ax)``.

    ``title`` default "Angular velocity of the beam" ("" for none); ``ax``/``style`` as for :func:`trajectory`.
    """
    return _lines(
        _field(traj, "t", "beam_rate"),
        [(r"$\dot\varphi$", _field(traj, "twist", "beam_rate")[:, 2])],
        ylabel=r"$\dot\varphi$ [rad/s]",
        title="Angular velocity of the beam" if title is None else title,
        ax=ax,
        style=style,
    )


def wheel_rates(traj, robot: int = 0, *, limits=None, ax=None, style=None, title=None):
    """Wheel rates α̇_Bi, α̇_Ci of one robot over time (the paper's Figs 6–7), rad/s.

    Args:
        traj: a :class:`~jaxbeam.Trajectory`. robot: 0-based index i − 1 (default 0, robot 1).
        limits: an optional :class:`~jaxbeam.WheelLimits`; draws ±max_rate.
        ax, style: as for :func:`trajectory`. title: default "Wheel rates of robot i"; "" for none.

    Returns:
        ``(fig, ax)``.
    """
    rates = _field(traj, "wheel_rates", "wheel_rates")
    n = rates.shape[1]
    if isinstance(robot, bool) or not isinstance(robot, numbers.Integral) or not 0 <= robot < n:
        raise ValueError(f"wheel_rates: robot={robot!r} is invalid; give a 0-based index below {n} (robot 1 is 0)")
    i = int(robot) + 1
    series = [
        (rf"$\dot\alpha_{{B{i}}}$ (wheel B)", rates[:, i - 1, 0]),
        (rf"$\dot\alpha_{{C{i}}}$ (wheel C)", rates[:, i - 1, 1]),
    ]
    hlines = [(float(limits.max_rate), f"limit ±{float(limits.max_rate):g} rad/s")] if limits is not None else []
    return _lines(
        _field(traj, "t", "wheel_rates"),
        series,
        ylabel=r"$\dot\alpha$ [rad/s]",
        title=f"Wheel rates of robot {i}" if title is None else title,
        ax=ax,
        style=style,
        hlines=hlines,
    )


def junction_angles(traj, *, ax=None, style=None, title=None):
    """Junction angles β_if of every robot over time, in degrees. Returns ``(fig, ax)``.

    ``title`` default "Junction angles" ("" for none); ``ax``/``style`` as for :func:`trajectory`.
    """
    beta = np.degrees(_field(traj, "beta_f", "junction_angles"))
    return _lines(
        _field(traj, "t", "junction_angles"),
        [(rf"$\beta_{{{i + 1}f}}$", beta[:, i]) for i in range(beta.shape[1])],
        ylabel=r"$\beta_{if}$ [deg]",
        title="Junction angles" if title is None else title,
        ax=ax,
        style=style,
    )


def heatmap(x, y, z, *, xlabel, ylabel, label, limit=None, limit_label=None, title=None, ax=None, style=None):
    """A heatmap of ``z`` over the grid ``x`` × ``y`` with a colour bar; ``limit`` draws its labelled contour.

    Args:
        x: (nx,) column coordinates. y: (ny,) row coordinates. z: (ny, nx) values; NaN cells stay blank.
        xlabel, ylabel: axis labels. label: the colour bar's label (the quantity and its unit).
        limit: optional level drawn as a white contour labelled ``limit_label`` (default the number). When no
            cell crosses it, a note says whether every value is above or below it.
        title: default none. ax, style: as for :func:`trajectory`.

    Returns:
        ``(fig, ax)`` (the heatmap's axes; the colour bar has its own).
    """
    x, y, z = np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)
    if x.ndim != 1 or y.ndim != 1 or z.shape != (y.size, x.size):
        raise ValueError(
            f"heatmap: x {x.shape}, y {y.shape}, z {z.shape}; expected z of shape (len(y), len(x)) "
            f"= {(y.size, x.size)} (rows follow y, columns follow x)"
        )
    with _style(style):
        fig, ax = _axes(ax, _HEAT_SIZE)
        mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(z), shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=label)
        if limit is not None:
            text = f"{float(limit):g}" if limit_label is None else limit_label
            finite = z[np.isfinite(z)]
            if finite.size and finite.min() < limit < finite.max() and min(x.size, y.size) > 1:
                contour = ax.contour(x, y, z, levels=[float(limit)], colors="w", linewidths=1.5)
                ax.clabel(contour, fmt=lambda _: text, fontsize="small")
            else:
                if not finite.size:
                    where = "no finite values"
                elif finite.min() >= limit:
                    where = "every value at or above it"
                elif finite.max() <= limit:
                    where = "every value at or below it"
                else:
                    where = "crossed, on a grid too small for a contour"
                box = {"fc": "k", "alpha": 0.5, "lw": 0}
                ax.text(
                    0.02, 0.97, f"{text}: {where}", transform=ax.transAxes, va="top", color="w", bbox=box, gid="limit"
                )
        _decorate(ax, xlabel, ylabel, title)
    return fig, ax


def tracking_error(runs, *, ax=None, style=None, title=None, log: bool = True):
    """Distance of M from its reference over time for labelled closed-loop runs (open vs closed loop).

    Args:
        runs: ``{label: run}`` of :class:`~jaxbeam.control.ClosedLoop` results (e.g. ``{"open loop": a, "LQR":
            b}``); a cross marks where a run jackknifed (|β_f − β_f,ref| > 90°) or went non-finite.
        log: a logarithmic error axis (default; errors span mm to m). ax, style: as for :func:`trajectory`.
        title: default "Tracking error of M" ("" for none).

    Returns:
        ``(fig, ax)``.
    """
    if not isinstance(runs, Mapping) or not runs:
        raise ValueError("tracking_error: runs must be a non-empty dict {label: jb.control.closed_loop(...) result}")
    with _style(style):
        fig, ax = _axes(ax, _LINE_SIZE)
        for label, run in runs.items():
            t, error = _field(run, "t", "tracking_error"), _field(run, "error", "tracking_error")
            if t.ndim != 1 or error.shape != t.shape:
                raise ValueError(f"tracking_error: run {label!r} is a batch; give single runs (one per label)")
            finite = np.isfinite(error)
            error = np.where(finite, error, np.nan)
            peak = _length(np.max(error[finite])) if finite.any() else "non-finite"
            (line,) = ax.plot(t, error, label=f"{label}: max {peak}")
            beta_error = _field(run, "beta_error", "tracking_error")
            lost = ~(np.abs(beta_error).max(-1) <= np.pi / 2) | ~finite  # jackknifed or non-finite (NaN included)
            if lost.any():
                k = int(np.argmax(lost))
                k = max((i for i in range(k + 1) if finite[i]), default=k)  # the last finite sample up to there
                ax.plot(t[k], error[k], "x", color=line.get_color(), ms=8, label=f"{label}: jackknife at {t[k]:.1f} s")
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize="small")
        _decorate(
            ax, "$t$ [s]", "distance of M from its reference [m]", "Tracking error of M" if title is None else title
        )
    return fig, ax


def _length(metres: float) -> str:
    return f"{1000 * metres:.3g} mm" if metres < 0.1 else f"{metres:.3g} m"


def error_histogram(mc, *, field: str = "max_error", bins: int = 40, ax=None, style=None, title=None):
    """Histogram over the Monte Carlo runs of one summary (default the max distance of M from its reference).

    Args:
        mc: a :class:`~jaxbeam.control.MonteCarlo` (one formation). field: ``"max_error"``, ``"final_error"``
            (m), ``"max_beta_error"`` (rad), ``"peak_wheel_rate"`` (rad/s) or ``"max_slip"`` (m/s).
        bins: histogram bins (>= 1). ax, style: as for :func:`trajectory`. title: default says the runs and the
            jackknife count.

    Returns:
        ``(fig, ax)``; the median and the 95th percentile are drawn as vertical lines.
    """
    units = {"max_error": "m", "final_error": "m", "max_beta_error": "rad", "peak_wheel_rate": "rad/s"}
    units["max_slip"] = "m/s"
    if field not in units:
        raise ValueError(f"error_histogram: field={field!r} is unknown; give one of {sorted(units)}")
    bins = _check_count("bins", bins, 1)
    values = _field(mc, field, "error_histogram")
    if values.ndim != 1:
        raise ValueError("error_histogram: mc holds a batch of formations; give one (jax.tree.map(lambda x: x[i], mc))")
    jack = np.asarray(mc.jackknife)
    finite = values[np.isfinite(values)]
    with _style(style):
        fig, ax = _axes(ax, _LINE_SIZE)
        if finite.size:
            ax.hist(finite, bins=bins, color="C0", alpha=0.8)
            for q, ls in ((0.5, "-"), (0.95, "--")):
                v = float(np.quantile(finite, q))
                ax.axvline(v, color="k", ls=ls, lw=1, label=f"{int(100 * q)}th percentile {v:.3g} {units[field]}")
            ax.legend(fontsize="small")
        ax.grid(alpha=0.3)
        default = f"{values.size} runs, {int(jack.sum())} jackknifed"
        if finite.size < values.size:
            default += f", {values.size - finite.size} non-finite (not shown)"
        _decorate(ax, f"{field.replace('_', ' ')} [{units[field]}]", "runs", default if title is None else title)
    return fig, ax


# --- writers ---------------------------------------------------------------------------------------------------


def _save_plan(path, dpi) -> tuple[Path, dict]:
    """``path`` and the ``savefig`` arguments that write it (format from the suffix, ``dpi``), checked."""
    path = Path(path)
    fmt = path.suffix[1:].lower()
    if fmt not in FORMATS:
        raise ValueError(f"save: path {str(path)!r} has suffix {path.suffix!r}; give a path ending .png, .svg or .pdf")
    return path, {"dpi": _check_dpi(dpi), "format": fmt, "metadata": _METADATA[fmt]}


def _save_rc() -> dict:
    """rcParams while saving: a fixed SVG hash salt unless the user set one (same figure, same bytes)."""
    return {"svg.hashsalt": "jaxbeam"} if matplotlib.rcParams["svg.hashsalt"] is None else {}


def save(fig, path, *, dpi: int = 200) -> Path:
    """Writes ``fig`` atomically to ``path``, its format from the suffix (.png, .svg or .pdf), at ``dpi``.

    SVG and PDF carry no date, so the same figure gives the same bytes. Returns the path.
    """
    path, kwargs = _save_plan(path, dpi)
    root = getattr(fig, "figure", fig)  # a SubFigure saves through its figure
    with atomic_path(path) as tmp, matplotlib.rc_context(_save_rc()):
        root.savefig(tmp, **kwargs)
    return path


def _runtime_rc() -> dict:
    """The rcParams this process changed since matplotlib's import, for the helper (which reads the same
    matplotlibrc), and :func:`_save_rc`'s."""
    changed = {}
    for key, value in matplotlib.rcParams.items():
        with contextlib.suppress(Exception):  # a value that does not compare is left at the helper's own
            if key != "backend" and value != matplotlib.rcParamsOrig[key]:
                changed[key] = value
    return {**changed, **_save_rc()}


class PendingFigures:
    """Figures being written by a helper Python process while the caller goes on (:func:`paper_figures` with
    ``background=True``; the CLI renders the animation meanwhile, one core each).

    The helper (:mod:`jaxbeam._figure_helper`, possibly started ahead so that its start-up is already paid)
    imports matplotlib only and receives the figures pickled, with the rcParams changed in this process.
    :meth:`wait` returns the paths once every file is written; each is renamed from a hidden temporary beside it, so
    none is ever seen half-written. If the figures do not pickle, the helper cannot start or it fails, :meth:`wait`
    writes them in this process instead: the same files either way. Call :meth:`wait` once the other work is done
    (until then the temporaries exist).
    """

    def __init__(self, jobs):
        self._jobs = [(getattr(fig, "figure", fig), path, kwargs) for fig, path, kwargs in jobs]
        self._temps = [temporary_beside(path) for _, path, _ in self._jobs]
        self._process, self._payload, self._paths = None, None, None
        try:
            fd, self._payload = tempfile.mkstemp(prefix="jaxbeam-figures.", suffix=".pickle")
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(_runtime_rc(), fh)
                pickle.dump([(fig, tmp, kw) for (fig, _, kw), tmp in zip(self._jobs, self._temps, strict=True)], fh)
        except (OSError, pickle.PicklingError, TypeError, AttributeError):  # written here by wait() instead
            return
        helper = _figure_helper.take()
        if helper is not None and _figure_helper.hand(helper, self._payload):
            self._process = helper
        elif helper is not None:  # it could not be told where its payload is: wait() writes the figures here
            _figure_helper.stop(helper)

    def cancel(self) -> None:
        """Stops the helper and removes the temporaries: none of the figures is written (for a command that failed
        after handing them over). Does nothing once :meth:`wait` has returned."""
        if self._paths is not None:
            return
        if self._process is not None:
            _figure_helper.stop(self._process)
        for leftover in [*self._temps, self._payload]:
            if leftover is not None and os.path.exists(leftover):
                os.unlink(leftover)
        self._paths = []

    def wait(self) -> list[Path]:
        """Waits for the helper and returns the paths written, in the order given (the same list on later calls;
        empty after :meth:`cancel`)."""
        if self._paths is not None:
            return self._paths
        helped = False
        if self._process is not None:
            helped = self._process.wait() == 0
        try:
            for (fig, path, kwargs), tmp in zip(self._jobs, self._temps, strict=True):
                if not helped:
                    with matplotlib.rc_context(_save_rc()):
                        fig.savefig(tmp, **kwargs)
                commit(tmp, path)
        finally:
            for leftover in [*self._temps, self._payload]:
                if leftover is not None and os.path.exists(leftover):
                    os.unlink(leftover)
        self._paths = [path for _, path, _ in self._jobs]
        return self._paths


def paper_figures(
    traj, out_dir, *, formation=None, track=None, paper=False, fmt="png", dpi=200, style=None, background=False
):
    """Writes the trajectory, speed, beam rate, wheel rates per robot and junction angle figures.

    Args:
        traj: a :class:`~jaxbeam.Trajectory`. out_dir: an existing directory.
        formation: draws the robots' paths and snapshots in the trajectory figure (default ``None``: M only).
        track: drawn under the paths (default none).
        paper: ``True`` only for the paper's own scenario: titles then carry "Fig. 3" … "Fig. 7" (default False).
        fmt: "png" (default), "svg" or "pdf". dpi: dots per inch (default 200). style: as for :func:`trajectory`.
        background: write the files in a helper process and return at once (default False): see
            :class:`PendingFigures`.

    Returns:
        The paths written: ``trajectory``, ``speed``, ``beam_rate``, ``wheel_rates_robot1`` … ``robotn``,
        ``junction_angles``, each with the suffix ``.fmt``; with ``background=True`` a :class:`PendingFigures`
        whose ``wait()`` returns them once they are written.
    """
    fmt, dpi, out = _check_fmt(fmt), _check_dpi(dpi), Path(out_dir)

    def title(number, text):
        return f"Fig. {number}: {text}" if paper and number else text[0].upper() + text[1:]

    n = _field(traj, "wheel_rates", "paper_figures").shape[1]
    figures = [
        (
            "trajectory",
            trajectory(formation, traj, track=track, style=style, title=title(3, "trajectory of M and the robots")),
        ),
        ("speed", speed(traj, style=style, title=title(4, "speed of M"))),
        ("beam_rate", beam_rate(traj, style=style, title=title(5, "angular velocity of the beam"))),
    ]
    for i in range(n):
        number = 6 + i if n == 2 else None  # the paper's Figs 6 and 7 are its two robots
        figures.append(
            (
                f"wheel_rates_robot{i + 1}",
                wheel_rates(traj, i, style=style, title=title(number, f"wheel rates of robot {i + 1}")),
            )
        )
    figures.append(("junction_angles", junction_angles(traj, style=style)))
    if background:
        return PendingFigures([(fig, *_save_plan(out / f"{name}.{fmt}", dpi)) for name, (fig, _) in figures])
    return [save(fig, out / f"{name}.{fmt}", dpi=dpi) for name, (fig, _) in figures]


def optimisation_figures(traj, limits, out_dir, *, fmt="png", dpi=200, style=None):
    """Writes the time-optimal speed of M and each robot's wheel rates against ±max_rate.

    Args:
        traj: the re-simulated :class:`~jaxbeam.Trajectory`. limits: the :class:`~jaxbeam.WheelLimits` used (a
            ``max_speed`` on it, when present, is drawn on the speed figure). out_dir: an existing directory.
        fmt, dpi, style: as for :func:`paper_figures`.

    Returns:
        The paths written: ``optimal_speed`` and ``optimal_wheel_rates_robot1`` … ``robotn``, suffix ``.fmt``.
    """
    fmt, dpi, out = _check_fmt(fmt), _check_dpi(dpi), Path(out_dir)
    fig, _ = speed(traj, limit=getattr(limits, "max_speed", None), style=style, title="Time-optimal speed of M")
    paths = [save(fig, out / f"optimal_speed.{fmt}", dpi=dpi)]
    for i in range(_field(traj, "wheel_rates", "optimisation_figures").shape[1]):
        heading = f"Robot {i + 1}: wheel rates and the limit ±{float(limits.max_rate):g} rad/s"
        fig, _ = wheel_rates(traj, i, limits=limits, style=style, title=heading)
        paths.append(save(fig, out / f"optimal_wheel_rates_robot{i + 1}.{fmt}", dpi=dpi))
    return paths


def _walls(ax, corridor):
    for j, wall in enumerate(corridor.walls):
        ax.plot(wall[:, 0], wall[:, 1], color="k", lw=1.6, zorder=3, gid="wall", label="walls" if j == 0 else None)


def _check_space(corridor, footprint):
    if corridor is not None and not isinstance(corridor, geometry.Corridor):
        raise ValueError(f"corridor={corridor!r:.60} must be a jaxbeam Corridor or None")
    if footprint is not None and not isinstance(footprint, geometry.Footprint):
        raise ValueError(f"footprint={footprint!r:.60} must be a jaxbeam Footprint or None")
    return _FOOTPRINT if footprint is None else footprint


def _emulator_scene(formation, emulation, *, track=None, corridor=None, footprint=None, width_px=960, dpi=100):
    """The animation's figure (``width_px`` wide at ``dpi``), ``draw(k)``, which poses it at sample k and returns
    the artists it moved, and ``reach(k0, k1, renderer)``: a box ``(x0, y0, x1, y1)`` in display pixels that
    holds every pixel in which the figure posed at k0 and at k1 can differ (the formation and time stamp at both,
    the trace of M between them, padded by the widest stroke or marker). The trace is drawn unsnapped, so its
    pixels up to k0 do not move when it grows (drawn without path simplification, see :func:`animate`)."""
    footprint = _check_space(corridor, footprint)
    pose, beta = _poses(formation, emulation, "animate")
    t = _field(emulation, "t", "animate")
    hitch, axle, heading = _robot_frames(formation, pose, beta)
    pad = float(np.max(np.abs(np.asarray(formation.attach)))) + float(footprint.body_length)
    lo, hi = pose[:, :2].min(0) - pad, pose[:, :2].max(0) + pad
    aspect = float(np.clip((hi[1] - lo[1]) / (hi[0] - lo[0]), 0.5, 1.2))
    width = (width_px + 0.5) / dpi  # the half pixel keeps int(width · dpi) == width_px
    fig = Figure(figsize=(width, width * aspect), dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    if track is not None:
        xy = _track_xy(track, 400)
        ax.plot(xy[:, 0], xy[:, 1], color="0.85", lw=6, solid_capstyle="butt", zorder=1)
    if corridor is not None:
        _walls(ax, corridor)
    (trace,) = ax.plot([], [], color="tab:red", lw=1.2, zorder=2, label="trace of $M$", snap=False)
    scene = _Snapshot(ax, beta.shape[1], alpha=0.55)
    stamp = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", family="monospace", gid="timestamp")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    _decorate(ax, "$x$ [m]", "$y$ [m]", "Emulator: the wheel rates driven through the forward kinematics")

    def label(k):
        return f"t = {float(t[k]):.1f} s"

    def outlines(k):
        return _shapes(formation, pose[k], hitch[k], axle[k], heading[k], footprint)

    def draw(k):
        trace.set_data(pose[: k + 1, 0], pose[: k + 1, 1])
        stamp.set_text(label(k))
        return [trace, stamp, *scene.pose(*outlines(k), hitch[k])]

    stamp_boxes = {}

    def stamp_box(k, renderer):
        if k not in stamp_boxes:
            shown = stamp.get_text()
            stamp.set_text(label(k))
            stamp_boxes[k] = stamp.get_window_extent(renderer).extents
            stamp.set_text(shown)
        return stamp_boxes[k]

    def reach(k0, k1, renderer):
        points = [pose[k0 : k1 + 1, :2], hitch[k0], hitch[k1]]
        for k in (k0, k1):
            points += [shape.reshape(-1, 2) for shape in outlines(k)]
        xy = ax.transData.transform(np.concatenate(points))
        strokes = [trace.get_linewidth(), scene.hitches.get_markersize() / 2 + scene.hitches.get_markeredgewidth()]
        strokes += [patch.get_linewidth() for patch in [scene.beam, *scene.bodies, *scene.wheels]]
        margin = 2 + np.ceil(max(strokes) * fig.dpi / 72)  # points → pixels, and the antialiased edge
        boxes = np.array([[*xy.min(0), *xy.max(0)], stamp_box(k0, renderer), stamp_box(k1, renderer)])
        return (*(boxes[:, :2].min(0) - margin), *(boxes[:, 2:].max(0) + margin))

    return fig, draw, reach


def _pixel_box(box, width: int, height: int):
    """A display box ``(x0, y0, x1, y1)`` (origin bottom left) as the image rows and columns it touches,
    ``(left, top, right, bottom)`` (origin top left, right and bottom exclusive), clipped; None when empty."""
    x0, y0, x1, y1 = box
    left, right = max(int(np.floor(x0)), 0), min(int(np.ceil(x1)), width)
    top, bottom = max(height - int(np.ceil(y1)), 0), min(height - int(np.floor(y0)), height)
    return (left, top, right, bottom) if left < right and top < bottom else None


def animate(
    formation,
    emulation,
    out_path,
    *,
    frames: int = 120,
    fps: int = 15,
    track=None,
    corridor=None,
    footprint=None,
    mp4: bool = True,
    width_px: int = 960,
):
    """The emulator view (the paper's Fig. 8) as an animated GIF, and an MP4 beside it when ffmpeg is available.

    Beam, bodies and wheels to scale, hitch points, the trace of M, a time stamp "t = 12.3 s" per frame and axes
    in metres; frames rendered with the Agg canvas of a bare figure.

    Args:
        formation: the :class:`~jaxbeam.Formation`. emulation: a :class:`~jaxbeam.Emulation` (or Trajectory).
        out_path: the GIF's path. frames: frames, evenly spaced over the samples (default 120). fps: frames per
            second (default 15). track: drawn under the formation (default none). corridor: walls to draw
            (a :class:`~jaxbeam.Corridor`, gid "wall"). footprint: the bodies' sizes and placement (default
            :class:`~jaxbeam.Footprint`, AmigoBot). mp4: also write
            ``out_path.with_suffix(".mp4")`` when ffmpeg is on PATH (default True). width_px: the width in
            pixels (default 960; the height follows the motion's extent).

    Returns:
        The paths written (the GIF, then the MP4 if any).
    """
    frames, fps = _check_count("frames", frames, 1), _check_count("fps", fps, 1)
    width_px = _check_count("width_px", width_px, 100)
    fig, draw, reach = _emulator_scene(
        formation, emulation, track=track, corridor=corridor, footprint=footprint, width_px=width_px
    )
    n_samples = _field(emulation, "pose", "animate").shape[0]
    idx = np.unique(np.round(np.linspace(0, n_samples - 1, frames)).astype(int))
    canvas = FigureCanvasAgg(fig)
    moving = draw(idx[-1])  # the artists a frame moves; everything else is drawn once (blitting)
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()  # lays the figure out and renders the still background
    background = canvas.copy_from_bbox(fig.bbox)
    renderer = canvas.get_renderer()
    width, height = int(renderer.width), int(renderer.height)

    def render(k, box=(0, 0, width, height)):
        """Frame k as RGB: the pixels of ``box`` (left, top, right, bottom)."""
        canvas.restore_region(background)
        for artist in sorted(draw(k), key=lambda a: a.get_zorder()):  # stable: equal z-orders keep their order
            fig.draw_artist(artist)
        left, top, right, bottom = box
        rgba = np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[top:bottom, left:right])
        # converted to RGB in C (fromarray of a strided RGB slice copies it in Python's buffer protocol first)
        return Image.frombuffer("RGBA", (right - left, bottom - top), rgba, "raw", "RGBA", 0, 1).convert("RGB")

    # Each frame is the one before with the pixels that can have changed (reach) converted and mapped to the
    # palette: one palette for every frame, from the last (its trace of M is complete), so a pixel maps to the
    # same index whichever frame it is converted in, and the frames equal whole-frame conversions (2-core CPU,
    # 120 frames at 960 px: the conversions took 0.4 s of the animation's 1.1 s). The trace is drawn without path
    # simplification, which can move the pixels of a straight run behind its end as the trace grows.
    with matplotlib.rc_context({"path.simplify": False}):
        palette = render(idx[-1]).quantize(colors=255)
        images = [render(idx[0]).quantize(palette=palette, dither=Image.Dither.NONE)]
        for k0, k1 in zip(idx[:-1], idx[1:], strict=True):
            frame, box = images[-1].copy(), _pixel_box(reach(k0, k1, renderer), width, height)
            if box is not None:
                frame.paste(render(k1, box).quantize(palette=palette, dither=Image.Dither.NONE), box[:2])
            images.append(frame)
    for artist in moving:
        artist.set_animated(False)
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    written = [out_path]
    if mp4 and shutil.which("ffmpeg") and animation.writers.is_available("ffmpeg"):
        anim = animation.FuncAnimation(fig, draw, frames=idx, blit=False)
        mp4_path = out_path.with_suffix(".mp4")
        with atomic_path(mp4_path) as tmp:
            anim.save(tmp, writer=animation.FFMpegWriter(fps=fps))
        written.append(mp4_path)
    return written
