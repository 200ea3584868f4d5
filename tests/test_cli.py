"""The command line end to end in temp dirs: outputs, determinism, the config example, limits and exit codes,
the missing-value convention of CSV/JSON, and one-line errors. (The config schema's messages: test_config.py.)"""

import contextlib
import io
import json
import math
import re
import subprocess
import sys
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import _figure_helper, cli
from jaxbeam.cli import main
from jaxbeam.config import load_config, parse_config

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


def _run(argv):
    """``main(argv)`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _strict_json(text):
    """JSON that must not contain NaN / Infinity tokens (the convention writes null / "inf")."""
    return json.loads(text, parse_constant=lambda token: pytest.fail(f"non-standard JSON token {token}"))


def _read_csv(path):
    lines = path.read_text().strip().splitlines()
    return lines[0].split(","), [line.split(",") for line in lines[1:]]


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "short.toml"
    path.write_text(SHORT)
    return path


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    """`jaxbeam config --example` written to a file and simulated as it is (coarse and without the animation)."""
    root = tmp_path_factory.mktemp("example")
    code, text, _ = _run(["config", "--example"])
    assert code == 0
    (root / "example.toml").write_text(text)
    argv = ["simulate", "--config", str(root / "example.toml"), "--dt", "0.2", "--no-animation", "--dpi", "50"]
    result = _run([*argv, "--out", str(root / "out")])
    return root, text, result


def test_config_example_parses_and_runs_as_is(example_run):
    root, text, (code, out, err) = example_run
    assert parse_config(tomllib.loads(text)).formation.n_robots == 2
    assert code == 0, err
    summary = _strict_json((root / "out" / "summary.json").read_text())
    assert summary["dt_s"] == 0.2 and summary["samples"] > 100
    assert summary["track_length_m"] == pytest.approx(float(jb.corner_track().length), rel=1e-12)  # the paper course
    assert not list((root / "out").glob("*.gif")) and not list((root / "out").glob("*.mp4"))  # --no-animation
    assert "peak wheel rate" in out
    code, out, _ = _run(["config", "--check", str(root / "example.toml")])
    assert code == 0 and "ok: 2 robots, track 9.94159 m" in out


def test_summary_json_writes_never_as_inf_and_no_nan_tokens(example_run):
    root, _, _ = example_run
    text = (root / "out" / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    summary = _strict_json(text)
    assert summary["reversing"] is False and summary["first_reverse_time"] == "inf"  # never: +inf, as in sweep.csv
    assert summary["jackknife"] is False and summary["jackknife_time"] == "inf"
    assert float(summary["first_reverse_time"]) == math.inf


def test_csv_and_json_missing_value_convention(tmp_path):
    values = [1.5, math.nan, math.inf, -math.inf, np.float32(0.25)]
    cli._csv(tmp_path / "a.csv", ["a", "b", "c", "d", "e"], [values])
    assert (tmp_path / "a.csv").read_text() == "a,b,c,d,e\n1.5,,inf,-inf,0.25\n"
    cli._json(tmp_path / "a.json", {"x": values, "y": np.array([math.nan, 2.0]), "z": {"w": np.float64(math.inf)}})
    back = _strict_json((tmp_path / "a.json").read_text())
    assert back == {"x": [1.5, None, "inf", "-inf", 0.25], "y": [None, 2.0], "z": {"w": "inf"}}
    assert [float(v) for v in ("inf", "-inf")] == [math.inf, -math.inf]  # both files read back with float()


def test_help_names_the_config_example_and_the_conventions(capsys):
    for cmd in ([], ["simulate"], ["sweep"], ["optimize"]):
        with pytest.raises(SystemExit) as done:
            main([*cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
        assert done.value.code == 0 and "jaxbeam config --example" in text, cmd
        assert " ".join(cli.MISSING_VALUES.split()) in text, cmd
    with pytest.raises(SystemExit) as done:
        main(["config", "--help"])
    assert done.value.code == 0 and "--example" in capsys.readouterr().out
    with pytest.raises(SystemExit) as done:  # config needs --example or --check
        main(["config"])
    assert done.value.code == 2


def test_simulate_writes_everything_and_is_deterministic(tmp_path, config):
    out1, out2 = tmp_path / "a", tmp_path / "b"
    assert _run(["simulate", "--config", str(config), "--out", str(out1), "--dpi", "50"])[0] == 0
    assert _run(["simulate", "--config", str(config), "--out", str(out2), "--no-animation", "--dpi", "50"])[0] == 0
    for name in ("trajectory.csv", "trajectory.npz", "summary.json"):
        assert (out1 / name).stat().st_size > 0, name
    assert len(list(out1.glob("*.png"))) >= 5 and list(out1.glob("emulator.*"))  # figures and the animation
    for name in ["trajectory.csv", "summary.json"] + [p.name for p in out1.glob("*.png")]:  # figures: a helper's
        assert (out1 / name).read_bytes() == (out2 / name).read_bytes(), name
    summary = _strict_json((out1 / "summary.json").read_text())
    assert summary["emulator_max_drift_m"] < 1e-4
    assert summary["reversing"] is False
    assert not list(out1.glob(".*"))  # no temporary files left behind


def test_sweep_reads_limits_from_config_and_flags_override(tmp_path, config):
    cfg = tmp_path / "limits.toml"
    cfg.write_text(config.read_text() + "\n[limits]\nmax_rate = 1.0\nmax_accel = 1.0\n")  # nothing holds these
    grid = ["--hitch-offset", "0.05:0.2:3", "--half-track", "0.07:0.1:2", "--chunk", "4", "--dpi", "50"]
    code, out, err = _run(["sweep", "--config", str(cfg), "--out", str(tmp_path / "c"), *grid])
    assert code == 0, err
    assert "0 within limits" in out and "6/6" in err  # the config's limit, and the progress bar
    code, out, err = _run(["sweep", "--config", str(cfg), "--out", str(tmp_path / "f"), *grid] + [
        "--max-rate", "8", "--max-accel", "10",
    ])  # fmt: skip
    assert code == 0, err
    text = (tmp_path / "f" / "sweep.csv").read_text()
    assert "nan" not in text.lower()
    header, rows = _read_csv(tmp_path / "f" / "sweep.csv")
    assert len(rows) == 6 and header[:3] == ["beam_length", "half_track", "hitch_offset"]
    col = {name: [row[i] for row in rows] for i, name in enumerate(header)}
    rate = np.array(col["peak_wheel_rate"], float)
    accel = np.array(col["peak_wheel_accel"], float)
    expect = (rate <= 8) & (accel <= 10)
    assert 0 < expect.sum() < 6  # the grid straddles the 8 rad/s limit: the test can tell the limits apart
    np.testing.assert_array_equal(np.array(col["within_limits"], float).astype(bool), expect)
    assert set(col["first_reverse_time"]) == {"inf"}  # never reverses: inf, the same as summary.json
    assert all(v == "" or math.isfinite(float(v)) for v in col["peak_wheel_jerk"])  # NaN is an empty field
    assert _strict_json((tmp_path / "f" / "sweep.json").read_text())["within_limits"] == int(expect.sum())
    assert (tmp_path / "f" / "heatmap_peak_wheel_rate.png").stat().st_size > 0


def test_optimize_exit_code_follows_the_limits(tmp_path, config, monkeypatch):
    cfg = tmp_path / "opt.toml"
    cfg.write_text(config.read_text() + "\n[limits]\nmax_rate = 10.0\nmax_accel = 20.0\n")
    argv = ["optimize", "--config", str(cfg), "--spans", "12", "--quiet", "--dpi", "50", "--out", str(tmp_path / "o")]
    real, solved = jb.optimize.time_optimal, []
    monkeypatch.setattr(jb.optimize, "time_optimal", lambda *a, **k: solved.append(real(*a, **k)) or solved[-1])
    code, out, err = _run(argv)
    assert code == 0, err
    summary = _strict_json((tmp_path / "o" / "optimize.json").read_text())
    assert summary["limits_hold"] is True and summary["limits"]["max_rate"] == 10.0
    assert summary["knot_placement"] == "adaptive"  # the default
    assert summary["peak_wheel_rate_rad_s"] <= 10.0 * 1.01
    assert summary["peak_wheel_accel_rad_s2"] <= 20.0 * 1.01
    with jax.enable_x64(False):  # Python's default dtype: the same scenario, the same answer within 0.1%
        sc = load_config(cfg)
        res = real(sc.formation, sc.track, jb.WheelLimits(10.0, 20.0), spans=12)
        assert res.profile.knots.dtype == np.float32 and res.limits_hold
    assert float(res.duration) == pytest.approx(summary["duration_s"], rel=1e-3)

    class Broken:  # the same result, but 5 % over a limit
        def __init__(self, res):
            self._res = res

        def __getattr__(self, name):
            overrides = {"limits_hold": False, "success": False, "max_violation": 0.05, "status": "limits_violated"}
            return overrides.get(name, getattr(self._res, name))

    monkeypatch.setattr(jb.optimize, "time_optimal", lambda *a, **k: Broken(solved[0]))  # no second solve
    code, out, err = _run(argv)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "breaks a limit by up to 5 %" in lines[0], err
    monkeypatch.undo()

    code, _, err = _run(["optimize", "--spans", "12", "--out", str(tmp_path / "n")])  # no limit anywhere
    assert code == 2 and err.count("\n") == 1
    assert "give --max-rate R (rad/s) or max_rate in the config's [limits] table" in err


def test_export_commands_writes_csv_and_reports_the_hold_drift(tmp_path, config):
    commands = pytest.importorskip("jaxbeam.commands")
    out = tmp_path / "o"
    argv = ["simulate", "--config", str(config), "--no-animation", "--out", str(out), "--export-commands", "5"]
    code, text, err = _run(argv)
    assert code == 0, err
    summary = _strict_json((out / "summary.json").read_text())
    sc = parse_config(tomllib.loads(SHORT))
    traj = jb.simulate(sc.formation, sc.track, jb.speed_profile(sc.track, **sc.profile), dt=0.05)
    ref = commands.export_commands(sc.formation, traj, 5.0, "unicycle")
    assert summary["commands_zoh_drift_m"] == pytest.approx(ref.zoh_drift, rel=1e-9)
    assert summary["commands_rate_hz"] == 5.0 and summary["commands_kind"] == "unicycle"
    line = re.search(r"commands at 5 Hz held constant drift ([\d.]+) cm \(zero-order hold\)", text)
    assert line and float(line.group(1)) == pytest.approx(100 * ref.zoh_drift, rel=5e-3)
    header, rows = _read_csv(out / "commands_5hz.csv")
    assert header == ["t_s", *ref.columns] and len(rows) == ref.t.shape[0]
    code, _, err = _run([*argv[:-1], "7"])  # 1/7 s is not a whole number of 0.05 s steps
    assert code == 2 and err.count("\n") == 1 and "--export-commands 7" in err and "rate_hz" not in err


@pytest.mark.parametrize(
    ("argv", "toml", "message"),
    [
        (["simulate"], "[formation]\nhitch_offst = 0.1\n", "[formation] hitch_offst = 0.1 is not a known key"),
        (["simulate"], "[formaton]\n", "[formaton] is not a known table: give [formation]"),
        (
            ["simulate"],
            '[[track.segments]]\ntype = "straight"\nlength = -2.0\n',
            "[track] segments[0].length = -2.0 is invalid: give a positive length in m",
        ),
        (["simulate", "--dt", "nan"], "", "--dt nan is invalid: give a positive time step in s"),
        (["simulate", "--peak-speed", "0"], "", "--peak-speed 0.0 is invalid: give a positive peak speed in m/s"),
        (["sweep", "--max-rate", "-1"], "", "--max-rate -1.0 is invalid: give a positive wheel-rate limit in rad/s"),
        (["sweep", "--max-accel", "3"], "", "no wheel-rate limit (max_accel = 3 needs a wheel-rate limit too)"),
        (["sweep", "--hitch-offset=-0.1:0.2:3"], "", "--hitch-offset -0.1:0.2:3 is invalid: give a positive length"),
        (["optimize", "--max-rate", "0"], "", "--max-rate 0.0 is invalid: give a positive wheel-rate limit in rad/s"),
        (["simulate"], "this is not toml", "invalid TOML"),
        (["simulate", "--path", "missing.csv"], "", "path file 'missing.csv' does not exist"),
        (["control", "--runs", "-1"], "", "--runs -1 is invalid: give a whole number >= 0"),
        (["control", "--radius-error", "1.5"], "", "--radius-error 1.5 is invalid: give a fraction > -1 and < 1"),
        (["control", "--rate-noise", "nan"], "", "--rate-noise nan is invalid: give a standard deviation >= 0"),
    ],
)
def test_user_mistakes_give_one_line_and_exit_2(tmp_path, argv, toml, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    code, out, err = _run([*argv, "--config", str(cfg), "--out", str(tmp_path / "o")])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"jaxbeam {argv[0]}: error: "), err
    assert message in lines[0], lines[0]


def test_unwritable_output_and_missing_config(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    started = []
    start_ahead = _figure_helper.start_ahead
    monkeypatch.setattr(_figure_helper, "start_ahead", lambda: (start_ahead(), started.append(_figure_helper._spare)))
    code, _, err = _run(["simulate", "--out", str(blocker / "sub")])
    assert code == 2 and "output directory" in err
    # the figures' helper it started ahead is stopped with the command, not left waiting
    assert started and started[0] is not None and started[0].returncode is not None and _figure_helper._spare is None
    code, _, err = _run(["simulate", "--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path)])
    assert code == 2 and "cannot read" in err
    code, _, err = _run(["sweep", "--hitch-offset", "a:b", "--out", str(tmp_path)])
    assert code == 2 and "--hitch-offset a:b is invalid" in err


def test_a_run_that_fails_after_its_figures_are_handed_over_writes_none_of_them(tmp_path, monkeypatch, config):
    def broken(*args, **kwargs):
        raise ValueError("the emulator failed")

    monkeypatch.setattr(jb, "emulate", broken)
    code, _, err = _run(["simulate", "--config", str(config), "--out", str(tmp_path / "o"), "--dpi", "50"])
    assert code == 2 and "the emulator failed" in err
    assert list((tmp_path / "o").iterdir()) == []  # no figure, no temporary
    assert _figure_helper._spare is None


def test_messages_drop_jax_jargon():
    plain = cli._plain
    assert plain("beta_f0 has shape (3,); expected (2,) (write for one formation and use jax.vmap for batches)") == (
        "beta_f0 has shape (3,); expected (2,)"
    )
    assert plain("formation is a batch; rollout takes one formation (use jax.vmap or jb.sweep)") == (
        "formation is a batch; rollout takes one formation"
    )
    assert plain("the profile is traced (an argument of jit/vmap), so its duration is unknown; pass n_steps") == (
        "pass n_steps"
    )
    assert plain("first line\nsecond line") == "first line"
    assert plain("[profile] peak_speed = -1 is invalid: give a positive peak speed in m/s").startswith("[profile]")


def test_console_script_help_and_error_without_traceback(tmp_path):
    # as a user runs it (a fresh interpreter each: ~2 s of imports, so only the top-level help and one mistake)
    out = subprocess.run([sys.executable, "-m", "jaxbeam.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage" in out.stdout and "jaxbeam config --example" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "jaxbeam.cli", "simulate", "--dt", "-1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr == "jaxbeam simulate: error: --dt -1.0 is invalid: give a positive time step in s\n"


def test_console_script_exits_with_mains_code_after_the_exit_handlers():
    # run() skips the interpreter's teardown (os._exit), not the atexit handlers nor what is buffered on stdout
    script = (
        "import atexit, sys; from jaxbeam import cli; atexit.register(lambda: print('handler ran'));"
        "sys.argv = ['jaxbeam', 'config'] + sys.argv[1:]; cli.run()"
    )
    good = subprocess.run([sys.executable, "-c", script, "--example"], capture_output=True, text=True)
    assert good.returncode == 0 and "[formation]" in good.stdout and good.stdout.endswith("handler ran\n")
    bad = subprocess.run([sys.executable, "-c", script, "--check", "no-such.toml"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stdout == "handler ran\n" and "Traceback" not in bad.stderr


def test_reversing_robot_warns_and_summary_says_so(tmp_path):
    cfg = tmp_path / "reverse.toml"
    cfg.write_text(SHORT.replace("dt = 0.05", "dt = 0.05\nbeta_f0 = [0.0, 3.0]"))
    code, _, err = _run(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-animation"])
    assert code == 0
    assert "backwards" in err and "jackknife" in err
    summary = _strict_json((tmp_path / "o" / "summary.json").read_text())
    assert summary["reversing"] is True and summary["jackknife"] is True
    assert isinstance(summary["first_reverse_time"], float) and summary["first_reverse_time"] >= 0


def test_path_file_replaces_the_track_fitted_or_filleted(tmp_path, config):
    """--path: CSV samples are fitted (the fit error is reported), JSON waypoints filleted; the summary's track
    length is the file's track, the same as the library builds."""
    track = jb.track_from_waypoints([[0.0, 0.0], [0.8, 0.0], [1.2, 0.5]], radius=0.4)
    xy = np.asarray(track.position(jnp.linspace(0.0, track.length, 40)))
    samples = tmp_path / "planner.csv"
    samples.write_text("x,y\n" + "".join(f"{x:.17g},{y:.17g}\n" for x, y in xy))
    waypoints = tmp_path / "plan.json"
    waypoints.write_text(json.dumps({"waypoints": [[0.0, 0.0], [0.8, 0.0], [1.2, 0.5]], "radius": 0.4}))
    for path, expected in ((samples, jb.track_from_file(samples)[0]), (waypoints, track)):
        out = tmp_path / path.stem
        argv = ["simulate", "--config", str(config), "--path", str(path), "--no-animation", "--dpi", "50"]
        code, _, err = _run([*argv, "--out", str(out)])
        assert code == 0, err
        summary = _strict_json((out / "summary.json").read_text())
        assert summary["track_length_m"] == pytest.approx(float(expected.length), rel=1e-12)
        assert ("fitted to 40 samples, max error" in err) == (path is samples)
    assert float(jb.track_from_file(samples)[0].length) == pytest.approx(float(track.length), abs=1e-3)


def test_control_writes_figures_and_a_summary_that_holds_the_reference(tmp_path):
    """`jaxbeam control --reverse`: the closed loop follows the reverse reference the open loop loses; the Monte
    Carlo runs are in the CSV and the JSON, the figures are written."""
    out = tmp_path / "ctl"
    argv = ["control", "--reverse", "--runs", "3", "--rate-noise", "0.2", "--dpi", "40"]  # the paper's course
    code, text, err = _run([*argv, "--quiet", "--out", str(out)])
    assert code == 0, err
    summary = _strict_json((out / "control.json").read_text())
    assert summary["facing"] == "backward" and summary["controller"] == "lqr"
    assert summary["LQR"]["max_error_m"] < 0.05 and not summary["LQR"]["jackknife"]
    assert summary["open loop"]["final_error_m"] > 10 * summary["LQR"]["max_error_m"]
    assert summary["monte_carlo"]["runs"] == 3
    header, rows = _read_csv(out / "control_runs.csv")
    assert header[:2] == ["run", "max_error"] and len(rows) == 3
    assert max(float(r[1]) for r in rows) < 0.05
    assert (out / "control_error.png").stat().st_size > 0 and (out / "control_histogram.png").stat().st_size > 0
    assert "LQR keeps M within" in text
