"""The sensitivity stage (rest2rest.robustness) against direct simulations and the design model's
own sensitivity."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from conftest import cli as _cli
from rest2rest.design.lp import design, design_table
from rest2rest.checks import MAX_PLANTS, Grid, Tolerance, check_box_points
from rest2rest.design.spec import DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1, design_matrices, scaled_plants, zoh
from rest2rest.robustness import _Design, box_outcome, curves, exact_draw, insensitivity, surface
from rest2rest.simulation import simulate

MODEL = replace(TABLE1, beta=0.0)
SETTLE = 1.0


@pytest.fixture(scope="module")
def designs() -> list[_Design]:
    out = []
    for variant in ("nonrobust", "robust"):
        frame, meta = design_table(design(MODEL, DesignSpec(variant=variant, dt=0.005, umax=0.6, xf=1.0)))
        out.append(_Design(name=variant, path=None, u=frame["u"][:-1], meta=meta))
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
    Ad, Bd = zoh(*design_matrices(MODEL, ("k",)), nonrobust.meta["dt"])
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


def test_a_point_exactly_at_a_tolerance_is_within_it():
    """|error| = position_pct and energy = the energy tolerance count as tolerable."""
    frame = pd.DataFrame({"design": "d", "parameter": "k", "rel_error": np.linspace(-0.2, 0.2, 5),
                          "th1_final_err_pct": [-5.0, 5.0, 0.0, 1.0, 5.5],
                          "residual_vibration_energy": [0.0, 0.0, 0.0, 1e-3, 0.0]})
    row = insensitivity(frame, Tolerance(position_pct=5.0, energy=1e-3)).iloc[0]
    assert (row["width_low"], row["width_high"]) == pytest.approx((-0.2, 0.1))
    assert row["low_at_edge"] and not row["high_at_edge"]


@pytest.mark.parametrize(("parameter", "e"), [("fc", 0.3), ("k", -0.3), ("k", 0.3), ("J2", -0.3)])
def test_stick_events_and_time_to_rest_are_the_stops_of_disk_1_in_a_direct_simulation(designs, parameter, e):
    """Sliding at sample i - 1 and stuck at sample i, for i = 1..N - 1: the stop at tf that ends
    every move is not an event (the robust design stops at N at J2 - 30 %, at N - 1 at k + 30 %).
    time_to_rest is the time of the last stop, where disk 1 stopped for good (sqrt(2 k E) <= fs)."""
    table = curves(MODEL, designs, Grid(parameters=(parameter,), span=0.3, points=3), SETTLE)
    scaled = {parameter: getattr(MODEL, parameter) * (1 + e)}
    if parameter == "fc":
        scaled["fs"] = MODEL.fs * (1 + e)
    plant = replace(MODEL, **scaled)
    for d in designs:
        sim = simulate(plant, d.u, d.meta["dt"], SETTLE)
        mode, N = sim["mode"].to_numpy(), d.meta["N"]
        stops = [i for i in range(1, mode.size) if mode[i - 1] != 0 and mode[i] == 0]
        row = table[(table["design"] == d.name) & np.isclose(table["rel_error"], e)].iloc[0]
        assert row["stick_events"] == sum(i < N for i in stops), (d.name, parameter, e)
        if mode[-1] == 0 and np.sqrt(2 * plant.k * sim["E"].iloc[-1]) <= plant.fs:
            assert row["time_to_rest"] == pytest.approx(sim["t"].iloc[stops[-1]], abs=1e-12)
        else:
            assert np.isnan(row["time_to_rest"])


def test_a_disk_that_stops_for_good_at_the_records_last_sample_is_at_rest(designs):
    """nonrobust at fc - 30 %: disk 1 stops for the last time at sample 160; a record that ends there
    has it at rest at t = 0.8 s (not NaN: being stuck at the last sample is what counts)."""
    d = designs[0]
    plant = replace(MODEL, fc=0.7 * MODEL.fc, fs=0.7 * MODEL.fs)
    mode = simulate(plant, d.u, d.meta["dt"], SETTLE)["mode"].to_numpy()
    last = max(i for i in range(1, mode.size) if mode[i - 1] != 0 and mode[i] == 0)
    assert last == 160
    settle = (last - d.meta["N"]) * d.meta["dt"]
    table = curves(MODEL, [d], Grid(parameters=("fc",), span=0.3, points=3), settle)
    row = table[np.isclose(table["rel_error"], -0.3)].iloc[0]
    assert row["time_to_rest"] == pytest.approx(last * d.meta["dt"], abs=1e-12)


def test_a_check_grid_of_exactly_max_plants_is_accepted():
    assert 1000**2 == MAX_PLANTS
    check_box_points(1000, {"k": 0.1, "fc": 0.05})
    with pytest.raises(Rest2restError, match="1001 points on each of the 2 boxed parameters make 1002001 plants"):
        check_box_points(1001, {"k": 0.1, "fc": 0.05})


def test_a_map_point_off_the_axes_is_a_direct_simulation_of_both_errors(designs):
    grid = Grid(parameters=("k", "fc"), span=0.1, points=3)
    d = designs[0]
    table = surface(MODEL, [d], grid, SETTLE)
    for ek, efc in ((0.1, -0.1), (-0.1, 0.1), (0.0, 0.1)):
        plant = replace(MODEL, k=MODEL.k * (1 + ek), fc=MODEL.fc * (1 + efc), fs=MODEL.fs * (1 + efc))
        row = table[np.isclose(table["rel_error_x"], ek) & np.isclose(table["rel_error_y"], efc)].iloc[0]
        direct = _direct(plant, d)
        assert row["th1_final_err_pct"] == pytest.approx(direct["th1_final_err_pct"], abs=1e-9), (ek, efc)
        assert row["residual_energy_tf"] == pytest.approx(direct["residual_energy_tf"], rel=1e-9)


def test_the_worst_over_a_box_is_the_worst_of_direct_simulations_of_its_corners(designs):
    """A box given k first: each parameter takes its own error (k +-10 %, fc +-5 %) at the 4 corners."""
    d = designs[0]
    got = box_outcome(MODEL, d.u, d.meta, {"k": 0.1, "fc": 0.05}, 2, SETTLE)
    worst = max(abs(_direct(replace(MODEL, k=MODEL.k * (1 + ek), fc=MODEL.fc * (1 + efc), fs=MODEL.fs * (1 + efc)),
                            d)["th1_final_err_pct"]) for ek in (-0.1, 0.1) for efc in (-0.05, 0.05))
    assert got["check_points"] == 4
    assert got["worst_th1_err_pct"] == pytest.approx(worst, rel=1e-9)


def test_a_corrected_trial_over_the_box_lands_where_its_last_move_stuck_and_closer_than_open_loop(designs):
    from rest2rest.encoder import COUNTS_PER_REV
    from rest2rest.trials.correction import Correction
    from rest2rest.trials.moves import first_move
    from rest2rest.trials.sim import corrected_batch

    d, box, corr = designs[0], {"k": 0.1, "fc": 0.05}, Correction(moves=1)
    open_loop = box_outcome(MODEL, d.u, d.meta, box, 2, SETTLE)
    corrected = box_outcome(MODEL, d.u, d.meta, box, 2, SETTLE, (MODEL, corr))
    plants = scaled_plants(MODEL, {"fc": 1.0 + np.repeat([-0.05, 0.05], 2), "k": 1.0 + np.tile([-0.1, 0.1], 2)})
    _, _, moves, _ = corrected_batch(exact_draw(plants), MODEL, first_move(d.u, d.meta, corr.aim), d.meta, SETTLE,
                                     COUNTS_PER_REV, corr)
    landed = max(abs(100 * (m[-1]["landing_true"] - d.meta["xf"]) / d.meta["xf"]) for m in moves)
    assert corrected["check_points"] == 4 and corrected["not_stopped"] == 0
    assert corrected["worst_th1_err_pct"] == pytest.approx(landed, abs=1e-9)  # disk 1 stays where it stuck
    assert corrected["worst_th1_err_pct"] < open_loop["worst_th1_err_pct"] / 5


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
    ({"parameters": ("k",), "points": 1}, "points: must be an odd integer in [3, 999]"),
    ({"parameters": ("k",), "points": 4}, "points: must be an odd integer in [3, 999]"),
    ({"parameters": ("k",), "points": 1001}, "a map has points^2 plants, at most 1e+06), got 1001"),
])
def test_a_bad_grid_is_refused(kwargs, message):
    with pytest.raises(Rest2restError, match=re.escape(message)):
        Grid(**kwargs)


def test_fs_scaled_below_fc_is_refused_not_clipped():
    with pytest.raises(Rest2restError, match=r"grid: at fs x 0.4 fs = 0.1 N m falls below fc"):
        scaled_plants(MODEL, {"fs": np.array([1.0, 0.4])})
    plants = scaled_plants(MODEL, {"fc": np.array([0.5, 1.5])})
    np.testing.assert_allclose(plants["fs"] / plants["fc"], MODEL.fs / MODEL.fc)


# --------------------------------------------------------------------------- the command


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    import yaml

    from rest2rest.cli import main

    root = tmp_path_factory.mktemp("sensitivity")
    plant, other = root / "plant.yaml", root / "other.yaml"
    plant.write_text(yaml.safe_dump(MODEL.as_dict()))
    other.write_text(yaml.safe_dump({**MODEL.as_dict(), "k": 1.7}))
    made = {}
    for name, source, variant, dt in (("nonrobust", plant, "nonrobust", 0.005), ("robust", plant, "robust", 0.005),
                                      ("coarse", plant, "robust", 0.01), ("other", other, "robust", 0.005)):
        made[name] = root / f"{name}.parquet"
        assert main(["design", "--plant", str(source), "--variant", variant, "--dt", str(dt), "--umax", "0.6",
                     "--xf", "1", "--out", str(made[name])]) == 0
    return root, plant, made


def test_the_command_writes_curves_insensitivity_and_a_map(files, capsys):
    from rest2rest import artefacts

    root, plant, made = files
    out, ins, surface_out = root / "curves.parquet", root / "ins.parquet", root / "map.parquet"
    designs = ("--designs", made["nonrobust"], made["robust"], "--span", "0.2", "--points", "5")
    code, err = _cli(capsys, "sensitivity", "--plant", plant, *designs, "--parameters", "k", "fc", "--out", out,
                     "--insensitivity", ins)
    assert code == 0, err
    code, err = _cli(capsys, "sensitivity", "--plant", plant, *designs, "--grid", "k", "fc", "--out", surface_out)
    assert code == 0, err
    curves_art, ins_art, map_art = (artefacts.read(p) for p in (out, ins, surface_out))
    assert (curves_art.kind, ins_art.kind, map_art.kind) == ("sensitivity_curves", "insensitivity", "sensitivity_map")
    assert len(curves_art.frame) == 2 * 2 * 5 and len(map_art.frame) == 2 * 25
    assert curves_art.meta["insensitivity"] == ins_art.frame.to_dict(orient="records")
    assert set(ins_art.frame["design"]) == {"nonrobust", "robust"}
    png, map_png = root / "curves.png", root / "map.png"
    for source, target in ((("--curves", out), png), (("--map", surface_out), map_png)):
        code, err = _cli(capsys, "plot-sensitivity", *source, "--out", target)
        assert code == 0, err
    assert png.read_bytes()[:4] == map_png.read_bytes()[:4] == b"\x89PNG"


def test_moves_zero_leaves_the_curves_byte_identical_and_a_corrected_stage_says_so(files, capsys):
    from rest2rest import artefacts

    root, plant, made = files
    args = ("sensitivity", "--plant", plant, "--designs", made["nonrobust"], "--parameters", "fc", "--span", "0.05",
            "--points", "3")
    paths = {name: root / f"moves_{name}.parquet" for name in ("none", "zero", "one")}
    for name, extra in (("none", ()), ("zero", ("--correction", "moves=0", "aim=0.9")), ("one", ("--correction", "moves=1"))):
        code, err = _cli(capsys, *args, *extra, "--out", paths[name])
        assert code == 0, err
    assert paths["none"].read_bytes() == paths["zero"].read_bytes()
    open_loop, corrected = (artefacts.read(paths[n]) for n in ("none", "one"))
    assert "correction" not in open_loop.meta and corrected.meta["correction"]["moves"] == 1
    assert corrected.provenance["config"]["sensitivity"]["correction"]["moves"] == 1
    worst = {n: a.frame["th1_final_err_pct"].abs().max() for n, a in (("none", open_loop), ("one", corrected))}
    assert worst["one"] < worst["none"] / 5


@pytest.mark.parametrize(("args", "message"), [
    (("--parameters", "k", "mass"), "parameters: expected names among"),
    (("--span", "0"), "span: must be a number in (0, 1)"),
    (("--span", "1"), "span: must be a number in (0, 1)"),
    (("--points", "2"), "points: must be an odd integer in [3, 999]"),
    (("--grid", "k", "k"), "named twice"),
    (("--grid", "k", "fc", "--insensitivity", "MAP"), "--insensitivity: the widths come from the curves"),
    (("--designs", "nonrobust", "coarse"), "designs: of different dt"),
    (("--designs", "nonrobust", "other"), "made on another plant"),
    (("--designs", "robust", "robust"), "designs: two of variant robust"),
    (("--settle", "0.1"), "settle: must be a number of seconds in"),
    (("--correction", "moves=-1"), "trials.correction.moves: must be an integer in [0, 5]"),
    (("--correction", "moves=1", "observe=0.01"), "trials.correction.observe: 0.01 s is shorter than"),
    (("--correction", "moves"), "--correction: expected KEY=VALUE"),
])
def test_bad_requests_end_in_one_line_and_no_artefact(files, capsys, args, message):
    root, plant, made = files
    out, surface_out = root / "bad.parquet", root / "bad_map.parquet"
    args = [str(surface_out) if a == "MAP" else made.get(a, a) for a in args]
    if "--designs" not in args:
        args = ["--designs", made["nonrobust"], *args]
    code, err = _cli(capsys, "sensitivity", "--plant", plant, "--points", "5", *args, "--out", out)
    assert code == 2
    assert err.count("\n") == 1 and message in err and err.startswith("rest2rest sensitivity: error:")
    assert not out.exists() and not surface_out.exists()


def test_a_corrected_pareto_measures_each_minimax_design_s_corrected_trial(files):
    from rest2rest import artefacts
    from rest2rest.design.minimax import Minimax
    from rest2rest.robustness import run_pareto
    from rest2rest.trials.correction import Correction

    root, plant, made = files
    spec = DesignSpec(variant="minimax", dt=0.005, umax=0.6, xf=1.0)
    mm = Minimax(box={"fc": 0.05, "k": 0.1}, scenarios="vertices")
    paths = {m: root / f"pareto_{m}.parquet" for m in (0, 1)}
    for moves, path in paths.items():
        run_pareto(plant, spec, mm, [1.1], 2, SETTLE, [made["nonrobust"]], path, Correction(moves=moves))
    open_loop, corrected = (artefacts.read(paths[m], "pareto") for m in (0, 1))
    assert "correction" not in open_loop.meta and corrected.provenance["config"]["pareto"]["correction"]["moves"] == 1
    pd.testing.assert_frame_equal(open_loop.frame.drop(columns=["worst_th1_err_pct", "worst_residual_energy"]),
                                  corrected.frame.drop(columns=["worst_th1_err_pct", "worst_residual_energy"]))
    ratio = corrected.frame["worst_th1_err_pct"] / open_loop.frame["worst_th1_err_pct"]
    assert (ratio < 0.2).all(), ratio  # the same designs, each corrected trial landing far closer
