"""jb.grid: the Cartesian product of formation geometries in itertools.product order, its columns, sweep tables
whose rows match per-formation sweeps, reshape for heatmaps, and clear errors."""

import dataclasses
import itertools
import sys
import types

import jax
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.grid import Grid, grid

HITCH = np.linspace(0.05, 0.3, 6)
TRACK = [0.06, 0.09]


def test_sizes_and_order_follow_itertools_product():
    g = grid(hitch_offset=HITCH, half_track=TRACK)
    assert isinstance(g, Grid) and g.shape == (6, 2) and g.size == 12
    assert g.formations.batch_shape == (12,) and g.formations.n_robots == 2
    assert list(g.axes) == ["hitch_offset", "half_track"]
    np.testing.assert_array_equal(g.axes["hitch_offset"], HITCH)
    np.testing.assert_array_equal(g.axes["half_track"], TRACK)
    expected = list(itertools.product(HITCH, TRACK))  # the last axis fastest
    np.testing.assert_array_equal(g.columns["hitch_offset"], [h for h, _ in expected])
    np.testing.assert_array_equal(g.columns["half_track"], [l1 for _, l1 in expected])
    # the other fields come from the default formation
    np.testing.assert_array_equal(g.columns["beam_length"], np.full(12, 1.0))
    np.testing.assert_array_equal(g.columns["wheel_radius"], np.full(12, 0.05))
    # reversed keyword order reverses the axes and the order of the rows
    r = grid(half_track=TRACK, hitch_offset=HITCH)
    assert r.shape == (2, 6)
    np.testing.assert_array_equal(r.columns["half_track"][:6], np.full(6, TRACK[0]))


def test_formations_equal_stacking_them_one_by_one():
    base = jb.Formation(beam_length=1.2, half_track=0.08, hitch_offset=0.12, wheel_radius=0.04, attach=[0.6, -0.3])
    g = grid(base, beam_length=[1.2, 2.4], wheel_radius=[0.03, 0.05, 0.07])
    one_by_one = jb.stack(
        [
            dataclasses.replace(base, beam_length=l, wheel_radius=r, attach=[0.5 * l, -0.25 * l])
            for l, r in itertools.product([1.2, 2.4], [0.03, 0.05, 0.07])
        ]
    )
    for name in ("beam_length", "half_track", "hitch_offset", "wheel_radius", "attach"):
        np.testing.assert_allclose(getattr(g.formations, name), getattr(one_by_one, name), rtol=1e-15, err_msg=name)
    for name, column in g.columns.items():  # the columns are the formations' own values
        np.testing.assert_array_equal(column, np.asarray(getattr(g.formations, name)))
    assert set(g.columns) == {"beam_length", "half_track", "hitch_offset", "wheel_radius"}
    np.testing.assert_allclose(g.formations.attach[3], [1.2, -0.6])  # attach scales with the beam: ends stay ends


@pytest.fixture(scope="module")
def swept():
    track = jb.make_track([jb.Straight(0.2), jb.Corner(0.4, 1.0, 0.2), jb.Straight(0.2)])
    profile = jb.speed_profile(track, 0.2, max_accel=0.2)
    g = grid(hitch_offset=[0.05, 0.2], half_track=[0.06, 0.09, 0.12])
    limits = jb.WheelLimits(max_rate=7.5, max_accel=20.0)  # splits the grid: peaks 6.7 to 9.5 rad/s
    return g, track, profile, limits, jb.sweep(g, track, profile, dt=0.2, limits=limits)  # a Grid is accepted


def test_table_rows_match_per_formation_sweeps(swept):
    g, track, profile, limits, metrics = swept
    table = g.table(metrics)
    names = [f.name for f in dataclasses.fields(metrics)]
    assert list(table) == ["beam_length", "half_track", "hitch_offset", "wheel_radius", *names]
    assert all(column.shape == (6,) for column in table.values())
    assert table["within_limits"].dtype == bool and table["finite"].dtype == bool
    assert 0 < table["within_limits"].sum() < 6
    assert np.isinf(table["jackknife_time"]).all() and table["jackknife_time"].dtype == np.float64
    # the formations built one by one, swept in reverse order (the same batch size: the same compilation)
    combos = list(itertools.product([0.05, 0.2], [0.06, 0.09, 0.12]))
    reverse = jb.stack([jb.Formation(hitch_offset=h, half_track=l1) for h, l1 in combos[::-1]])
    other = jb.sweep(reverse, track, profile, dt=0.2, limits=limits)
    for b, (h, l1) in enumerate(combos):
        assert (table["hitch_offset"][b], table["half_track"][b]) == (h, l1)
        for name in names:
            expected = np.asarray(getattr(other, name))[len(combos) - 1 - b]
            np.testing.assert_allclose(table[name][b], expected, rtol=1e-12, err_msg=name)
    assert list(g.table()) == ["beam_length", "half_track", "hitch_offset", "wheel_radius"]


