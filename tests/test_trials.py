"""The trial-spread model, the trials and simulation artefacts, and their CLI (the sim benchmark: test_bench.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.cli import main
from rest2rest.config import validate_config
from rest2rest.errors import Rest2restError
from rest2rest.plant import PARAMETERS, Plant
from rest2rest.plant_io import load_plant
from rest2rest.simulation import simulate
from rest2rest.encoder import quantise
from rest2rest.trials.batch import TRIAL_COLUMNS, read_profile, trial_table
from rest2rest.trials.sim import simulate_trials
from rest2rest.trials.spread import Spread, draw

from conftest import TABLE1

NOMINAL = Plant(**{**TABLE1, "beta": 1e-3})
ZERO = Spread(model_error={p: 0.0 for p in PARAMETERS}, friction_drift=0.0, ripple_amplitude=0.0,
              clock_scale=0.0, clock_jitter=0.0)
DT = 0.005
ROOT = Path(__file__).resolve().parents[1]


def check_config(config: dict) -> None:
    validate_config(config, ROOT / "workflow/schemas/config.schema.yaml")


def run_cli(*args) -> int:
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A Table-1 plant file (beta 1e-3) and the nonrobust design made from it."""
    root = tmp_path_factory.mktemp("trials")
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump(NOMINAL.as_dict()))
    design = root / "nonrobust.parquet"
    assert run_cli("design", "--plant", plant, "--variant", "nonrobust", "--dt", DT, "--umax", 0.6, "--xf", 1,
                   "--out", design) == 0
    return plant, design


# --------------------------------------------------------------------------- the spread model


def test_same_seed_same_draws_other_seed_other_draws():
    a, b, c = (draw(NOMINAL, Spread(), 30, seed, DT, 200) for seed in (4, 4, 5))
    for name in PARAMETERS:
        np.testing.assert_array_equal(a.plants[name], b.plants[name])
    np.testing.assert_array_equal(a.ripples, b.ripples)
    np.testing.assert_array_equal(a.intervals, b.intervals)
    assert not np.any(a.plants["k"] == c.plants["k"])


def test_model_error_std_matches_config():
    """20 000 draws: the sample std of each relative error is the configured std (clipping at
    3 sigma lowers it by 0.3 %; the sampling error of the std is 0.5 %), and the mean is 0."""
    spread = Spread(model_error={"J1": 0.01, "J2": 0.02, "k": 0.08, "fc": 0.03, "fs": 0.05, "beta": 0.3},
                    friction_drift=0.0)
    d = draw(NOMINAL, spread, 20_000, 1, DT, 10)
    for name, std in spread.model_error.items():
        rel = d.plants[name] / getattr(NOMINAL, name) - 1.0
        assert np.std(rel) == pytest.approx(std, rel=0.02), name
        assert abs(np.mean(rel)) < 4 * std / np.sqrt(rel.size), name
        assert np.max(np.abs(rel)) <= 3 * std * (1 + 1e-12), name


def test_friction_drift_is_linear_over_the_batch():
    spread = Spread(model_error={p: 0.0 for p in PARAMETERS}, friction_drift=-0.1)
    d = draw(NOMINAL, spread, 11, 0, DT, 10)
    np.testing.assert_allclose(d.plants["fc"] / NOMINAL.fc, 1.0 - 0.01 * np.arange(11), rtol=1e-14)
    np.testing.assert_allclose(d.plants["fs"] / NOMINAL.fs, 1.0 - 0.01 * np.arange(11), rtol=1e-14)
    np.testing.assert_array_equal(d.plants["k"], NOMINAL.k)


def test_static_friction_never_below_coulomb():
    plant = Plant(**{**TABLE1, "fs": TABLE1["fc"]})
    d = draw(plant, Spread(model_error={**ZERO.model_error, "fc": 0.1, "fs": 0.1}), 2000, 3, DT, 10)
    assert np.all(d.plants["fs"] >= d.plants["fc"]) and np.any(d.plants["fs"] == d.plants["fc"])


def test_ripple_is_a_once_per_revolution_cosine_with_mean_one():
    d = draw(NOMINAL, Spread(ripple_amplitude=0.2, ripple_sectors=8), 500, 2, DT, 10)
    assert d.ripples.shape == (500, 8)
    np.testing.assert_allclose(d.ripples.mean(axis=1), 1.0, atol=1e-15)
    centres = 2 * np.pi * (np.arange(8) + 0.5) / 8
    np.testing.assert_allclose(d.ripples, 1 + 0.2 * np.cos(d.ripple_phase[:, None] + centres), rtol=0, atol=0)
    assert d.ripple_phase.min() >= 0 and d.ripple_phase.max() < 2 * np.pi
    assert np.std(d.ripple_phase) == pytest.approx(2 * np.pi / np.sqrt(12), rel=0.1)  # uniform


