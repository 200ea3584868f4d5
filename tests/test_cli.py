"""The command line end to end in a temp dir: outputs, determinism, one-line errors."""

import json
import subprocess
import sys

import pytest

from jaxbeam.cli import main

SHORT = """
[track]
[[track.segments]]
type = "straight"
length = 0.5
[[track.segments]]
type = "corner"
radius = 0.6
angle_deg = 60
transition = 0.2

[profile]
peak_speed = 0.25
max_accel = 0.2

[simulation]
dt = 0.05

[output]
frames = 8
fps = 4
"""


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "short.toml"
    path.write_text(SHORT)
    return path


def test_simulate_writes_everything_and_is_deterministic(tmp_path, config, capsys):
    out1, out2 = tmp_path / "a", tmp_path / "b"
    assert main(["simulate", "--config", str(config), "--out", str(out1)]) == 0
    assert main(["simulate", "--config", str(config), "--out", str(out2)]) == 0
    for name in (
        "fig3_trajectory.png",
        "fig4_speed.png",
        "fig5_beam_angular_velocity.png",
        "fig6_wheel_rates_robot1.png",
        "fig7_wheel_rates_robot2.png",
        "emulator.gif",
        "trajectory.csv",
        "trajectory.npz",
        "summary.json",
    ):
        assert (out1 / name).stat().st_size > 0, name
    for name in ("trajectory.csv", "summary.json"):
        assert (out1 / name).read_bytes() == (out2 / name).read_bytes(), name
    summary = json.loads((out1 / "summary.json").read_text())
    assert summary["emulator_max_drift_m"] < 1e-4
    assert summary["reversing"] is False
    assert not list(out1.glob(".*"))  # no temporary files left behind
    assert "peak wheel rate" in capsys.readouterr().out


def test_sweep_writes_csv_and_heatmaps(tmp_path, config, capsys):
    out = tmp_path / "sweep"
    code = main(
        [
            "sweep",
            "--config",
            str(config),
            "--out",
            str(out),
            "--hitch-offset",
            "0.05:0.2:3",
            "--half-track",
            "0.07:0.1:2",
            "--max-rate",
            "8",
            "--max-accel",
            "10",
            "--chunk",
            "4",
        ]
    )
    assert code == 0
    rows = (out / "sweep.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 6 and rows[0].startswith("beam_length,half_track,hitch_offset")
    assert (out / "heatmap_peak_wheel_rate.png").stat().st_size > 0
    assert "6/6" in capsys.readouterr().err  # progress bar


@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ("[formation]\nhitch_offst = 0.1\n", "hitch_offst"),
        ("[formaton]\n", "formaton"),
        ("[formation]\nhitch_offset = 0.0\n", "hitch_offset"),
        ("[formation]\nbeam_length = nan\n", "beam_length"),
        ('[formation]\nbeam_length = "long"\n', "beam_length"),
        ("[profile]\npeak_speed = -1\n", "peak_speed"),
        ("[simulation]\ndt = 0\n", "dt"),
        ("[track]\nsegments = []\n", "empty"),
        ('[[track.segments]]\ntype = "corner"\nradius = -1\nangle_deg = 90\n', "radius"),
        ('[[track.segments]]\ntype = "bend"\n', "type"),
        ('[[track.segments]]\ntype = "straight"\nlength = 1\nwidth = 2\n', "width"),
        ("this is not toml", "invalid TOML"),
    ],
)
def test_user_mistakes_give_one_line_and_exit_2(tmp_path, toml, needle, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    assert main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jaxbeam simulate: error:") and needle in err[0], err


def test_unwritable_output_and_missing_config(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["simulate", "--out", str(blocker / "sub")]) == 2
    assert "output directory" in capsys.readouterr().err
    assert main(["simulate", "--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["sweep", "--hitch-offset", "a:b", "--out", str(tmp_path)]) == 2
    assert "range" in capsys.readouterr().err


def test_console_script_help_and_error_without_traceback(tmp_path, capsys):
    for cmd in (["simulate"], ["sweep"], ["optimize"]):  # in process: each subcommand's help
        with pytest.raises(SystemExit) as done:
            main([*cmd, "--help"])
        assert done.value.code == 0 and f"usage: jaxbeam {cmd[0]}" in capsys.readouterr().out
    # as a user runs it (a fresh interpreter each: ~2 s of imports, so only the top-level help and one mistake)
    out = subprocess.run([sys.executable, "-m", "jaxbeam.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "jaxbeam.cli", "simulate", "--dt", "-1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and bad.stderr.count("\n") == 1 and "dt" in bad.stderr


def test_reversing_robot_warns_and_summary_says_so(tmp_path, capsys):
    cfg = tmp_path / "reverse.toml"
    cfg.write_text(SHORT.replace("dt = 0.05", "dt = 0.05\nbeta_f0 = [0.0, 3.0]"))
    assert main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-animation"]) == 0
    err = capsys.readouterr().err
    assert "backwards" in err and "jackknife" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["reversing"] is True and summary["jackknife"] is True
