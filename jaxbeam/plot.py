"""Figures of the paper (Figs 3–8) and sweep heatmaps with matplotlib; every file written atomically.

Every figure is a bare `matplotlib.figure.Figure` (no pyplot state): saving picks the renderer from the file's
suffix, so it works headless and under any backend, and importing this module never switches the user's backend.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from jaxbeam._io import atomic_path

__all__ = ["animate", "heatmap", "optimisation_figures", "paper_figures"]

BODY_LENGTH, BODY_WIDTH = 0.33, 0.279  # AmigoBot footprint, m


def _axes(figsize, dpi=None):
    """A pyplot-free figure with one axes (the pyplot defaults: rcParams dpi unless given)."""
    fig = Figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots()


def _save(fig, path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format=Path(path).suffix[1:])
    return Path(path)


def _line_figure(t, series, ylabel, title, path):
    fig, ax = _axes(figsize=(6, 3.2))
    for label, y in series:
        ax.plot(t, y, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(series) > 1:
        ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def paper_figures(traj, out_dir, track=None):
    """Writes Figs 3–7 (trajectory of M, speed of M, beam angular velocity, wheel rates per robot) as PNG.

    Returns:
        The list of paths written.
    """
    out = Path(out_dir)
    t, pose = np.asarray(traj.t), np.asarray(traj.pose)
    paths = []
    fig, ax = _axes(figsize=(5, 4.5))
    if track is not None:
        xy = np.asarray(track.position(np.linspace(0, float(track.length), 600)))
        ax.plot(xy[:, 0], xy[:, 1], color="0.8", lw=4, label="track")
    ax.plot(pose[:, 0], pose[:, 1], label="M")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 3: trajectory of M")
    ax.legend()
    fig.tight_layout()
    paths.append(_save(fig, out / "fig3_trajectory.png"))
    paths.append(
        _line_figure(t, [("v_M", np.asarray(traj.speed))], "v [m/s]", "Fig. 4: speed of M", out / "fig4_speed.png")
    )
    paths.append(
        _line_figure(
            t,
            [("dφ/dt", np.asarray(traj.twist)[:, 2])],
            "dφ/dt [rad/s]",
            "Fig. 5: angular velocity of the beam",
            out / "fig5_beam_angular_velocity.png",
        )
    )
    rates = np.asarray(traj.wheel_rates)
    for i in range(rates.shape[1]):
        names = {0: "fig6_wheel_rates_robot1.png", 1: "fig7_wheel_rates_robot2.png"}
        name = names.get(i, f"wheel_rates_robot{i + 1}.png")
        paths.append(
            _line_figure(
                t,
                [(f"α̇_1{i + 1} (wheel B)", rates[:, i, 0]), (f"α̇_2{i + 1} (wheel C)", rates[:, i, 1])],
                "α̇ [rad/s]",
                f"Wheel rates of robot {i + 1}",
                out / name,
            )
        )
    beta = np.degrees(np.asarray(traj.beta_f))
    paths.append(
        _line_figure(
            t,
            [(f"β_{i + 1}f", beta[:, i]) for i in range(beta.shape[1])],
            "β_f [deg]",
            "Junction angles",
            out / "junction_angles.png",
        )
    )
    return paths


def _robot_outline(formation, pose, beta_f, i):
    phi = pose[2]
    heading = phi + beta_f[i]
    c, s = np.cos(phi), np.sin(phi)
    hitch = pose[:2] + float(formation.attach[i]) * np.array([c, s])
    e = np.array([np.cos(heading), np.sin(heading)])
    n = np.array([-e[1], e[0]])
    axle = hitch - float(formation.hitch_offset) * e
    body = [axle + a * e * BODY_LENGTH / 2 + b * n * BODY_WIDTH / 2 for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    r, l1 = float(formation.wheel_radius), float(formation.half_track)
    wheels = []
    for side in (-1, 1):  # B at -l1, C at +l1
        centre = axle + side * l1 * n
        wheels.append([centre + a * r * e + b * 0.012 * n for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    return np.array(body), [np.array(w) for w in wheels], hitch


def animate(formation, emulation, out_path, *, frames: int = 120, fps: int = 15, track=None, mp4: bool = True):
    """Fig. 8: the emulator view (beam, robot bodies with wheels, hitch points, trace of M) as an animated GIF.

    Also writes an MP4 beside it when ``mp4`` and ffmpeg is available. Returns the paths written.
    """
    pose, beta = np.asarray(emulation.pose), np.asarray(emulation.beta_f)
    n = beta.shape[1]
    idx = np.unique(np.linspace(0, pose.shape[0] - 1, max(2, frames)).astype(int))
    attach = np.asarray(formation.attach)
    pad = float(np.max(np.abs(attach))) + BODY_LENGTH
    fig, ax = _axes(figsize=(5, 4.5), dpi=70)
    ax.set_xlim(pose[:, 0].min() - pad, pose[:, 0].max() + pad)
    ax.set_ylim(pose[:, 1].min() - pad, pose[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_title("Fig. 8: emulator (FK-driven)")
    if track is not None:
        xy = np.asarray(track.position(np.linspace(0, float(track.length), 400)))
        ax.plot(xy[:, 0], xy[:, 1], color="0.85", lw=3)
    (trace,) = ax.plot([], [], color="tab:red", lw=1)
    (beam,) = ax.plot([], [], color="saddlebrown", lw=4)
    (hitches,) = ax.plot([], [], "ko", ms=4)
    bodies = [ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc="tab:blue", alpha=0.5)) for _ in range(n)]
    wheels = [ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc="k")) for _ in range(2 * n)]

    def draw(k):
        p = pose[k]
        e = np.array([np.cos(p[2]), np.sin(p[2])])
        ends = np.array([p[:2] + attach.max() * e, p[:2] + attach.min() * e])
        beam.set_data(ends[:, 0], ends[:, 1])
        trace.set_data(pose[: k + 1, 0], pose[: k + 1, 1])
        hs = []
        for i in range(n):
            body, wh, h = _robot_outline(formation, p, beta[k], i)
            bodies[i].set_xy(body)
            wheels[2 * i].set_xy(wh[0])
            wheels[2 * i + 1].set_xy(wh[1])
            hs.append(h)
        hs = np.array(hs)
        hitches.set_data(hs[:, 0], hs[:, 1])
        return [trace, beam, hitches, *bodies, *wheels]

    anim = animation.FuncAnimation(fig, draw, frames=idx, blit=False)
    out_path = Path(out_path)
    written = []
    with atomic_path(out_path) as tmp:
        anim.save(tmp, writer=animation.PillowWriter(fps=fps))
    written.append(out_path)
    if mp4 and shutil.which("ffmpeg") and animation.writers.is_available("ffmpeg"):
        mp4_path = out_path.with_suffix(".mp4")
        with atomic_path(mp4_path) as tmp:
            anim.save(tmp, writer=animation.FFMpegWriter(fps=fps))
        written.append(mp4_path)
    return written


def heatmap(x, y, z, out_path, *, xlabel, ylabel, title, limit=None):
    """A heatmap of ``z`` (len(y), len(x)) over the grid ``x`` × ``y``; ``limit`` draws its contour."""
    fig, ax = _axes(figsize=(5.5, 4.2))
    z = np.asarray(z)
    mesh = ax.pcolormesh(x, y, z, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=title)
    if limit is not None and np.nanmin(z) < limit < np.nanmax(z):
        ax.contour(x, y, z, levels=[limit], colors="w", linewidths=1.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, out_path)


def optimisation_figures(traj, limits, out_dir):
    """Speed profile of M and wheel rates per robot with the limit lines. Returns the paths written."""
    out = Path(out_dir)
    t = np.asarray(traj.t)
    paths = [
        _line_figure(
            t, [("v_M", np.asarray(traj.speed))], "v [m/s]", "Time-optimal speed of M", out / "optimal_speed.png"
        )
    ]
    rates = np.asarray(traj.wheel_rates)
    for i in range(rates.shape[1]):
        fig, ax = _axes(figsize=(6, 3.2))
        ax.plot(t, rates[:, i, 0], label="wheel B")
        ax.plot(t, rates[:, i, 1], label="wheel C")
        for sign in (-1, 1):
            ax.axhline(sign * limits.max_rate, color="r", ls="--", lw=1)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("α̇ [rad/s]")
        ax.set_title(f"Robot {i + 1}: wheel rates and the limit ±{limits.max_rate:g} rad/s")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(_save(fig, out / f"optimal_wheel_rates_robot{i + 1}.png"))
    return paths
