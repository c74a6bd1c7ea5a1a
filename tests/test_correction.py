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


# --------------------------------------------------------------------------- the sim backend's corrected trial

from rest2rest import artefacts  # noqa: E402
from rest2rest.config import validate_config  # noqa: E402
from rest2rest.design.lp import design_table  # noqa: E402
from rest2rest.encoder import quantise  # noqa: E402
from rest2rest.plant import PARAMETERS  # noqa: E402
from rest2rest.simulation import simulate_batch  # noqa: E402
from rest2rest.trials.correction import Correction  # noqa: E402
from rest2rest.trials.moves import fit_ringing  # noqa: E402
from rest2rest.trials.sim import corrected_batch, run_trials  # noqa: E402
from rest2rest.trials.spread import Draw, Spread  # noqa: E402

DAMPED = replace(TABLE1, beta=1e-3)
ZERO = Spread(model_error={p: 0.0 for p in PARAMETERS}, friction_drift=0.0, ripple_amplitude=0.0,
              clock_scale=0.0, clock_jitter=0.0)
# fc and k errors of the true plants (fs scales with fc): inside the default minimax box
GRID = [(-0.04, -0.08), (-0.04, 0.08), (0.0, 0.0), (0.04, -0.08), (0.04, 0.08)]


def grid_draw(model: Plant, grid) -> Draw:
    n = len(grid)
    plants = {p: np.full(n, getattr(model, p)) for p in PARAMETERS}
    for i, (e_fc, e_k) in enumerate(grid):
        plants["fc"][i] *= 1 + e_fc
        plants["fs"][i] *= 1 + e_fc
        plants["k"][i] *= 1 + e_k
    return Draw(plants=plants, ripples=None, intervals=None, friction_factor=np.ones(n), ripple_phase=np.zeros(n),
                clock_scale=np.zeros(n))


@pytest.fixture(scope="module")
def corrected():
    """The nonrobust design on DAMPED, one correction, on the GRID plants (exact simulator, encoders)."""
    d = design(DAMPED, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0))
    _, meta = design_table(d)
    corr = Correction(moves=1)
    from rest2rest.trials.moves import first_move
    u0 = first_move(d.u, meta, corr.aim)
    out, draw_, moves, stopped = corrected_batch(grid_draw(DAMPED, GRID), DAMPED, u0, meta, 1.0, 8192, corr)
    return d, u0, out, draw_, moves, stopped


def test_per_trial_profiles_simulate_as_separate_runs():
    u = np.array([[0.4, 0.3, 0.0, 0.2], [0.3, 0.3, 0.3, 0.1]])
    both = simulate_batch([DAMPED, TABLE1], u, DT, 0.05)
    for i, plant in enumerate((DAMPED, TABLE1)):
        one = simulate(plant, u[i], DT, 0.05)
        np.testing.assert_array_equal(both["th1"][i], one["th1"].to_numpy())
        np.testing.assert_array_equal(both["w2"][i], one["w2"].to_numpy())


def test_ringing_fit_recovers_amplitude_phase_and_frequency_from_quantised_encoders():
    true = replace(DAMPED, k=DAMPED.k * 1.06)
    om, sig = math.sqrt(true.k / true.J2), true.beta / (2 * true.J2)
    t = 0.7 + np.arange(101) * DT  # the default 0.5 s window
    y = np.exp(-sig * (t - t[0])) * (0.03 * np.cos(om * (t - t[0])) - 0.02 * np.sin(om * (t - t[0])))
    th1 = np.full(t.size, 0.9 + 1e-4)
    r = fit_ringing(t, quantise(th1), quantise(th1 + y), DAMPED, True, 8192)
    assert r.omega == pytest.approx(om, rel=2e-3)  # k to 0.4 %
    assert (r.A, r.B) == pytest.approx((0.03, -0.02), abs=5e-4)
    assert r.th1 == pytest.approx(th1[0], abs=math.pi / 8192)  # within half a count
    y_pred, dy_pred = r.at(t[-1] + 0.05)  # predicted past the window, to the move's start
    tau = t[-1] + 0.05 - t[0]
    assert y_pred == pytest.approx(np.exp(-sig * tau) * (0.03 * np.cos(om * tau) - 0.02 * np.sin(om * tau)), abs=1e-3)


def test_fc_estimate_from_the_first_move_recovers_the_plant_fc(corrected):
    """The landing of the first move (aim 0.85) updates fc to within 1.5 % on every grid plant
    (k from disk 2's ringing, fs scaled), where the plants' fc differ from the model's by 4 %."""
    _, _, _, draw_, moves, _ = corrected
    for i, mv in enumerate(moves):
        if len(mv) > 1:
            assert mv[1]["fc"] == pytest.approx(draw_.plants["fc"][i], rel=0.015), (GRID[i], mv[1])
    assert sum(len(mv) > 1 for mv in moves) >= 4


