"""jb.export_commands: columns equal the unicycle/wheel formulas and the model's heading rates, the ZOH drift equals
an independent integration of the held (v, ω) commands, grows with the hold period, and the CSV round-trips."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxbeam as jb
from jaxbeam.commands import Commands, export_commands

fk = jax.jit(jb.forward_kinematics)


@pytest.fixture(scope="module")
def run(short_course):
    """The default formation on the short course at dt = 0.05 s (N ≈ 100 samples)."""
    track, profile = short_course
    f = jb.Formation()
    return f, jb.simulate(f, track, profile, dt=0.05)


def _sample_index(traj, t):
    """Indices of the trajectory samples at times t (found by time, not by stride)."""
    idx = np.searchsorted(np.asarray(traj.t), t - 1e-9)
    assert np.allclose(np.asarray(traj.t)[idx], t, atol=1e-12)
    return idx


def test_unicycle_columns_equal_the_formulas_and_the_heading_rates(run):
    f, traj = run
    cmd = export_commands(f, traj, rate_hz=5.0)  # hold 4 steps of 0.05 s
    assert isinstance(cmd, Commands) and cmd.kind == "unicycle" and cmd.rate_hz == 5.0
    t_end = float(traj.t[-1])
    np.testing.assert_allclose(cmd.t, np.arange(int(np.floor(t_end * 5 + 1e-9)) + 1) / 5.0, rtol=0, atol=1e-12)
    assert list(cmd.columns) == ["robot1_v_m_s", "robot1_omega_rad_s", "robot2_v_m_s", "robot2_omega_rad_s"]
    assert cmd.units == {"t_s": "s", "robot1_v_m_s": "m/s", "robot1_omega_rad_s": "rad/s", "robot2_v_m_s": "m/s",
                         "robot2_omega_rad_s": "rad/s"}  # fmt: skip
    idx = _sample_index(traj, cmd.t)
    w = np.asarray(traj.wheel_rates)[idx]
    r, l1 = 0.05, 0.091  # the default formation
    heading_rate = np.asarray(traj.twist)[idx, 2:3] + np.asarray(traj.beta_f_dot)[idx]  # β̇_i = φ̇ + β̇_if
    for i in range(2):
        v, omega = cmd.columns[f"robot{i + 1}_v_m_s"], cmd.columns[f"robot{i + 1}_omega_rad_s"]
        assert v.shape == omega.shape == cmd.t.shape
        np.testing.assert_allclose(v, r * (w[:, i, 0] + w[:, i, 1]) / 2, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(omega, r * (w[:, i, 0] - w[:, i, 1]) / (2 * l1), rtol=1e-12, atol=1e-15)
        # the sign convention against the model: ω is the robot's own heading rate, positive turning left
        np.testing.assert_allclose(omega, heading_rate[:, i], atol=1e-9)
    assert np.max(cmd.columns["robot1_omega_rad_s"]) > 0.1  # the course turns left: ω > 0 there
    assert np.max(cmd.columns["robot1_v_m_s"]) > 0.2


def test_wheel_columns_equal_the_rates_at_the_command_times(run):
    f, traj = run
    cmd = export_commands(f, traj, rate_hz=10.0, kind="wheels")
    assert list(cmd.columns) == [
        "robot1_wheel_left_rad_s",
        "robot1_wheel_right_rad_s",
        "robot2_wheel_left_rad_s",
        "robot2_wheel_right_rad_s",
    ]
    assert set(cmd.units.values()) == {"s", "rad/s"}
    w = np.asarray(traj.wheel_rates)[_sample_index(traj, cmd.t)]
    for i in range(2):
        np.testing.assert_array_equal(cmd.columns[f"robot{i + 1}_wheel_left_rad_s"], w[:, i, 1])  # C at +l1
        np.testing.assert_array_equal(cmd.columns[f"robot{i + 1}_wheel_right_rad_s"], w[:, i, 0])  # B at −l1
    # the same commands in another form: the same held wheel rates, the same drift
    assert cmd.zoh_drift == pytest.approx(export_commands(f, traj, rate_hz=10.0).zoh_drift, rel=1e-12)


def _held_reference(f, traj, cmd):
    """Drift of M driven by the held (v, ω) of every robot, by scipy's DOP853 on the forward kinematics, one
    integration per hold period (independent of the emulator, its RK4 and the segment chaining)."""
    r, l1, n = float(f.wheel_radius), float(f.half_track), f.n_robots
    t = np.asarray(traj.t)
    pose_ref = np.asarray(traj.pose)
    y = np.concatenate([pose_ref[0], np.asarray(traj.beta_f)[0]])
    bounds = list(cmd.t) + [t[-1]]
    drift = []
    for k in range(len(cmd.t)):
        v = np.array([cmd.columns[f"robot{i + 1}_v_m_s"][k] for i in range(n)])
        om = np.array([cmd.columns[f"robot{i + 1}_omega_rad_s"][k] for i in range(n)])
        rates = jnp.asarray(np.stack([(v + om * l1) / r, (v - om * l1) / r], axis=1))  # what the robot turns
        lo, hi = bounds[k], bounds[k + 1]
        if hi <= lo + 1e-12:
            continue

        def rhs(_, y, rates=rates):
            twist, bd, _ = fk(f, jnp.asarray(y[:3]), jnp.asarray(y[3:]), rates)
            return np.concatenate([np.asarray(twist), np.asarray(bd)])

        inside = (t > lo + 1e-9) & (t <= hi + 1e-9)
        sol = solve_ivp(rhs, (lo, hi), y, method="DOP853", t_eval=t[inside], rtol=1e-11, atol=1e-12)
        drift.append(np.linalg.norm(sol.y[:2].T - pose_ref[inside, :2], axis=1))
        y = sol.y[:, -1]
    drift = np.concatenate(drift)
    return drift.max(), t[1:][np.argmax(drift)]


@pytest.mark.parametrize("samples", [None, 43])
def test_zoh_drift_equals_an_independent_integration_of_the_held_commands(run, samples):
    f, traj = run
    if samples is not None:  # cut while moving: the last command is held past nothing
        traj = jax.tree.map(lambda x: x[:samples], traj)
        assert float(traj.speed[-1]) > 0.1
    cmd = export_commands(f, traj, rate_hz=4.0)  # hold 5 steps; the end cuts the last period short
    assert (len(traj.t) - 1) % 5 != 0
    drift, when = _held_reference(f, traj, cmd)
    assert drift > 5e-3  # the hold costs something measurable
    assert cmd.zoh_drift == pytest.approx(drift, rel=1e-6)
    assert cmd.zoh_drift_time == pytest.approx(when, abs=1e-9)
    assert cmd.zoh_drift > 100 * float(jb.emulate(f, traj).max_drift)  # not the smooth emulation's drift


def test_the_last_command_is_held_to_the_end_and_not_past_it(run):
    f, traj = run
    traj = jax.tree.map(lambda x: x[:43], traj)  # t_end = 2.1 s; at 4 Hz the last command is at 2.0 s
    rates = jnp.zeros_like(traj.wheel_rates).at[40].set(5.0)  # at rest, then straight on at r·5 = 0.25 m/s
    rest = jax.tree.map(lambda x: jnp.broadcast_to(x[0], x.shape), traj)  # the commanded M stays at the start
    held = dataclasses.replace(rest, t=traj.t, wheel_rates=rates, wheel_accel=jnp.zeros_like(rates))
    cmd = export_commands(f, held, rate_hz=4.0, kind="wheels")
    assert cmd.t[-1] == pytest.approx(2.0) and cmd.columns["robot2_wheel_left_rad_s"][-1] == 5.0
    assert cmd.zoh_drift == pytest.approx(0.25 * 0.1, rel=1e-9)  # 0.1 s of held travel in a straight line
    assert cmd.zoh_drift_time == pytest.approx(2.1)


def test_zoh_drift_is_first_order_in_the_hold_period(run):
    f, traj = run
    drift = {rate: export_commands(f, traj, rate_hz=rate).zoh_drift for rate in (20.0, 10.0, 5.0)}
    assert drift[5.0] > drift[10.0] > drift[20.0] > 0
    assert drift[5.0] / drift[20.0] == pytest.approx(4.0, rel=0.15)  # ≈ half a period's travel
    # at the trajectory's own rate (1/dt = 20 Hz) the hold lags half a step: at most v_peak·dt/2 (0.25 m/s here)
    assert drift[20.0] <= 0.25 * 0.05 / 2 * 1.05


def test_default_course_at_10_hz_drifts_half_a_period_of_cruise(paper_run):
    f, traj, _ = paper_run  # jb.corner_track(), jb.speed_profile (peak 0.2 m/s), dt = 0.01
    cmd = export_commands(f, traj, rate_hz=10.0)
    assert cmd.zoh_drift == pytest.approx(0.2 * 0.1 / 2, rel=0.02)  # 1.00 cm
    assert 0 < cmd.zoh_drift_time < float(traj.t[-1])


def test_float32_trajectory(run):
    f, traj = run
    f32, traj32 = (jax.tree.map(lambda x: x.astype(np.float32) if x.dtype == np.float64 else x, a) for a in (f, traj))
    assert traj32.t.dtype == np.float32
    cmd, cmd32 = export_commands(f, traj, rate_hz=4.0), export_commands(f32, traj32, rate_hz=4.0)
    np.testing.assert_allclose(cmd32.t, cmd.t, rtol=1e-12)
    for name, values in cmd.columns.items():
        assert cmd32.columns[name].dtype == np.float32
        np.testing.assert_allclose(cmd32.columns[name], values, rtol=1e-5, atol=1e-6)
    assert cmd32.zoh_drift == pytest.approx(cmd.zoh_drift, rel=1e-3)


def test_csv_round_trips(run, tmp_path):
    f, traj = run
    for kind in ("unicycle", "wheels"):
        cmd = export_commands(f, traj, rate_hz=10.0, kind=kind)
        path = cmd.write_csv(tmp_path / f"{kind}.csv")
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary left
        header = path.read_text().splitlines()[0].split(",")
        assert header == ["t_s", *cmd.columns]
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        assert data.shape == (len(cmd.t), 1 + len(cmd.columns))
        np.testing.assert_array_equal(data[:, 0], cmd.t)
        for j, values in enumerate(cmd.columns.values()):
            np.testing.assert_array_equal(data[:, j + 1], values)  # bit-exact


def _three_robot_traj(run):
    f, traj = run
    return dataclasses.replace(traj, wheel_rates=jnp.concatenate([traj.wheel_rates, traj.wheel_rates[:, :1]], 1))


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda f, traj: {"formation": "robot"}, "formation="),
        (lambda f, traj: {"formation": jb.stack([f, f])}, "formation is a batch"),
        (lambda f, traj: {"traj": np.zeros((5, 2, 2))}, "traj="),
        (lambda f, traj: {"traj": jax.tree.map(lambda x: x[:1], traj)}, "at least 2 samples"),
        (lambda f, traj: {"traj": jax.tree.map(lambda x: jnp.stack([x, x]), traj)}, "traj.t has shape"),
        (lambda f, traj: {"traj": _three_robot_traj((f, traj))}, "traj.wheel_rates has shape"),
        (lambda f, traj: {"traj": dataclasses.replace(traj, t=traj.t**1.01)}, "traj.t is not uniformly"),
        (lambda f, traj: {"rate_hz": 0.0}, "rate_hz=0.0"),
        (lambda f, traj: {"rate_hz": -10.0}, "rate_hz=-10.0"),
        (lambda f, traj: {"rate_hz": float("nan")}, "rate_hz=nan"),
        (lambda f, traj: {"rate_hz": float("inf")}, "rate_hz=inf"),
        (lambda f, traj: {"rate_hz": "fast"}, "rate_hz='fast'"),
        (lambda f, traj: {"rate_hz": True}, "rate_hz=True"),
        (lambda f, traj: {"rate_hz": 40.0}, "above the trajectory's sample rate 1/dt = 20 Hz"),
        (lambda f, traj: {"rate_hz": 7.0}, r"whole number m of steps.*e\.g\. 6\.66667 or 10 Hz"),
        (lambda f, traj: {"kind": "twist"}, "kind='twist'.*'unicycle', 'wheels'"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(run, change, match):
    f, traj = run
    args = {"formation": f, "traj": traj, "rate_hz": 10.0, "kind": "unicycle"} | change(f, traj)
    with pytest.raises(ValueError, match=match):
        export_commands(**args)
