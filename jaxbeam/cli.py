"""The ``jaxbeam`` command line: ``simulate``, ``sweep`` and ``optimize``.

User mistakes (bad values, unknown config keys, unwritable directories) print one line on stderr and exit 2;
every output file is written to a temporary file and renamed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import numpy as np

__all__ = ["main"]


def _progress(done: int, total: int, width: int = 30) -> None:
    filled = int(width * done / max(total, 1))
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _range(text: str):
    """``a:b:n`` → n points from a to b; ``a`` → one point."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return np.array([float(parts[0])])
        if len(parts) == 3:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            return np.linspace(a, b, n)
    except ValueError:
        pass
    raise ValueError(f"range {text!r} must be a number or start:stop:count (e.g. 0.05:0.30:32)")


def _json(path, data) -> None:
    from jaxbeam._io import write_text

    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _csv(path, header, rows) -> None:
    from jaxbeam._io import write_text

    lines = [",".join(header)] + [",".join(f"{float(v):.12g}" for v in row) for row in rows]
    write_text(path, "\n".join(lines) + "\n")


def _scenario(args):
    from jaxbeam.config import load_config

    scenario = load_config(args.config)
    if getattr(args, "peak_speed", None) is not None:
        scenario.profile["peak_speed"] = args.peak_speed
    if getattr(args, "dt", None) is not None:
        scenario.simulation["dt"] = args.dt
    return scenario


def cmd_simulate(args) -> int:
    import jax.numpy as jnp

    import jaxbeam as jb
    from jaxbeam import plot
    from jaxbeam._io import atomic_path, ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    f, track = sc.formation, sc.track
    profile = jb.speed_profile(track, **sc.profile)
    dt = sc.simulation.get("dt", 0.01)
    integrator = sc.simulation.get("integrator", "rk4")
    beta_f0 = sc.simulation.get("beta_f0")
    t0 = time.perf_counter()
    traj = jb.simulate(f, track, profile, dt, beta_f0=beta_f0, integrator=integrator)
    emu = jb.emulate(f, traj, integrator=integrator)
    elapsed = time.perf_counter() - t0
    report = jb.assess(f, traj)
    summary = {
        "formation": {
            k: np.asarray(getattr(f, k)).tolist()
            for k in ("beam_length", "half_track", "hitch_offset", "wheel_radius", "attach")
        },
        "track_length_m": float(track.length),
        "duration_s": float(profile.duration),
        "dt_s": float(dt),
        "samples": int(traj.t.shape[0]),
        "integrator": str(integrator),
        "peak_wheel_rate_rad_s": float(jnp.max(jnp.abs(traj.wheel_rates))),
        "peak_wheel_accel_rad_s2": float(jnp.max(jnp.abs(traj.wheel_accel))),
        "peak_wheel_jerk_rad_s3": float(jnp.max(jnp.abs(traj.wheel_jerk))),
        "peak_abs_beta_f_rad": float(jnp.max(jnp.abs(traj.beta_f))),
        "peak_speed_m_s": float(jnp.max(traj.speed)),
        "emulator_max_drift_m": float(emu.max_drift),
        "emulator_max_residual_m_s": float(jnp.max(emu.residual)),
        **report.as_dict(),
    }
    for message in report.warnings():
        print(f"jaxbeam simulate: warning: {message}", file=sys.stderr)
    paths = plot.paper_figures(traj, out, track=track)
    if sc.output.get("animation", True) and not args.no_animation:
        paths += plot.animate(
            f, emu, out / "emulator.gif", frames=sc.output.get("frames", 120), fps=sc.output.get("fps", 15), track=track
        )
    columns = {
        "t": traj.t,
        "s": traj.s,
        "speed": traj.speed,
        "x_M": traj.pose[:, 0],
        "y_M": traj.pose[:, 1],
        "phi": traj.pose[:, 2],
        "x_M_dot": traj.twist[:, 0],
        "y_M_dot": traj.twist[:, 1],
        "phi_dot": traj.twist[:, 2],
    }
    for i in range(f.n_robots):
        columns[f"beta_{i + 1}f"] = traj.beta_f[:, i]
        for j, wheel in enumerate("BC"):
            columns[f"alpha_dot_{j + 1}{i + 1}_{wheel}"] = traj.wheel_rates[:, i, j]
    _csv(out / "trajectory.csv", list(columns), np.stack([np.asarray(c) for c in columns.values()], 1))
    with atomic_path(out / "trajectory.npz") as tmp:
        np.savez(
            tmp,
            **{k: np.asarray(getattr(traj, k)) for k in traj.__dataclass_fields__},
            emulated_pose=np.asarray(emu.pose),
            drift=np.asarray(emu.drift),
        )
    _json(out / "summary.json", summary)
    print(
        f"simulated {summary['samples']} samples in {elapsed:.2f} s (compile included); "
        f"peak wheel rate {summary['peak_wheel_rate_rad_s']:.3f} rad/s, "
        f"emulator drift {summary['emulator_max_drift_m']:.2e} m; wrote {len(paths) + 3} files to {out}/"
    )
    return 0