def plain_fc_bisection(models, u, x0, read, landing):
    """estimate_fc's reference: FC_STEPS halvings, one exact simulation of every trial per halving."""
    from rest2rest.trials.moves import FC_RANGE, FC_STEPS
    fc = np.array([m.fc for m in models])
    lo, hi = np.full(len(models), FC_RANGE[0]), np.full(len(models), FC_RANGE[1])
    for _ in range(FC_STEPS):
        mid = 0.5 * (lo + hi)
        sim = simulate_batch([replace(m, fc=m.fc * f, fs=m.fs * f) for m, f in zip(models, mid)], u, DT, 0.0, x0=x0)
        short = sim["th1"][np.arange(len(models)), read] < landing
        hi, lo = np.where(short, mid, hi), np.where(short, lo, mid)
    return fc * 0.5 * (lo + hi)


@pytest.mark.parametrize("trials", [1, 3])
def test_the_fc_estimate_in_rounds_is_the_plain_bisection_bit_for_bit(trials):
    """A round simulates every midpoint its halvings could visit in one batch: the same fc to the
    last bit as 16 sequential halvings, for one trial (2 rounds) and, with a small row cap, for
    several (3 rounds), landings inside the range, at its ends and past them."""
    from rest2rest.trials import moves
    max_rows = moves.FC_ROWS if trials == 1 else 200
    rounds = moves.fc_rounds(trials, max_rows)
    assert sum(rounds) == moves.FC_STEPS and len(rounds) == (2 if trials == 1 else 3)
    d = design(DAMPED, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=0.2))
    u = np.pad(d.u, (0, 40))[None, :].repeat(trials, axis=0)
    models = [replace(DAMPED, k=DAMPED.k * (1 + 0.05 * i)) for i in range(trials)]
    x0, read = np.zeros((trials, 4)), np.full(trials, u.shape[1] - 1)
    landing = np.array([0.195, 0.5, -1.0][:trials]) if trials > 1 else np.array([0.19])
    got = moves.estimate_fc(models, u, x0, read, landing, DT, max_rows)
    want = plain_fc_bisection(models, u, x0, read, landing)
    np.testing.assert_array_equal(got, want)
    assert np.all((got > 0.5 * DAMPED.fc) & (got < 2 * DAMPED.fc))


def test_a_corrected_trial_lands_closer_than_the_same_trial_without_correction(corrected):
    d, _, out, draw_, moves, stopped = corrected
    open_loop = simulate_batch(draw_.plants, d.u, DT, 1.0)
    before = np.abs(open_loop["th1"][:, -1] - 1.0)
    after = np.abs(out["th1"][:, -1] - 1.0)
    assert np.all(after <= before + 1e-3)
    assert after.max() < 0.01 and before.max() > 0.05  # within 1 % of xf, against over 5 % open loop
    assert set(np.unique(out["move"])) == {0, 1}
    assert all(stopped)  # each trial says why it stopped correcting


def test_the_record_keeps_the_true_states_and_each_move_its_estimate(corrected):
    _, u0, out, _, moves, _ = corrected
    np.testing.assert_array_equal(out["th1_enc"], quantise(out["th1"]))
    for i, mv in enumerate(moves):
        assert mv[0]["N"] == len(u0) and mv[0]["target"] == pytest.approx(0.85)
        if len(mv) > 1:
            start = round(mv[1]["start"] / DT)
            assert out["move"][i, start - 1] == 0 and out["move"][i, start] == 1
            assert out["u"][i, start] >= DAMPED.fs  # the correction breaks disk 1 away at its start
            assert set(mv[1]) >= {"N", "start", "fc", "k", "start_state", "predicted_error", "landing"}


def test_a_landing_the_stop_rule_ends_pays_for_no_fc_estimate(monkeypatch):
    import rest2rest.trials.sim as sim
    d = design(DAMPED, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0))
    _, meta = design_table(d)
    corr = Correction(moves=2)
    from rest2rest.trials.moves import first_move
    estimated, real = [], sim.estimate_fc
    monkeypatch.setattr(sim, "estimate_fc", lambda models, *a: estimated.append(len(models)) or real(models, *a))
    _, _, moves, stopped = corrected_batch(grid_draw(DAMPED, GRID), DAMPED, first_move(d.u, meta, corr.aim), meta,
                                           1.0, 8192, corr)
    assert any(why.startswith(("within", "overshot")) for why in stopped)
    # an estimate for each correction made and each one the LP or the predicted error turned down
    turned_down = sum(why.startswith(("no correction move", "predicted error")) for why in stopped)
    assert sum(estimated) == sum(len(mv) - 1 for mv in moves) + turned_down


