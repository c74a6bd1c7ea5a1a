"""Tests of the exact event-driven stick-slip simulator (rest2rest.simulation) against analytic
cases, the design model and an independent brute-force integrator (written below)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rest2rest.errors import Rest2restError
from rest2rest.plant import Plant, design_matrices, zoh
from rest2rest.simulation import (
    COLUMNS,
    _damping_integral,
    _first_zero,
    _Piece,
    simulate,
    simulate_batch,
)

TABLE1 = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.119, fs=0.25, beta=1e-3)
DT = 0.005


def pulse_profile() -> np.ndarray:
    """Positive torques up to 0.4 N m over 0.6 s (120 samples of 5 ms): stick-slip with reversals."""
    u = np.zeros(120)
    u[0:14] = 0.40
    u[14:40] = 0.10
    u[40:52] = 0.35
    u[80:88] = 0.30
    u[100:106] = 0.30
    return u


# --------------------------------------------------------------------------- brute-force reference


def reference(plant: Plant, u, dt, settle, ripple=None, x0=(0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """States [th1, th2, w1, w2] at every sample, integrated with solve_ivp (DOP853, rtol 1e-12,
    max step dt/20) on the raw 4-state equations, one friction mode at a time; mode changes are
    terminal events (w1 = 0 while sliding, |u_sum| = fs while stuck, sector boundaries) and follow
    the same rule as the simulator: after w1 reaches 0 slide towards u_sum if |u_sum| > fs, else stick.
    """
    J1, J2, k, beta = plant.J1, plant.J2, plant.k, plant.beta
    S = None if ripple is None else len(ripple)

    def factor(sector):
        return 1.0 if S is None else ripple[sector % S]

    def u_sum(x, uj):
        return uj - k * (x[0] - x[1]) - beta * (x[2] - x[3])

    n = len(u) + math.ceil(settle / dt - 1e-9)
    u = np.concatenate([u, np.zeros(n - len(u))])
    x = np.array(x0, float)
    mode = int(np.sign(x[2]))
    sector = 0 if S is None else math.floor(x[0] * S / (2 * math.pi))
    out = [x.copy()]
    opts = dict(method="DOP853", rtol=1e-12, atol=1e-13, max_step=dt / 20)
    for j in range(n):
        t, t_end, uj = j * dt, (j + 1) * dt, u[j]
        while t < t_end - 1e-15:
            fc, fs = plant.fc * factor(sector), plant.fs * factor(sector)
            if mode == 0 and abs(u_sum(x, uj)) > fs:
                mode = int(np.sign(u_sum(x, uj)))
            if mode != 0:
                s = mode

                def rhs(_, z):
                    tq = k * (z[0] - z[1]) + beta * (z[2] - z[3])
                    return [z[2], z[3], (uj - s * fc - tq) / J1, tq / J2]

                def stop(_, z):
                    return z[2]

                stop.terminal, stop.direction = True, -s
                events = [stop]
                if S is not None:
                    bound = (sector + (s > 0)) * 2 * math.pi / S

                    def cross(_, z):
                        return z[0] - bound

                    cross.terminal, cross.direction = True, s
                    events.append(cross)
                sol = solve_ivp(rhs, (t, t_end), x, events=events, **opts)
                x, t = sol.y[:, -1].copy(), sol.t[-1]
                if sol.status == 1 and sol.t_events[0].size:
                    x[2] = 0.0
                    us = u_sum(x, uj)
                    mode = int(np.sign(us)) if abs(us) > fs else 0
                elif sol.status == 1:
                    sector += s
            else:

                def rhs(_, z):
                    tq = k * (x[0] - z[0]) - beta * z[1]
                    return [z[1], tq / J2]

                def above(_, z):
                    return uj - k * (x[0] - z[0]) + beta * z[1] - fs

                def below(_, z):
                    return uj - k * (x[0] - z[0]) + beta * z[1] + fs

                above.terminal, above.direction = True, 1
                below.terminal, below.direction = True, -1
                sol = solve_ivp(rhs, (t, t_end), x[[1, 3]], events=[above, below], **opts)
                x[[1, 3]], t = sol.y[:, -1], sol.t[-1]
                if sol.status == 1:
                    mode = 1 if sol.t_events[0].size else -1
        out.append(x.copy())
    return np.array(out)


def states(df) -> np.ndarray:
    return df[["th1", "th2", "w1", "w2"]].to_numpy()


# --------------------------------------------------------------------------- analytic cases


def test_rigid_pulse_stops_at_impulse_friction_balance():
    """Nearly rigid body (k = 1e5 N m/rad, heavily damped so the spring mode dies at once): a pulse
    U for Tp seconds slides the pair (Jt = J1 + J2) with deceleration fc/Jt after the pulse until
    the impulse balance U Tp = fc t_stop holds; the rest position is U (U - fc) Tp^2 / (2 Jt fc)."""
    plant = Plant(J1=0.00214, J2=0.01129, k=1e5, fc=0.119, fs=0.25, beta=50.0)
    U, n_pulse = 0.4, 20
    u = np.zeros(n_pulse)
    u[:] = U
    df = simulate(plant, u, DT, 1.0)
    Tp, Jt = n_pulse * DT, plant.J1 + plant.J2
    expected = U * (U - plant.fc) * Tp**2 / (2 * Jt * plant.fc)
    assert df.th1.iloc[-1] == pytest.approx(expected, rel=1e-4)
    assert df.th2.iloc[-1] == pytest.approx(expected, rel=1e-4)
    t_stop = U * Tp / plant.fc
    assert (df["mode"][df.t > t_stop + 0.01] == 0).all()
    assert (df["mode"][df.t < t_stop - 0.01] == 1).all()


def test_coulomb_damped_free_oscillation():
    """Disk 1 (J1) on a spring to a practically fixed disk 2 (J2 = 1e9 kg m^2), beta = 0, released at
    rest from th1 = A0: each half period pi/omega it stops at |th1| = A0 - 2 n fc/k, alternating in
    sign, until k |th1| <= fs; then it stays stuck.  dt is pi/omega/8 so the stops fall on samples."""
    plant = Plant(J1=0.00214, J2=1e9, k=1.585, fc=0.119, fs=0.25, beta=0.0)
    A0 = 1.0
    dt = math.pi / plant.omega / 8
    df = simulate(plant, np.zeros(0), dt, 80 * dt, x0=[A0, 0.0, 0.0, 0.0])
    drop = 2 * plant.fc / plant.k
    n_half = math.ceil((A0 - plant.fs / plant.k) / drop)  # first n with k (A0 - n drop) <= fs
    assert n_half == 6
    for n in range(n_half + 1):
        assert df.th1.iloc[8 * n] == pytest.approx((-1) ** n * (A0 - n * drop), abs=1e-9)
    # the last stop falls on sample 8 n_half (within the root tolerance): stuck from the next one
    assert (df["mode"].iloc[8 * n_half + 1 :] == 0).all()
    assert np.all(df.th1.iloc[8 * n_half + 1 :] == df.th1.iloc[8 * n_half + 1])
    assert list(df["mode"].iloc[4 : 8 * n_half : 8]) == [(-1) ** (n + 1) for n in range(n_half)]


def test_stuck_while_u_sum_within_fs_then_breaks_away():
    """From rest: disk 1 does not move while u <= fs (friction f = u), and slides from the first
    sample where u exceeds fs."""
    u = np.array([0.05, 0.1, 0.2, 0.25, 0.25, 0.25 + 1e-9, 0.0])
    df = simulate(TABLE1, u, DT, 0.0)
    assert list(df["mode"][:5]) == [0, 0, 0, 0, 0] and df["mode"][5] == 1
    assert np.all(df.th1[:6] == 0.0) and np.all(df.th2[:6] == 0.0) and df.th1[6] > 0
    assert np.allclose(df.f[:5], u[:5], rtol=0, atol=1e-15)


def test_breakaway_when_spring_torque_exceeds_fs():
    """Disk 1 stuck (beta = 0) under constant U with disk 2 released from th2 = -r0: u_sum(t) =
    U - k r0 cos(omega2 t), omega2 = sqrt(k/J2), stays <= fs (disk 1 fixed exactly) until
    t* = arccos((U - fs)/(k r0))/omega2, then disk 1 slides forward."""
    plant = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.119, fs=0.25, beta=0.0)
    U, r0 = 0.2, 0.1
    t_star = math.acos((U - plant.fs) / (plant.k * r0)) / math.sqrt(plant.k / plant.J2)
    df = simulate(plant, np.full(80, U), DT, 0.0, x0=[0.0, -r0, 0.0, 0.0], substeps=10)
    before, after = df[df.t < t_star - 1e-9], df[df.t > t_star + 1e-9]
    assert (before["mode"] == 0).all() and np.all(before.th1 == 0.0)
    assert after["mode"].iloc[0] == 1 and after.th1.iloc[0] > 0
    omega2 = math.sqrt(plant.k / plant.J2)
    assert np.allclose(before.th2, -r0 * np.cos(omega2 * before.t), atol=1e-13)
    # small amplitude: k r0 + U <= fs, disk 1 never moves
    df = simulate(plant, np.full(80, 0.1), DT, 0.0, x0=[0.0, -0.09, 0.0, 0.0])
    assert (df["mode"] == 0).all() and np.all(df.th1 == 0.0)


def _balance_residual(out) -> float:
    W_in, W_f, W_d, E = (np.asarray(out[name]) for name in ("W_in", "W_friction", "W_damping", "E"))
    residual = W_in - W_f - W_d - (E - E[..., :1])
    return float(np.max(np.abs(residual)) / np.max(np.abs(W_in)))


def test_work_energy_balance_closes():
    """Input work = friction loss + damping loss + stored energy change, to round-off, on stick-slip
    trajectories with damping and ripple (underdamped Table 1 plant) and with an overdamped spring."""
    rng = np.random.default_rng(3)
    ripple = rng.uniform(0.8, 1.2, 12)
    df = simulate(TABLE1.__class__(**{**TABLE1.as_dict(), "beta": 5e-3}), pulse_profile(), DT, 1.0, ripple=ripple)
    assert (df["mode"] == -1).any() and (df["mode"] == 0).any()
    assert df.W_damping.iloc[-1] > 1e-3 * df.W_in.iloc[-1]
    assert _balance_residual(df) < 1e-9
    overdamped = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.119, fs=0.25, beta=0.5)
    out = simulate_batch([overdamped], pulse_profile(), DT, 1.0, ripples=ripple)
    assert _balance_residual(out) < 1e-9


def test_equals_design_model_while_sliding():
    """beta = 0, constant friction, and a two-step (posicast) profile that keeps w1 > 0: the samples
    equal x(j+1) = Ad x(j) + Bd (u(j) - fc) of the ZOH design model."""
    plant = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.119, fs=0.25, beta=0.0)
    u = np.array([0.27] * 21 + [0.42] * 59)
    fine = simulate(plant, u, DT, 0.0, substeps=20)
    assert (fine["mode"] == 1).all() and fine.w1.iloc[1:].min() > 0.01
    Ad, Bd = zoh(*design_matrices(plant), DT)
    x = np.zeros((u.size + 1, 4))
    for j in range(u.size):
        x[j + 1] = Ad @ x[j] + Bd * (u[j] - plant.fc)
    sim = states(simulate(plant, u, DT, 0.0))
    assert np.max(np.abs(sim - x)) < 1e-12
    assert np.max(np.abs(states(fine)[::20] - x)) < 1e-12


# --------------------------------------------------------------------------- brute-force agreement

REF_TOL = 1e-6  # rad and rad/s; the two agree to ~1e-9 in practice


def test_matches_reference_table1_pulses():
    """Table 1 plant, beta 1e-3, positive pulses up to 0.4 N m over 0.6 s, 1 s settle (stick-slip
    with reversals): every sampled state within 1e-6 of the solve_ivp reference."""
    df = simulate(TABLE1, pulse_profile(), DT, 1.0)
    assert {-1, 0, 1} <= set(df["mode"])
    ref = reference(TABLE1, pulse_profile(), DT, 1.0)
    assert np.max(np.abs(states(df) - ref)) < REF_TOL


def test_matches_reference_with_ripple():
    """As above with a 16-sector friction ripple of +-20 %."""
    ripple = 1 + 0.2 * np.sin(np.arange(16) * 2.1)
    df = simulate(TABLE1, pulse_profile(), DT, 1.0, ripple=ripple)
    ref = reference(TABLE1, pulse_profile(), DT, 1.0, ripple=ripple)
    assert np.max(np.abs(states(df) - ref)) < REF_TOL


def test_zero_of_w1_inside_an_interval_is_not_missed():
    """Coarse dt = 0.1 s, constant 0.4 N m: without friction stops (design model) w1 is positive at
    t = 0.1 and 0.2 s but dips below 0 in between; the simulator must stop disk 1 inside that
    interval (w1 = 0 on the fine grid) and then match the reference."""
    u, dt = np.full(4, 0.4), 0.1
    plant = Plant(**{**TABLE1.as_dict(), "beta": 0.0})
    Ad, Bd = zoh(*design_matrices(plant), dt)
    x1 = Bd * (0.4 - plant.fc)
    x2 = Ad @ x1 + Bd * (0.4 - plant.fc)
    assert x1[2] > 1 and x2[2] > 1
    fine = simulate(plant, u, dt, 0.0, substeps=100)
    assert (fine.w1.iloc[1:100] > 0).all() and fine.w1.iloc[100:200].min() == 0.0
    df = simulate(plant, u, dt, 0.5)
    assert np.max(np.abs(states(df) - reference(plant, u, dt, 0.5))) < REF_TOL


@pytest.mark.parametrize("sig", [0.0, 0.3, 30.0, 100.0])  # undamped, under-, critically (D = 0), overdamped
def test_oscillator_closed_forms(sig):
    """For y'' + 2 sig y' + om2 y = 0 (om2 = 900 1/s^2): the closed-form integral of y'^2 over [0, t]
    equals quadrature of the matrix-exponential solution, and the first zero of
    z(t) = exp(-sig t) (z0 C(t) + P S(t)) is a sign change of z with none before it."""
    om2, y0, v0 = 900.0, 0.3, -100.0  # y crosses 0 in every regime
    D = om2 - sig**2
    one = np.ones(1)
    fields = dict.fromkeys(_Piece._fields, 0 * one)
    fields.update(y0=y0 * one, v0=v0 * one, sig=sig * one, om2=om2 * one, D=D * one, w=math.sqrt(abs(D)) * one)
    piece = _Piece(**fields)
    # reference: the ODE with the running integral of y'^2 as a third state
    ref = solve_ivp(
        lambda _, z: [z[1], -om2 * z[0] - 2 * sig * z[1], z[1] ** 2],
        (0, 0.5), [y0, v0, 0.0], method="DOP853", rtol=1e-13, atol=1e-16, dense_output=True,
    ).sol  # fmt: skip
    for t in (1e-6, 0.004, 0.05, 0.3):
        assert _damping_integral(piece, np.array([t]))[0] == pytest.approx(ref(t)[2], rel=1e-10, abs=1e-16)
    z = lambda s: ref(s)[0]  # noqa: E731  (y itself: z0 = y0, P = v0 + sig y0)
    t1 = _first_zero(np.array([y0]), np.array([v0 + sig * y0]), np.array([D]), np.array([math.sqrt(abs(D))]))[0]
    grid = np.linspace(0, 0.5, 2001)
    sign_changes = grid[1:][np.diff(np.sign(z(grid))) != 0]
    assert abs(z(t1)) < 1e-12 and sign_changes[0] - 0.5 / 2000 < t1 <= sign_changes[0]


# --------------------------------------------------------------------------- API consistency


def test_batch_equals_single():
    """Perturbed plants with their own ripple: simulate_batch rows equal simulate exactly."""
    rng = np.random.default_rng(7)
    plants = [Plant(**{name: v * rng.uniform(0.95, 1.05) for name, v in TABLE1.as_dict().items()}) for _ in range(6)]
    plants = [Plant(**{**p.as_dict(), "fs": max(p.fs, p.fc)}) for p in plants]
    ripples = rng.uniform(0.85, 1.15, (6, 10))
    out = simulate_batch(plants, pulse_profile(), DT, 1.0, ripples=ripples)
    assert out["th1"].shape == (6, 120 + 200 + 1) and out["t"].shape == (321,)
    for i, p in enumerate(plants):
        df = simulate(p, pulse_profile(), DT, 1.0, ripple=ripples[i])
        for name in COLUMNS[1:]:
            np.testing.assert_array_equal(out[name][i], df[name].to_numpy(), err_msg=name)
    cols = {name: np.array([getattr(p, name) for p in plants]) for name in TABLE1.as_dict()}
    out2 = simulate_batch(cols, pulse_profile(), DT, 1.0, ripples=ripples)
    np.testing.assert_array_equal(out2["th1"], out["th1"])


def test_without_energy_the_states_are_the_same_bit_for_bit():
    """energy=False (a fit's evaluations): the same th1, th2, w1, w2, mode, f, spring, and no E or W_*."""
    ripples = np.random.default_rng(3).uniform(0.85, 1.15, (2, 10))
    full = simulate_batch([TABLE1, TABLE1], pulse_profile(), DT, 0.5, ripples=ripples)
    lean = simulate_batch([TABLE1, TABLE1], pulse_profile(), DT, 0.5, ripples=ripples, energy=False)
    assert set(full) - set(lean) == {"E", "W_in", "W_friction", "W_damping"}
    for name in lean:
        np.testing.assert_array_equal(lean[name], full[name], err_msg=name)
    with pytest.raises(Rest2restError, match="^energy: expected True or False"):
        simulate_batch([TABLE1], pulse_profile(), DT, 0.5, energy=0)


def test_hold_intervals_set_the_true_sample_clock():
    """Intervals all dt reproduce the nominal clock exactly; a uniformly stretched clock equals the
    nominal simulation at the stretched period; uneven intervals give t_true as their running sum."""
    u, ripple = pulse_profile(), np.array([1.0, 1.1, 0.9])
    n = len(u) + 100
    ref = simulate_batch([TABLE1], u, DT, 0.5, ripples=ripple)
    same = simulate_batch([TABLE1], u, DT, 0.5, ripples=ripple, intervals=np.full((1, n), DT))
    np.testing.assert_array_equal(same["th1"], ref["th1"])
    slow = simulate_batch([TABLE1], u, DT, 0.5, ripples=ripple, intervals=np.full((1, n), 1.01 * DT))
    stretched = simulate(TABLE1, u, 1.01 * DT, 0.5 * 1.01, ripple=ripple)
    assert np.max(np.abs(slow["th1"][0] - stretched["th1"].to_numpy())) < 1e-12
    uneven = np.random.default_rng(3).uniform(0.9, 1.1, (2, n)) * DT
    out = simulate_batch([TABLE1, TABLE1], u, DT, 0.5, intervals=uneven, substeps=2)
    np.testing.assert_allclose(out["t_true"][:, ::2][:, 1:], np.cumsum(uneven, axis=1), rtol=1e-13)
    with pytest.raises(Rest2restError, match="intervals"):
        simulate_batch([TABLE1], u, DT, 0.5, intervals=np.full((1, n - 1), DT))
    with pytest.raises(Rest2restError, match="intervals"):
        simulate_batch([TABLE1], u, DT, 0.5, intervals=np.zeros((1, n)))


def test_substeps_refine_the_same_trajectory():
    ripple = np.array([1.0, 1.1, 0.9])
    coarse = simulate(TABLE1, pulse_profile(), DT, 0.5, ripple=ripple)
    fine = simulate(TABLE1, pulse_profile(), DT, 0.5, ripple=ripple, substeps=5)
    assert len(fine) == 5 * (len(coarse) - 1) + 1
    np.testing.assert_allclose(fine.t.to_numpy()[::5], coarse.t.to_numpy(), rtol=0, atol=0)
    assert np.max(np.abs(states(fine)[::5] - states(coarse))) < 1e-10


def test_output_columns_and_settle_length():
    df = simulate(TABLE1, pulse_profile()[:10], DT, 0.0123)
    assert tuple(df.columns) == COLUMNS
    assert len(df) == 10 + 3 + 1 and df["mode"].dtype == np.int8
    np.testing.assert_allclose(df.spring, TABLE1.k * (df.th1 - df.th2), rtol=0, atol=0)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"u": [0.3, float("nan")]}, "u"),
        ({"u": [0.3, float("inf")]}, "u"),
        ({"u": [[0.3]]}, "u"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.005}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"settle": -1.0}, "settle"),
        ({"ripple": [1.0, 0.0]}, "ripple"),
        ({"ripple": [1.0, -0.5]}, "ripple"),
        ({"ripple": [[1.0, 1.0]]}, "ripple"),
        ({"ripple": []}, "ripple"),
        ({"x0": [0.0, 0.0]}, "x0"),
        ({"substeps": 0}, "substeps"),
    ],
)
def test_bad_input_raises(kwargs, word):
    args = {"u": [0.3, 0.3], "dt": DT, "settle": 0.1, **kwargs}
    with pytest.raises(Rest2restError, match=rf"^{word}\b"):
        simulate(TABLE1, args.pop("u"), args.pop("dt"), args.pop("settle"), **args)


def test_bad_batch_input_raises():
    with pytest.raises(Rest2restError, match="ripple"):
        simulate_batch([TABLE1, TABLE1], [0.3], DT, 0.1, ripples=np.ones((3, 4)))
    with pytest.raises(Rest2restError, match="plants.fs"):
        cols = {**{k: np.full(2, v) for k, v in TABLE1.as_dict().items()}, "fs": np.array([0.25, 0.1])}
        simulate_batch(cols, [0.3], DT, 0.1)
    with pytest.raises(Rest2restError, match="plants"):
        simulate_batch([], [0.3], DT, 0.1)
