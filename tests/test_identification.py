"""Identification: log validation, counter unwrapping, accuracy on random truths, the artefact and the CLI."""

from pathlib import Path

import numpy as np
import pytest

from rest2rest import artefacts
from rest2rest.bench import identification as study
from rest2rest.identification import estimator, excitation
from rest2rest.identification import logs as log_io
from rest2rest.cli import main
from rest2rest.plant import TABLE1
from rest2rest.plant_io import load_plant
from rest2rest.errors import Rest2restError
from rest2rest.plant import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data/encoder_logs"
GOOD = "# a comment\ntime_s,torque_Nm,encoder1_counts,encoder2_counts\n0.000,0.4,10,20\n0.005,0.4,11,20\n0.010,0.4,13,21\n"


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def _log(tmp_path, text: str) -> Path:
    path = tmp_path / "log.csv"
    path.write_text(text)
    return path


def test_a_good_log_reads_as_angles_from_the_first_sample(tmp_path):
    log = log_io.read_log(_log(tmp_path, GOOD), 8192)
    assert log.dt == pytest.approx(0.005)
    np.testing.assert_allclose(log.th1, np.array([0, 1, 3]) * 2 * np.pi / 8192)
    np.testing.assert_allclose(log.u, 0.4)


@pytest.mark.parametrize("modulus", [2**16, 2**32])
def test_counter_wrap_is_unwrapped(modulus):
    counts = np.array([modulus - 2, modulus - 1, 0, 3, 1, modulus - 1]) % modulus
    np.testing.assert_array_equal(log_io.unwrap_counts(counts, 8192, "f", list(range(2, 8))), [0, 1, 2, 5, 3, 1])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("# only a comment\n", "empty file"),
        ("time_s,torque_Nm,encoder1_counts,encoder2_counts\n0,0,0,0\n", "empty file (fewer than 2 data rows)"),
        ("time_s,torque_Nm,encoder1_counts\n0,0,0\n", "line 1: missing column(s) encoder2_counts"),
        ("time_s,torque_Nm,encoder1_counts,encoder2_counts,volts\n0,0,0,0,1\n", "line 1: extra column(s) volts"),
        (GOOD.replace("0.005,0.4,11", "0.005,high,11"), "line 4: torque_Nm: expected a number, got 'high'"),
        (GOOD.replace("0.005,0.4,11", "0.005,nan,11"), "line 4: torque_Nm: not finite"),
        (GOOD.replace("0.005,0.4,11", "0.005,0.4,11.5"), "line 4: encoder1_counts: expected an integer count"),
        (GOOD.replace("0.005,0.4,11,20", "0.005,0.4,11"), "line 4: expected 4 values, found 3"),
        (GOOD.replace("0.010,", "0.004,"), "line 5: time_s not increasing"),
        (GOOD.replace("0.010,", "0.012,"), "must be uniform"),
        (GOOD.replace("0.010,0.4,13", "0.010,0.4,9000"), "line 5: impossible jump of 8989 counts"),
    ],
)
def test_bad_logs_are_one_line_errors_naming_file_and_line(tmp_path, text, message):
    path = _log(tmp_path, text)
    with pytest.raises(Rest2restError) as info:
        log_io.read_log(path, 8192)
    assert message in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)


def test_excite_writes_the_same_profiles_twice(tmp_path):
    assert run_cli("excite", "--out", tmp_path / "a") == 0 and run_cli("excite", "--out", tmp_path / "b") == 0
    names = sorted(p.name for p in (tmp_path / "a").glob("*.csv"))
    assert names == sorted(f"{n}.csv" for n in excitation.excitation_profiles())
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_shipped_logs_are_what_synth_logs_writes(tmp_path):
    assert run_cli("synth-logs", "--out", tmp_path, "--seed", 2010) == 0
    for path in sorted(SHIPPED.glob("*.csv")):
        assert (tmp_path / path.name).read_bytes() == path.read_bytes(), path.name
    assert sum(p.stat().st_size for p in SHIPPED.glob("*.csv")) < 300_000


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
def test_identification_meets_the_accuracy_targets_on_random_truths(seed):
    rng = np.random.default_rng(seed)
    truth = study.random_truth(rng)
    imp = excitation.Imperfections(offset=float(rng.uniform(-0.01, 0.01)))
    logs = [log_io.frame_log(n, f, imp.counts_per_rev) for n, f in excitation.synthetic_logs(truth, imp, seed).items()]
    result = estimator.identify(logs, imp.counts_per_rev)
    for name, target in study.TARGETS.items():
        true = getattr(truth, name)
        assert abs(result.estimate[name] / true - 1) < target / 100, (name, result.estimate[name], true)
        assert result.ci[name][0] < result.estimate[name] < result.ci[name][1]


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    out = tmp_path_factory.mktemp("identified") / "parameters.parquet"
    assert run_cli("identify", "--logs", SHIPPED, "--out", out) == 0
    return out