def test_sample_clock_scale_and_jitter_are_applied():
    d = draw(NOMINAL, Spread(clock_scale=2e-3, clock_jitter=2e-4), 4000, 6, DT, 50)
    assert d.intervals.shape == (4000, 50)
    edges = np.cumsum(d.intervals, axis=1)
    latency = edges - DT * np.arange(1, 51) * (1 + d.clock_scale[:, None])
    assert np.std(latency) == pytest.approx(2e-4, rel=0.02)  # does not accumulate along the trial
    assert np.std(d.clock_scale) == pytest.approx(2e-3, rel=0.03)
    assert np.all(d.intervals > 0)


@pytest.mark.parametrize(("scale", "jitter"), [(2e-3, 0.0), (0.0, 2e-4), (0.0, 0.0)])
def test_either_clock_error_alone_is_applied_and_none_leaves_the_nominal_clock(scale, jitter):
    d = draw(NOMINAL, Spread(clock_scale=scale, clock_jitter=jitter), 2000, 6, DT, 50)
    if scale == jitter == 0.0:
        assert d.intervals is None  # the nominal tick grid t = j dt
        return
    latency = np.cumsum(d.intervals, axis=1) - DT * np.arange(1, 51) * (1 + d.clock_scale[:, None])
    assert np.std(d.clock_scale) == pytest.approx(scale, rel=0.05)
    assert np.std(latency) == pytest.approx(jitter, rel=0.05, abs=1e-15)


def test_quantisation_step_is_exactly_one_count():
    step = 2 * np.pi / 8192
    th = np.linspace(-7.0, 7.0, 100_001)
    q = quantise(th, 8192)
    counts = q / step
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
    assert np.max(np.abs(q - th)) <= step / 2 * (1 + 1e-12)
    assert np.unique(np.round(np.diff(np.unique(q)) / step)).tolist() == [1.0]


def test_zero_spread_reproduces_the_noiseless_simulation_exactly(files):
    u, meta = read_profile(files[1])
    out, d = simulate_trials(NOMINAL, u, DT, 0.5, ZERO, 3, 11)
    assert d.ripples is None and d.intervals is None
    ref = simulate(NOMINAL, u, DT, 0.5)
    for i in range(3):
        for name in ("th1", "th2", "w1", "w2", "E"):
            np.testing.assert_array_equal(out[name][i], ref[name].to_numpy())
        np.testing.assert_array_equal(out["th1_enc"][i], quantise(ref["th1"].to_numpy(), 8192))
    np.testing.assert_array_equal(out["t_true"][0], ref["t"].to_numpy())


def test_default_spread_keeps_the_designs_near_target(files):
    """25 default trials of the nonrobust design end within the paper's rough band (0.8 .. 1.25 rad)."""
    u, _ = read_profile(files[1])
    out, _ = simulate_trials(NOMINAL, u, DT, 1.0, Spread(), 25, 2010)
    final = out["th1_enc"][:, -1]
    assert 0.8 < final.min() < 0.98 and 1.02 < final.max() < 1.25


def test_spread_refuses_bad_magnitudes():
    with pytest.raises(Rest2restError, match="spread.model_error.k"):
        Spread(model_error={**ZERO.model_error, "k": 0.5})
    with pytest.raises(Rest2restError, match="spread.model_error: expected exactly"):
        Spread(model_error={"k": 0.1})
    with pytest.raises(Rest2restError, match="spread.ripple_sectors"):
        Spread(ripple_sectors=1)
    with pytest.raises(Rest2restError, match="spread.encoder_counts"):
        Spread(encoder_counts=0)
    with pytest.raises(Rest2restError, match="spread.clock_jitter"):
        Spread(clock_jitter=1e-3).check_timing(DT)
    with pytest.raises(Rest2restError, match="count"):
        draw(NOMINAL, Spread(), 0, 1, DT, 10)
    with pytest.raises(Rest2restError, match="seed"):
        draw(NOMINAL, Spread(), 3, -1, DT, 10)


