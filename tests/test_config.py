"""The scenario schema: the example it generates, its defaults against the library's, and one error style."""

import dataclasses
import inspect
import math
import re
import tomllib

import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import config
from jaxbeam.config import SCHEMA, example_toml, load_config, parse_config

# `[table] key = value is invalid: give ...` (key may be `segments[i].key`), the one shape of a bad value
SHAPE = re.compile(r"^\[(formation|track|profile|simulation|limits|output)\] [\w\[\]\.]+ = .+ is invalid: give .+$")


def _uncommented(text: str) -> str:
    """The example with every optional key switched on (`# key = value   # comment` → `key = value`)."""
    return re.sub(r"^# (\w+ = \S.*?)\s+#.*$", r"\1", text, flags=re.MULTILINE)


def test_example_parses_to_the_default_scenario():
    text = example_toml()
    sc = parse_config(tomllib.loads(text))
    default = load_config(None)
    for name in ("beam_length", "half_track", "hitch_offset", "wheel_radius", "attach"):
        np.testing.assert_array_equal(getattr(sc.formation, name), getattr(jb.Formation(), name), err_msg=name)
    np.testing.assert_allclose(sc.track.node_xy, jb.corner_track().node_xy, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(sc.track.piece_length, jb.corner_track().piece_length)
    assert (sc.profile, sc.simulation, sc.output, sc.limits) == (
        default.profile,
        default.simulation,
        default.output,
        default.limits,
    )
    assert sc.limits == dict.fromkeys(("max_rate", "max_accel", "max_jerk", "max_speed"))


def test_schema_defaults_are_the_library_defaults():
    """The schema states each default once; it must be what the library does when the key is left out."""
    key = {(k.table, k.name): k.default for k in SCHEMA}
    formation = {f.name: f.default for f in dataclasses.fields(jb.Formation)}
    for name in ("beam_length", "half_track", "hitch_offset", "wheel_radius"):
        assert key["formation", name] == formation[name], name
    profile = inspect.signature(jb.speed_profile).parameters
    assert key["profile", "peak_speed"] == profile["peak_speed"].default
    assert key["profile", "max_accel"] == profile["max_accel"].default
    assert profile["corner_speed"].default is None and key["profile", "corner_speed"] is None
    simulate = inspect.signature(jb.simulate).parameters
    assert key["simulation", "dt"] == simulate["dt"].default
    assert key["simulation", "integrator"] == simulate["integrator"].default
    assert key["track.segments", "transition"] == jb.Corner(1.0, 1.0).transition
    assert key["track", "start"] == list(inspect.signature(jb.make_track).parameters["start"].default)


def test_example_names_every_key_with_its_unit_and_the_docstring_shows_it():
    lines = example_toml().splitlines()
    for k in SCHEMA:
        header = "[[track.segments]]" if k.table == "track.segments" else f"[{k.table}]"
        assert header in lines, header
        section = lines[lines.index(header) + 1 :]
        pattern = re.compile(rf"^(# ?)?(\s*or: )?{k.name}[ :]")
        first = next((ln for ln in section if pattern.match(ln)), None)  # the first mention carries the comment
        assert first is not None and (k.kind == "segments" or "#" in first.lstrip("#")), (k.name, first)
        assert k.unit in first.split("#")[-1], (k.name, first)
        if k.table != "track.segments" and k.kind != "segments":
            assert ("optional" in first) == (k.default is None), first
            assert "default" in first, first
    assert example_toml() in config.__doc__.replace("\n    ", "\n")  # the module docstring lists the same file


def test_example_with_every_optional_key_switched_on_parses():
    text = _uncommented(example_toml())
    assert "\nmax_rate = 10.0" in text and "\ncorner_speed = 0.15" in text  # the rewrite did switch them on
    sc = parse_config(tomllib.loads(text))
    optional = [k for k in SCHEMA if k.default is None and k.table != "track.segments"]
    for k in optional:
        value = getattr(sc, k.table)[k.name] if k.table != "formation" else np.asarray(sc.formation.attach).tolist()
        assert value == k.example, k.name
    assert jb.WheelLimits(sc.limits["max_rate"], sc.limits["max_accel"]).max_rate == 10.0


def test_values_are_resolved_and_converted():
    sc = parse_config(
        {
            "formation": {"beam_length": 2},  # an integer is a number
            "track": {"segments": [{"type": "corner", "radius": 1, "angle": math.pi / 2}]},
            "simulation": {"integrator": "Heun", "beta_f0": [0, 0.1]},
            "limits": {"max_rate": 4},
        }
    )
    assert float(sc.formation.beam_length) == 2.0
    np.testing.assert_allclose(sc.formation.attach, [1.0, -1.0])  # ±l/2 of the given l
    deg = parse_config({"track": {"segments": [{"type": "corner", "radius": 1, "angle_deg": 90}]}}).track
    np.testing.assert_allclose(sc.track.node_xy, deg.node_xy, atol=1e-15)
    assert sc.simulation == {"dt": 0.01, "integrator": "heun", "beta_f0": [0.0, 0.1]}
    assert sc.limits == {"max_rate": 4.0, "max_accel": None, "max_jerk": None, "max_speed": None}
    assert isinstance(sc.limits["max_rate"], float)


BAD = [
    # (toml, the whole message)
    (
        '[[track.segments]]\ntype = "straight"\nlength = -2.0\n',
        "[track] segments[0].length = -2.0 is invalid: give a positive length in m",
    ),
    (
        "[formation]\nhitch_offset = 0.0\n",
        "[formation] hitch_offset = 0.0 is invalid: give a positive hitch offset in m",
    ),
    ("[formation]\nbeam_length = nan\n", "[formation] beam_length = nan is invalid: give a positive beam length in m"),
    (
        '[formation]\nbeam_length = "long"\n',
        '[formation] beam_length = "long" is invalid: give a positive beam length in m',
    ),
    (
        "[formation]\nbeam_length = true\n",
        "[formation] beam_length = true is invalid: give a positive beam length in m",
    ),
    (
        "[formation]\nattach = [0.6, -0.6000001]\n",  # the value as typed (%.6g), never float32 noise
        "[formation] attach = [0.6, -0.6] is invalid: give positions within ±beam_length/2 = ±0.5 m",
    ),
    (
        "[formation]\nattach = [0.25, 0.25]\n",
        "[formation] attach = [0.25, 0.25] is invalid: give distinct positions (two robots share a hitch point)",
    ),
    (
        "[formation]\nattach = [0.5]\n",
        "[formation] attach = [0.5] is invalid: give at least two hitch positions in m (one per robot)",
    ),
    ("[profile]\npeak_speed = -1\n", "[profile] peak_speed = -1 is invalid: give a positive peak speed in m/s"),
    (
        "[profile]\npeak_speed = 0.123456789\ncorner_speed = 0.5\n",
        "[profile] corner_speed = 0.5 is invalid: give at most peak_speed = 0.123457 m/s",
    ),
    ("[simulation]\ndt = 0\n", "[simulation] dt = 0 is invalid: give a positive time step in s"),
    (
        '[simulation]\nintegrator = "leapfrog"\n',
        '[simulation] integrator = "leapfrog" is invalid: give one of "rk4", "heun", "euler"',
    ),
    (
        "[simulation]\nbeta_f0 = [0.0, 0.0, 0.0]\n",
        "[simulation] beta_f0 = [0.0, 0.0, 0.0] is invalid: give 2 junction angles in rad (one per robot)",
    ),
    ("[limits]\nmax_rate = -4\n", "[limits] max_rate = -4 is invalid: give a positive wheel-rate limit in rad/s"),
    ("[limits]\nmax_speed = inf\n", "[limits] max_speed = inf is invalid: give a positive path-speed limit in m/s"),
    ("[output]\nframes = 1.5\n", "[output] frames = 1.5 is invalid: give a whole number >= 2 (frames)"),
    ("[output]\nanimation = 1\n", "[output] animation = 1 is invalid: give true or false (animation switch)"),
    (
        "[track]\nstart = [0, 0]\n",
        "[track] start = [0, 0] is invalid: give 3 finite numbers (x, y, heading of M at s = 0; m, m, rad)",
    ),
    (
        "[track]\nsegments = []\n",
        "[track] segments = [] is invalid: give at least one [[track.segments]] table (the track is empty)",
    ),
    (
        '[[track.segments]]\ntype = "corner"\nradius = -1\nangle_deg = 90\n',
        "[track] segments[0].radius = -1 is invalid: give a positive radius in m",
    ),
    (
        '[[track.segments]]\ntype = "corner"\nradius = 1\nangle_deg = 0.0\n',
        "[track] segments[0].angle_deg = 0.0 is invalid: give a non-zero turn in deg (> 0 turns left, < 0 right)",
    ),
    (
        '[[track.segments]]\ntype = "corner"\nradius = 1\nangle_deg = 20\ntransition = 0.5\n',
        "[track] segments[0].transition = 0.5 is invalid: give at most |turn|*radius = 0.349066 m "
        "(the ramps would overlap)",
    ),
    (
        '[[track.segments]]\ntype = "bend"\n',
        '[track] segments[0].type = "bend" is invalid: give one of "straight", "corner"',
    ),
]


@pytest.mark.parametrize(("toml", "message"), BAD, ids=[m.split(" is ")[0] for _, m in BAD])
def test_bad_value_names_table_key_value_and_fix(toml, message):
    with pytest.raises(ValueError) as err:
        parse_config(tomllib.loads(toml))
    assert str(err.value) == message
    assert SHAPE.match(str(err.value)), str(err.value)


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        (
            "[formation]\nhitch_offst = 0.1\n",
            "[formation] hitch_offst = 0.1 is not a known key: give hitch_offset "
            "(valid: attach, beam_length, half_track, hitch_offset, wheel_radius)",
        ),
        (
            "[limits]\ncolour = 3\n",
            "[limits] colour = 3 is not a known key: give one of max_accel, max_jerk, max_rate, max_speed",
        ),
        (
            "[formaton]\n",
            "[formaton] is not a known table: give [formation] "
            "(valid: [formation], [limits], [output], [profile], [simulation], [track])",
        ),
        ("formation = 3\n", "formation = 3 is invalid: give a [formation] table"),
        (
            '[[track.segments]]\ntype = "straight"\nlength = 1\nwidth = 2\n',
            "[track] segments[0].width = 2 is not a known key: give one of length, type",
        ),
        (
            "[[track.segments]]\nlength = 1\n",
            '[track] segments[0] has no type: give type = "straight" or type = "corner"',
        ),
        (
            '[[track.segments]]\ntype = "corner"\nangle_deg = 90\n',
            "[track] segments[0] (a corner) has no radius: give radius (a positive radius in m)",
        ),
        (
            '[[track.segments]]\ntype = "corner"\nradius = 1\nangle_deg = 90\nangle = 1.0\n',
            "[track] segments[0] (a corner) gives both angle_deg and angle: give exactly one (the turn in deg or rad)",
        ),
        (
            '[[track.segments]]\ntype = "corner"\nradius = 1\nangle_deg = 10\n',
            "[track] segments[0] (a corner) is 0.174533 m long (|turn|*radius), shorter than the default "
            "transition = 0.4 m: give transition <= 0.174533 m, or a larger radius or turn",
        ),
    ],
)
def test_unknown_and_missing_keys_name_table_and_fix(toml, message):
    with pytest.raises(ValueError) as err:
        parse_config(tomllib.loads(toml))
    assert str(err.value) == message
    assert str(err.value).startswith(("[", "formation")) and ": give " in str(err.value)