def test_the_rig_asks_the_stop_rule_before_it_pays_for_an_fc_estimate(monkeypatch):
    """Encoder 1 stuck one count short of xf, disk 2 still: the step ends the corrections, and an
    fc estimate (made to fail here) is never started."""
    from rest2rest.encoder import rad_per_count
    from rest2rest.trials.rig import corrected
    from rest2rest.trials.rig.settings import RigSettings

    def no_estimate(*_):
        raise AssertionError("fc estimated")

    monkeypatch.setattr(corrected, "estimate_fc", no_estimate)
    s = RigSettings(port="fake://", between="none")
    meta = {"dt": DT, "xf": 1.0, "umax": 0.06}
    trial = corrected.CorrectedPlan(np.full(4, 0.06), meta, DAMPED, Correction(moves=1), 1.0, s).trial()
    stuck, near = 20, round(1.0 / rad_per_count(s.counts_per_rev)) - 1
    rows = [(j, 0 if j < stuck else near, 0 if j < stuck else near) for j in range(stuck + trial.n_obs + 1)]
    move, why = trial._solve(rows, 0, stuck, DAMPED, np.zeros(4), np.full(4, 0.06))
    assert move is None and why.startswith("within 1 encoder count(s) of the target")


def test_moves_zero_is_the_open_loop_batch_byte_for_byte(tmp_path, plant_yaml):
    from rest2rest.design.lp import design as make
    profile = tmp_path / "design.parquet"
    frame, meta = design_table(make(TABLE1, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0)))
    artefacts.write(profile, "design", frame, meta, artefacts.provenance({}, {}))
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    run_trials(plant_yaml, profile, 1.0, Spread(), 3, 7, a)
    run_trials(plant_yaml, profile, 1.0, Spread(), 3, 7, b, Correction(moves=0, aim=0.5, observe=2.0))
    assert a.read_bytes() == b.read_bytes()
    art = artefacts.read(a, "trials")
    assert "move" not in art.frame and "correction" not in art.meta


@pytest.mark.parametrize("changes, message", [
    ({"moves": -1}, "trials.correction.moves: must be an integer in"),
    ({"moves": 10**6}, "trials.correction.moves: must be an integer in"),
    ({"aim": 0.0}, "trials.correction.aim: must be a fraction of xf in"),
    ({"aim": 1.2}, "trials.correction.aim"),
    ({"observe": 0.1}, "trials.correction.observe: 0.1 s is shorter than"),
    ({"estimator": "k"}, "trials.correction.estimator: must be one of"),
    ({"variant": "minimax"}, "trials.correction.variant"),
    ({"tf_factor": 0.9}, "trials.correction.tf_factor"),
    ({"stop": {"counts": 0, "fc_tolerance": 0.01}}, "trials.correction.stop.counts"),
    ({"wait": 0}, "trials.correction.wait: must be a number in (0, 10], got 0"),
    ({"wait": 11.0}, "trials.correction.wait: must be a number in"),
    ({"wait": "5 s"}, "trials.correction.wait: '5 s' is not of type 'number'"),
])
def test_bad_correction_config_is_one_line_at_load(changes, message):
    import yaml
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((root / "config/config.yaml").read_text())
    config["trials"]["correction"].update(changes)
    with pytest.raises(Rest2restError) as info:
        validate_config(config, root / "workflow/schemas/config.schema.yaml")
    assert message in str(info.value) and "\n" not in str(info.value)


def test_corrections_grid_and_figure_through_the_cli(tmp_path, plant_yaml):
    from rest2rest.cli import main
    design_path, out, fig = tmp_path / "d.parquet", tmp_path / "c.parquet", tmp_path / "c.png"
    assert main(["design", "--plant", str(plant_yaml), "--variant", "nonrobust", "--dt", str(DT), "--umax", "0.6",
                 "--xf", "1", "--out", str(design_path)]) == 0
    assert main(["corrections", "--plant", str(plant_yaml), "--design", str(design_path), "--points", "2",
                 "--correction", "moves=1", "--out", str(out)]) == 0
    art = artefacts.read(out, "corrections")
    f = art.frame
    assert sorted(f["corrections"].unique()) == [0, 1] and len(f) == 8
    open_loop, corrected = (f[f["corrections"] == m]["th1_err_pct"].abs().max() for m in (0, 1))
    assert corrected < 1.0 < open_loop  # within 1 % of xf where open loop is not
    Jt = TABLE1.J1 + TABLE1.J2
    assert art.meta["floor_pct"] == pytest.approx(100 * art.meta["tf"] ** 2 * 0.05 * TABLE1.fc / (2 * Jt))
    assert main(["plot-corrections", "--corrections", str(out), "--out", str(fig)]) == 0
    assert fig.stat().st_size > 10_000
    assert main(["corrections", "--plant", str(plant_yaml), "--design", str(design_path), "--correction", "moves=0",
                 "--out", str(tmp_path / "x.parquet")]) == 2
    assert not (tmp_path / "x.parquet").exists()