def test_config_check_refuses_a_rig_link_too_slow_and_a_clock_too_coarse_for_dt():
    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())
    check_config(config)
    assert Spread.from_config(config["trials"]["spread"]) == Spread()  # config defaults = the package defaults
    rig = {**config["trials"], "backend": "rig"}
    with pytest.raises(Rest2restError, match=r"^config: trials.rig.torque: design.umax = 0.6 N m needs 16 A .* covers 0.1 .. 2.3 A"):
        check_config({**config, "trials": rig})  # the EPICS calibration (2.3 A) cannot give 0.6 N m
    fits = {**rig["rig"], "baud": 115200, "reply_latency": 1.0e-4, "torque": {**rig["rig"]["torque"], "kt": 0.3}}
    check_config({**config, "trials": {**rig, "rig": fits}})
    with pytest.raises(Rest2restError, match="^config: trials.rig.baud: a tick needs 7.04 ms on the controller link at 57600 baud"):
        check_config({**config, "trials": {**rig, "rig": {**fits, "baud": 57600}}})
    with pytest.raises(Rest2restError, match="^config: trials.spread.clock.jitter: "):
        check_config({**config, "design": {**config["design"], "dt": 1e-4}})


# --------------------------------------------------------------------------- artefacts and CLI


def test_trials_artefact_schema_and_identical_bytes(files, tmp_path):
    plant, design = files
    a, b, c = tmp_path / "a.parquet", tmp_path / "b.parquet", tmp_path / "c.parquet"
    for out, seed in ((a, 7), (b, 7), (c, 8)):
        assert run_cli("trials", "--backend", "sim", "--plant", plant, "--profile", design, "--count", 4,
                       "--seed", seed, "--settle", 0.5, "--out", out) == 0
    assert a.read_bytes() == b.read_bytes() and a.read_bytes() != c.read_bytes()
    art = artefacts.read(a, "trials")
    f, m = art.frame, art.meta
    assert tuple(f.columns) == TRIAL_COLUMNS
    n = m["N"] + 100 + 1
    assert m["samples_per_trial"] == n and len(f) == 4 * n
    assert f["trial"].tolist() == np.repeat(np.arange(4), n).tolist()
    assert f["mode"].dtype == np.int8 and f["trial"].dtype == np.int32
    assert (m["variant"], m["count"], m["seed"], m["dt"], m["settle"], m["backend"]) == ("nonrobust", 4, 7, DT, 0.5, "sim")
    assert m["spread"]["encoder_counts"] == 8192 and m["nominal_plant"]["k"] == NOMINAL.k
    assert art.provenance["inputs"] == {"plant": artefacts.file_hash(plant), "profile": artefacts.file_hash(design)}
    assert art.provenance["config"]["trials"]["seed"] == 7
    table = trial_table(art)
    assert table["trial"].tolist() == [0, 1, 2, 3] and set(PARAMETERS) <= set(table.columns)
    # each trial is its true plant simulated (with its ripple and clock), as the encoders see it
    u, _ = read_profile(design)
    out, d = simulate_trials(load_plant(plant), u, DT, 0.5, Spread(), 4, 7)
    np.testing.assert_array_equal(table["k"].to_numpy(), d.plants["k"])
    np.testing.assert_array_equal(f["th1_true"].to_numpy().reshape(4, n), out["th1"])
    step = 2 * np.pi / 8192
    assert np.max(np.abs(f["th1"] - f["th1_true"])) <= step / 2 * (1 + 1e-9)
    np.testing.assert_allclose(f["th2"] / step, np.round(f["th2"] / step), rtol=0, atol=1e-9)
    assert f["u"].iloc[: m["N"]].tolist() == u.tolist() and (f["u"].iloc[m["N"] : n] == 0).all()
    assert np.all(np.diff(f["t_true"].to_numpy().reshape(4, n), axis=1) > 0)


def test_simulate_writes_the_noiseless_simulation(files, tmp_path):
    plant, design = files
    out = tmp_path / "s.parquet"
    assert run_cli("simulate", "--plant", plant, "--profile", design, "--settle", 0.3, "--out", out) == 0
    art = artefacts.read(out, "simulation")
    u, meta = read_profile(design)
    ref = simulate(NOMINAL, u, DT, 0.3)
    np.testing.assert_array_equal(art.frame["th1"], ref["th1"])
    np.testing.assert_array_equal(art.frame["energy"], ref["E"])
    assert art.meta["settle"] == 0.3 and art.meta["N"] == meta["N"] and len(art.frame) == meta["N"] + 60 + 1


