"""The command line end to end: ``jaxbeam simulate --out DIR`` (the paper scenario: figures, GIF, CSV, NPZ, JSON) as a
user runs it, first with an empty compilation cache and then again (the persistent cache warm), and ``import
jaxbeam`` alone, each in fresh processes, wall time as ``time`` would print it.

A second stage times the command's parts in one process (cache warm), the two ways of writing the six figures
side by side: ``background`` as the CLI does (``paper_figures`` builds them and a helper process writes them while
this one renders the GIF; ``figures_left_after_animation_s`` is the wait for it after), and ``sequential``
(``paper_figures`` builds and writes them, then the GIF). Modes alternate (these machines' load drifts) and medians
are reported.

Run: ``python benchmarks/cli.py [--repeats 3] [--out FILE]``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from _common import emit

TARGETS = {"simulate_second_run_max_s": 3.0}

IMPORT = "import time; t = time.perf_counter(); import jaxbeam; print(time.perf_counter() - t)"

PARTS = """
import json, sys, time
t = time.perf_counter()
import jaxbeam as jb
from jaxbeam import plot
parts = {"import_s": time.perf_counter() - t}
jb.cache.enable_compilation_cache()  # as the CLI does: warm from the runs before
out, background = sys.argv[1], sys.argv[2] == "1"
track = jb.corner_track()
f, profile = jb.Formation(), jb.speed_profile(track)
t = time.perf_counter()
traj = jb.simulate(f, track, profile, 0.01)
emu = jb.emulate(f, traj)
parts["simulate_emulate_s"] = time.perf_counter() - t
t = time.perf_counter()
figures = plot.paper_figures(traj, out, formation=f, track=track, paper=True, background=background)
parts["paper_figures_call_s"] = time.perf_counter() - t
t = time.perf_counter()
plot.animate(f, emu, out + "/emulator.gif", track=track)
parts["animation_s"] = time.perf_counter() - t
t = time.perf_counter()
if background:
    figures.wait()
parts["figures_left_after_animation_s"] = time.perf_counter() - t
print(json.dumps(parts))
"""


def wall(cmd, env) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", help="also write the JSON to this file")
    args = parser.parse_args(argv)
    runs = {"first_run_s": [], "second_run_s": [], "import_jaxbeam_s": []}
    parts = {"background": [], "sequential": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            env = {**os.environ, "JAXBEAM_CACHE_DIR": os.path.join(tmp, f"cache{r}"), "MPLBACKEND": "Agg"}
            env.pop("JAX_COMPILATION_CACHE_DIR", None)
            cli = [sys.executable, "-m", "jaxbeam.cli", "simulate", "--out", os.path.join(tmp, f"out{r}")]
            runs["first_run_s"].append(wall(cli, env))
            runs["second_run_s"].append(wall(cli, env))
            runs["import_jaxbeam_s"].append(
                float(subprocess.run([sys.executable, "-c", IMPORT], check=True, env=env, capture_output=True).stdout)
            )
            for mode in ["warm-up", *parts]:  # the warm-up fills the cache with what the script compiles apart
                out = os.path.join(tmp, f"parts{r}{mode}")
                os.makedirs(out)
                cmd = [sys.executable, "-c", PARTS, out, "1" if mode == "background" else "0"]
                result = subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
                if mode in parts:
                    parts[mode].append(json.loads(result.stdout.strip().splitlines()[-1]))
    result = {
        "runs": runs,
        "medians": {k: statistics.median(v) for k, v in runs.items()},
        "parts_medians": {
            mode: {k: statistics.median(p[k] for p in rows) for k in rows[0]} for mode, rows in parts.items()
        },
        "targets": TARGETS,
        "python": sys.version.split()[0],
        "cpus": os.cpu_count(),
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
