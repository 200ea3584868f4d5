"""The ``jaxbeam`` command line: ``simulate``, ``sweep``, ``optimize``, ``control`` and ``config``.

``jaxbeam config --example`` prints a complete, commented scenario file (see :mod:`jaxbeam.config`) that every
command reads with ``--config``; flags override its keys.

Exit codes: 0 done; 1 ``optimize`` returned a profile that breaks a limit (one line on stderr says which);
2 a user mistake (bad values, unknown config keys, unwritable directories): one line on stderr, no traceback;
130 interrupted. Messages speak of flags and config keys, never of the library's internals.

Missing and non-finite values, the same in every CSV and JSON file written: NaN (a value that does not exist,
e.g. a metric of a rollout that failed) is an empty CSV field and ``null`` in JSON; +inf / -inf (a value that is
unbounded or an event that never happens) is ``inf`` / ``-inf`` in CSV and the strings ``"inf"`` / ``"-inf"`` in
JSON (``float()`` reads both back). Every output file is written to a temporary file and renamed.
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import json
import math
import os
import re
import sys
import time
import warnings

import numpy as np

__all__ = ["main", "run"]


def _progress(done: int, total: int, width: int = 30) -> None:
    filled = int(width * done / max(total, 1))
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _range(text: str, flag: str = "range"):
    """``a:b:n`` → n points from a to b; ``a`` → one point; each a positive length in m (``flag`` names it)."""
    parts = text.split(":")
    values = None
    try:
        if len(parts) == 1:
            values = np.array([float(parts[0])])
        elif len(parts) == 3 and int(parts[2]) >= 1:
            values = np.linspace(float(parts[0]), float(parts[1]), int(parts[2]))
    except ValueError:
        pass
    if values is None or not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(
            f"{flag} {text} is invalid: give a positive length in m or a range start:stop:count of them "
            "(e.g. 0.05:0.30:32)"
        )
    return values


MISSING_VALUES = (
    'missing values: NaN is an empty CSV field and null in JSON; +inf/-inf is inf/-inf in CSV and "inf"/"-inf" in JSON'
)
_JARGON = ("vmap", "jit", "trace", "pytree", "lax.", "jax.", "jnp.")


def _plain(message: str) -> str:
    """The first line of a library message without the parts that speak JAX (vmap, jit, tracing, pytrees).

    Parentheticals that mention such words are dropped, then clauses (split at ``; ``) that still do; a message
    that is nothing but jargon keeps its first clause."""
    line = message.splitlines()[0] if message else ""

    def plain(text):
        return not any(word in text.lower() for word in _JARGON)

    bare = re.sub(r"\s*\([^()]*\)", lambda m: m.group(0) if plain(m.group(0)) else "", line)
    kept = [clause for clause in bare.split("; ") if plain(clause)]
    return "; ".join(kept) if kept else line.split("; ")[0]


def _json_value(value):
    """``value`` for JSON by the missing-value convention: NaN → None, ±inf → "inf"/"-inf", numpy → Python."""
    if isinstance(value, dict):
        return {k: _json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_value(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        if np.isnan(value):
            return None
        if np.isinf(value):
            return "inf" if value > 0 else "-inf"
    return value


def _json(path, data) -> None:
    from jaxbeam._io import write_text

    write_text(path, json.dumps(_json_value(data), indent=2, sort_keys=True, allow_nan=False) + "\n")


def _cell(v: float) -> str:
    """One CSV field by the missing-value convention: NaN → empty, ±inf → inf/-inf, else 12 significant digits."""
    if math.isnan(v):
        return ""
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.12g}"


def _csv(path, header, rows) -> None:
    from jaxbeam._io import write_text

    values = np.asarray(rows, float).tolist()  # Python floats: math.isnan on them is ~10x np.isnan on NumPy scalars
    lines = [",".join(header)] + [",".join(_cell(v) for v in row) for row in values]
    write_text(path, "\n".join(lines) + "\n")


_OVERRIDES = {  # scenario key ← the flag that overrides it (argparse dest = flag without dashes)
    "simulation.dt": "--dt",
    "profile.peak_speed": "--peak-speed",
    "limits.max_rate": "--max-rate",
    "limits.max_accel": "--max-accel",
    "limits.max_jerk": "--max-jerk",
    "limits.max_speed": "--max-speed",
}


def _scenario(args):
    from jaxbeam.config import load_config

    overrides = {}
    for key, flag in _OVERRIDES.items():
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value is not None:
            overrides[key] = (flag, value)
    sc = load_config(args.config, overrides)
    if getattr(args, "path", None):  # the path file replaces the config's track
        import jaxbeam as jb

        track, fit = jb.track_from_file(args.path)
        if fit is not None and not getattr(args, "quiet", False):
            print(
                f"jaxbeam {args.command}: path {args.path}: fitted to {fit.distance.size} samples, max error "
                f"{1000 * fit.max_error:.3g} mm (rms {1000 * fit.rms_error:.3g} mm)",
                file=sys.stderr,
            )
        sc = dataclasses.replace(sc, track=track)
    return sc


def _limits(sc, command: str, required: bool):
    """The scenario's wheel limits (config ``[limits]``, flags override), or ``None`` when none is given.

    ``max_speed`` and an absent ``max_accel`` are passed only when given, so this runs on a ``WheelLimits``
    with or without them."""
    import jaxbeam as jb

    lim = {k: v for k, v in sc.limits.items() if v is not None}
    if "max_rate" not in lim:
        if required or lim:
            given = ", ".join(f"{k} = {v:.6g}" for k, v in lim.items())
            why = f"{given} needs a wheel-rate limit too" if lim else f"{command} needs one"
            raise ValueError(
                f"no wheel-rate limit ({why}): give --max-rate R (rad/s) or max_rate in the config's [limits] table"
            )
        return None
    try:
        return jb.WheelLimits(**lim)
    except TypeError:  # a WheelLimits that still needs max_accel (or has no max_speed)
        missing = "max_speed" if "max_speed" in lim else "max_accel"
        flag = "--" + missing.replace("_", "-")
        raise ValueError(f"no {missing} limit: give {flag} or {missing} in the config's [limits] table") from None


def cmd_simulate(args) -> int:
    from jaxbeam import _figure_helper

    _figure_helper.start_ahead()  # the figures' helper starts and imports matplotlib while this process simulates
    try:
        return _simulate(args)
    finally:
        _figure_helper.discard()  # still waiting only when the command failed before its figures


def _simulate(args) -> int:
    import jax

    import jaxbeam as jb
    from jaxbeam import plot
    from jaxbeam._io import atomic_path, ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    f, track = sc.formation, sc.track
    profile = jb.speed_profile(track, **sc.profile)
    dt, integrator, beta_f0 = (sc.simulation[k] for k in ("dt", "integrator", "beta_f0"))
    limits = _limits(sc, "simulate", required=False)
    t0 = time.perf_counter()
    traj = jb.simulate(f, track, profile, dt, beta_f0=beta_f0, integrator=integrator)
    elapsed = time.perf_counter() - t0
    # peaks, columns and figures from NumPy copies: each eager jax.numpy op would compile a program of its own
    samples = jax.tree.map(np.asarray, traj)
    paper = args.config is None and args.peak_speed is None  # the paper's own scenario: titles say "Fig. N"
    figures = plot.paper_figures(  # written by the helper while this process emulates and renders the animation
        samples, out, formation=f, track=track, paper=paper, fmt=args.format, dpi=args.dpi, background=True
    )
    try:
        t0 = time.perf_counter()
        emu = jax.tree.map(np.asarray, jb.emulate(f, traj, integrator=integrator))
        elapsed += time.perf_counter() - t0
        report = jb.assess(f, traj, limits=limits)
        commands = None if args.export_commands is None else _commands(f, traj, args, out)
        for message in report.warnings():
            print(f"jaxbeam simulate: warning: {message}", file=sys.stderr)
        if sc.output.get("animation", True) and not args.no_animation:
            frames, fps = sc.output.get("frames", 120), sc.output.get("fps", 15)
            movie = plot.animate(f, emu, out / "emulator.gif", frames=frames, fps=fps, track=track)
        else:
            movie = []
    except BaseException:  # a failed run writes none of its figures (and leaves no temporaries)
        figures.cancel()
        raise
    paths = figures.wait() + movie
    summary = {
        "formation": {
            k: np.asarray(getattr(f, k)).tolist()
            for k in ("beam_length", "half_track", "hitch_offset", "wheel_radius", "attach")
        },
        "track_length_m": float(track.length),
        "duration_s": float(profile.duration),
        "dt_s": float(dt),
        "samples": int(samples.t.shape[0]),
        "integrator": str(integrator),
        "peak_wheel_rate_rad_s": float(np.max(np.abs(samples.wheel_rates))),
        "peak_wheel_accel_rad_s2": float(np.max(np.abs(samples.wheel_accel))),
        "peak_wheel_jerk_rad_s3": float(np.max(np.abs(samples.wheel_jerk))),
        "peak_abs_beta_f_rad": float(np.max(np.abs(samples.beta_f))),
        "peak_speed_m_s": float(np.max(samples.speed)),
        "emulator_max_drift_m": float(emu.max_drift),
        "emulator_max_residual_m_s": float(np.max(emu.residual)),
        **report.as_dict(),
    }
    for key in ("first_reverse_time", "jackknife_time"):  # never: inf, as in sweep.csv (see the module docstring)
        if summary.get(key, 0.0) is None and hasattr(report.metrics, key):
            summary[key] = float(getattr(report.metrics, key))
    if limits is not None:
        summary["limits"] = {k: getattr(limits, k, None) for k in ("max_rate", "max_accel", "max_jerk", "max_speed")}
        summary["within_limits"] = bool(report.metrics.within_limits)
    if commands is not None:
        summary.update(
            commands_rate_hz=float(commands.rate_hz),
            commands_kind=str(args.commands_kind),
            commands_zoh_drift_m=float(commands.zoh_drift),
        )
    columns = {
        "t": samples.t,
        "s": samples.s,
        "speed": samples.speed,
        "x_M": samples.pose[:, 0],
        "y_M": samples.pose[:, 1],
        "phi": samples.pose[:, 2],
        "x_M_dot": samples.twist[:, 0],
        "y_M_dot": samples.twist[:, 1],
        "phi_dot": samples.twist[:, 2],
    }
    for i in range(f.n_robots):
        columns[f"beta_{i + 1}f"] = samples.beta_f[:, i]
        for j, wheel in enumerate("BC"):
            columns[f"alpha_dot_{j + 1}{i + 1}_{wheel}"] = samples.wheel_rates[:, i, j]
    _csv(out / "trajectory.csv", list(columns), np.stack([np.asarray(c) for c in columns.values()], 1))
    with atomic_path(out / "trajectory.npz") as tmp:
        np.savez(
            tmp,
            **{k: np.asarray(getattr(traj, k)) for k in samples.__dataclass_fields__},
            emulated_pose=np.asarray(emu.pose),
            drift=np.asarray(emu.drift),
        )
    _json(out / "summary.json", summary)
    print(
        f"simulated {summary['samples']} samples in {elapsed:.2f} s (compile included); "
        f"peak wheel rate {summary['peak_wheel_rate_rad_s']:.3f} rad/s, "
        f"emulator drift {summary['emulator_max_drift_m']:.2e} m; wrote {len(paths) + 3 + (commands is not None)} "
        f"files to {out}/"
    )
    if commands is not None:
        print(
            f"commands at {commands.rate_hz:g} Hz held constant drift {commands.zoh_drift * 100:#.3g} cm "
            f"(zero-order hold); wrote {out / _commands_name(commands.rate_hz)}"
        )
    return 0


_COMMANDS_WORDS = (  # export_commands' argument names → the flags a CLI user gave
    ("give rate_hz = ", "give --export-commands "),
    ("rate_hz=", "--export-commands "),
    ("rate_hz <=", "--export-commands <="),
    ("rate_hz", "RATE"),
    ("simulate with dt", "simulate with --dt"),
)


def _commands_name(rate_hz: float) -> str:
    return f"commands_{rate_hz:g}hz.csv"


def _commands(f, traj, args, out):
    """The trajectory as robot commands at ``--export-commands`` Hz, written as CSV (jaxbeam.commands)."""
    try:
        from jaxbeam.commands import export_commands
    except ImportError:
        raise ValueError("--export-commands needs jaxbeam.commands, which this installation lacks") from None
    try:
        commands = export_commands(f, traj, args.export_commands, args.commands_kind)
    except ValueError as err:  # speak of the flags, not of the function's arguments
        text = str(err)
        for old, new in _COMMANDS_WORDS:
            text = text.replace(old, new)
        raise ValueError(text) from None
    commands.write_csv(out / _commands_name(commands.rate_hz))
    return commands


def cmd_sweep(args) -> int:
    import jaxbeam as jb
    from jaxbeam import plot
    from jaxbeam._io import ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    base = sc.formation
    axes = {
        "hitch_offset": _range(args.hitch_offset, "--hitch-offset"),
        "half_track": _range(args.half_track, "--half-track"),
    }
    if args.beam_length is not None or args.wheel_radius is not None:
        axes["beam_length"] = (
            _range(args.beam_length, "--beam-length") if args.beam_length else np.array([float(base.beam_length)])
        )
        axes["wheel_radius"] = (
            _range(args.wheel_radius, "--wheel-radius") if args.wheel_radius else np.array([float(base.wheel_radius)])
        )
    grid = jb.grid(base, **axes)  # the Cartesian batch, last axis fastest; attach scaled with the beam length
    formations, size = grid.formations, grid.size
    limits = _limits(sc, "sweep", required=False)
    args.max_rate = None if limits is None else limits.max_rate  # the heatmap's limit contour
    profile = jb.speed_profile(sc.track, **sc.profile)
    t0 = time.perf_counter()
    metrics = jb.sweep(
        formations,
        sc.track,
        profile,
        sc.simulation["dt"],
        limits,
        beta_f0=sc.simulation["beta_f0"],
        integrator=sc.simulation["integrator"],
        chunk_size=args.chunk,
        progress=None if args.quiet else _progress,
    )
    elapsed = time.perf_counter() - t0
    table = grid.table(metrics)  # geometry columns, then every metric
    header = list(table)
    rows = np.column_stack([np.asarray(v, float) for v in table.values()])
    jb_csv = out / "sweep.csv"
    _csv(jb_csv, header, rows)
    shape = grid.shape
    v_peak = float(np.max(np.asarray(profile.derivatives(np.linspace(0.0, profile.duration, 2001), 1)[1])))
    radius = float(axes["wheel_radius"][0]) if len(shape) == 4 else float(base.wheel_radius)  # the slice drawn
    conditions = f"v = {v_peak:.3g} m/s, r = {radius:.3g} m"
    for key, label in (("peak_wheel_rate", "peak wheel rate [rad/s]"), ("peak_beta_f", r"peak $|\beta_f|$ [rad]")):
        z = (
            np.asarray(getattr(metrics, key)).reshape(shape)[:, :, 0, 0]
            if len(shape) == 4
            else np.asarray(getattr(metrics, key)).reshape(shape)
        )
        limit = args.max_rate if key == "peak_wheel_rate" else None
        fig, _ = plot.heatmap(
            axes["hitch_offset"],
            axes["half_track"],
            z.T,
            xlabel="hitch offset $l_3$ [m]",
            ylabel="half track $l_1$ [m]",
            label=label,
            limit=limit,
            limit_label=None if limit is None else rf"$\mathtt{{max\_rate}}$ {limit:g} rad/s",
            title=f"{label} — {conditions}" + ("" if limit is None else f", limit {limit:g} rad/s"),
        )
        plot.save(fig, out / f"heatmap_{key}.{args.format}", dpi=args.dpi)
    summary = {
        "formations": int(size),
        "within_limits": int(np.sum(np.asarray(metrics.within_limits))),
        "peak_wheel_rate_max": float(np.max(metrics.peak_wheel_rate)),
        "peak_wheel_rate_min": float(np.min(metrics.peak_wheel_rate)),
    }
    explained = [] if limits is None else jb.limit_summary(formations, metrics, limits)
    summary["limits"] = explained
    _json(out / "sweep.json", summary)
    print(f"swept {size} formations in {elapsed:.2f} s; {summary['within_limits']} within limits; wrote {out}/")
    for line in explained[1:]:  # why, in numbers
        print(f"jaxbeam sweep: {line}", file=sys.stderr)
    return 0


def cmd_optimize(args) -> int:
    import jax.numpy as jnp

    import jaxbeam as jb
    from jaxbeam import optimize, plot
    from jaxbeam._io import ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    limits = _limits(sc, "optimize", required=True)
    total = len(optimize.STAGES) + 1

    def progress(done, _):
        if not args.quiet:
            print(f"[{done}/{total}] done: {optimize.STAGES[done - 1]}", file=sys.stderr, flush=True)

    res = optimize.time_optimal(
        sc.formation,
        sc.track,
        limits,
        backend=args.backend,
        spans=args.spans,
        progress=progress,
        knot_placement=args.knots,
    )
    traj = jb.simulate(sc.formation, sc.track, res.profile, dt=float(res.duration) / (30 * args.spans))
    if not args.quiet:
        print(f"[{total}/{total}] done: re-simulated the optimal profile 10x finer", file=sys.stderr, flush=True)
    paths = plot.optimisation_figures(traj, limits, out, fmt=args.format, dpi=args.dpi)
    summary = {
        "backend": args.backend,
        "status": str(res.status),
        "message": res.message,
        "duration_s": float(res.duration),
        "spans": args.spans,
        "knot_placement": res.problem.knot_placement,
        "iterations": int(res.iterations),
        "limits": {k: getattr(limits, k, None) for k in ("max_rate", "max_accel", "max_jerk", "max_speed")},
        "limits_hold": bool(getattr(res, "limits_hold", res.success)),
        "max_violation": float(res.max_violation),
        "peak_wheel_rate_rad_s": float(jnp.max(jnp.abs(traj.wheel_rates))),
        "peak_wheel_accel_rad_s2": float(jnp.max(jnp.abs(traj.wheel_accel))),
        "peak_wheel_jerk_rad_s3": float(jnp.max(jnp.abs(traj.wheel_jerk))),
        "peak_speed_m_s": float(jnp.max(traj.speed)),
        "track_length_m": float(sc.track.length),
    }
    _json(out / "optimize.json", summary)
    _csv(out / "profile.csv", ["t", "s", "speed"], np.stack([res.t, res.s, res.speed], 1))
    print(f"{res.status}: minimum time {summary['duration_s']:.3f} s ({res.message}); wrote {len(paths) + 2} files")
    if summary["limits_hold"]:  # 0 whenever the returned profile holds every limit (converged or not)
        return 0
    reason = str(res.message).splitlines()[0] if res.message else str(res.status)
    print(
        f"jaxbeam optimize: the returned profile breaks a limit by up to {100 * float(res.max_violation):.3g} % "
        f"({res.status}): {_plain(reason)}",
        file=sys.stderr,
    )
    return 1


def cmd_control(args) -> int:
    import jax
    import jax.numpy as jnp

    import jaxbeam as jb
    from jaxbeam import control, plot
    from jaxbeam._io import ensure_dir

    for flag in ("radius_error", "radius_noise", "rate_noise", "pose_noise", "beta_noise"):
        value = getattr(args, flag)
        if not np.isfinite(value) or (abs(value) >= 1 if flag == "radius_error" else value < 0):
            what = "a fraction > -1 and < 1 of the radius" if flag == "radius_error" else "a standard deviation >= 0"
            raise ValueError(f"--{flag.replace('_', '-')} {value} is invalid: give {what}")
    if args.runs < 0:
        raise ValueError(f"--runs {args.runs} is invalid: give a whole number >= 0 of runs (0 skips the Monte Carlo)")
    out = ensure_dir(args.out)
    sc = _scenario(args)
    f, track = sc.formation, sc.track
    dt = sc.simulation["dt"]
    motion = jb.PathMotion(
        track, jb.speed_profile(track, **sc.profile), facing="backward" if args.reverse else "forward"
    )
    n = f.n_robots
    scale = np.ones((n, 2))
    scale[0, 0] += args.radius_error  # robot 1's wheel B
    dist = control.Disturbance(
        wheel_radius_scale=jnp.asarray(scale),
        radius_noise=args.radius_noise,
        rate_noise=args.rate_noise,
        pose_noise=args.pose_noise,
        beta_noise=args.beta_noise,
    )
    key = jax.random.key(args.seed)
    t0 = time.perf_counter()
    ctrl = control.lqr(f, motion, dt) if args.controller == "lqr" else control.kanayama(f, motion, dt)
    jax.block_until_ready(ctrl)
    gains_s = time.perf_counter() - t0
    label = {"lqr": "LQR", "kanayama": "Kanayama (per robot)"}[args.controller]
    runs = {"open loop": control.closed_loop(f, motion, None, dist, dt, key)}
    runs[label] = control.closed_loop(f, motion, ctrl, dist, dt, key)
    paths = [plot.save(plot.tracking_error(runs)[0], out / f"control_error.{args.format}", dpi=args.dpi)]
    summary = {
        "facing": motion.facing,
        "controller": args.controller,
        "dt_s": float(dt),
        "duration_s": float(motion.duration),
        "disturbance": {
            k: getattr(args, k) for k in ("radius_error", "radius_noise", "rate_noise", "pose_noise", "beta_noise")
        },
        "seed": args.seed,
        "controller_build_s": gains_s,
    }
    for name, run in runs.items():
        summary[name] = {
            "max_error_m": float(run.max_error),
            "final_error_m": float(run.final_error),
            "max_beta_error_rad": float(run.max_beta_error),
            "jackknife": bool(run.jackknife),
            "peak_command_rad_s": float(jnp.max(jnp.abs(run.command))),
        }
    if args.runs:
        t0 = time.perf_counter()
        progress = None if args.quiet else _progress
        mc = control.monte_carlo(
            f, motion, ctrl, dist, args.runs, jax.random.fold_in(key, 1), chunk_size=100, progress=progress
        )
        elapsed = time.perf_counter() - t0
        quantiles = mc.quantiles((0.5, 0.95, 0.99))
        summary["monte_carlo"] = {
            "runs": args.runs,
            "seconds": elapsed,
            "jackknife_rate": float(mc.jackknife_rate()),
            **{f"{k}_quantiles_50_95_99": v for k, v in quantiles.items()},
        }
        paths.append(plot.save(plot.error_histogram(mc)[0], out / f"control_histogram.{args.format}", dpi=args.dpi))
        header = ["run", "max_error", "final_error", "max_beta_error", "peak_wheel_rate", "max_slip", "jackknife"]
        columns = [np.arange(args.runs)] + [np.asarray(getattr(mc, k), float) for k in header[1:]]
        _csv(out / "control_runs.csv", header, np.stack(columns, 1))
    _json(out / "control.json", summary)
    closed, open_ = summary[label], summary["open loop"]
    if closed["jackknife"] or not np.isfinite(closed["max_error_m"]):
        held = f"{label} loses the reference (jackknifes)"
    else:
        held = f"{label} keeps M within {1000 * closed['max_error_m']:.3g} mm of the reference"
    text = (
        f"{motion.facing}: {held}; open loop ends {open_['final_error_m']:.3g} m off"
        f"{' and jackknifes' if open_['jackknife'] else ''}"
    )
    if args.runs:
        mcs = summary["monte_carlo"]
        text += (
            f"; {args.runs} runs: max error 95th percentile {1000 * mcs['max_error_quantiles_50_95_99'][1]:.3g} mm, "
            f"{100 * mcs['jackknife_rate']:.3g} % jackknifed ({mcs['seconds']:.1f} s)"
        )
    print(f"{text}; wrote {len(paths) + 1 + bool(args.runs)} files to {out}/")
    return 0


_EPILOG = f"""\
start from a scenario file: jaxbeam config --example > scenario.toml; edit it; then
  jaxbeam simulate --config scenario.toml   (sweep and optimize read it too; flags override its keys)
