"""The sensitivity stage (rest2rest.robustness) against direct simulations and the design model's
own sensitivity."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from rest2rest.design.lp import design, design_table
from rest2rest.design.spec import DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1, design_matrices, zoh
from rest2rest.robustness import Grid, Tolerance, _Design, curves, insensitivity, scaled_plants, surface
from rest2rest.simulation import simulate

MODEL = replace(TABLE1, beta=0.0)
SETTLE = 1.0


@pytest.fixture(scope="module")
def designs() -> list[_Design]:
    out = []
    for variant in ("nonrobust", "robust"):
        frame, meta = design_table(design(MODEL, DesignSpec(variant=variant, dt=0.005, umax=0.6, xf=1.0)))
        out.append(_Design(name=variant, path=None, u=frame["u"].to_numpy()[:-1], meta=meta))
    return out


def _direct(plant, d: _Design) -> dict:
    sim = simulate(plant, d.u, d.meta["dt"], SETTLE)
    return {"th1_final_err_pct": 100.0 * (sim["th1"].iloc[-1] - d.meta["xf"]) / d.meta["xf"],
            "residual_energy_tf": sim["E"].iloc[d.meta["N"]], "E_end": sim["E"].iloc[-1]}


def test_at_zero_error_each_design_lands_where_its_nominal_simulation_does(designs):
    table = curves(MODEL, designs, Grid(parameters=("k", "fc", "J1", "J2"), span=0.2, points=5), SETTLE)
    at_zero = table[table["rel_error"] == 0.0]
    assert len(at_zero) == 8
    for d in designs:
        direct = _direct(MODEL, d)
        rows = at_zero[at_zero["design"] == d.name]
        assert rows["th1_final_err_pct"].to_numpy() == pytest.approx(direct["th1_final_err_pct"], abs=1e-12)
        assert rows["residual_vibration_energy"].to_numpy() == pytest.approx(direct["E_end"], abs=1e-15)
        assert abs(direct["th1_final_err_pct"]) < 1e-9  # the exact simulator of the design's own plant: at xf


@pytest.mark.parametrize(("parameter", "e"), [("k", 0.1), ("fc", -0.2), ("J2", 0.05), ("J1", -0.1)])
def test_a_curve_point_is_a_direct_simulation_of_the_scaled_plant(designs, parameter, e):
    table = curves(MODEL, designs, Grid(parameters=(parameter,), span=0.2, points=9), SETTLE)
    scaled = {parameter: getattr(MODEL, parameter) * (1 + e)}
    if parameter == "fc":
        scaled["fs"] = MODEL.fs * (1 + e)  # fs/fc kept
    plant = replace(MODEL, **scaled)
    for d in designs:
        row = table[(table["design"] == d.name) & np.isclose(table["rel_error"], e)].iloc[0]
        direct = _direct(plant, d)
        assert row["th1_final_err_pct"] == pytest.approx(direct["th1_final_err_pct"], abs=1e-9)
        assert row["residual_energy_tf"] == pytest.approx(direct["residual_energy_tf"], rel=1e-9)


def test_robust_final_error_is_flat_in_k_where_the_nonrobust_follows_its_sensitivity(designs):
    """The nonrobust final-error slope in k at e = 0 is the design model's terminal sensitivity,
    100 k s1(tf) / xf (% per unit e, s1 = -(J2/J1) s2 from the augmented model); the robust design
    zeroes s1(tf), so its central difference at step h is second order: below h times the
    nonrobust slope for any third derivative of the same order as the slope."""
    h = 1e-3
    table = curves(MODEL, designs, Grid(parameters=("k",), span=h, points=3), SETTLE)
    slope = {}
    for name, g in table.groupby("design"):
        f = g.sort_values("rel_error")["th1_final_err_pct"].to_numpy()
        slope[name] = (f[2] - f[0]) / (2 * h)
    nonrobust = designs[0]
    Ad, Bd = zoh(*design_matrices(MODEL, robust=True), nonrobust.meta["dt"])
    x = np.zeros(6)
    for u in nonrobust.u:
        x = Ad @ x + Bd * (u - MODEL.fc)
    s1 = -MODEL.J2 / MODEL.J1 * x[2]
    assert slope["nonrobust"] == pytest.approx(100.0 * MODEL.k * s1 / nonrobust.meta["xf"], rel=1e-2)
    assert abs(slope["robust"]) < h * abs(slope["nonrobust"])


def test_friction_error_moves_the_final_position_more_than_stiffness_error(designs):
    """The finding of issue 11 (Table 1, beta 0): +-5 % fc moves disk 1 by more than +-10 % k."""
    table = curves(MODEL, designs, Grid(parameters=("k", "fc"), span=0.1, points=5), SETTLE)
    for name, g in table.groupby("design"):
        spread = g.groupby("parameter").apply(
            lambda x: x.loc[x["rel_error"].abs() <= 0.05 + 1e-12, "th1_final_err_pct"].abs().max(), include_groups=False)
        assert spread["fc"] > spread["k"], name


def test_insensitivity_is_the_run_of_tolerable_points_around_zero():
    e = np.linspace(-0.3, 0.3, 7)
    frame = pd.DataFrame({"design": "d", "parameter": "k", "rel_error": e,
                          "th1_final_err_pct": [9.0, 4.0, 1.0, 0.0, 2.0, 4.9, 1.0],
                          "residual_vibration_energy": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.nan]})
    row = insensitivity(frame, Tolerance(position_pct=5.0, energy=1e-3)).iloc[0]
    assert (row["width_low"], row["width_high"]) == pytest.approx((-0.2, 0.2))
    assert not row["low_at_edge"] and not row["high_at_edge"]  # the NaN energy at +0.3 (not stopped) fails
    frame["th1_final_err_pct"] = [6.0, 6.0, 6.0, 6.0, 0.0, 0.0, 0.0]
    row = insensitivity(frame, Tolerance()).iloc[0]
    assert np.isnan(row["width_low"]) and np.isnan(row["width_high"])


def test_a_map_holds_every_pair_of_errors_and_its_axes_agree_with_the_curves(designs):
    grid = Grid(parameters=("k", "fc"), span=0.1, points=3)
    table = surface(MODEL, designs[:1], grid, SETTLE)
    assert len(table) == 9
    line = curves(MODEL, designs[:1], grid, SETTLE)
    on_axis = table[table["rel_error_y"] == 0.0].sort_values("rel_error_x")["th1_final_err_pct"].to_numpy()
    along = line[line["parameter"] == "k"].sort_values("rel_error")["th1_final_err_pct"].to_numpy()
    np.testing.assert_allclose(on_axis, along, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"parameters": ("k", "mass")}, "parameters: expected names among"),
    ({"parameters": ("k", "k")}, "named twice"),
    ({"parameters": ("k",), "span": 0.0}, "span: must be a number in"),
    ({"parameters": ("k",), "span": 1.0}, "span: must be a number in"),
    ({"parameters": ("k",), "points": 1}, "points: must be an odd integer >= 3"),
    ({"parameters": ("k",), "points": 4}, "points: must be an odd integer >= 3"),
])
def test_a_bad_grid_is_refused(kwargs, message):
    with pytest.raises(Rest2restError, match=message):
        Grid(**kwargs)


def test_fs_scaled_below_fc_is_refused_not_clipped():
    with pytest.raises(Rest2restError, match=r"grid: at fs x 0.4 fs = 0.1 N m falls below fc"):
        scaled_plants(MODEL, {"fs": np.array([1.0, 0.4])})
    plants = scaled_plants(MODEL, {"fc": np.array([0.5, 1.5])})
    np.testing.assert_allclose(plants["fs"] / plants["fc"], MODEL.fs / MODEL.fc)
