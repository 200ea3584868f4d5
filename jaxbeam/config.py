"""TOML configuration of a scenario: formation, track, profile, simulation and output settings.

Every table and key is checked: unknown keys, wrong types and invalid values raise ``ValueError`` naming the
key (``[profile] peak_speed``), its value and what is valid. An empty or missing file means the paper scenario
with our documented defaults. Example::

    [formation]
    beam_length = 1.0          # l, m
    half_track = 0.091         # l1, m
    hitch_offset = 0.10        # l3, m
    wheel_radius = 0.05        # r, m
    attach = [0.5, -0.5]       # hitch positions along the beam, m (default ±l/2)

    [track]
    start = [0.0, 0.0, 0.0]    # x, y (m), heading (rad)
    [[track.segments]]
    type = "straight"
    length = 2.0
    [[track.segments]]
    type = "corner"
    radius = 1.0
    angle_deg = 90.0           # or angle = 1.5708 (rad); > 0 turns left
    transition = 0.4

    [profile]
    peak_speed = 0.2           # m/s
    max_accel = 0.1            # m/s²
    corner_speed = 0.15        # optional, m/s

    [simulation]
    dt = 0.01                  # s
    integrator = "rk4"         # rk4 | heun | euler
    beta_f0 = [0.0, 0.0]       # initial junction angles, rad

    [output]
    animation = true
    frames = 120
    fps = 15
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from jaxbeam.formation import Formation
from jaxbeam.track import Corner, Straight, Track, corner_track, make_track

__all__ = ["Scenario", "load_config", "parse_config"]

_SCHEMA = {
    "formation": {
        "beam_length": float,
        "half_track": float,
        "hitch_offset": float,
        "wheel_radius": float,
        "attach": list,
    },
    "track": {"start": list, "segments": list},
    "profile": {"peak_speed": float, "max_accel": float, "corner_speed": float},
    "simulation": {"dt": float, "integrator": str, "beta_f0": list},
    "output": {"animation": bool, "frames": int, "fps": int},
}
_SEGMENT_KEYS = {"straight": {"type", "length"}, "corner": {"type", "radius", "angle", "angle_deg", "transition"}}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A parsed configuration."""

    formation: Formation
    track: Track
    profile: dict
    simulation: dict
    output: dict


def _check_type(where, value, kind):
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        what = "a number"
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        what = "an integer"
    else:
        ok = isinstance(value, kind)
        what = {list: "an array", str: "a string", bool: "true or false"}[kind]
    if not ok:
        raise ValueError(f"{where}={value!r} must be {what}")
    if kind is list and any(isinstance(v, bool) for v in value):
        raise ValueError(f"{where}={value!r} must contain numbers")


def _segments(raw) -> list:
    out = []
    for i, seg in enumerate(raw):
        where = f"[track] segments[{i}]"
        if not isinstance(seg, dict) or seg.get("type") not in _SEGMENT_KEYS:
            raise ValueError(f'{where} needs type = "straight" or "corner", got {seg!r}')
        unknown = set(seg) - _SEGMENT_KEYS[seg["type"]]
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; valid: {sorted(_SEGMENT_KEYS[seg['type']])}")
        for key, value in seg.items():
            if key != "type":
                _check_type(f"{where} {key}", value, float)
        if seg["type"] == "straight":
            if "length" not in seg:
                raise ValueError(f"{where}: a straight needs length (m)")
            out.append(Straight(float(seg["length"])))
        else:
            if "radius" not in seg or ("angle" in seg) == ("angle_deg" in seg):
                raise ValueError(f"{where}: a corner needs radius (m) and exactly one of angle (rad) or angle_deg")
            angle = float(seg["angle"]) if "angle" in seg else math.radians(float(seg["angle_deg"]))
            out.append(Corner(float(seg["radius"]), angle, float(seg.get("transition", 0.4))))
    return out


def parse_config(data: dict) -> Scenario:
    """Validates a configuration dictionary (as read from TOML) and builds the scenario objects."""
    unknown = set(data) - set(_SCHEMA)
    if unknown:
        raise ValueError(f"config: unknown table(s) {sorted(unknown)}; valid tables: {sorted(_SCHEMA)}")
    tables = {}
    for table, keys in _SCHEMA.items():
        raw = data.get(table, {})
        if not isinstance(raw, dict):
            raise ValueError(f"config: [{table}] must be a table")
        bad = set(raw) - set(keys)
        if bad:
            raise ValueError(f"config: unknown key(s) {sorted(bad)} in [{table}]; valid keys: {sorted(keys)}")
        for key, value in raw.items():
            if not (table == "track" and key == "segments"):
                _check_type(f"[{table}] {key}", value, keys[key])
        tables[table] = raw
    formation = Formation(**tables["formation"])
    track_cfg = tables["track"]
    start = track_cfg.get("start", (0.0, 0.0, 0.0))
    if "segments" in track_cfg:
        if not isinstance(track_cfg["segments"], list):
            raise ValueError("[track] segments must be an array of tables")
        track = make_track(_segments(track_cfg["segments"]), start)
    else:
        track = corner_track(start=start)
    return Scenario(formation, track, dict(tables["profile"]), dict(tables["simulation"]), dict(tables["output"]))


def load_config(path: str | Path | None) -> Scenario:
    """Reads and validates a TOML file (``None``: the default scenario)."""
    if path is None:
        return parse_config({})
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ValueError(f"--config {str(path)!r}: cannot read ({err.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--config {str(path)!r}: invalid TOML ({err})") from None
    return parse_config(data)
