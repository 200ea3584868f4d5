"""A million formations along the default course, and how the cost grows with batch, steps, spans and robots.

Sweep: ``jb.sweep`` (IK rollout + FK emulator + metrics folded inside the scan, nothing stored per step) over
``--formations`` random formations (l, l1, l3, r uniform over ranges around the AmigoBot defaults, one seed),
``--dt`` 0.05 s on the default course, in chunks of ``--chunk`` formations sharded over all devices (this CPU split
into ``--cpu-devices`` XLA devices, as it would be over several GPUs), with a progress bar on stderr. Reported:
wall time (compile apart: the first chunk is compiled before the clock starts), formation-steps per second, the
peak resident memory of the process and its resident memory after every chunk (flat: nothing grows with the
formations done), and the XLA buffers of one chunk for two step counts (flat in the steps).

Growth (``--growth``): time per call, compile apart, of the sweep vs batch size and vs number of steps, of the
optimiser (CasADi and optax) vs spline spans, and of the sweep vs number of robots (2–8); written to
``docs/cost_growth.png``.

Run: ``python benchmarks/scale.py [--formations 1000000] [--chunk 16384] [--growth] [--out FILE]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

from _cpu_devices import split_cpu

if __name__ == "__main__":
    split_cpu(sys.argv[1:])

import jax  # noqa: E402
import numpy as np  # noqa: E402
from _common import device_info, emit  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.batch import _sweep_batch  # noqa: E402
from jaxbeam.integrators import RK4  # noqa: E402
from jaxbeam.motion import PathMotion  # noqa: E402

TARGETS = {"million_wall_max_s": 600.0}


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS")) / 1024


class PeakMemory:
    """Samples the resident memory every 10 ms in a thread; ``peak`` is the largest seen (MB)."""

    def __enter__(self):
        self.peak, self._done = rss_mb(), threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._done.is_set():
            self.peak = max(self.peak, rss_mb())
            time.sleep(0.01)

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


def formations(b: int, seed: int = 0, n: int = 2) -> jb.Formation:
    """``b`` random formations around the defaults: l 0.6–1.6 m, l1 0.06–0.14 m, l3 0.05–0.30 m, r 0.03–0.08 m."""
    rng = np.random.default_rng(seed)
    length = rng.uniform(0.6, 1.6, b)
    attach = np.linspace(0.5, -0.5, n)[None, :] * length[:, None]
    return jb.Formation(
        beam_length=length,
        half_track=rng.uniform(0.06, 0.14, b),
        hitch_offset=rng.uniform(0.05, 0.30, b),
        wheel_radius=rng.uniform(0.03, 0.08, b),
        attach=attach,
    )


class Bar:
    """A progress bar on stderr with the rate and the time left."""

    def __init__(self, width: int = 30):
        self.width, self.t0 = width, time.perf_counter()
        self.rss = []

    def __call__(self, done: int, total: int) -> None:
        self.rss.append(rss_mb())
        elapsed = time.perf_counter() - self.t0
        rate = done / max(elapsed, 1e-9)
        filled = int(self.width * done / max(total, 1))
        left = (total - done) / max(rate, 1e-9)
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} formations, "
            f"{rate:,.0f}/s, {left:,.0f} s left, {self.rss[-1]:,.0f} MB   "
        )
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def million(args, track, profile) -> dict:
    fs = formations(args.formations)
    n_steps = PathMotion(track, profile).n_steps(args.dt)
    chunk = args.chunk
    t0 = time.perf_counter()
    jax.block_until_ready(jb.sweep(formations(chunk, seed=1), track, profile, dt=args.dt))  # compile one chunk
    compile_s = time.perf_counter() - t0
    bar = Bar()
    base = rss_mb()
    with PeakMemory() as peak:
        t0 = time.perf_counter()
        metrics = jb.sweep(fs, track, profile, dt=args.dt, chunk_size=chunk, progress=bar)
        jax.block_until_ready(metrics)
        wall = time.perf_counter() - t0
    steps = args.formations * (n_steps + 1)
    memory = {}
    for steps_k in (n_steps // 4, n_steps):  # XLA's buffers of one chunk: independent of the number of steps
        beta0 = np.zeros((chunk, 2), fs.beam_length.dtype)
        dt = np.asarray(args.dt, fs.beam_length.dtype)
        compiled = _sweep_batch.lower(
            formations(chunk), track, profile, beta0, dt, None,
            n_steps=steps_k, integrator=RK4(), jerk=False, profile_batched=False,
        ).compile()  # fmt: skip
        m = compiled.memory_analysis()
        memory[str(steps_k)] = {
            "temp_mb": m.temp_size_in_bytes / 2**20,
            "args_plus_outputs_mb": (m.argument_size_in_bytes + m.output_size_in_bytes) / 2**20,
        }
    rss = np.asarray(bar.rss)
    return {
        "formations": args.formations,
        "chunk": chunk,
        "dt": args.dt,
        "steps": n_steps,
        "compile_first_chunk_s": compile_s,
        "wall_s": wall,
        "formation_steps_per_s": steps / wall,
        "formations_per_s": args.formations / wall,
        "peak_rss_mb": peak.peak,
        "rss_before_mb": base,
        "rss_after_chunks_mb": {"first": float(rss[0]), "median": float(np.median(rss)), "last": float(rss[-1])},
        "rss_growth_over_chunks_mb": float(rss[-1] - rss[0]),
        "xla_buffers_per_chunk_by_steps": memory,
        "finite_metrics": int(np.isfinite(np.asarray(metrics.peak_wheel_rate)).sum()),
        "target_wall_max_s": TARGETS["million_wall_max_s"],
        "meets_target": wall <= TARGETS["million_wall_max_s"],
    }


def _timed(fn, repeats=3):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def growth(track, profile) -> dict:
    """Time per call of the sweep vs batch, steps and robots, and of time_optimal vs spans (first call apart)."""
    out = {"batch": [], "steps": [], "robots": [], "spans": []}
    for b in (256, 1024, 4096, 16384, 32768):
        fs = formations(b)
        first, run = _timed(lambda fs=fs: jb.sweep(fs, track, profile, dt=0.05), repeats=1)
        out["batch"].append({"batch": b, "first_s": first, "run_s": run})
    fs = formations(4096)
    for dt in (0.2, 0.1, 0.05, 0.025, 0.0125):
        steps = PathMotion(track, profile).n_steps(dt)
        first, run = _timed(lambda dt=dt: jb.sweep(fs, track, profile, dt=dt), repeats=1)
        out["steps"].append({"steps": steps, "dt": dt, "first_s": first, "run_s": run})
    for n in range(2, 9):
        fs = formations(4096, n=n)
        first, run = _timed(lambda fs=fs: jb.sweep(fs, track, profile, dt=0.05), repeats=1)
        out["robots"].append({"robots": n, "first_s": first, "run_s": run})
    f, limits = jb.Formation(), jb.WheelLimits(10.0, 20.0)
    for spans in (50, 100, 200, 400, 800):
        row = {"spans": spans}
        for backend in ("casadi", "optax"):
            t0 = time.perf_counter()
            jb.optimize.time_optimal(f, track, limits, backend=backend, spans=spans)
            row[f"{backend}_first_s"] = time.perf_counter() - t0
            res = jb.optimize.time_optimal(f, track, limits, backend=backend, spans=spans)
            row[f"{backend}_solve_s"] = res.solve_time_s
            row[f"{backend}_duration_s"] = float(res.duration)
        out["spans"].append(row)
    return out


def plot_growth(data: dict, path: str) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), layout="constrained")
    panels = (
        ("batch", "batch", "formations in one call", [("run_s", "run"), ("first_s", "first call (compile)")]),
        ("steps", "steps", "steps (default course, dt 0.2 … 0.0125 s)", [("run_s", "run"), ("first_s", "first call")]),
        ("robots", "robots", "robots on the beam (4096 formations)", [("run_s", "run"), ("first_s", "first call")]),
        (
            "spans",
            "spans",
            "spline spans of time_optimal",
            [("casadi_solve_s", "CasADi solve"), ("optax_solve_s", "optax solve"), ("casadi_first_s", "CasADi first")],
        ),
    )
    for ax, (key, x, label, series) in zip(axes.ravel(), panels, strict=True):
        xs = [row[x] for row in data[key]]
        for field, name in series:
            ax.plot(xs, [row[field] for row in data[key]], "o-", label=name)
        ax.set_xlabel(label)
        ax.set_ylabel("time per call [s]")
        if key in ("batch", "steps", "spans"):
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # only the decades are labelled
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize="small")
    fig.suptitle("Cost growth of jaxbeam.sweep and time_optimal (this machine)")
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, dpi=150)
    os.replace(tmp, path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--formations", type=int, default=1_000_000)
    parser.add_argument("--chunk", type=int, default=16384, help="formations per compiled batch")
    parser.add_argument("--dt", type=float, default=0.05)
    parser.add_argument("--cpu-devices", type=int, default=os.cpu_count() or 1, help="XLA CPU devices")
    parser.add_argument("--growth", action="store_true", help="also measure cost growth and plot it")
    parser.add_argument("--skip-million", action="store_true", help="only the growth measurements")
    parser.add_argument("--plot", default="docs/cost_growth.png", help="where --growth writes its figure")
    parser.add_argument("--out", help="also write the JSON here")
    parser.add_argument("--replot", help="only redraw --plot from the growth of this JSON file")
    args = parser.parse_args(argv)
    if args.replot:
        with open(args.replot) as fh:
            plot_growth(json.load(fh)["growth"], args.plot)
        return
    track = jb.corner_track()
    profile = jb.speed_profile(track)
    results = {"benchmark": "scale", **device_info(), "targets": TARGETS}
    if not args.skip_million:
        results["million"] = million(args, track, profile)
    if args.growth:
        results["growth"] = growth(track, profile)
        plot_growth(results["growth"], args.plot)
        results["growth_plot"] = args.plot
    emit(results, args.out)


if __name__ == "__main__":
    main()