def cmd_sweep(args) -> int:
    import jaxbeam as jb
    from jaxbeam import plot
    from jaxbeam._io import ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    base = sc.formation
    axes = {"hitch_offset": _range(args.hitch_offset), "half_track": _range(args.half_track)}
    if args.beam_length is not None or args.wheel_radius is not None:
        axes["beam_length"] = _range(args.beam_length) if args.beam_length else np.array([float(base.beam_length)])
        axes["wheel_radius"] = _range(args.wheel_radius) if args.wheel_radius else np.array([float(base.wheel_radius)])
    grid = np.meshgrid(*axes.values(), indexing="ij")
    flat = {k: g.ravel() for k, g in zip(axes, grid, strict=True)}
    size = next(iter(flat.values())).size
    fields = {
        k: np.full(size, float(getattr(base, k))) for k in ("beam_length", "half_track", "hitch_offset", "wheel_radius")
    }
    fields.update(flat)
    attach = np.asarray(base.attach) / float(base.beam_length) * fields["beam_length"][:, None]
    formations = jb.Formation(**fields, attach=attach)
    limits = None
    if args.max_rate is not None or args.max_accel is not None:
        if args.max_rate is None or args.max_accel is None:
            raise ValueError("give both --max-rate and --max-accel (or neither)")
        limits = jb.WheelLimits(args.max_rate, args.max_accel)
    profile = jb.speed_profile(sc.track, **sc.profile)
    t0 = time.perf_counter()
    metrics = jb.sweep(
        formations,
        sc.track,
        profile,
        sc.simulation.get("dt", 0.01),
        limits,
        integrator=sc.simulation.get("integrator", "rk4"),
        chunk_size=args.chunk,
        progress=None if args.quiet else _progress,
    )
    elapsed = time.perf_counter() - t0
    names = [k for k in metrics.__dataclass_fields__]
    header = ["beam_length", "half_track", "hitch_offset", "wheel_radius", *names]
    rows = np.column_stack([fields[k] for k in header[:4]] + [np.asarray(getattr(metrics, k), float) for k in names])
    jb_csv = out / "sweep.csv"
    _csv(jb_csv, header, rows)
    shape = tuple(len(v) for v in axes.values())
    for key, label in (("peak_wheel_rate", "peak |wheel rate| [rad/s]"), ("peak_beta_f", "peak |β_f| [rad]")):
        z = (
            np.asarray(getattr(metrics, key)).reshape(shape)[:, :, 0, 0]
            if len(shape) == 4
            else np.asarray(getattr(metrics, key)).reshape(shape)
        )
        plot.heatmap(
            axes["hitch_offset"],
            axes["half_track"],
            z.T,
            out / f"heatmap_{key}.png",
            xlabel="hitch_offset l3 [m]",
            ylabel="half_track l1 [m]",
            title=label,
            limit=args.max_rate if key == "peak_wheel_rate" else None,
        )
    summary = {
        "formations": int(size),
        "within_limits": int(np.sum(np.asarray(metrics.within_limits))),
        "peak_wheel_rate_max": float(np.max(metrics.peak_wheel_rate)),
        "peak_wheel_rate_min": float(np.min(metrics.peak_wheel_rate)),
    }
    _json(out / "sweep.json", summary)
    print(f"swept {size} formations in {elapsed:.2f} s; {summary['within_limits']} within limits; wrote {out}/")
    return 0


