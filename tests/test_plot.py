"""Figures: importing jaxbeam or jaxbeam.plot leaves the user's matplotlib backend alone, and every figure
function writes its files (pyplot-free figures, so saving works under any backend and headless)."""

import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import plot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHECK_BACKEND = """
import matplotlib
{select}
before = matplotlib.get_backend()
import jaxbeam
import jaxbeam.plot as plot
after = matplotlib.get_backend()
assert after == before, f"importing jaxbeam.plot switched the backend {{before!r}} -> {{after!r}}"
plot.heatmap([0.0, 1.0], [0.0, 1.0], [[0.0, 1.0], [2.0, 3.0]], {out!r}, xlabel="x", ylabel="y", title="z")
assert matplotlib.get_backend() == before, "saving a figure switched the backend"
print(after)
"""


@pytest.mark.parametrize(
    ("select", "env_backend", "expected"),
    [("", "svg", "svg"), ('matplotlib.use("pdf")', None, "pdf")],
    ids=["MPLBACKEND=svg", "matplotlib.use(pdf)"],
)
def test_import_keeps_the_backend_and_png_saves_under_it(tmp_path, select, env_backend, expected):
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    if env_backend:
        env["MPLBACKEND"] = env_backend
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    out = tmp_path / "heat.png"
    code = textwrap.dedent(CHECK_BACKEND.format(select=select, out=str(out)))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == expected
    assert out.read_bytes().startswith(b"\x89PNG")


def _small_run(n=2, steps=6):
    """Trajectory-shaped data (no rollout needed): a slow left arc with wheel rates around 4 rad/s."""
    t = np.linspace(0.0, 1.0, steps)
    pose = np.stack([0.3 * t, 0.05 * t**2, 0.2 * t], -1)
    rates = 4.0 + np.stack([np.stack([t, -t], -1) * (i + 1) for i in range(n)], 1)
    return SimpleNamespace(
        t=t,
        pose=pose,
        speed=0.3 * np.sin(np.pi * t),
        twist=np.stack([0.3 + 0 * t, 0.1 * t, 0.2 + 0 * t], -1),
        wheel_rates=rates,
        beta_f=0.05 * np.stack([t] * n, -1),
    )


def _nonempty(paths, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for p in paths:
        assert p.stat().st_size > 0, p
    assert not [p for p in paths[0].parent.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_figure_functions_write_nonempty_files(tmp_path):
    run = _small_run()
    track = SimpleNamespace(length=0.4, position=lambda s: np.stack([s, 0 * s], -1))  # duck-typed: no jit here
    for sub in ("paper", "opt", "heat", "anim"):
        (tmp_path / sub).mkdir()
    _nonempty(
        plot.paper_figures(run, tmp_path / "paper", track=track),
        [
            "fig3_trajectory.png",
            "fig4_speed.png",
            "fig5_beam_angular_velocity.png",
            "fig6_wheel_rates_robot1.png",
            "fig7_wheel_rates_robot2.png",
            "junction_angles.png",
        ],
    )
    _nonempty(
        plot.optimisation_figures(run, jb.WheelLimits(5.0, 10.0), tmp_path / "opt"),
        ["optimal_speed.png", "optimal_wheel_rates_robot1.png", "optimal_wheel_rates_robot2.png"],
    )
    x, y = np.linspace(0.05, 0.3, 3), np.linspace(0.06, 0.14, 2)
    z = np.arange(6.0).reshape(2, 3)
    heat = plot.heatmap(x, y, z, tmp_path / "heat" / "h.png", xlabel="l3", ylabel="l1", title="peak", limit=2.5)
    _nonempty([heat], ["h.png"])
    gif = plot.animate(jb.Formation(), run, tmp_path / "anim" / "emulator.gif", frames=3, fps=3, track=track, mp4=False)
    _nonempty(gif, ["emulator.gif"])
    assert gif[0].read_bytes()[:6] in (b"GIF87a", b"GIF89a")


def test_three_robots_get_numbered_wheel_rate_figures(tmp_path):
    paths = plot.paper_figures(_small_run(n=3), tmp_path)
    assert "wheel_rates_robot3.png" in [p.name for p in paths]
