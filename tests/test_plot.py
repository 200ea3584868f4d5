"""Figures: every figure function returns ``(fig, ax)`` with the artists and data expected (the robots' paths
against a hand-written hitch/axle formula, bodies and beam to scale), draws into given axes, renders mathtext
without literal underscores, says "Fig." only for the paper scenario, writes PNG/SVG/PDF atomically, and the
animation is a GIF at least 800 px wide with a time stamp; importing jaxbeam.plot leaves matplotlib's backend."""

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text
from PIL import Image

import jaxbeam as jb
from jaxbeam import _figure_helper, plot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHECK_BACKEND = """
import matplotlib
{select}
before = matplotlib.get_backend()
import jaxbeam
import jaxbeam.plot as plot
after = matplotlib.get_backend()
assert after == before, f"importing jaxbeam.plot switched the backend {{before!r}} -> {{after!r}}"
fig, ax = plot.heatmap([0.0, 1.0], [0.0, 1.0], [[0.0, 1.0], [2.0, 3.0]], xlabel="x", ylabel="y", label="z")
plot.save(fig, {out!r})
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


@pytest.fixture(scope="module")
def run(short_course):
    """A tiny real rollout (dt 0.2 s on the short course: 50 samples) and its emulation."""
    track, profile = short_course
    f = jb.Formation()
    traj = jb.simulate(f, track, profile, dt=0.2)
    return SimpleNamespace(f=f, track=track, traj=traj, emu=jb.emulate(f, traj))


def _fake(n, steps=8):
    """Trajectory-shaped data for n robots (no rollout): a slow left arc."""
    t = np.linspace(0.0, 1.4, steps)
    return SimpleNamespace(
        t=t,
        pose=np.stack([0.3 * t, 0.05 * t**2, 0.2 * t], -1),
        speed=0.3 * np.sin(np.pi * t / 1.4),
        twist=np.stack([0.3 + 0 * t, 0.1 * t, 0.2 + 0 * t], -1),
        wheel_rates=4.0 + np.stack([np.stack([t, -t], -1) * (i + 1) for i in range(n)], 1),
        beta_f=0.05 * np.stack([t * (i + 1) for i in range(n)], -1),
    )


def _axle_centres(f, pose, beta):
    """A_i = M + attach_i·(cos, sin)φ − l3·(cos, sin)(φ + β_if), written out by hand: (N, n, 2)."""
    attach, l3 = np.asarray(f.attach), float(f.hitch_offset)
    phi, heading = pose[:, 2:3], pose[:, 2:3] + beta
    x = pose[:, 0:1] + attach * np.cos(phi) - l3 * np.cos(heading)
    y = pose[:, 1:2] + attach * np.sin(phi) - l3 * np.sin(heading)
    return np.stack([x, y], -1)


def _by_gid(artists, gid):
    return [a for a in artists if a.get_gid() == gid]


def _sides(polygon):
    xy = polygon.get_xy()[:4]
    return np.linalg.norm(np.roll(xy, -1, 0) - xy, axis=1), xy.mean(0)


def _texts(fig):
    """Every non-empty rendered text of ``fig`` (drawn first, so ticks exist and mathtext is parsed)."""
    FigureCanvasAgg(fig).draw()
    return [t.get_text() for t in fig.findobj(Text) if t.get_visible() and t.get_text()]


def _outside_mathtext(text):
    return re.sub(r"\$[^$]*\$", "", text)


def test_envelope_draws_the_walls_every_body_and_the_closest_one(run):
    cor = jb.corridor(run.track, 0.75)
    fig, ax = plot.envelope(run.f, run.traj, cor, every=2)
    walls = _by_gid(ax.lines, "wall")
    assert len(walls) == 2
    np.testing.assert_allclose(np.column_stack(walls[0].get_data()), cor.walls[0])
    (swept,) = [c for c in ax.collections if c.get_gid() == "envelope"]
    polys = np.asarray(jb.footprint_polygons(run.f, run.traj.pose, run.traj.beta_f))
    assert len(swept.get_paths()) == polys[::2].shape[0] * 3  # two robots and the beam per drawn sample
    c = jb.clearance(run.f, run.traj, cor)
    (closest,) = _by_gid(ax.patches, "closest")
    np.testing.assert_allclose(closest.get_xy()[:4], polys[int(c.index), int(c.body)], atol=1e-12)
    assert f"{1000 * float(c.min):.0f} mm" in ax.get_title()


def test_trajectory_draws_every_path_and_snapshots_to_scale(run):
    f, traj = run.f, run.traj
    pose, beta = np.asarray(traj.pose), np.asarray(traj.beta_f)
    fig, ax = plot.trajectory(f, traj, track=run.track, snapshots=3)
    assert isinstance(fig, Figure) and ax.figure is fig and fig.canvas.manager is None  # no pyplot figure
    paths = _by_gid(ax.lines, "path")
    assert len(paths) == f.n_robots + 1
    np.testing.assert_allclose(np.column_stack(paths[0].get_data()), pose[:, :2])
    axle = _axle_centres(f, pose, beta)
    for i in range(f.n_robots):
        np.testing.assert_allclose(np.column_stack(paths[i + 1].get_data()), axle[:, i], atol=1e-12)
    bodies, beams = _by_gid(ax.patches, "body"), _by_gid(ax.patches, "beam")
    assert (len(bodies), len(beams), len(_by_gid(ax.patches, "wheel"))) == (3 * 2, 3, 3 * 4)
    snaps = [0, round((len(pose) - 1) / 2), len(pose) - 1]
    for j, k in enumerate(snaps):
        sides, centre = _sides(beams[j])
        np.testing.assert_allclose(sides, [1.0, 0.04, 1.0, 0.04], atol=1e-12)
        np.testing.assert_allclose(centre, pose[k, :2], atol=1e-12)
        for i in range(2):
            sides, centre = _sides(bodies[2 * j + i])
            np.testing.assert_allclose(sides, [0.33, 0.279, 0.33, 0.279], atol=1e-12)  # AmigoBot footprint
            np.testing.assert_allclose(centre, axle[k, i], atol=1e-12)
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "$x$ [m]" and ax.get_ylabel() == "$y$ [m]"


def test_animation_and_plan_draw_the_walls_and_the_footprint_s_bodies(run):
    """With corridor= and footprint=, the walls are drawn and every body is the footprint's polygon (sizes and
    body_offset) at that sample: the same corners as jb.footprint_polygons."""
    cor, fp = jb.corridor(run.track, 0.9), jb.Footprint(body_length=0.4, body_width=0.2, body_offset=0.05)
    polys = np.asarray(jb.footprint_polygons(run.f, run.emu.pose, run.emu.beta_f, fp))
    fig, draw, _ = plot._emulator_scene(run.f, run.emu, corridor=cor, footprint=fp)
    ax = fig.axes[0]
    walls = _by_gid(ax.lines, "wall")
    assert len(walls) == 2
    np.testing.assert_allclose(np.column_stack(walls[1].get_data()), cor.walls[1])
    draw(17)
    bodies, (beam,) = _by_gid(ax.patches, "body"), _by_gid(ax.patches, "beam")
    for i, body in enumerate(bodies):
        _same_rectangle(body.get_xy()[:4], polys[17, i])
    _same_rectangle(beam.get_xy()[:4], polys[17, -1])
    fig, ax = plot.trajectory(run.f, run.emu, corridor=cor, footprint=fp, snapshots=2)
    assert len(_by_gid(ax.lines, "wall")) == 2
    _same_rectangle(_by_gid(ax.patches, "body")[2].get_xy()[:4], polys[-1, 0])
    with pytest.raises(ValueError, match="corridor=.*Corridor"):
        plot.trajectory(run.f, run.emu, corridor=[[0, 0], [1, 1]])


def _same_rectangle(a, b):
    """The same four corners, whatever the order they are listed in."""
    key = np.lexsort(np.round(a, 9).T)
    np.testing.assert_allclose(a[key], b[np.lexsort(np.round(b, 9).T)], atol=1e-9)


def test_trajectory_of_three_robots_and_of_m_alone():
    f = jb.Formation(attach=[0.5, 0.0, -0.5])
    run = _fake(3)
    fig, ax = plot.trajectory(f, run, snapshots=2)
    assert len(_by_gid(ax.lines, "path")) == 4
    assert len(_by_gid(ax.patches, "body")) == 6
    np.testing.assert_allclose(
        np.column_stack(_by_gid(ax.lines, "path")[2].get_data()),
        _axle_centres(f, run.pose, run.beta_f)[:, 1],
        atol=1e-6,
    )
    _, ax = plot.trajectory(None, run)
    assert len(_by_gid(ax.lines, "path")) == 1 and not ax.patches
    with pytest.raises(ValueError, match="3 junction angles but the formation 2 robots"):
        plot.trajectory(jb.Formation(), run)
    with pytest.raises(ValueError, match="snapshots=-1"):
        plot.trajectory(f, run, snapshots=-1)


def test_line_figures_plot_the_data_and_the_limits(run):
    traj = run.traj
    t = np.asarray(traj.t)
    _, ax = plot.speed(traj)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.asarray(traj.speed))
    np.testing.assert_allclose(ax.lines[0].get_xdata(), t)
    _, ax = plot.beam_rate(traj)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.asarray(traj.twist)[:, 2])
    _, ax = plot.junction_angles(traj)
    for i, line in enumerate(ax.lines):
        np.testing.assert_allclose(line.get_ydata(), np.degrees(np.asarray(traj.beta_f)[:, i]))
    _, ax = plot.wheel_rates(traj, 1, limits=jb.WheelLimits(7.5, 20.0))
    rates = np.asarray(traj.wheel_rates)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), rates[:, 1, 0])
    np.testing.assert_allclose(ax.lines[1].get_ydata(), rates[:, 1, 1])
    assert sorted(float(line.get_ydata()[0]) for line in ax.lines[2:]) == [-7.5, 7.5]
    assert [line.get_label() for line in ax.lines[:2]] == [
        r"$\dot\alpha_{B2}$ (wheel B)",
        r"$\dot\alpha_{C2}$ (wheel C)",
    ]
    with pytest.raises(ValueError, match="robot=2"):
        plot.wheel_rates(traj, 2)
    with pytest.raises(ValueError, match="Emulation"):
        plot.speed(run.emu)


def test_every_function_draws_into_the_given_axes(run):
    fig = Figure()
    axes = fig.subplots(2, 3).ravel()
    x, y = np.linspace(0.05, 0.3, 3), np.linspace(0.06, 0.14, 2)
    calls = [
        lambda ax: plot.trajectory(run.f, run.emu, ax=ax),  # an Emulation has poses too
        lambda ax: plot.speed(run.traj, ax=ax),
        lambda ax: plot.beam_rate(run.traj, ax=ax),
        lambda ax: plot.wheel_rates(run.traj, ax=ax),
        lambda ax: plot.junction_angles(run.traj, ax=ax),
        lambda ax: plot.heatmap(x, y, np.arange(6.0).reshape(2, 3), xlabel="a", ylabel="b", label="c", ax=ax),
    ]
    for ax, call in zip(axes, calls, strict=True):
        got_fig, got_ax = call(ax)
        assert got_fig is fig and got_ax is ax
        assert ax.lines or ax.collections
    assert len(fig.axes) == 7  # six axes and the heatmap's colour bar, no new figure


def test_heatmap_labels_its_limit_contour_and_colour_bar():
    x, y = np.linspace(0.05, 0.3, 4), np.linspace(0.06, 0.14, 3)
    z = np.arange(12.0).reshape(3, 4)
    fig, ax = plot.heatmap(x, y, z, xlabel="a", ylabel="b", label="peak [rad/s]", limit=5.5, limit_label="lim 5.5")
    assert fig.axes[1].get_ylabel() == "peak [rad/s]"
    (contour,) = [c for c in ax.collections if hasattr(c, "levels")]
    assert list(contour.levels) == [5.5]
    assert "lim 5.5" in _texts(fig)
    fig, ax = plot.heatmap(x, y, z, xlabel="a", ylabel="b", label="c", limit=50.0, title="T")
    assert [t.get_text() for t in ax.texts if t.get_gid() == "limit"] == ["50: every value at or below it"]
    assert ax.get_title() == "T"
    with pytest.raises(ValueError, match=r"expected z of shape \(len\(y\), len\(x\)\) = \(3, 4\)"):
        plot.heatmap(x, y, z.T, xlabel="a", ylabel="b", label="c")


def _captured(monkeypatch, write=True):
    """Figures that the writers hand to ``plot.save``, by file name (written too unless ``write`` is False)."""
    figures, save = {}, plot.save

    def capture(fig, path, **kw):
        figures[os.path.basename(path)] = fig
        return save(fig, path, **kw) if write else Path(path)

    monkeypatch.setattr(plot, "save", capture)
    return figures


def test_text_is_mathtext_and_fig_numbers_only_for_the_paper(run, tmp_path, monkeypatch):
    figures = _captured(monkeypatch, write=False)
    plot.paper_figures(run.traj, tmp_path, formation=run.f, track=run.track)
    assert not [k for k, fig in figures.items() if "Fig." in fig.axes[0].get_title()]
    figures.clear()
    plot.paper_figures(run.traj, tmp_path, formation=run.f, track=run.track, paper=True)
    plot.optimisation_figures(run.traj, jb.WheelLimits(10.0, 20.0), tmp_path)
    x, y = np.linspace(0.05, 0.3, 3), np.linspace(0.06, 0.14, 2)
    figures["heatmap"] = plot.heatmap(
        x, y, np.arange(6.0).reshape(2, 3), xlabel="hitch offset $l_3$ [m]", ylabel="half track $l_1$ [m]",
        label="peak wheel rate [rad/s]", limit=2.5, limit_label=r"$\mathtt{max\_rate}$ 2.5 rad/s",
    )[0]  # fmt: skip
    figures["emulator"], _, _ = plot._emulator_scene(run.f, run.emu, track=run.track)
    titles = {}
    for name, fig in figures.items():
        texts = _texts(fig)  # drawing parses every mathtext string: a malformed one raises here
        assert not [s for s in texts if "_" in _outside_mathtext(s)], (name, texts)
        titles[name] = fig.axes[0].get_title()
    expected = ["trajectory", "speed", "beam_rate", "wheel_rates_robot1", "wheel_rates_robot2"]
    assert {k: v.split(":")[0] for k, v in titles.items() if "Fig." in v} == {
        f"{name}.png": f"Fig. {n}" for n, name in enumerate(expected, start=3)
    }
    assert titles["trajectory.png"] == "Fig. 3: trajectory of M and the robots"


def test_formats_dpi_names_and_bad_arguments(tmp_path, monkeypatch):
    run = _fake(2)
    fig, _ = plot.speed(run)
    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}
    for fmt in ("png", "svg", "pdf"):
        assert plot.save(fig, tmp_path / f"s.{fmt}", dpi=30).read_bytes().startswith(magic[fmt])
    for dpi in (50, 100):
        with Image.open(plot.save(fig, tmp_path / f"s{dpi}.png", dpi=dpi)) as im:
            assert im.size == (round(6.4 * dpi), round(3.4 * dpi))
    a, b = plot.save(fig, tmp_path / "a.svg"), plot.save(fig, tmp_path / "b.svg")
    assert a.read_bytes() == b.read_bytes()  # no date, fixed hash salt
    (tmp_path / "paper").mkdir()
    paths = plot.paper_figures(run, tmp_path / "paper", formation=jb.Formation(), fmt="svg", dpi=20)
    names = ["trajectory", "speed", "beam_rate", "wheel_rates_robot1", "wheel_rates_robot2", "junction_angles"]
    assert [p.name for p in paths] == [f"{n}.svg" for n in names]
    assert all(p.read_bytes().startswith(magic["svg"]) for p in paths)
    assert sorted(q.name for q in (tmp_path / "paper").iterdir()) == sorted(p.name for p in paths)  # no temporaries
    with pytest.raises(ValueError, match="fmt='jpg'"):
        plot.paper_figures(run, tmp_path, fmt="jpg")
    for dpi in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match=re.escape(f"dpi={dpi!r}")):
            plot.paper_figures(run, tmp_path, dpi=dpi)
    with pytest.raises(ValueError, match="suffix '.jpg'"):
        plot.save(fig, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="dpi=0"):
        plot.optimisation_figures(run, jb.WheelLimits(5.0, 10.0), tmp_path, dpi=0)
    _captured(monkeypatch, write=False)
    three = plot.paper_figures(_fake(3), tmp_path, fmt="pdf")
    assert [p.name for p in three if "wheel" in p.name] == [f"wheel_rates_robot{i}.pdf" for i in (1, 2, 3)]
    opt = plot.optimisation_figures(_fake(3), jb.WheelLimits(5.0, 10.0), tmp_path, fmt="svg")
    assert [p.name for p in opt] == ["optimal_speed.svg"] + [f"optimal_wheel_rates_robot{i}.svg" for i in (1, 2, 3)]


def test_background_figures_equal_the_foreground_ones_and_fall_back_when_the_helper_fails(tmp_path, monkeypatch):
    """paper_figures(background=True) writes the same bytes (SVG: no date, fixed salt) from a helper process, new
    or started ahead, with the rcParams changed in this process (svg.fonttype is read while saving), leaves no
    temporaries, and writes the same files here when the helper cannot start or fails."""
    run = _fake(2)
    dirs = {k: tmp_path / k for k in ("here", "helper", "ahead", "no_python", "failing")}
    for d in dirs.values():
        d.mkdir()
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text kept as <text>, not paths
        here = plot.paper_figures(run, dirs["here"], fmt="svg", dpi=20)
        pending = plot.paper_figures(run, dirs["helper"], fmt="svg", dpi=20, background=True)
        assert isinstance(pending, plot.PendingFigures)
        helper = pending.wait()
        _figure_helper.start_ahead()
        started = _figure_helper._spare
        ahead = plot.paper_figures(run, dirs["ahead"], fmt="svg", dpi=20, background=True)
        assert ahead._process is started and _figure_helper._spare is None  # the waiting helper took the figures
        ahead = ahead.wait()
    assert pending._process is not None and pending._process.returncode == 0  # the helper wrote them, no fallback
    assert started.returncode == 0
    assert pending.wait() is helper  # waiting again returns the same list
    assert [p.name for p in helper] == [p.name for p in here] == [p.name for p in ahead]
    assert "<text" in here[1].read_text()
    for a, b, c in zip(here, helper, ahead, strict=True):
        assert a.read_bytes() == b.read_bytes() == c.read_bytes(), a.name
    monkeypatch.setattr(_figure_helper.sys, "executable", str(tmp_path / "no-such-python"))
    fallback = plot.paper_figures(run, dirs["no_python"], fmt="svg", dpi=20, background=True)
    assert fallback._process is None
    fallback = fallback.wait()
    monkeypatch.undo()
    monkeypatch.setattr(_figure_helper, "CODE", "raise SystemExit(3)")
    failed = plot.paper_figures(run, dirs["failing"], fmt="svg", dpi=20, background=True).wait()
    for paths in (fallback, failed):
        assert [p.name for p in paths] == [p.name for p in here]
        assert all(p.read_bytes().startswith(b"<?xml") for p in paths)
    for d in dirs.values():  # nothing but the figures: no temporaries left behind
        assert sorted(q.name for q in d.iterdir()) == sorted(p.name for p in here), d


def test_style_applies_while_drawing_and_is_checked(run):
    before = dict(matplotlib.rcParams)
    _, ax = plot.speed(run.traj, style={"lines.linewidth": 3.5, "axes.facecolor": "#eeeeee"})
    assert ax.lines[0].get_linewidth() == 3.5
    assert matplotlib.colors.to_hex(ax.get_facecolor()) == "#eeeeee"
    _, ax = plot.speed(run.traj, style="grayscale")
    assert matplotlib.colors.to_hex(ax.lines[0].get_color()) != matplotlib.colors.to_hex("C0")
    assert dict(matplotlib.rcParams) == before
    with pytest.raises(ValueError, match="not a matplotlib style"):
        plot.speed(run.traj, style="no-such-style")
    with pytest.raises(ValueError, match="unknown rcParams"):
        plot.speed(run.traj, style={"lines.width": 2})


def test_animation_is_a_wide_gif_with_a_time_stamp(run, tmp_path):
    t = np.asarray(run.emu.t)
    fig, draw, _ = plot._emulator_scene(run.f, run.emu, track=run.track)
    ax = fig.axes[0]
    (stamp,) = [x for x in ax.texts if x.get_gid() == "timestamp"]
    for k in (0, 17):
        draw(k)
        assert stamp.get_text() == f"t = {t[k]:.1f} s"
        (body,) = _by_gid(ax.patches, "body")[:1]
        np.testing.assert_allclose(
            _sides(body)[1], _axle_centres(run.f, np.asarray(run.emu.pose), np.asarray(run.emu.beta_f))[k, 0]
        )
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("$x$ [m]", "$y$ [m]")
    written = plot.animate(run.f, run.emu, tmp_path / "emulator.gif", frames=4, fps=4, track=run.track, mp4=False)
    assert written == [tmp_path / "emulator.gif"]
    with Image.open(written[0]) as gif:
        assert gif.format == "GIF" and gif.size[0] >= 800 and gif.n_frames == 4
        first = np.asarray(gif.convert("RGB"))
        gif.seek(3)
        last = np.asarray(gif.convert("RGB")).astype(int)
        assert np.abs(last - first).sum() > 0  # it moves
    # the blitted last frame is the figure drawn whole at that sample (z-order kept: the beam over the bodies)
    fig, draw, _ = plot._emulator_scene(run.f, run.emu, track=run.track)
    draw(t.size - 1)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    whole = np.asarray(canvas.buffer_rgba())[..., :3].astype(int)
    assert whole.shape == last.shape
    assert np.mean(np.max(np.abs(whole - last), -1) > 48) < 2e-4  # beyond the palette's rounding
    assert [p.name for p in tmp_path.iterdir()] == ["emulator.gif"]
    with pytest.raises(ValueError, match="frames=0"):
        plot.animate(run.f, run.emu, tmp_path / "x.gif", frames=0)


def _whole_frames(formation, emulation, idx, **scene):
    """The animation's frames each converted whole (no changed-pixel boxes), mapped to the last frame's palette."""
    fig, draw, _ = plot._emulator_scene(formation, emulation, **scene)
    canvas = FigureCanvasAgg(fig)
    for artist in draw(idx[-1]):
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)

    def render(k):
        canvas.restore_region(background)
        for artist in sorted(draw(k), key=lambda a: a.get_zorder()):
            fig.draw_artist(artist)
        return Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])

    with matplotlib.rc_context({"path.simplify": False}):
        palette = render(idx[-1]).quantize(colors=255)
        return [np.asarray(render(k).quantize(palette=palette, dither=Image.Dither.NONE).convert("RGB")) for k in idx]


def test_animation_frames_equal_frames_converted_whole(tmp_path):
    """Each GIF frame is the one before with only the pixels that can have changed converted: it must equal the
    frame converted whole, pixel for pixel, over a trace long enough for path simplification (≥ 128 points), with
    straight runs (snapping, simplification), a formation that turns, and a trace that leaves the box of the
    formation at the frames on both sides."""
    n, frames = 400, 4  # frames at samples 0, 133, 266, 399; a U-turn at 180–220 whose apex leaves their box
    s = np.linspace(0.0, 1.0, n)
    heading = np.where(s < 0.45, 0.0, np.where(s < 0.55, (s - 0.45) * np.pi / 0.1, np.pi))
    x = np.cumsum(np.cos(heading)) * 0.03
    y = np.cumsum(np.sin(heading)) * 0.03 + 0.0123  # the first straight between pixel centres
    beta = 0.4 * np.sin(6 * s)
    emulation = SimpleNamespace(t=10 * s, pose=np.stack([x, y, heading], -1), beta_f=np.stack([beta, -beta], -1))
    f = jb.Formation()
    written = plot.animate(f, emulation, tmp_path / "a.gif", frames=frames, fps=4, mp4=False, width_px=480)
    idx = np.unique(np.round(np.linspace(0, n - 1, frames)).astype(int))
    whole = _whole_frames(f, emulation, idx, width_px=480)
    with Image.open(written[0]) as gif:
        assert gif.n_frames == len(idx) == frames
        for j, expected in enumerate(whole):
            gif.seek(j)
            np.testing.assert_array_equal(np.asarray(gif.convert("RGB")), expected, err_msg=f"frame {j}")


def _closed_loop_like(error, beta_error):
    t = np.arange(error.size) * 0.1
    return SimpleNamespace(t=t, error=error, beta_error=beta_error)


def test_tracking_error_draws_each_run_and_marks_the_jackknife():
    calm = _closed_loop_like(np.full(50, 1e-3), np.zeros((50, 2)))
    lost = np.zeros((50, 2))
    lost[30:, 1] = 2.0  # jackknifed from t = 3.0 s
    drift = _closed_loop_like(np.linspace(0, 2.0, 50), lost)
    fig, ax = plot.tracking_error({"LQR": calm, "open loop": drift})
    lines = ax.get_lines()
    np.testing.assert_allclose(lines[0].get_ydata(), calm.error)
    np.testing.assert_allclose(lines[1].get_ydata(), drift.error)
    assert lines[2].get_marker() == "x" and lines[2].get_xdata()[0] == pytest.approx(3.0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["LQR: max 1 mm", "open loop: max 2 m", "open loop: jackknife at 3.0 s"]
    assert ax.get_yscale() == "log"
    with pytest.raises(ValueError, match="runs must be a non-empty dict"):
        plot.tracking_error([calm])


def test_error_histogram_counts_the_runs_and_their_quantiles():
    rng = np.random.default_rng(0)
    values = np.abs(rng.normal(size=200)) * 1e-3
    values[0] = np.inf
    mc = SimpleNamespace(max_error=values, jackknife=np.arange(200) < 3)
    fig, ax = plot.error_histogram(mc, bins=20)
    assert sum(p.get_height() for p in ax.patches) == 199  # the non-finite run is left out, and said so
    assert ax.get_title() == "200 runs, 3 jackknifed, 1 non-finite (not shown)"
    median = [line.get_xdata()[0] for line in ax.get_lines()][0]
    assert median == pytest.approx(np.median(values[1:]))
    with pytest.raises(ValueError, match="field='error' is unknown"):
        plot.error_histogram(mc, field="error")
    with pytest.raises(ValueError, match="a batch of formations"):
        plot.error_histogram(SimpleNamespace(max_error=np.zeros((2, 3)), jackknife=np.zeros((2, 3), bool)))