def test_identified_plant_artefact_feeds_design_and_names_its_logs(identified, tmp_path):
    art = artefacts.read(identified, "plant")
    assert list(art.frame["name"]) == list(PARAMETERS) and art.meta["source"] == "identified"
    assert set(art.provenance["inputs"]) == {f"log:{p.name}" for p in SHIPPED.glob("*.csv")}
    assert art.provenance["inputs"]["log:pulses_1.csv"] == artefacts.file_hash(SHIPPED / "pulses_1.csv")
    f = art.frame.set_index("name")
    assert (f["ci_low"] < f["estimate"]).all() and (f["estimate"] < f["ci_high"]).all()
    plant = load_plant(identified)
    for name, target in study.TARGETS.items():
        assert abs(getattr(plant, name) / getattr(TABLE1, name) - 1) < target / 100
    out = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", identified, "--variant", "nonrobust", "--dt", 0.005, "--umax", 0.6,
                   "--xf", 1, "--out", out) == 0
    assert artefacts.read(out).meta["plant"]["k"] == pytest.approx(plant.k)
    fig = tmp_path / "res.png"
    assert run_cli("plot-identification", "--plant", identified, "--logs", SHIPPED, "--out", fig) == 0
    assert fig.stat().st_size > 10_000


def _copy_logs(tmp_path, names) -> Path:
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in names:
        (logs / name).write_bytes((SHIPPED / name).read_bytes())
    return logs


def test_bad_identification_input_is_one_line_error_and_no_artefact(tmp_path, capsys):
    out = tmp_path / "p.parquet"
    pulses_only = _copy_logs(tmp_path, ["pulses_1.csv"])
    cases = [
        (["--logs", tmp_path / "none"], "none: no such file"),
        (["--logs", tmp_path], "no encoder logs"),
        (["--logs", pulses_only], "needs pulse logs and breakaway logs"),
        (["--logs", pulses_only, "--counts-per-rev", 0], "counts_per_rev: must be an integer >= 4"),
    ]
    (tmp_path / "bad").mkdir()
    bad = tmp_path / "bad" / "pulses_2.csv"
    bad.write_text((SHIPPED / "pulses_2.csv").read_text().replace("\n0.0100,", "\n0.0120,", 1))
    cases.append((["--logs", bad], "pulses_2.csv: line 6: time step"))
    for args, message in cases:
        assert run_cli("identify", *args, "--out", out) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert not out.exists()


def test_friction_trend_is_read_from_the_protocol_order_and_recovered():
    names = list(excitation.excitation_profiles())
    assert [excitation.session_index(n) for n in names] == list(range(7)) and excitation.session_index("my_run") is None
    d = -0.02 / 6  # the synthetic drift per log
    f = lambda n, x: x * np.exp(d * (excitation.session_index(n) - 3))  # noqa: E731
    pulses, breaks = names[4:], names[:4]
    fc, fs = np.array([f(n, 0.1) for n in pulses]), np.array([f(n, 0.25) for n in breaks])
    slope, var, mean = estimator.friction_trend(pulses, fc, np.ones(3, bool), breaks, fs)
    assert slope == pytest.approx(d) and var == pytest.approx(0, abs=1e-20) and mean == 3
    assert estimator.friction_trend(["my_run"], fc[:1], np.ones(1, bool), breaks, fs) == (0.0, 0.0, 0.0)


def test_a_count_beyond_any_counter_is_one_line(tmp_path):
    path = _log(tmp_path, GOOD.replace(",11,20", "," + "9" * 400 + ",20"))
    with pytest.raises(Rest2restError, match=r"line 4: encoder1_counts: 9{20}\.\.\. is beyond any hardware counter"):
        log_io.read_log(path, 8192)
