"""TOML configuration of a scenario: formation, track, profile, simulation, limits and output settings.

One schema, :data:`SCHEMA` (a :class:`Key` per table and key: type, default, unit, comment), drives everything
here: the validation in :func:`parse_config`, the complete commented file :func:`example_toml` prints (``jaxbeam
config --example``) and the listing at the end of this docstring, so the three cannot disagree.

Every table and key is optional: an empty or missing file is the paper scenario with the documented defaults, and
a key left out takes its default. Keys without a default (``[formation] attach``, ``[profile] corner_speed``,
``[simulation] beta_f0``, every ``[limits]`` key) mean what their comment says when left out; the example shows
them commented out. ``jaxbeam optimize`` and ``jaxbeam sweep`` read ``[limits]``; their flags override it.

Every mistake raises one ``ValueError`` in one style, naming the table and key, the value as typed (numbers with
``%.6g``, from the parsed Python value) and the fix::

    [track] segments[0].length = -2.0 is invalid: give a positive length in m
    [formation] hitch_offst = 0.1 is not a known key: give hitch_offset (valid keys: attach, beam_length, ...)

Values given by command-line flags (``overrides``) are checked by the same schema and named by their flag
(``--dt -1.0 is invalid: give a positive time step in s``).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import textwrap
import tomllib
from collections.abc import Mapping
from pathlib import Path

from jaxbeam.formation import Formation
from jaxbeam.track import Corner, Straight, Track, make_track

__all__ = ["SCHEMA", "Key", "Scenario", "example_toml", "load_config", "parse_config"]

REQUIRED = "required"
"""The ``default`` of a segment key that must be given (a straight's length, a corner's radius)."""


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of the scenario schema.

    Attributes:
        table: ``"formation"``, ``"track"``, ``"profile"``, ``"simulation"``, ``"limits"``, ``"output"``, or
            ``"track.segments"`` for the keys of a ``[[track.segments]]`` table.
        name: the key. kind: ``"positive"`` (finite number > 0), ``"number"`` (finite), ``"turn"`` (finite,
            non-zero), ``"count"`` (whole number >= ``minimum``), ``"bool"``, ``"choice"`` (one of ``choices``),
            ``"numbers"`` (array of finite numbers; ``size`` entries when set), ``"segments"``.
        default: the value used when the key is left out; ``None``: no default (``absent`` says what then);
            :data:`REQUIRED`: a segment key that must be given.
        unit: SI unit of the value (``""`` for none). doc: what it is (the comment in the example). noun: the
            thing to give in an error's fix (``give a positive <noun> in <unit>``). absent: meaning when left out
            (keys without a default). example: the value the example shows for a key without a default.
        choices, size, minimum: constraints of ``choice``, ``numbers`` and ``count`` keys.
        segment: for ``track.segments`` keys, the segment types (``"straight"``, ``"corner"``) that take it.
    """

    table: str
    name: str
    kind: str
    default: object
    unit: str
    doc: str
    noun: str = ""
    absent: str = ""
    example: object = None
    choices: tuple = ()
    size: int | None = None
    minimum: int = 1
    segment: tuple = ()


TABLES = {
    "formation": "The geometry (paper Fig. 1): n >= 2 two-wheeled robots hitched to one rigid beam.",
    "track": "The path of the beam centre M: straights and corners with C2 curvature ramps.",
    "profile": "The speed of M along the track: rest to rest, C2.",
    "simulation": "The rollout.",
    "limits": "Wheel and path-speed limits, read by `jaxbeam optimize` and `jaxbeam sweep` (their flags override).",
    "output": "What `jaxbeam simulate` writes.",
}
"""The tables of a scenario, in file order, with the comment the example prints above each."""

_COURSE = (
    {"type": "straight", "length": 2.0},
    {"type": "corner", "radius": 1.0, "angle_deg": 90.0, "transition": 0.4},
    {"type": "straight", "length": 2.0},
    {"type": "corner", "radius": 1.0, "angle_deg": -90.0, "transition": 0.4},
    {"type": "straight", "length": 2.0},
)

