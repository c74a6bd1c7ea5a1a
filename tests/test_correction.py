"""Tests of the trial with corrections: the correction LP from a stuck, ringing start
(DesignSpec.start), checked against the exact simulator from that state."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rest2rest.design.lp import (design, lower_bound_samples, rigid_body_min_time, rigid_body_min_time_from,
                                 sparse_feasible)
from rest2rest.design.spec import DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import Plant
from rest2rest.simulation import simulate

from conftest import TABLE1 as TABLE1_VALUES

TABLE1 = Plant(**TABLE1_VALUES)  # beta = 0: the design model's plant
DT, UMAX = 0.005, 0.6
# Disk 1 stuck short of the target, disk 2 ahead or behind and ringing (spring torque < fs).
STARTS = [(0.9, 0.93, 0.2), (0.9, 0.88, -0.3), (0.97, 0.97, 0.0)]


def correction_spec(start, variant="nonrobust", xf=1.0) -> DesignSpec:
    return DesignSpec(variant=variant, dt=DT, umax=UMAX, xf=xf, start=start)


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
@pytest.mark.parametrize("start", STARTS)
def test_correction_lp_ends_at_rest_at_the_target_in_the_exact_simulator(start, variant):
    d = design(TABLE1, correction_spec(start, variant))
    th1, th2, w2 = start
    sim = simulate(TABLE1, d.u, DT, 0.0, x0=[th1, th2, 0.0, w2])
    end = sim.iloc[-1]
    assert abs(end["th1"] - 1.0) < 1e-9 and abs(end["th2"] - 1.0) < 1e-9
    assert abs(end["w1"]) < 1e-9 and abs(end["w2"]) < 1e-9
    assert (sim["mode"].iloc[:-1] == 1).all()  # disk 1 broke away at once and slid forward throughout
    assert d.u[0] >= TABLE1.fs + 1e-3 + TABLE1.k * (th1 - th2) - 1e-9  # breakaway against the spring
    assert d.u.min() >= 0.0 and d.u.max() <= UMAX
    # minimal: one sample fewer is infeasible
    assert not sparse_feasible(TABLE1, correction_spec(start, variant), d.N - 1)


def test_a_ringing_start_changes_the_move_and_the_start_at_rest_is_the_paper_s_lp():
    rest = design(TABLE1, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=0.1))
    moved = design(TABLE1, correction_spec((0.0, 0.0, 0.0), xf=0.1))
    assert moved.N == rest.N and np.allclose(moved.u, rest.u, atol=1e-6)
    ringing = design(TABLE1, correction_spec((0.0, 0.03, 0.3), xf=0.1))
    assert not np.allclose(ringing.u[: rest.N], rest.u[: ringing.N], atol=1e-3)
    assert DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=0.1).settings() == \
        {k: v for k, v in correction_spec(None, xf=0.1).settings().items()}  # start None: not in the artefact


@pytest.mark.parametrize("start", STARTS)
def test_rigid_body_bound_from_a_start_is_a_lower_bound(start):
    spec = correction_spec(start)
    n = design(TABLE1, spec).N
    assert lower_bound_samples(TABLE1, spec) < n
    assert rigid_body_min_time_from(TABLE1, UMAX, 1.0, 0.0) == pytest.approx(rigid_body_min_time(TABLE1, UMAX, 1.0))


def test_a_start_whose_momentum_overshoots_has_no_design():
    Jt = TABLE1.J1 + TABLE1.J2
    # disk 2 moving forward so fast that coasting the rigid body at fc/Jt passes the target
    v = 3.0
    assert (TABLE1.J2 * v / Jt) ** 2 / (2 * TABLE1.fc / Jt) > 0.05
    assert math.isinf(rigid_body_min_time_from(TABLE1, UMAX, 0.05, TABLE1.J2 * v / Jt))
    with pytest.raises(Rest2restError, match="no feasible nonrobust design"):
        design(TABLE1, correction_spec((0.95, 0.95, v)))


@pytest.mark.parametrize("variant, start, message", [
    ("minimax", (0.9, 0.9, 0.0), "LP variant"),
    ("nonrobust", (0.9, 0.9), "th1_0, th2_0, w2_0"),
    ("nonrobust", (0.9, math.nan, 0.0), "finite"),
    ("nonrobust", (0.9, 1.2, 0.0), "disk 1 is not stuck"),
    ("nonrobust", (1.1, 1.1, 0.0), "not ahead"),
])
def test_bad_start_is_refused_naming_the_field(variant, start, message):
    with pytest.raises(Rest2restError, match=f"design.start: .*{message}"):
        design(TABLE1, correction_spec(start, variant))