def test_table_keeps_nan_and_inf(swept):
    g, *_, metrics = swept
    broken = dataclasses.replace(
        metrics,
        max_drift=metrics.max_drift.at[1].set(np.nan),
        peak_wheel_rate=metrics.peak_wheel_rate.at[2].set(np.inf),
    )
    table = g.table(broken)
    assert np.isnan(table["max_drift"][1]) and np.isposinf(table["peak_wheel_rate"][2])
    assert np.isfinite(table["max_drift"][[0, 2, 3, 4, 5]]).all()


def test_reshape_round_trip(swept):
    g, *_, metrics = swept
    peak = g.reshape(metrics.peak_wheel_rate)
    assert peak.shape == (2, 3)
    np.testing.assert_array_equal(peak.ravel(), np.asarray(metrics.peak_wheel_rate))
    hitch, track = g.reshape(g.columns["hitch_offset"]), g.reshape(g.columns["half_track"])
    np.testing.assert_array_equal(hitch[:, 0], [0.05, 0.2])  # out[i, j] has axes[0][i], axes[1][j]
    np.testing.assert_array_equal(track[0], [0.06, 0.09, 0.12])
    whole = g.reshape(metrics)  # a pytree: every field reshaped
    assert whole.within_limits.shape == (2, 3) and whole.within_limits.dtype == bool
    attach = g.reshape(g.formations.attach)  # trailing axes kept
    assert attach.shape == (2, 3, 2)
    with pytest.raises(ValueError, match=r"leading axis of 6"):
        g.reshape(np.zeros(5))
    with pytest.raises(ValueError, match=r"metrics.peak_wheel_rate has shape \(5,\)"):
        g.table(jax.tree.map(lambda x: x[:5], metrics))
    with pytest.raises(ValueError, match="metrics="):
        g.table({"peak_wheel_rate": np.zeros(6)})


def test_to_dataframe_uses_pandas_and_says_how_to_install_it(swept, monkeypatch):
    g, *_, metrics = swept
    fake = types.ModuleType("pandas")
    fake.DataFrame = lambda columns: ("frame", columns)
    monkeypatch.setitem(sys.modules, "pandas", fake)
    kind, columns = g.to_dataframe(metrics)
    assert kind == "frame" and list(columns) == list(g.table(metrics))
    monkeypatch.setitem(sys.modules, "pandas", None)  # as if not installed
    with pytest.raises(ImportError, match="python -m pip install pandas"):
        g.to_dataframe(metrics)


def test_float32_base_gives_a_float32_batch():
    base = jax.tree.map(lambda x: x.astype(np.float32), jb.Formation())
    g = grid(base, hitch_offset=[0.1, 0.2])
    assert g.formations.hitch_offset.dtype == np.float32 and g.columns["hitch_offset"].dtype == np.float32


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"attach": [0.5, -0.5]}, "unknown axis 'attach'; valid axes are beam_length, half_track"),
        ({"hitch": [0.1]}, "unknown axis 'hitch'"),
        ({}, "no axes"),
        ({"hitch_offset": []}, "hitch_offset is empty"),
        ({"hitch_offset": 0.1}, r"hitch_offset has shape \(\)"),
        ({"hitch_offset": [[0.1, 0.2]]}, r"hitch_offset has shape \(1, 2\)"),
        ({"half_track": [0.1, float("nan")]}, "half_track has the invalid value nan"),
        ({"half_track": [0.1, float("inf")]}, "half_track has the invalid value inf"),
        ({"wheel_radius": [0.05, 0.0]}, "wheel_radius has the invalid value 0.0"),
        ({"beam_length": [-1.0]}, "beam_length has the invalid value -1.0"),
        ({"hitch_offset": [0.1, 0.2, 0.1]}, "hitch_offset repeats the value 0.1"),
        ({"hitch_offset": ["a", "b"]}, "hitch_offset=.* is not a sequence of numbers"),
        ({"base": "default", "hitch_offset": [0.1]}, "base='default' must be a jaxbeam Formation"),
        ({"base": jb.stack([jb.Formation()] * 2), "hitch_offset": [0.1]}, r"base is a batch of shape \(2,\)"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        grid(**kwargs)