SCHEMA = (
    Key("formation", "beam_length", "positive", 1.0, "m", "l: beam length", "beam length"),
    Key("formation", "half_track", "positive", 0.091, "m", "l1: axle centre to each wheel (AmigoBot)", "half track"),
    Key("formation", "hitch_offset", "positive", 0.10, "m", "l3: axle centre forward to the hitch", "hitch offset"),
    Key("formation", "wheel_radius", "positive", 0.05, "m", "r: wheel radius (AmigoBot)", "wheel radius"),
    Key(
        "formation",
        "attach",
        "numbers",
        None,
        "m",
        "hitch points along the beam from M, one per robot (>= 2)",
        "hitch positions",
        absent="[+l/2, -l/2]",
        example=[0.5, -0.5],
    ),
    Key("track", "start", "numbers", [0.0, 0.0, 0.0], "m, m, rad", "x, y, heading of M at s = 0", "start", size=3),
    Key("track", "segments", "segments", list(_COURSE), "", "[[track.segments]] tables, in order", "segments"),
    Key("track.segments", "type", "choice", REQUIRED, "", "segment type", choices=("straight", "corner")),
    Key(
        "track.segments", "length", "positive", REQUIRED, "m", "length of the straight", "length", segment=("straight",)
    ),
    Key("track.segments", "radius", "positive", REQUIRED, "m", "corner radius", "radius", segment=("corner",)),
    Key(
        "track.segments",
        "angle_deg",
        "turn",
        None,
        "deg",
        "turn, > 0 left, < 0 right (give angle_deg or angle)",
        "turn",
        segment=("corner",),
    ),
    Key("track.segments", "angle", "turn", None, "rad", "turn in radians instead", "turn", segment=("corner",)),
    Key(
        "track.segments",
        "transition",
        "positive",
        0.4,
        "m",
        "each curvature ramp, at most |turn|*radius",
        "transition length",
        segment=("corner",),
    ),
    Key("profile", "peak_speed", "positive", 0.2, "m/s", "cruise speed of M", "peak speed"),
    Key(
        "profile", "max_accel", "positive", 0.1, "m/s²", "peak path acceleration of every speed change", "acceleration"
    ),
    Key(
        "profile",
        "corner_speed",
        "positive",
        None,
        "m/s",
        "speed on curved parts, <= peak_speed",
        "corner speed",
        absent="peak_speed throughout",
        example=0.15,
    ),
    Key("simulation", "dt", "positive", 0.01, "s", "time step", "time step"),
    Key(
        "simulation",
        "integrator",
        "choice",
        "rk4",
        "",
        "rk4 | heun | euler",
        "integrator",
        choices=("rk4", "heun", "euler"),
    ),
    Key(
        "simulation",
        "beta_f0",
        "numbers",
        None,
        "rad",
        "initial junction angles, one per robot",
        "junction angles",
        absent="0 for every robot",
        example=[0.0, 0.0],
    ),
    Key(
        "limits",
        "max_rate",
        "positive",
        None,
        "rad/s",
        "|wheel rate| (AmigoBot: 10 to 20)",
        "wheel-rate limit",
        absent="none (optimize needs one)",
        example=10.0,
    ),  # fmt: skip
    Key(
        "limits",
        "max_accel",
        "positive",
        None,
        "rad/s²",
        "|wheel acceleration|",
        "wheel-acceleration limit",
        absent="none",
        example=20.0,
    ),  # fmt: skip
    Key(
        "limits",
        "max_jerk",
        "positive",
        None,
        "rad/s³",
        "|wheel jerk|",
        "wheel-jerk limit",
        absent="none",
        example=50.0,
    ),  # fmt: skip
    Key(
        "limits",
        "max_speed",
        "positive",
        None,
        "m/s",
        "path speed of M",
        "path-speed limit",
        absent="none",
        example=0.3,
    ),  # fmt: skip
    Key("output", "animation", "bool", True, "", "write the emulator animation", "animation switch"),
    Key("output", "frames", "count", 120, "", "animation frames", "frames", minimum=2),
    Key("output", "fps", "count", 15, "1/s", "animation frames per second", "frame rate"),
)
"""The schema: one :class:`Key` per table and key, in file order."""