exit codes: 0 done, 1 optimize's profile breaks a limit, 2 a mistake in the input (one line on stderr)
compiled programs are kept in ~/.cache/jaxbeam/xla (or $XDG_CACHE_HOME/jaxbeam/xla), so a second run skips the
  compile: set JAXBEAM_CACHE_DIR to move it, JAXBEAM_CACHE_DIR=off to turn it off
{MISSING_VALUES}"""


def cmd_config(args) -> int:
    from jaxbeam.config import example_toml, load_config

    if args.example:
        sys.stdout.write(example_toml())
        return 0
    sc = load_config(args.check)
    print(
        f"{args.check}: ok: {sc.formation.n_robots} robots, track {float(sc.track.length):.6g} m, "
        f"peak speed {sc.profile['peak_speed']:.6g} m/s, dt {sc.simulation['dt']:.6g} s"
    )
    return 0


def _parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="jaxbeam",
        description="Kinematics of robot formations carrying a beam.",
        epilog=_EPILOG,
        formatter_class=raw,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--config", help="scenario TOML file (`jaxbeam config --example` prints a complete one); default: the paper's"
    )
    common.add_argument("--out", default="out", help="output directory (default: out)")
    common.add_argument(
        "--path",
        help="path of M from a file instead of the config's track: CSV x,y samples (fitted), or JSON samples, a "
        'GeoJSON LineString or {"waypoints": [[x, y], ...], "radius": R} (filleted)',
    )
    common.add_argument("--dt", type=float, help="time step in s (overrides the config)")
    common.add_argument("--peak-speed", type=float, help="peak speed of M in m/s (overrides the config)")
    common.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format (default: png)")
    common.add_argument("--dpi", type=int, default=200, help="figure resolution, dots per inch (default: 200)")
    sim = sub.add_parser(
        "simulate",
        parents=[common],
        help="paper scenario: figures, animation, trajectory, summary",
        epilog=_EPILOG,
        formatter_class=raw,
    )
    sim.add_argument(
        "--export-commands",
        type=float,
        metavar="RATE",
        help="also write the robots' commands at RATE Hz (out/commands_<RATE>hz.csv) and their zero-order-hold drift",
    )
    sim.add_argument(
        "--commands-kind",
        choices=("unicycle", "wheels"),
        default="unicycle",
        help="commands as (v, omega) per robot or as wheel rates (default unicycle)",
    )
    sim.add_argument("--no-animation", action="store_true", help="skip the GIF/MP4")
    sim.set_defaults(func=cmd_simulate)
    sw = sub.add_parser(
        "sweep",
        parents=[common],
        help="batch-evaluate a grid of geometries: CSV + heatmaps",
        epilog=_EPILOG,
        formatter_class=raw,
    )
    sw.add_argument("--hitch-offset", default="0.05:0.30:8", help="l3 range start:stop:count, m")
    sw.add_argument("--half-track", default="0.06:0.14:5", help="l1 range start:stop:count, m")
    sw.add_argument("--beam-length", help="l range start:stop:count, m (default: the config's)")
    sw.add_argument("--wheel-radius", help="r range start:stop:count, m (default: the config's)")
    sw.add_argument("--max-rate", type=float, help="wheel-rate limit to check, rad/s (overrides [limits] max_rate)")
    sw.add_argument("--max-accel", type=float, help="wheel-acceleration limit to check, rad/s² (optional)")
    sw.add_argument("--max-jerk", type=float, help="wheel-jerk limit to check, rad/s³ (optional)")
    sw.add_argument("--max-speed", type=float, help="path-speed limit of M to check, m/s (optional)")
    sw.add_argument("--chunk", type=int, default=256, help="formations per compiled batch (default 256)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)
    op = sub.add_parser(
        "optimize",
        parents=[common],
        help="time-optimal C2 profile under wheel limits",
        epilog=_EPILOG,
        formatter_class=raw,
    )
    op.add_argument("--max-rate", type=float, help="wheel-rate limit, rad/s (or [limits] max_rate in the config)")
    op.add_argument("--max-accel", type=float, help="optional wheel-acceleration limit, rad/s²")
    op.add_argument("--max-jerk", type=float, help="optional wheel-jerk limit, rad/s³")
    op.add_argument("--max-speed", type=float, help="optional path-speed limit of M, m/s")
    op.add_argument("--backend", choices=("casadi", "optax"), default="casadi")
    op.add_argument("--spans", "--intervals", dest="spans", type=int, default=200, help="spline spans (default 200)")
    op.add_argument(
        "--knots",
        choices=("adaptive", "uniform"),  # optimize.KNOT_PLACEMENTS (not imported: a fast --help)
        default="adaptive",
        help="spline spans placed where the limits switch (adaptive, default) or evenly (uniform)",
    )
    op.add_argument("--quiet", action="store_true", help="no progress display")
    op.set_defaults(func=cmd_optimize)
    ct = sub.add_parser(
        "control",
        parents=[common],
        help="closed-loop control: LQR vs open loop under wheel-radius errors and noise, Monte Carlo",
        epilog=_EPILOG,
        formatter_class=raw,
    )
    ct.add_argument("--reverse", action="store_true", help="the robots face backwards and push the beam (beta_f ~ pi)")
    ct.add_argument("--controller", choices=("lqr", "kanayama"), default="lqr", help="feedback law (default lqr)")
    ct.add_argument(
        "--radius-error",
        type=float,
        default=0.01,
        help="robot 1's wheel B larger by this fraction (default 0.01; negative: smaller)",
    )
    ct.add_argument(
        "--radius-noise", type=float, default=0.0, help="sigma of a random radius error per wheel and run (fraction)"
    )
    ct.add_argument("--rate-noise", type=float, default=0.0, help="sigma of motor-rate noise, rad/s (default 0)")
    ct.add_argument("--pose-noise", type=float, default=0.0, help="sigma of pose measurement noise, m and rad")
    ct.add_argument("--beta-noise", type=float, default=0.0, help="sigma of junction-angle measurement noise, rad")
    ct.add_argument("--runs", type=int, default=200, help="Monte Carlo runs (default 200; 0 skips it)")
    ct.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ct.add_argument("--quiet", action="store_true", help="no progress bar")
    ct.set_defaults(func=cmd_control)
    cf = sub.add_parser("config", help="print a complete, commented scenario file, or check one")
    what = cf.add_mutually_exclusive_group(required=True)
    what.add_argument("--example", action="store_true", help="print a scenario TOML with every key, unit and default")
    what.add_argument("--check", metavar="FILE", help="validate a scenario TOML file")
    cf.set_defaults(func=cmd_config)
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    warnings.showwarning = lambda msg, cat, *a, **k: print(
        f"jaxbeam {args.command}: warning: {_plain(str(msg))}", file=sys.stderr
    )
    try:
        from jaxbeam.cache import enable_compilation_cache

        enable_compilation_cache()
    except ValueError as err:  # the cache is optional: say why it is off and go on
        print(f"jaxbeam {args.command}: warning: compilation cache off: {_plain(str(err))}", file=sys.stderr)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:
        message = _plain(str(err)) if str(err) else type(err).__name__
        print(f"jaxbeam {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxbeam {args.command}: interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The ``jaxbeam`` console script (and ``python -m jaxbeam.cli``): :func:`main`, then the exit handlers, then
    exit with its code, skipping the interpreter's teardown.

    Freeing JAX's compiled programs, XLA's thread pools and every module one by one took 0.60–0.64 s after
    :func:`main` returned (``jaxbeam simulate``, 2-core CPU; 0.17 s with this exit, the handlers included). Every
    file is complete by then (written to a temporary file and renamed), the figures' helper process has been
    waited for, and the ``atexit`` handlers still run (a coverage tool's, JAX's, multiprocessing's), so nothing
    is lost. An uncaught exception exits the usual way, with its traceback.
    """
    code = main()
    atexit._run_exitfuncs()  # noqa: SLF001 - the handlers os._exit would skip (stable since Python 2)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``) or stream: nothing more can be said there
            pass
    os._exit(0 if code is None else int(code))


if __name__ == "__main__":
    run()