def cmd_optimize(args) -> int:
    import jax.numpy as jnp

    import jaxbeam as jb
    from jaxbeam import optimize, plot
    from jaxbeam._io import ensure_dir

    out = ensure_dir(args.out)
    sc = _scenario(args)
    limits = jb.WheelLimits(args.max_rate, args.max_accel, args.max_jerk)
    total = len(optimize.STAGES) + 1

    def progress(done, _):
        if not args.quiet:
            print(f"[{done}/{total}] done: {optimize.STAGES[done - 1]}", file=sys.stderr, flush=True)

    res = optimize.time_optimal(
        sc.formation, sc.track, limits, backend=args.backend, spans=args.spans, progress=progress
    )
    traj = jb.simulate(sc.formation, sc.track, res.profile, dt=float(res.duration) / (30 * args.spans))
    if not args.quiet:
        print(f"[{total}/{total}] done: re-simulated the optimal profile 10x finer", file=sys.stderr, flush=True)
    paths = plot.optimisation_figures(traj, limits, out)
    summary = {
        "backend": args.backend,
        "status": str(res.status),
        "message": res.message,
        "duration_s": float(res.duration),
        "spans": args.spans,
        "iterations": int(res.iterations),
        "limits": {"max_rate": limits.max_rate, "max_accel": limits.max_accel, "max_jerk": limits.max_jerk},
        "peak_wheel_rate_rad_s": float(jnp.max(jnp.abs(traj.wheel_rates))),
        "peak_wheel_accel_rad_s2": float(jnp.max(jnp.abs(traj.wheel_accel))),
        "peak_wheel_jerk_rad_s3": float(jnp.max(jnp.abs(traj.wheel_jerk))),
        "peak_speed_m_s": float(jnp.max(traj.speed)),
        "track_length_m": float(sc.track.length),
    }
    _json(out / "optimize.json", summary)
    _csv(out / "profile.csv", ["t", "s", "speed"], np.stack([res.t, res.s, res.speed], 1))
    print(f"{res.status}: minimum time {summary['duration_s']:.3f} s ({res.message}); wrote {len(paths) + 2} files")
    return 0 if res.status == "converged" else 1


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxbeam", description="Kinematics of robot formations carrying a beam.")
    sub = parser.add_subparsers(dest="command", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", help="scenario TOML file (see jaxbeam.config); default: the paper scenario")
    common.add_argument("--out", default="out", help="output directory (default: out)")
    common.add_argument("--dt", type=float, help="time step in s (overrides the config)")
    common.add_argument("--peak-speed", type=float, help="peak speed of M in m/s (overrides the config)")
    sim = sub.add_parser("simulate", parents=[common], help="paper scenario: figures, animation, trajectory, summary")
    sim.add_argument("--no-animation", action="store_true", help="skip the GIF/MP4")
    sim.set_defaults(func=cmd_simulate)
    sw = sub.add_parser("sweep", parents=[common], help="batch-evaluate a grid of geometries: CSV + heatmaps")
    sw.add_argument("--hitch-offset", default="0.05:0.30:8", help="l3 range start:stop:count, m")
    sw.add_argument("--half-track", default="0.06:0.14:5", help="l1 range start:stop:count, m")
    sw.add_argument("--beam-length", help="l range start:stop:count, m (default: the config's)")
    sw.add_argument("--wheel-radius", help="r range start:stop:count, m (default: the config's)")
    sw.add_argument("--max-rate", type=float, help="wheel-rate limit to check, rad/s")
    sw.add_argument("--max-accel", type=float, help="wheel-acceleration limit to check, rad/s²")
    sw.add_argument("--chunk", type=int, default=256, help="formations per compiled batch (default 256)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)
    op = sub.add_parser("optimize", parents=[common], help="time-optimal C2 profile under wheel limits")
    op.add_argument("--max-rate", type=float, required=True, help="wheel-rate limit, rad/s")
    op.add_argument("--max-accel", type=float, required=True, help="wheel-acceleration limit, rad/s²")
    op.add_argument("--max-jerk", type=float, help="optional wheel-jerk limit, rad/s³")
    op.add_argument("--backend", choices=("casadi", "optax"), default="casadi")
    op.add_argument("--spans", "--intervals", dest="spans", type=int, default=200, help="spline spans (default 200)")
    op.add_argument("--quiet", action="store_true", help="no progress display")
    op.set_defaults(func=cmd_optimize)
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    warnings.showwarning = lambda msg, cat, *a, **k: print(f"jaxbeam {args.command}: warning: {msg}", file=sys.stderr)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"jaxbeam {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxbeam {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