_KEYS = {(k.table, k.name): k for k in SCHEMA}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A parsed, validated configuration, every key resolved (given or default).

    Attributes:
        formation: the :class:`~jaxbeam.formation.Formation`. track: the :class:`~jaxbeam.track.Track`.
        profile: keyword arguments of :func:`jaxbeam.speed_profile` (``peak_speed``, ``max_accel``,
            ``corner_speed``). simulation: ``dt`` (s), ``integrator``, ``beta_f0`` (list or ``None``).
        limits: ``max_rate``, ``max_accel``, ``max_jerk``, ``max_speed`` (``None`` where not given).
        output: ``animation``, ``frames``, ``fps``.
    """

    formation: Formation
    track: Track
    profile: dict
    simulation: dict
    output: dict
    limits: dict = dataclasses.field(default_factory=lambda: dict.fromkeys(_table_keys("limits")))


def _table_keys(table: str) -> list[str]:
    return [k.name for k in SCHEMA if k.table == table]


def _show(value) -> str:
    """A value as the user typed it, TOML-style: numbers with %.6g (``-2.0``, ``0.6``, ``nan``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = f"{value:.6g}"
        return text if any(c in text for c in ".eni") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _where(table: str, key: str) -> str:
    return f"[{table}] {key}"


def _invalid(where: str, value, fix: str) -> ValueError:
    """The one error style: ``[table] key = value is invalid: give ...`` (``--flag value ...`` for flags)."""
    sep = " " if where.startswith("--") else " = "
    return ValueError(f"{where}{sep}{_show(value)} is invalid: give {fix}")


def _in(unit: str) -> str:
    return f" in {unit}" if unit else ""


def _fix(spec: Key) -> str:
    """What to give for ``spec``, the end of its error message."""
    if spec.kind == "positive":
        return f"a positive {spec.noun}{_in(spec.unit)}"
    if spec.kind == "number":
        return f"a finite {spec.noun}{_in(spec.unit)}"
    if spec.kind == "turn":
        return f"a non-zero {spec.noun}{_in(spec.unit)} (> 0 turns left, < 0 right)"
    if spec.kind == "count":
        return f"a whole number >= {spec.minimum} ({spec.noun})"
    if spec.kind == "bool":
        return f"true or false ({spec.noun})"
    if spec.kind == "choice":
        return "one of " + ", ".join(json.dumps(c) for c in spec.choices)
    if spec.size is not None:
        return f"{spec.size} finite numbers ({spec.doc}; {spec.unit})"
    return f"an array of finite numbers ({spec.doc}; {spec.unit})"


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check(spec: Key, value, where: str):
    """``value`` checked against ``spec`` and normalised (floats, ints, a list of floats); ValueError otherwise."""
    bad = _invalid(where, value, _fix(spec))
    kind = spec.kind
    if kind in ("positive", "number", "turn"):
        if not _is_number(value) or not math.isfinite(value):
            raise bad
        if (kind == "positive" and value <= 0) or (kind == "turn" and value == 0):
            raise bad
        return float(value)
    if kind == "count":
        if not isinstance(value, int) or isinstance(value, bool) or value < spec.minimum:
            raise bad
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad
        return value
    if kind == "choice":
        if not isinstance(value, str) or value.lower() not in spec.choices:
            raise bad
        return value.lower()
    if kind == "numbers":
        if not isinstance(value, list) or not all(_is_number(v) and math.isfinite(v) for v in value):
            raise bad
        if spec.size is not None and len(value) != spec.size:
            raise bad
        return [float(v) for v in value]
    raise AssertionError(f"schema kind {kind!r}")  # pragma: no cover - the schema is fixed


def _unknown(what: str, name: str, value, valid: list[str], bracket: bool = False) -> ValueError:
    """``[table] key = value is not a known key: give <closest> (valid keys: ...)``."""
    close = difflib.get_close_matches(name, valid, n=1)
    wrap = (lambda s: f"[{s}]") if bracket else (lambda s: s)
    listing = ", ".join(wrap(v) for v in sorted(valid))
    fix = f"{wrap(close[0])} (valid: {listing})" if close else f"one of {listing}"
    shown = f"[{name}]" if bracket else f"{what}{name} = {_show(value)}"
    return ValueError(f"{shown} is not a known {'table' if bracket else 'key'}: give {fix}")


def _segments(raw) -> list:
    if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw):
        raise _invalid("[track] segments", raw, "[[track.segments]] tables (or leave segments out: the paper course)")
    if not raw:
        raise _invalid("[track] segments", raw, "at least one [[track.segments]] table (the track is empty)")
    out = []
    for i, seg in enumerate(raw):
        at = f"[track] segments[{i}]"
        if "type" not in seg:
            raise ValueError(f'{at} has no type: give type = "straight" or type = "corner"')
        kind = _check(_KEYS["track.segments", "type"], seg["type"], f"{at}.type")
        valid = ["type"] + [k.name for k in SCHEMA if k.table == "track.segments" and kind in k.segment]
        v = {}
        for key, value in seg.items():
            if key not in valid:
                raise _unknown(f"{at}.", key, value, valid)
            if key != "type":
                v[key] = _check(_KEYS["track.segments", key], value, f"{at}.{key}")
        for key in valid:
            spec = _KEYS["track.segments", key]
            if spec.default is REQUIRED and key not in v and key != "type":
                raise ValueError(f"{at} (a {kind}) has no {key}: give {key} (a positive {spec.noun}{_in(spec.unit)})")
        if kind == "straight":
            out.append(Straight(v["length"]))
            continue
        if ("angle" in v) == ("angle_deg" in v):
            raise ValueError(
                f"{at} (a corner) gives {'both' if 'angle' in v else 'neither'} angle_deg and angle: "
                "give exactly one (the turn in deg or rad)"
            )
        angle = v["angle"] if "angle" in v else math.radians(v["angle_deg"])
        transition = v.get("transition", _KEYS["track.segments", "transition"].default)
        arc = abs(angle) * v["radius"]
        if transition > arc and "transition" in v:
            raise _invalid(
                f"{at}.transition", seg["transition"], f"at most |turn|*radius = {arc:.6g} m (the ramps would overlap)"
            )
        if transition > arc:
            raise ValueError(
                f"{at} (a corner) is {arc:.6g} m long (|turn|*radius), shorter than the default transition = "
                f"{_show(transition)} m: give transition <= {arc:.6g} m, or a larger radius or turn"
            )
        out.append(Corner(v["radius"], angle, transition))
    return out


