"""The baselines (rest2rest.design.shaping): textbook input shapers, the rigid-body pulse, and
their design artefacts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rest2rest.design.lp import baseline_min_w1, design, design_table
from rest2rest.design.shaping import rigid_motion, sampled_input, shaped_design, shaper
from rest2rest.design.spec import BASELINES, DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1
from rest2rest.simulation import simulate

PLANT = replace(TABLE1, beta=0.0)
OMEGA = math.sqrt(PLANT.k * (1 / PLANT.J1 + 1 / PLANT.J2))


def test_undamped_shapers_have_the_textbook_impulses():
    a, t = shaper("zv", PLANT)
    np.testing.assert_allclose(a, [0.5, 0.5])
    np.testing.assert_allclose(t, [0.0, math.pi / OMEGA])
    a, t = shaper("zvd", PLANT)
    np.testing.assert_allclose(a, [0.25, 0.5, 0.25])
    np.testing.assert_allclose(t, [0.0, math.pi / OMEGA, 2 * math.pi / OMEGA])
    a, t = shaper("rigid", PLANT)
    assert a.tolist() == [1.0] and t.tolist() == [0.0]


@pytest.mark.parametrize("beta", [0.001, 0.02])
def test_damped_shapers_cancel_the_mode_and_zvd_its_frequency_derivative(beta):
    """Residual vibration of the damped mode after the impulses: |sum A_i exp(-s t_i)| = 0 at the
    mode's pole s = -zeta omega + i omega_d (ZV and ZVD), and its derivative in s too (ZVD)."""
    plant = replace(PLANT, beta=beta)
    mu = 1 / plant.J1 + 1 / plant.J2
    omega = math.sqrt(plant.k * mu)
    zeta = beta * mu / (2 * omega)
    s = complex(-zeta * omega, omega * math.sqrt(1 - zeta**2))
    for variant in ("zv", "zvd"):
        a, t = shaper(variant, plant)
        assert a.sum() == pytest.approx(1.0) and np.all(a > 0)
        assert abs(np.sum(a * np.exp(-s * t))) < 1e-12
    a, t = shaper("zvd", plant)
    assert abs(np.sum(a * t * np.exp(-s * t))) < 1e-12


def test_the_sampled_input_keeps_the_impulse_and_stays_within_umax():
    a, t = shaper("zv", PLANT)
    u = sampled_input(a, t, 0.1234, 0.6, 0.005, 200)
    assert u.sum() * 0.005 == pytest.approx(0.6 * 0.1234)
    assert u.min() >= 0.0 and u.max() <= 0.6 + 1e-12


def test_the_rigid_body_under_a_whole_sample_pulse_stops_where_the_closed_form_says():
    """Umax over tau = n dt from rest, then friction: x = (Umax - fc) Umax tau^2 / (2 fc Jt),
    at rest at t = Umax tau / fc."""
    n, dt, umax = 20, 0.005, 0.6
    x, rest = rigid_motion(np.r_[np.full(n, umax), np.zeros(200)], PLANT, dt)
    tau, Jt = n * dt, PLANT.J1 + PLANT.J2
    assert x == pytest.approx((umax - PLANT.fc) * umax * tau**2 / (2 * PLANT.fc * Jt), rel=1e-12)
    assert rest == pytest.approx(umax * tau / PLANT.fc, rel=1e-12)
    assert rigid_motion(np.full(10, 0.9 * PLANT.fs), PLANT, dt) == (0.0, 0.0)  # below breakaway: no motion


def test_a_torque_exactly_at_fs_does_not_break_the_body_away():
    """Breakaway needs u > fs, as in the simulator: u = fs holds the body at rest, just above it moves it."""
    dt = 0.005
    assert rigid_motion(np.full(10, PLANT.fs), PLANT, dt) == (0.0, 0.0)
    assert simulate(PLANT, np.full(10, PLANT.fs), dt, 0.0)["th1"].abs().max() == 0.0
    assert rigid_motion(np.full(10, PLANT.fs * (1 + 1e-9)), PLANT, dt)[0] > 0.0


def test_a_body_sliding_under_u_equal_to_fc_keeps_its_speed():
    """u = fc while it slides: no acceleration, x grows by v dt a sample; then the closed-form coast."""
    n, m, dt, umax = 20, 10, 0.005, 0.6
    Jt = PLANT.J1 + PLANT.J2
    v = (umax - PLANT.fc) / Jt * n * dt
    x, rest = rigid_motion(np.r_[np.full(n, umax), np.full(m, PLANT.fc)], PLANT, dt)
    assert x == pytest.approx(0.5 * v * n * dt + v * m * dt + v**2 * Jt / (2 * PLANT.fc), rel=1e-12)
    assert rest == pytest.approx((n + m) * dt + v * Jt / PLANT.fc, rel=1e-12)


