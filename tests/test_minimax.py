"""The minimax design (rest2rest.design.minimax): its scenarios, its LP against an own recursion of
every scenario, the worst case the simulator measures over the box, and bad requests."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from rest2rest.cli import main
from rest2rest.design import minimax as mx
from rest2rest.design.lp import _solve, design
from rest2rest.design.spec import DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1, design_matrices, zoh
from rest2rest.robustness import box_outcome
from rest2rest.simulation import simulate

SPEC = DesignSpec(variant="minimax", dt=0.005, umax=0.6, xf=1.0)


def test_scenarios_are_the_nominal_then_the_vertices_or_the_grid():
    vertices = mx.Minimax(box={"k": 0.1, "fc": 0.05}, scenarios="vertices").factors()
    assert vertices["fc"] == pytest.approx([1.0, 0.95, 0.95, 1.05, 1.05])  # names sorted: the last varies fastest
    assert vertices["k"] == pytest.approx([1.0, 0.9, 1.1, 0.9, 1.1])
    grid = mx.Minimax(box={"k": 0.1, "fc": 0.05, "J2": 0.02}, scenarios="grid", points=3).factors()
    assert len(grid["k"]) == 27 and (grid["k"][0], grid["fc"][0], grid["J2"][0]) == (1.0, 1.0, 1.0)
    assert len({(a, b, c) for a, b, c in zip(grid["k"], grid["fc"], grid["J2"])}) == 27
    plants = mx.scenario_plants(TABLE1, mx.Minimax(box={"fc": 0.05}, scenarios="vertices"))
    assert [p.fs / p.fc for p in plants] == pytest.approx([TABLE1.fs / TABLE1.fc] * 3)  # fs scales with fc


def test_the_sliding_model_with_damping_is_the_simulator_while_disk_1_slides():
    """A constant torque well above fs keeps disk 1 sliding: the exact ZOH of sliding_matrices
    (beta included) gives the simulator's states at the samples."""
    plant = replace(TABLE1, beta=0.01)
    A, B = mx.sliding_matrices(plant)
    np.testing.assert_array_equal(mx.sliding_matrices(replace(plant, beta=0.0))[0], design_matrices(plant)[0])
    dt, u = 0.005, np.full(30, 0.5)
    Ad, Bd = zoh(A, B, dt)
    x = np.zeros(4)
    sim = simulate(plant, u, dt, 0.0)
    assert (sim["mode"].iloc[1:-1] == 1).all()
    for j, uj in enumerate(u):
        x = Ad @ x + Bd * (uj - plant.fc)
        np.testing.assert_allclose(x, sim[["th1", "th2", "w1", "w2"]].iloc[j + 1], rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def made():
    mm = mx.Minimax()
    return mm, design(TABLE1, SPEC, mm)


def test_the_lp_bound_is_the_worst_weighted_terminal_error_of_its_scenarios(made):
    """Recompute every scenario's sliding model from u: the largest of |th - xf| and |w| / omega at
    N + 1 over the scenarios is the LP's t, and no scenario reverses at the samples."""
    mm, d = made
    worst = 0.0
    for plant in mx.scenario_plants(TABLE1, mm):
        Ad, Bd = zoh(*mx.sliding_matrices(plant), SPEC.dt)
        x, w1 = np.zeros(4), []
        for uj in d.u:
            x = Ad @ x + Bd * (uj - plant.fc)
            w1.append(x[2])
        err = np.abs(x - [SPEC.xf, SPEC.xf, 0.0, 0.0]) * [1, 1, 1 / TABLE1.omega, 1 / TABLE1.omega]
        worst = max(worst, err.max())
        assert min(w1[:-1]) >= SPEC.epsilon - 1e-7
    assert d.objective_value == pytest.approx(worst, rel=1e-5)
    assert d.u[0] >= max(p.fs for p in mx.scenario_plants(TABLE1, mm)) + SPEC.epsilon - 1e-9
    assert d.N == math.ceil(mm.tf_factor * d.extra["minimax"]["nonrobust_N"] - 1e-9)


def test_over_its_box_the_minimax_design_ends_closer_than_the_papers_designs(made):
    """The finding of issue 12, measured by the exact simulator on a 9 x 9 grid over the default box
    (k +-10 %, fc +-5 %, Table 1 with damping): the worst final error of disk 1."""
    mm, d = made
    worst = {"minimax": box_outcome(TABLE1, d.u, {"dt": SPEC.dt, "xf": SPEC.xf, "N": d.N}, mm.box, 9, 1.0)}
    for variant in ("nonrobust", "robust"):
        other = design(TABLE1, replace(SPEC, variant=variant))
        worst[variant] = box_outcome(TABLE1, other.u, {"dt": SPEC.dt, "xf": SPEC.xf, "N": other.N}, mm.box, 9, 1.0)
    errors = {v: w["worst_th1_err_pct"] for v, w in worst.items()}
    assert errors["minimax"] < min(errors["nonrobust"], errors["robust"]), errors


def test_an_infeasible_lp_names_the_constraint_family():
    calls = []

    def solve(lp):
        calls.append(lp.num_row_)
        return ("Infeasible", None) if len(calls) == 1 else ("Optimal", None)

    with pytest.raises(Rest2restError, match=r"minimax LP at N = 100 \(9 scenarios\) is infeasible: no reversal"):
        mx.minimax_design(TABLE1, SPEC, mx.Minimax(tf_factor=1.0), 100, solve)
    assert calls[1] < calls[0]  # the second LP: the no-reversal rows dropped
    status, _ = _solve(mx.minimax_lp(TABLE1, mx.scenario_plants(TABLE1, mx.Minimax()), SPEC, 120))
    assert status == "Optimal"


@pytest.mark.parametrize(("args", "message"), [
    (["--box", "mass=0.1"], "design.minimax.box: 'mass' is not one of k, fc, J1, J2"),
    (["--box", "k=0"], "design.minimax.box.k: must be a relative error in (0, 1)"),
    (["--box", "fc=1"], "design.minimax.box.fc: must be a relative error in (0, 1)"),
    (["--box", "k"], "--box: expected NAME=ERR"),
    (["--box", "k=0.1", "k=0.2"], "--box: k given twice"),
    (["--tf-factor", "0.9"], "design.minimax.tf_factor: must be a number in [1, 10]"),
    (["--scenario-points", "4"], "design.minimax.points: must be an odd integer >= 3"),
    (["--scenario-points", "11"], "11 points on each of the 2 boxed parameters make 121 scenarios, more than the 81"),
    (["--box", "fc=0.9", "--umax", "0.45"], "leaves no breakaway below umax"),
])
def test_bad_minimax_requests_end_in_one_line_and_no_artefact(tmp_path, capsys, args, message):
    plant = tmp_path / "plant.yaml"
    plant.write_text(yaml.safe_dump(TABLE1.as_dict()))
    out = tmp_path / "minimax.parquet"
    code = main(["design", "--plant", str(plant), "--variant", "minimax", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
                 *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not out.exists()


@pytest.mark.parametrize(("points", "message"), [
    (1, "--check-points: must be an integer >= 2, got 1"),
    (1001, "--check-points: 1001 points on each of the 2 boxed parameters make 1002001 plants per design, more than 1e+06"),
])
def test_a_pareto_check_grid_beyond_its_bound_is_one_line_before_any_design(tmp_path, capsys, points, message):
    plant = tmp_path / "plant.yaml"
    plant.write_text(yaml.safe_dump(TABLE1.as_dict()))
    out = tmp_path / "pareto.parquet"
    code = main(["pareto", "--plant", str(plant), "--dt", "0.005", "--umax", "0.6", "--xf", "1", "--factors", "1.0",
                 "--check-points", str(points), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_81_scenarios_are_one_lp_and_82_are_refused():
    """MAX_SCENARIOS is the largest count accepted: 3 points on 4 parameters and 9 on 2 make 81."""
    four = {"k": 0.1, "fc": 0.05, "J1": 0.02, "J2": 0.02}
    assert len(mx.Minimax(box=four, points=3).factors()["k"]) == mx.MAX_SCENARIOS == 81
    assert len(mx.Minimax(box={"k": 0.1, "fc": 0.05}, points=9).factors()["fc"]) == 81
    with pytest.raises(Rest2restError, match="make 625 scenarios, more than the 81"):
        mx.Minimax(box=four, points=5)


def test_u1_breaks_disk_1_away_in_the_scenario_of_largest_fs():
    """With fc boxed at +-30 % the input the LP wants starts below the largest scenario's fs (the
    nominal breakaway would give u(1) = 0.251 N m): u(1) >= max fs + eps, and the direct simulation
    of that scenario slides from the first sample."""
    mm = mx.Minimax(box={"fc": 0.3, "k": 0.1}, tf_factor=1.3)
    d = design(TABLE1, SPEC, mm)
    plants = mx.scenario_plants(TABLE1, mm)
    strongest = max(plants, key=lambda p: p.fs)
    assert strongest.fs == pytest.approx(1.3 * TABLE1.fs)
    assert d.u[0] >= strongest.fs + SPEC.epsilon - 1e-9
    assert simulate(strongest, d.u, SPEC.dt, 0.0)["mode"].iloc[1] == 1


def test_the_no_reversal_rows_bound_w1_at_samples_2_to_N_of_every_scenario(made):
    """The rows with lower bound eps dt are, scenario by scenario, w1(2..N) dt of the sliding model
    under the LP's own u (an own recursion), not the samples one later or earlier."""
    mm, d = made
    scenarios = mx.scenario_plants(TABLE1, mm)
    lp = mx.minimax_lp(TABLE1, scenarios, SPEC, d.N)
    status, h = _solve(lp)
    assert status == "Optimal"
    u = np.asarray(h.getSolution().col_value)[: d.N]
    expected = []
    for plant in scenarios:
        Ad, Bd = zoh(*mx.sliding_matrices(plant), SPEC.dt)
        x, w1 = np.zeros(4), []
        for uj in u:
            x = Ad @ x + Bd * (uj - plant.fc)
            w1.append(x[2])
        expected.append(np.array(w1[:-1]) * SPEC.dt)  # x(2..N); w1[-1] is x(N+1)
    lower, upper = np.asarray(lp.row_lower_), np.asarray(lp.row_upper_)
    reversal = (lower == SPEC.epsilon * SPEC.dt) & np.isinf(upper)
    assert reversal.sum() == len(scenarios) * (d.N - 1)
    np.testing.assert_allclose(np.asarray(h.getSolution().row_value)[reversal], np.concatenate(expected),
                               rtol=0, atol=1e-8)


def test_a_minimax_design_ending_exactly_at_max_tf_is_made():
    """tf_factor 1.2 of N_min = 115 is 138 samples of 5 ms, 0.6900000000000001 s in floats: within
    max_tf = 0.69 s (as the LP search's cap counts it); one sample more than max_tf allows is refused."""
    d = design(TABLE1, replace(SPEC, max_tf=0.69), mx.Minimax(tf_factor=1.2))
    assert d.N == 138 and d.N * SPEC.dt > 0.69
    with pytest.raises(Rest2restError, match=r"tf_factor: tf = 0.690 s exceeds design.max_tf = 0.685 s"):
        design(TABLE1, replace(SPEC, max_tf=0.685), mx.Minimax(tf_factor=1.2))