def test_overrides_are_checked_by_the_schema_and_named_by_their_flag():
    sc = parse_config({"simulation": {"dt": 0.1}}, {"simulation.dt": ("--dt", 0.05), "limits.max_rate": ("-r", None)})
    assert sc.simulation["dt"] == 0.05 and sc.limits["max_rate"] is None
    with pytest.raises(ValueError) as err:
        parse_config({}, {"simulation.dt": ("--dt", -1.0)})
    assert str(err.value) == "--dt -1.0 is invalid: give a positive time step in s"
    with pytest.raises(ValueError) as err:
        parse_config({}, {"limits.max_accel": ("--max-accel", math.nan)})
    assert str(err.value) == "--max-accel nan is invalid: give a positive wheel-acceleration limit in rad/s²"
    with pytest.raises(ValueError, match="'simulation.step' is not a scenario key"):
        parse_config({}, {"simulation.step": ("--step", 1.0)})
    with pytest.raises(ValueError, match=r"^\[profile\] corner_speed = 0.3 is invalid: give at most peak_speed = 0.25"):
        parse_config({"profile": {"corner_speed": 0.3}}, {"profile.peak_speed": ("--peak-speed", 0.25)})


def test_files_that_cannot_be_read(tmp_path):
    (tmp_path / "empty.toml").write_text("")
    assert load_config(tmp_path / "empty.toml").profile == load_config(None).profile
    with pytest.raises(ValueError, match=r"^--config '.*nope.toml': cannot read"):
        load_config(tmp_path / "nope.toml")
    (tmp_path / "bad.toml").write_text("this is not toml")
    with pytest.raises(ValueError, match=r"^--config '.*bad.toml': invalid TOML"):
        load_config(tmp_path / "bad.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="not UTF-8"):
        load_config(tmp_path / "bin.toml")