def test_a_damped_correction_ends_at_rest_on_the_damped_plant_and_checks_w1_on_it():
    start = (0.9, 0.93, 0.2)
    d = design(DAMPED, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0, start=start, damped=True))
    sim = simulate(DAMPED, d.u, DT, 0.0, x0=[start[0], start[1], 0.0, start[2]])
    assert abs(sim["th1"].iloc[-1] - 1.0) < 1e-9 and abs(sim["w2"].iloc[-1]) < 1e-9
    # the least w1 between samples, on the damped model, away from the move's two ends (w1 = 0 there)
    fine = simulate(DAMPED, d.u, DT, 0.0, x0=[start[0], start[1], 0.0, start[2]], substeps=50)
    inner = fine[(fine["t"] >= DT) & (fine["t"] <= d.tf - DT)]
    assert d.validation()["min_w1_between"] == pytest.approx(inner["w1"].min(), abs=1e-4)
    with pytest.raises(Rest2restError, match="design.damped"):
        design(DAMPED, DesignSpec(variant="robust", dt=DT, umax=UMAX, xf=1.0, start=start, damped=True))


def test_a_corrected_batch_reruns_byte_for_byte_and_carries_its_moves(tmp_path, plant_yaml):
    from rest2rest.design.lp import design as make
    profile = tmp_path / "design.parquet"
    frame, meta = design_table(make(TABLE1, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0)))
    artefacts.write(profile, "design", frame, meta, artefacts.provenance({}, {}))
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    for path in (a, b):
        run_trials(plant_yaml, profile, 1.0, Spread(), 2, 5, path, Correction(moves=1))
    assert a.read_bytes() == b.read_bytes()
    art = artefacts.read(a, "trials")
    assert art.meta["correction"]["moves"] == 1 and set(art.frame["move"].unique()) <= {0, 1}
    assert all(row["stopped"] and row["moves"][0]["N"] >= 1 for row in art.meta["trial_table"])


def test_auto_corrections_are_robust_only_where_the_ringing_could_not_tell_k():
    from rest2rest.trials.moves import correction_variant, k_told
    from rest2rest.trials.moves import Ringing
    count = 2 * math.pi / 8192
    small, large = (Ringing(0.0, a * count, 0.0, 11.8, 0.04, 0.9) for a in (2, 40))
    auto = Correction(moves=1, variant="auto")
    assert correction_variant(auto, k_told(small, "fc_k", 8192)) == "robust"
    assert correction_variant(auto, k_told(large, "fc_k", 8192)) == "nonrobust"
    assert correction_variant(auto, k_told(large, "fc", 8192)) == "robust"  # fc alone never updates k
    assert correction_variant(Correction(moves=1, variant="nonrobust"), False) == "nonrobust"


def test_a_batch_whose_trials_stop_two_moves_apart_runs_its_tail_on_the_drawn_clock(tmp_path, plant_yaml):
    """Seed 5, 6 trials, moves 2, the default spread (its sample clock drawn): one trial stops after
    its first move, another makes both corrections, so the motor-off tails start two segments apart
    and the later ones run past the drawn clock (once a ValueError in np.stack)."""
    from rest2rest.design.lp import design as make
    profile, out = tmp_path / "design.parquet", tmp_path / "trials.parquet"
    frame, meta = design_table(make(TABLE1, DesignSpec(variant="nonrobust", dt=DT, umax=UMAX, xf=1.0)))
    artefacts.write(profile, "design", frame, meta, artefacts.provenance({}, {}))
    run_trials(plant_yaml, profile, 1.0, Spread(), 6, 5, out, Correction(moves=2))
    art = artefacts.read(out, "trials")
    used = [len(row["moves"]) for row in art.meta["trial_table"]]
    assert min(used) == 1 and max(used) == 3
    for _, trial in art.frame.groupby("trial"):
        assert np.all(np.diff(trial["t_true"].to_numpy()) > 0)  # the drawn clock, then nominal dt: no gap
