"""Emulator drift vs time step on the default course: the FK emulator fed with the IK wheel rates converges
to the commanded path at the integrator's order. Run: ``python benchmarks/drift_order.py``. Prints JSON."""

from __future__ import annotations

import math

import jax

jax.config.update("jax_enable_x64", True)

from _common import device_info, emit  # noqa: E402

import jaxbeam as jb  # noqa: E402


def main():
    track = jb.corner_track()
    prof = jb.speed_profile(track)
    f = jb.Formation()
    rows = []
    for integrator in ("rk4", "heun"):
        prev = None
        for dt in (0.08, 0.04, 0.02, 0.01):
            traj = jb.simulate(f, track, prof, dt=dt, integrator=integrator)
            drift = float(jb.emulate(f, traj, integrator=integrator).max_drift)
            rows.append(
                {
                    "integrator": integrator,
                    "dt": dt,
                    "max_drift_m": drift,
                    "observed_order": None if prev is None else math.log2(prev / drift),
                }
            )
            prev = drift
    emit({"benchmark": "drift_order", **device_info(), "rows": rows})


if __name__ == "__main__":
    main()