def _formation(given: dict) -> Formation:
    if "attach" in given:
        attach = given["attach"]
        length = given.get("beam_length", _KEYS["formation", "beam_length"].default)
        if len(attach) < 2:
            raise _invalid("[formation] attach", attach, "at least two hitch positions in m (one per robot)")
        if any(abs(a) > length / 2 * (1 + 1e-9) for a in attach):
            raise _invalid("[formation] attach", attach, f"positions within ±beam_length/2 = ±{length / 2:.6g} m")
        if len(set(attach)) < len(attach):
            raise _invalid("[formation] attach", attach, "distinct positions (two robots share a hitch point)")
    try:
        return Formation(**given)
    except ValueError as err:  # pragma: no cover - the checks above catch what Formation rejects
        raise ValueError(f"[formation] {err}") from None


def parse_config(data: Mapping, overrides: Mapping[str, tuple[str, object]] | None = None) -> Scenario:
    """Validates a configuration (as read from TOML) and builds the scenario objects.

    Args:
        data: the parsed TOML: a mapping of table name to a mapping of keys (see :data:`SCHEMA`).
        overrides: ``{"table.key": (flag, value)}`` from the command line, e.g. ``{"simulation.dt": ("--dt",
            0.05)}``; a ``None`` value is skipped. Each is checked like the key and named by its flag.

    Returns:
        A :class:`Scenario` with every key resolved.

    Raises:
        ValueError: an unknown table or key, a wrong type or an invalid value, naming table, key, value and fix.

    Example:
        >>> from jaxbeam.config import parse_config
        >>> parse_config({"profile": {"peak_speed": 0.3}}).profile["peak_speed"]
        0.3
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"config = {_show(data)} is invalid: give a TOML document of tables")
    for table, raw in data.items():
        if table not in TABLES:
            raise _unknown("", table, raw, list(TABLES), bracket=True)
        if not isinstance(raw, dict):
            raise _invalid(table, raw, f"a [{table}] table")
    given: dict[str, dict] = {table: {} for table in TABLES}
    for table in TABLES:
        for key, value in data.get(table, {}).items():
            spec = _KEYS.get((table, key))
            if spec is None:
                raise _unknown(f"[{table}] ", key, value, _table_keys(table))
            given[table][key] = value if spec.kind == "segments" else _check(spec, value, _where(table, key))
    for name, (flag, value) in (overrides or {}).items():
        if value is not None:
            spec = _KEYS.get(tuple(name.split(".", 1)))
            if spec is None or spec.table == "track.segments":
                raise ValueError(f"overrides: {name!r} is not a scenario key; give 'table.key', e.g. 'simulation.dt'")
            given[spec.table][spec.name] = _check(spec, value, flag)
    formation = _formation(given["formation"])
    trk = given["track"]
    start = trk.get("start", _KEYS["track", "start"].default)
    segments = _segments(trk["segments"] if "segments" in trk else [dict(s) for s in _COURSE])
    try:
        track = make_track(segments, start)
    except ValueError as err:  # pragma: no cover - the segment checks above catch what make_track rejects
        raise ValueError(f"[track] {err}") from None
    resolved = {
        table: {k.name: given[table].get(k.name, k.default) for k in SCHEMA if k.table == table}
        for table in ("profile", "simulation", "limits", "output")
    }
    profile = resolved["profile"]
    if profile["corner_speed"] is not None and profile["corner_speed"] > profile["peak_speed"]:
        raise _invalid(
            "[profile] corner_speed",
            profile["corner_speed"],
            f"at most peak_speed = {_show(profile['peak_speed'])} m/s",
        )
    beta_f0 = resolved["simulation"]["beta_f0"]
    if beta_f0 is not None and len(beta_f0) != formation.n_robots:
        raise _invalid("[simulation] beta_f0", beta_f0, f"{formation.n_robots} junction angles in rad (one per robot)")
    return Scenario(
        formation, track, resolved["profile"], resolved["simulation"], resolved["output"], resolved["limits"]
    )


def read_toml(path: str | Path) -> dict:
    """The parsed TOML file at ``path``; ValueError naming ``--config`` when it cannot be read or parsed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ValueError(f"--config {str(path)!r}: cannot read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"--config {str(path)!r}: is not UTF-8 text; give a TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--config {str(path)!r}: invalid TOML ({err})") from None


def load_config(path: str | Path | None, overrides: Mapping[str, tuple[str, object]] | None = None) -> Scenario:
    """Reads and validates a TOML file (``None``: the default scenario); ``overrides`` as in :func:`parse_config`."""
    return parse_config({} if path is None else read_toml(path), overrides)


def _line(assignment: str, comment: str) -> str:
    return f"{assignment:<28}# {comment}" if len(assignment) < 28 else f"{assignment}  # {comment}"


def _comment(spec: Key) -> str:
    unit = f", {spec.unit}" if spec.unit else ""
    if spec.kind == "numbers":
        unit = f" ({spec.unit})"
    if spec.table == "track.segments" and spec.default is None:
        return f"{spec.doc}{unit}"
    if spec.default is None:
        return f"{spec.doc}{unit}; optional, default: {spec.absent}"
    if spec.default is REQUIRED:
        return f"{spec.doc}{unit}; required"
    return f"{spec.doc}{unit}; default {_show(spec.default)}"


def example_toml() -> str:
    """A complete, commented scenario file (every table and key with its unit and default) that runs as is.

    Keys with a default show it; keys without one are commented out with an example value. The file parses to
    the default scenario (the paper's): ``parse_config(tomllib.loads(example_toml()))``.
    """
    lines = [
        "# A jaxbeam scenario (TOML). Units: m, rad, s. Every table and key is optional: a key left out takes the",
        "# default shown; keys commented out have no default (their comment says what leaving them out means).",
        "# Run it: jaxbeam simulate --config scenario.toml   (jaxbeam optimize / sweep read [limits] too)",
    ]
    for table, doc in TABLES.items():
        lines += ["", f"# {doc}", f"[{table}]"]
        for spec in (k for k in SCHEMA if k.table == table):
            if spec.kind == "segments":
                lines.append(f"# {spec.name}: {spec.doc}; default: the paper's course, written out below")
                continue
            if spec.default is None:
                lines.append(_line(f"# {spec.name} = {_show(spec.example)}", _comment(spec)))
            else:
                lines.append(_line(f"{spec.name} = {_show(spec.default)}", _comment(spec)))
        if table == "track":
            seen = set()
            for seg in _COURSE:
                lines.append("[[track.segments]]")
                for key, value in seg.items():
                    spec = _KEYS["track.segments", key]
                    comment = "" if (seg["type"], key) in seen else _comment(spec)
                    if key == "type" and comment:
                        comment = '"straight" (needs length) or "corner" (needs radius and a turn)'
                    seen.add((seg["type"], key))
                    lines.append(_line(f"{key} = {_show(value)}", comment) if comment else f"{key} = {_show(value)}")
                    if key == "angle_deg" and ("corner", "angle") not in seen:
                        seen.add(("corner", "angle"))
                        angle = math.radians(value)
                        lines.append(_line(f"#   or: angle = {angle:.6g}", _comment(_KEYS["track.segments", "angle"])))
    return "\n".join(lines) + "\n"


if __doc__ is not None:  # python -OO strips docstrings
    __doc__ += "\nThe complete schema, as ``jaxbeam config --example`` prints it::\n\n" + textwrap.indent(
        example_toml(), "    "
    )
