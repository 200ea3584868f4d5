"""Commands for real robots: a trajectory's wheel rates sampled at a controller's fixed rate, and what holding costs.

A robot controller (an AmigoBot takes (v, ω) or wheel speeds) sends one command every 1/``rate_hz`` seconds and
the robot holds it until the next one (zero-order hold, ZOH). :func:`export_commands` samples a
:class:`~jaxbeam.rollout.Trajectory` at t_k = t_0 + k/``rate_hz`` (t_0 = 0 for a rollout) and converts it per robot:

* ``kind="unicycle"``: v_i = r(α̇_B + α̇_C)/2, the forward speed of the axle centre A_i (m/s), and
  ω_i = r(α̇_B − α̇_C)/(2·l1), its heading rate β̇_i = φ̇ + β̇_if (rad/s, counter-clockwise, i.e. positive turning
  left): wheel B (column 0 of ``wheel_rates``) is the right wheel at −l1, wheel C the left one at +l1.
* ``kind="wheels"``: the left (C) and right (B) wheel rates themselves, rad/s.

The drift of the held commands comes from the library's emulator (:func:`jaxbeam.emulate`): each hold period is
one emulation of constant wheel rates on the trajectory's own grid, started from where the previous one ended, so
the steps of the held signal are exact (one emulation of the whole held signal would round each step into a
smooth ramp over one sample). The two kinds give the same drift: a robot turns (v, ω) back into exactly these
wheel rates.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxbeam import _checks
from jaxbeam._compile import quick_jit
from jaxbeam._io import write_text
from jaxbeam.formation import Formation
from jaxbeam.rollout import State, Trajectory, emulate

__all__ = ["KINDS", "Commands", "export_commands"]

#: The command kinds and the columns each writes per robot i (1-based), with their units.
KINDS = {
    "unicycle": (("robot{i}_v_m_s", "m/s"), ("robot{i}_omega_rad_s", "rad/s")),
    "wheels": (("robot{i}_wheel_left_rad_s", "rad/s"), ("robot{i}_wheel_right_rad_s", "rad/s")),
}
_STEP_TOL = 1e-6  # relative tolerance for "1/rate_hz is a whole number of steps dt" and a uniform traj.t


@dataclasses.dataclass(frozen=True, eq=False)
class Commands:
    """Per-robot commands at a fixed rate, and the drift of holding them (see :func:`export_commands`).

    Attributes:
        t: (K,) command times t_k = t_0 + k/rate_hz, s.
        columns: name → (K,) values, in CSV order: per robot i = 1 … n, ``robot{i}_v_m_s`` then
            ``robot{i}_omega_rad_s`` (unicycle), or ``robot{i}_wheel_left_rad_s`` then
            ``robot{i}_wheel_right_rad_s`` (wheels).
        units: CSV column name → unit (``"t_s"`` → ``"s"``, speeds ``"m/s"``, rates ``"rad/s"``).
        rate_hz: the command rate, Hz. kind: ``"unicycle"`` or ``"wheels"``.
        zoh_drift: max distance of M, driven by these commands each held constant for one period, from the
            commanded M of the trajectory, m (over the trajectory's samples).
        zoh_drift_time: the time of that maximum, s.
    """

    t: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    rate_hz: float
    kind: str
    zoh_drift: float
    zoh_drift_time: float

    def write_csv(self, path) -> Path:
        """Writes ``t_s`` and the columns as CSV (one header line, one row per command), atomically.

        Values are printed as the shortest decimal that reads back to the same float (``repr``), so the file
        round-trips exactly. Returns the path.
        """
        path = Path(path)
        names = ["t_s", *self.columns]
        data = np.stack([np.asarray(self.t, np.float64)] + [np.asarray(c, np.float64) for c in self.columns.values()])
        lines = [",".join(names)] + [",".join(repr(float(v)) for v in row) for row in data.T]
        write_text(path, "\n".join(lines) + "\n")
        return path


def _hold_steps(rate_hz, dt: float) -> int:
    """The number m of trajectory steps in one hold period 1/rate_hz; ValueError unless it is whole and >= 1."""
    if isinstance(rate_hz, bool):
        raise ValueError(f"rate_hz={rate_hz!r} is not a number; give the command rate in Hz (a finite number > 0)")
    rate = _checks.positive("rate_hz", rate_hz, "the command rate in Hz")
    steps = 1.0 / (rate * dt)
    m = round(steps)
    if steps < 1 - _STEP_TOL:
        raise ValueError(
            f"rate_hz={rate_hz!r} is above the trajectory's sample rate 1/dt = {1 / dt:.6g} Hz; give "
            f"rate_hz <= {1 / dt:.6g}, or simulate with dt <= {1 / rate:.6g} s"
        )
    if abs(steps - m) > _STEP_TOL * steps:
        lo, hi = math.floor(steps), math.ceil(steps)
        choices = " or ".join(f"{1 / (k * dt):.6g}" for k in (hi, lo) if k >= 1)
        raise ValueError(
            f"rate_hz={rate_hz!r} holds each command for 1/rate_hz = {1 / rate:.6g} s = {steps:.4g} steps of the "
            f"trajectory's dt = {dt:.6g} s; the hold must be a whole number m of steps: give rate_hz = 1/(m·dt), "
            f"e.g. {choices} Hz, or simulate with dt = 1/(m·{rate:g}) s, e.g. dt = {1 / (math.ceil(steps) * rate):.6g}"
        )
    return m


def _step(traj: Trajectory) -> float:
    """The trajectory's uniform step dt, s; ValueError if ``traj.t`` is not uniform and increasing."""
    t = np.asarray(traj.t, np.float64)
    dt = (t[-1] - t[0]) / (t.shape[0] - 1)
    rounding = 8 * np.finfo(np.asarray(traj.t).dtype).eps * np.max(np.abs(t))  # t = k·dt rounded in its dtype
    if not np.isfinite(dt) or dt <= 0 or not np.allclose(np.diff(t), dt, rtol=_STEP_TOL, atol=rounding):
        raise ValueError(
            f"traj.t is not uniformly increasing (steps from {np.diff(t).min():.6g} to {np.diff(t).max():.6g} s); "
            "give a trajectory from jb.rollout or jb.simulate"
        )
    return float(dt)


@quick_jit(static_argnames=("hold",))
def _held_drift(formation: Formation, traj: Trajectory, held, dt, hold: int):
    """Drift of M under ``held`` (S, n, 2) wheel rates, each held for ``hold`` steps from sample k·hold.

    One :func:`~jaxbeam.rollout.emulate` per period, chained by ``lax.scan``: segment k is a trajectory of
    hold + 1 samples on the grid t_0 + (k·hold + i)·dt whose wheel rates are the held value (accelerations 0,
    so the emulator's Hermite interpolant is that constant), whose first row is the emulated state where the
    previous period ended and whose poses are the commanded ones (for the drift). Samples past the trajectory's
    end (the last period may be cut short) are masked.

    Returns:
        ``(drift, t)`` (S, hold + 1): the drift at each segment sample, −inf where masked (the first sample
        of each segment, which is the previous segment's last, and samples past the end); and their times.
    """
    n_rows = traj.t.shape[0]
    i = jnp.arange(hold + 1)

    def period(state: State, x):
        k, rates = x
        j = k * hold + i
        rows = jax.tree.map(lambda a: a[jnp.minimum(j, n_rows - 1)], traj)
        t = traj.t[0] + j.astype(traj.t.dtype) * dt
        segment = dataclasses.replace(
            rows,
            t=t,
            pose=rows.pose.at[0].set(state.pose),
            beta_f=rows.beta_f.at[0].set(state.beta_f),
            wheel_angles=rows.wheel_angles.at[0].set(state.wheel_angles),
            wheel_rates=jnp.broadcast_to(rates, rows.wheel_rates.shape),
            wheel_accel=jnp.zeros_like(rows.wheel_accel),
        )
        e = emulate(formation, segment)
        drift = jnp.where((i > 0) & (j < n_rows), e.drift, -jnp.inf)
        return State(e.pose[-1], e.beta_f[-1], e.wheel_angles[-1]), (drift, t)

    start = State(traj.pose[0], traj.beta_f[0], traj.wheel_angles[0])
    _, out = jax.lax.scan(period, start, (jnp.arange(held.shape[0]), held))
    return out


def export_commands(formation: Formation, traj: Trajectory, rate_hz: float, kind: str = "unicycle") -> Commands:
    """Samples a trajectory's wheel rates at a controller's rate as per-robot commands, with their ZOH drift.

    Args:
        formation: the geometry the trajectory was computed for (one formation): its r = ``wheel_radius`` and
            l1 = ``half_track`` convert wheel rates to (v, ω).
        traj: a :class:`~jaxbeam.rollout.Trajectory` (jb.rollout / jb.simulate), N >= 2 uniform samples with
            ``wheel_rates`` (N, n, 2) rad/s, column 0 wheel B (right, at −l1), column 1 wheel C (left, +l1).
        rate_hz: command rate, Hz: finite, > 0 and at most the trajectory's 1/dt, with a hold period
            1/rate_hz that is a whole number m of steps dt (e.g. 10 Hz with dt = 0.01 s: m = 10), so every
            command time is a sample of the trajectory and the held signal switches on its grid.
        kind: ``"unicycle"`` (default): per robot i (1-based) ``robot{i}_v_m_s`` = r(α̇_B + α̇_C)/2 and
            ``robot{i}_omega_rad_s`` = r(α̇_B − α̇_C)/(2·l1), positive turning left (counter-clockwise);
            ``"wheels"``: ``robot{i}_wheel_left_rad_s`` = α̇_C and ``robot{i}_wheel_right_rad_s`` = α̇_B.

    Returns:
        :class:`Commands` at t_k = t_0 + k/rate_hz for every t_k up to the trajectory's end (the value at t_k is
        the trajectory's rate at that sample), with ``zoh_drift``: the max distance over the trajectory's
        samples between M emulated (:func:`jaxbeam.emulate`, RK4) under the commands held constant over each
        period — the last one held to the end — and the commanded M, and ``zoh_drift_time``. The drift is first
        order in the period (about half a period's travel).

    Example:
        >>> import jaxbeam as jb
        >>> f, track = jb.Formation(), jb.corner_track()
        >>> traj = jb.simulate(f, track, jb.speed_profile(track), dt=0.1)
        >>> cmd = export_commands(f, traj, rate_hz=5.0)
        >>> list(cmd.columns)[:2], float(cmd.t[1])
        (['robot1_v_m_s', 'robot1_omega_rad_s'], 0.2)
    """
    if not isinstance(formation, Formation):
        raise ValueError(f"formation={_checks.describe(formation)} must be a jaxbeam Formation (jb.Formation(...))")
    if jnp.ndim(formation.beam_length) != 0:
        raise ValueError(
            f"formation is a batch of shape {formation.batch_shape}; export_commands takes the one formation "
            "the trajectory was computed for"
        )
    if not isinstance(traj, Trajectory):
        raise ValueError(f"traj={_checks.describe(traj)} must be a jaxbeam Trajectory (from jb.rollout/jb.simulate)")
    n = formation.n_robots
    if traj.t.ndim != 1 or traj.t.shape[0] < 2:
        raise ValueError(
            f"traj.t has shape {tuple(traj.t.shape)}; give one trajectory with at least 2 samples (t of shape (N,))"
        )
    if tuple(traj.wheel_rates.shape) != (traj.t.shape[0], n, 2):
        raise ValueError(
            f"traj.wheel_rates has shape {tuple(traj.wheel_rates.shape)}; expected {(traj.t.shape[0], n, 2)} "
            f"for this formation's {n} robots (was traj computed for another formation?)"
        )
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is not a command kind; give one of {', '.join(map(repr, KINDS))}")
    dt = _step(traj)
    hold = _hold_steps(rate_hz, dt)
    rate = float(rate_hz)
    n_rows = traj.t.shape[0]
    n_cmd = (n_rows - 1) // hold + 1
    rates = traj.wheel_rates[::hold]  # (K, n, 2): the sample at each command time

    r, l1 = float(formation.wheel_radius), float(formation.half_track)
    w = np.asarray(rates)
    if kind == "unicycle":
        pairs = (r * (w[..., 0] + w[..., 1]) / 2, r * (w[..., 0] - w[..., 1]) / (2 * l1))
    else:
        pairs = (w[..., 1], w[..., 0])
    columns, units = {}, {"t_s": "s"}
    for i in range(n):
        for (name, unit), values in zip(KINDS[kind], pairs, strict=True):
            columns[name.format(i=i + 1)] = values[:, i]
            units[name.format(i=i + 1)] = unit

    n_periods = -(-(n_rows - 1) // hold)  # a last command exactly at the end holds over no sample
    drift, times = _held_drift(formation, traj, rates[:n_periods], jnp.asarray(dt, traj.t.dtype), hold)
    drift, times = np.asarray(drift).ravel(), np.asarray(times).ravel()
    peak = int(np.argmax(drift))  # NaN (a non-finite trajectory) is found first and reported
    t0 = float(traj.t[0])
    return Commands(
        t=t0 + np.arange(n_cmd) / rate,
        columns=columns,
        units=units,
        rate_hz=rate,
        kind=kind,
        zoh_drift=float(drift[peak]),
        zoh_drift_time=float(times[peak]),
    )