def _nan_design(design, tmp_path):
    art = artefacts.read(design, "design")
    frame = art.frame.copy()
    frame.loc[3, "u"] = np.nan
    path = tmp_path / "nan.parquet"
    artefacts.write(path, "design", frame, art.meta, art.provenance)
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"profile": "plant"}, "expected a 'design' artefact, found 'plant'"),
        ({"profile": "nan"}, "column 'u' has a non-finite value in row 3"),
        ({"settle": -1}, "settle: must be a number of seconds in [0, 60]"),
        ({"plant_text": "J1: 0\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\nbeta: 0\n"}, "plant.J1: must be > 0"),
        ({"plant_text": "J1: 0.002\nJ2: 0.01\nk: -1\nfc: 0.1\nfs: 0.2\nbeta: 0\n"}, "plant.k: must be > 0"),
        ({"plant_text": "J1: 0.002\nJ2: 0.01\nk: 1.5\nfc: 0.3\nfs: 0.2\nbeta: 0\n"}, "plant.fs"),
        ({"count": 0}, "count: must be an integer >= 1"),
        ({"seed": -3}, "seed: must be an integer >= 0"),
        ({"backend": "rig"}, "--seed: options of --backend sim only"),
        ({"extra": ["--model-error", "mass=0.1"]}, "--model-error: expected NAME=STD"),
        ({"extra": ["--model-error", "k=0.1", "k=0.2"]}, "--model-error: k given twice"),
        ({"extra": ["--ripple-amplitude", "0.9"]}, "spread.ripple_amplitude"),
        ({"extra": ["--clock-jitter", "0.001"]}, "spread.clock_jitter"),
    ],
)
def test_bad_trials_input_is_one_line_error_and_no_artefact(files, tmp_path, capsys, change, message):
    plant, design = files
    if "plant_text" in change:
        plant = tmp_path / "bad.yaml"
        plant.write_text(change["plant_text"])
    profile = {"plant": tmp_path / "p.parquet", "nan": None}.get(change.get("profile"), design)
    if change.get("profile") == "plant":
        assert run_cli("plant", *[x for p, v in TABLE1.items() for x in (f"--{p}", v)], "--out", profile) == 0
    if change.get("profile") == "nan":
        profile = _nan_design(design, tmp_path)
    out = tmp_path / "out.parquet"
    args = ["--plant", plant, "--profile", profile, "--settle", change.get("settle", 0.5), "--out", out]
    trials = ["trials", "--backend", change.get("backend", "sim"), *args, "--count", change.get("count", 2),
              "--seed", change.get("seed", 1), *change.get("extra", [])]
    commands = [trials] if {"count", "seed", "backend", "extra"} & set(change) else [trials, ["simulate", *args]]
    for command in commands:
        capsys.readouterr()
        assert run_cli(*command) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err, err
        assert not out.exists()


@pytest.mark.parametrize(("damage", "message"), [
    (lambda f, m: (f, {k: v for k, v in m.items() if k != "dt"}), "'design' metadata dt must be a finite number, got None"),
    (lambda f, m: (f, {**m, "dt": "x"}), "'design' metadata dt must be a finite number, got 'x'"),
    (lambda f, m: (f, {**m, "variant": "bogus"}), "design metadata variant 'bogus' is not one of nonrobust, robust"),
    (lambda f, m: (f, {**m, "xf": -1.0}), "design metadata xf = -1.0 rad is not a rotation > 0"),
    (lambda f, m: (f, {**m, "plant": {**m["plant"], "fs": 0.01}}), "design metadata plant: plant.fs"),
    (lambda f, m: (f.assign(u=f["u"].astype(str)), m), "column 'u' is not numeric"),
    (lambda f, m: (f.assign(u=f["u"] * 1e6), m), "column 'u' leaves [0, umax = 0.6] N m"),
    (lambda f, m: (f.iloc[:5], m), "does not match its 5 rows"),
])
def test_a_damaged_design_is_refused_in_one_line_by_every_reader(files, tmp_path, capsys, damage, message):
    """simulate, trials and plot-profiles read a design through trials.batch.read_design."""
    plant, design = files
    art = artefacts.read(design, "design")
    frame, meta = damage(art.frame, art.meta)
    bad = tmp_path / "bad.parquet"
    artefacts.write(bad, "design", frame, meta, art.provenance)
    out = tmp_path / "out.parquet"
    for command in (["simulate", "--plant", plant, "--profile", bad, "--settle", 0.5, "--out", out],
                    ["trials", "--backend", "sim", "--plant", plant, "--profile", bad, "--settle", 0.5, "--count", 2, "--seed", 1,
                     "--out", out],
                    ["plot-profiles", "--designs", bad, "--out", tmp_path / "out.png"]):
        capsys.readouterr()
        assert run_cli(*command) == 2, command[0]
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err, (command[0], err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.parquet"]


def test_config_check_refuses_a_settle_window_shorter_than_the_ringing_period():
    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())
    config["trials"]["settle"] = 0.4
    with pytest.raises(Rest2restError, match=r"trials.settle: 0.4 s is shorter than one ringing period .* 0.530 s"):
        check_config(config)
