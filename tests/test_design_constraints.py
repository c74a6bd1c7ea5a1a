"""Every LP design's stored states meet the constraints its own LP imposed, and its validation never
contradicts them (issue 19: the minimax artefact stored the beta-free model's states, which dipped
to w1 = -0.069 rad/s at a sample, beside "disk 1 reverses between samples: no")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from rest2rest.design import minimax as mx
from rest2rest.design.lp import Design, design, min_w1_between_samples, simulate_design_model
from rest2rest.design.spec import DesignSpec
from rest2rest.plant import TABLE1, design_matrices, zoh

# The identified plant of the shipped logs, to four digits: its beta is what moved w1 by 0.09 rad/s.
IDENTIFIED = replace(TABLE1, J1=0.002133, J2=0.011303, k=1.5816, fc=0.11771, fs=0.25103, beta=0.0011715)
DT = 0.005


def spec(variant: str) -> DesignSpec:
    return DesignSpec(variant=variant, dt=DT, umax=0.6, xf=1.0)


@pytest.fixture(scope="module", params=["nonrobust", "robust", "minimax"])
def made(request):
    return design(IDENTIFIED, spec(request.param))


def own_model(d: Design) -> tuple[np.ndarray, np.ndarray]:
    """The model the variant's LP constrains: the paper's design model (beta = 0, with the
    sensitivities for robust), or minimax's nominal sliding model with the plant's beta."""
    if d.spec.variant == "minimax":
        return zoh(*mx.sliding_matrices(d.plant), d.spec.dt)
    return zoh(*design_matrices(replace(d.plant, beta=0.0), d.spec.sensitive), d.spec.dt)


def test_every_lp_variant_stores_the_states_of_its_own_lp_and_they_meet_its_constraints(made):
    d, s = made, made.spec
    Ad, Bd = own_model(d)
    np.testing.assert_allclose(d.states, simulate_design_model(Ad, Bd, d.u, d.plant.fc), rtol=0, atol=1e-12)
    assert (d.u >= 0.0).all() and (d.u <= s.umax).all()
    fs = max(p.fs for p in mx.scenario_plants(d.plant, mx.Minimax())) if s.variant == "minimax" else d.plant.fs
    assert d.u[0] >= fs + s.epsilon - 1e-9  # the breakaway, in every scenario for minimax
    w1 = d.states[1:-1, d.states.shape[1] // 2]
    assert w1.min() >= s.epsilon - 1e-7  # no reversal while it slides: w1 >= eps at samples 1 .. N-1
    v = d.validation()
    assert v["min_w1_samples"] >= s.epsilon - 1e-7 and v["min_w1_between"] <= v["min_w1_samples"]


def test_a_minimax_design_whose_w1_dips_below_zero_reverses_whatever_its_final_w1():
    """Minimax imposes no terminal state, so its |w1(tf)| is no round-off to excuse a dip with: a
    push then a coast on its sliding model ends at w1(tf) = -1.3 rad/s and must read as reversing."""
    u = np.array([0.5] * 10 + [0.0] * 10)
    Ad, Bd = zoh(*mx.sliding_matrices(IDENTIFIED), DT)
    states = simulate_design_model(Ad, Bd, u, IDENTIFIED.fc)
    assert states[-1, 2] < -1.0 and states[1:-1, 2].min() < -0.5
    d = Design(spec=spec("minimax"), plant=IDENTIFIED, u=u, states=states, status="Optimal", objective_value=0.0,
               trail=(), lp_solves=1)
    v = d.validation()
    assert v["min_w1_samples"] < 0 and v["reverses_between_samples"] is True


def dense_w1(plant, u, states, dt, per_interval=4000):
    """w1 of the damped sliding model on a grid in each hold interval, from expm of [[A, B], [0, 0]] tau."""
    A, B = mx.sliding_matrices(plant)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B
    taus = np.linspace(0.0, dt, per_interval + 1)[1:-1]
    rows = np.array([expm(M * t)[2] for t in taus])
    w = states[:-1] @ rows[:, :4].T + np.outer(u - plant.fc, rows[:, 4])
    return np.arange(len(u))[:, None] * dt + taus[None, :], w


@pytest.mark.parametrize("beta", [0.001, 0.0011715, 0.01, 0.05])
def test_the_least_w1_between_samples_of_a_damped_mode_is_the_dense_minimum(beta):
    """u = [0.6, 0.4, 0.6] at dt = 50 ms rings disk 1 through a dip inside the third interval: the
    closed form with its Newton steps against a 4000-point grid per interval, from light damping
    (where the dip's depth already moves by 0.2 rad/s from the undamped one) to s dt = 0.69."""
    plant = replace(TABLE1, beta=beta)
    dt = 0.05
    u = np.array([0.6, 0.4, 0.6])
    Ad, Bd = zoh(*mx.sliding_matrices(plant), dt)
    states = simulate_design_model(Ad, Bd, u, plant.fc)
    w_min, t_min = min_w1_between_samples(plant, u, states, dt)
    t, w = dense_w1(plant, u, states, dt)
    t, w = t[1:].ravel()[:-1], w[1:].ravel()[:-1]  # w1 = 0 at both ends of the move, which the check leaves out
    i = int(np.argmin(w))
    assert w_min <= w[i] + 1e-12
    if beta <= 0.01:  # the dip is inside the interval: the closed form finds its bottom
        assert w_min == pytest.approx(w[i], abs=1e-7) and t_min == pytest.approx(t[i], abs=dt / 4000)
        assert 2 * dt < t_min < 3 * dt
    else:  # damped enough that w1 is least at a sample
        assert t_min == pytest.approx(2 * dt) and w_min == pytest.approx(states[2, 2], abs=1e-12)


def test_an_overdamped_spring_is_refused_by_the_check_it_cannot_make():
    plant = replace(IDENTIFIED, beta=1.0)
    u = np.full(5, 0.5)
    states = simulate_design_model(*zoh(*mx.sliding_matrices(plant), DT), u, plant.fc)
    with pytest.raises(Exception, match="leaves no flexible mode"):
        min_w1_between_samples(plant, u, states, DT)