def test_a_shaped_input_that_outlasts_the_rigid_body_motion_is_kept_whole():
    """A soft spring (k / 16) spreads ZVD's impulses beyond the rigid body's rest (its last impulse,
    Umax / 4, stays below fs): tf is the input's end and the design holds all of its impulse Umax tau."""
    plant = replace(PLANT, k=PLANT.k / 16)
    spec = DesignSpec(variant="zvd", dt=0.005, umax=0.6, xf=0.2)
    u, _, tau = shaped_design(plant, spec)
    _, rest = rigid_motion(u, plant, spec.dt)
    assert rest < (len(u) - 1) * spec.dt and u[-1] > 0.0
    assert u.sum() * spec.dt == pytest.approx(spec.umax * tau, rel=1e-12)


def test_a_baseline_ending_exactly_at_max_tf_is_made():
    """zvd takes 139 samples of 5 ms, 0.6950000000000001 s in floats: within max_tf = 0.695 s; a
    max_tf one sample shorter is refused."""
    spec = DesignSpec(variant="zvd", dt=0.005, umax=0.6, xf=1.0, max_tf=0.695)
    d = design(PLANT, spec)
    assert d.N == 139 and d.N * spec.dt > spec.max_tf
    with pytest.raises(Rest2restError, match=r"the zvd pulse takes tf = 0.695 s > design.max_tf = 0.69 s"):
        design(PLANT, replace(spec, max_tf=0.69))


def test_a_pulse_that_ends_while_the_body_moves_coasts_to_the_closed_form_stop():
    """Umax over the whole input and no trailing zeros: the coast after the input, v^2 Jt / (2 fc),
    is the same as with the zeros written out."""
    n, dt, umax = 20, 0.005, 0.6
    tau, Jt = n * dt, PLANT.J1 + PLANT.J2
    x, rest = rigid_motion(np.full(n, umax), PLANT, dt)
    assert x == pytest.approx((umax - PLANT.fc) * umax * tau**2 / (2 * PLANT.fc * Jt), rel=1e-12)
    assert rest == pytest.approx(umax * tau / PLANT.fc, rel=1e-12)
    assert (x, rest) == pytest.approx(rigid_motion(np.r_[np.full(n, umax), np.zeros(200)], PLANT, dt), rel=1e-12)


@pytest.mark.parametrize("variant", BASELINES)
def test_each_baseline_brings_the_rigid_body_to_rest_at_xf_and_a_stiff_plant_nearly_so(variant):
    spec = DesignSpec(variant=variant, dt=0.005, umax=0.6, xf=1.0)
    d = design(PLANT, spec)
    x, rest = rigid_motion(np.r_[d.u, np.zeros(400)], PLANT, spec.dt)
    assert x == pytest.approx(1.0, abs=1e-9)
    assert d.tf == pytest.approx(math.ceil(rest / spec.dt - 1e-9) * spec.dt)
    assert d.u.min() >= 0.0 and d.u.max() <= spec.umax + 1e-12
    stiff = replace(PLANT, k=1e4 * PLANT.k)  # nearly the rigid body: the flexibility no longer matters
    sim = simulate(stiff, d.u, spec.dt, 1.0)
    assert sim["th1"].iloc[-1] == pytest.approx(1.0, abs=5e-3)
    frame, meta = design_table(d)
    assert meta["variant"] == variant and meta["N"] == len(d.u) and meta["lp_solves"] == 0
    assert list(frame) == ["t", "u", "th1", "th2", "w1", "w2", "spring"]


def test_the_rigid_pulse_is_fast_and_rings_where_the_shaped_ones_do_not():
    """On the flexible plant: the rigid pulse beats the LP's tf but leaves disk 1 reversing; ZV and
    ZVD keep w1 >= 0 at the cost of time (ZVD slowest)."""
    spec = lambda v: DesignSpec(variant=v, dt=0.005, umax=0.6, xf=1.0)  # noqa: E731
    tf = {v: design(PLANT, spec(v)).tf for v in ("nonrobust", *BASELINES)}
    assert tf["rigid"] < tf["nonrobust"] < tf["zv"] < tf["zvd"]
    meta = {v: design_table(design(PLANT, spec(v)))[1] for v in BASELINES}
    assert meta["rigid"]["reverses_between_samples"]
    assert not meta["zv"]["reverses_between_samples"] and not meta["zvd"]["reverses_between_samples"]


@pytest.mark.parametrize("variant", BASELINES)
@pytest.mark.parametrize("umax", [0.6, 1.2])
def test_the_baselines_least_w1_is_the_dense_simulations(variant, umax):
    """baseline_min_w1 (closed form where disk 1 slides forward through a sample, the simulator per
    sample elsewhere) agrees with the exact simulation output 20 times per sample over the whole move:
    the same least w1 and time, and never above it (the closed form is the exact minimum)."""
    d = design(TABLE1, DesignSpec(variant=variant, dt=0.005, umax=umax, xf=1.0))
    w_min, t_min = baseline_min_w1(d.plant, d.u, d.states, d.spec.dt)
    sim = simulate(PLANT, d.u, d.spec.dt, 0.0, substeps=20)
    i = int(sim["w1"].to_numpy().argmin())
    assert w_min <= sim["w1"].iloc[i] + 1e-12
    assert w_min == pytest.approx(sim["w1"].iloc[i], abs=1e-9)
    assert t_min == pytest.approx(sim["t"].iloc[i], abs=1e-12)
