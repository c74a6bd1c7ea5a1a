"""Identification: log validation, counter unwrapping, the artefact, the CLI, logs as a rig writes them
and the refusals (the accuracy studies over seeds: tests/test_identification_seeds.py)."""

import dataclasses
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from rest2rest import artefacts, report, simulation
from rest2rest.bench import identification as study
from rest2rest.identification import estimator, excitation, segments
from rest2rest.identification import logs as log_io
from rest2rest.cli import main
from rest2rest.plant import TABLE1
from rest2rest.plant_io import load_plant
from rest2rest.errors import Rest2restError
from rest2rest.plant import PARAMETERS
from rest2rest.simulation import simulate_batch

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


def test_a_byte_order_mark_is_read_past(tmp_path):
    plain, marked = _log(tmp_path, GOOD), tmp_path / "marked.csv"
    marked.write_text("\ufeff" + GOOD, encoding="utf-8")
    a, b = log_io.read_log(plain, 8192), log_io.read_log(marked, 8192)
    assert np.array_equal(a.th1, b.th1) and np.array_equal(a.u, b.u)


@pytest.mark.parametrize("modulus", [2**16, 2**32])
def test_counter_wrap_is_unwrapped(modulus):
    counts = np.array([modulus - 2, modulus - 1, 0, 3, 1, modulus - 1]) % modulus
    np.testing.assert_array_equal(log_io.unwrap_counts(counts, 8192, "f", list(range(2, 8))), [0, 1, 2, 5, 3, 1])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("# only a comment\n", "empty file"),
        ("# a comment\n\n" + GOOD.split("\n", 1)[1], "line 2: blank, where the header row time_s,torque_Nm,"),
        ("time_s,torque_Nm,encoder1_counts,encoder2_counts\n0,0,0,0\n", "empty file (fewer than 2 data rows)"),
        ("time_s,torque_Nm,encoder1_counts\n0,0,0\n", "line 1: missing column(s) encoder2_counts"),
        ("time_s,torque_Nm,encoder1_counts,encoder2_counts,volts\n0,0,0,0,1\n", "line 1: extra column(s) volts"),
        (GOOD.replace("0.005,0.4,11", "0.005,high,11"), "line 4: torque_Nm: expected a number, got 'high'"),
        (GOOD.replace("0.005,0.4,11", "0.005,nan,11"), "line 4: torque_Nm: not finite"),
        (GOOD.replace("0.005,0.4,11", "0.005,0_4,11"), "line 4: torque_Nm: expected a number, got '0_4'"),
        (GOOD.replace("0.005,0.4,11", "0.005,0.4,1_1"), "line 4: encoder1_counts: expected an integer count, got '1_1'"),
        (GOOD.replace("0.005,0.4,11", "0.005,0.4,\uff11\uff11"), "line 4: encoder1_counts: expected an integer count"),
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


def test_a_repeated_time_is_not_increasing(tmp_path):
    path = _log(tmp_path, GOOD.replace("0.010,", "0.005,"))
    with pytest.raises(Rest2restError, match=r"line 5: time_s not increasing \(0.005 then 0.005\)"):
        log_io.read_log(path, 8192)


@pytest.mark.parametrize("modulus", [2**16, 2**32])
def test_a_step_of_exactly_a_quarter_revolution_is_possible_across_a_wrap(modulus):
    """MAX_STEP_REV bounds a possible step: 2048 counts of 8192 is one, wrapped or not; 2049 is not."""
    limit = 8192 // 4
    counts = np.array([modulus - 1000, limit - 1000, 2 * limit - 1000])
    np.testing.assert_array_equal(log_io.unwrap_counts(counts, 8192, "f", [2, 3, 4]), [0, limit, 2 * limit])
    with pytest.raises(Rest2restError, match="line 3: impossible jump of 2049 counts"):
        log_io.unwrap_counts(np.array([0, limit + 1]), 8192, "f", [2, 3])


def test_fewer_than_4_counts_per_revolution_are_refused(tmp_path):
    with pytest.raises(Rest2restError, match="counts_per_rev: must be an integer >= 4, got 3"):
        log_io.read_log(_log(tmp_path, GOOD), 3)
    assert log_io.read_log(_log(tmp_path, GOOD.replace(",13,21", ",12,21")), 4).th1[-1] == pytest.approx(np.pi)


def test_a_bad_row_just_after_a_blank_line_is_named_by_its_own_line(tmp_path):
    """Row 2 sits on line 6, after the blank line 5: the time check names line 6."""
    text = GOOD.replace("0.005,0.4,11,20\n", "0.005,0.4,11,20\n\n").replace("0.010,", "0.004,")
    with pytest.raises(Rest2restError, match=r"log.csv: line 6: time_s not increasing"):
        log_io.read_log(_log(tmp_path, text), 8192)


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
        (["--logs", pulses_only], "the logs pulses_1 do not determine fs: none is a breakaway log"),
        (["--logs", pulses_only, "--counts-per-rev", 0], "counts_per_rev: must be an integer >= 4"),
    ]
    (tmp_path / "bad").mkdir()
    bad = tmp_path / "bad" / "pulses_2.csv"
    bad.write_text((SHIPPED / "pulses_2.csv").read_text().replace("\n0.0100,", "\n0.0120,", 1))
    cases.append((["--logs", bad], "pulses_2.csv: line 6: time step"))
    short = tmp_path / "short"
    short.mkdir()
    (short / "breakaway_fwd_1.csv").write_bytes((SHIPPED / "breakaway_fwd_1.csv").read_bytes())
    text = (SHIPPED / "pulses_1.csv").read_text().splitlines(keepends=True)
    header = next(i for i, line in enumerate(text) if not line.startswith("#"))
    (short / "pulses_1.csv").write_text("".join(text[: header + 9]))  # 8 samples
    cases.append((["--logs", short], "pulse log pulses_1: 8 samples, fewer than the 18 the derivatives need"))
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
    # three logs: two intercepts and a slope leave no degree of freedom for its variance
    assert estimator.friction_trend(pulses[:2], fc[:2], np.ones(2, bool), breaks[:1], fs[:1]) == (0.0, 0.0, 0.0)


def test_a_count_beyond_any_counter_is_one_line(tmp_path):
    path = _log(tmp_path, GOOD.replace(",11,20", "," + "9" * 400 + ",20"))
    with pytest.raises(Rest2restError, match=r"line 4: encoder1_counts: 9{20}\.\.\. is beyond any hardware counter"):
        log_io.read_log(path, 8192)


# --------------------------------------------------------------------------- long logs

LONG_LINES = 4000  # 10 segments of at most 512 samples, 4 of them fitted below


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    """(truth, directory with the four breakaway logs and one exact pulse log of LONG_LINES lines, the frame of it)."""
    rng = np.random.default_rng(21)
    truth = study.random_truth(rng)
    imp = excitation.Imperfections(offset=float(rng.uniform(-0.01, 0.01)))
    directory = tmp_path_factory.mktemp("long")
    for name, frame in excitation.synthetic_logs(truth, imp, 21).items():
        if name.startswith("breakaway"):
            excitation.write_log(directory / f"{name}.csv", frame, [name])
    frame = excitation.long_pulse_log(truth, imp, 21, LONG_LINES)
    excitation.write_log(directory / "pulses_1.csv", frame, ["a long pulse log"])
    return truth, directory, frame


def test_a_long_log_is_fitted_on_segments_spread_over_it_and_meets_the_targets(long_log, capsys):
    truth, directory, _ = long_log
    logs = [log_io.read_log(p, 8192) for p in sorted(directory.glob("*.csv"))]
    pulse = next(log for log in logs if not log.breakaway)
    bounds = [groups for groups in segments.segment_bounds(pulse)]
    assert all(len(groups) == 1 for groups in bounds)
    bounds = [groups[0] for groups in bounds]
    assert len(bounds) == 10 and all(b - a <= segments.SEGMENT_SAMPLES for a, b in bounds)
    assert [a for a, _ in bounds] == [a for a, _ in sorted(bounds)] and bounds[-1][1] == LONG_LINES
    found, _ = segments.selection(pulse, 4)
    assert [c.lacks for c in found] == [""] * 9 + ["direction"]  # the log ends inside a forward half
    chosen = [seg for seg, in segments.segments(pulse, 4)]
    assert len(chosen) == 4 and chosen[0].x0 is None and chosen[-1].start == bounds[-2][0]
    assert all(seg.x0[2] == 0.0 for seg in chosen[1:])  # each starts with disk 1 at rest, before a pulse
    result = estimator.identify(logs, 8192, max_segments=4, progress_after=0.0)
    for name, target in study.TARGETS.items():
        true = getattr(truth, name)
        assert abs(result.estimate[name] / true - 1) < target / 100, (name, result.estimate[name], true)
    assert "identify: pulses_1: 1 of 4 segments fitted" in capsys.readouterr().err


def test_the_residuals_of_a_long_log_are_those_of_its_fitted_segments(identified, long_log):
    _, directory, _ = long_log
    log = log_io.read_log(directory / "pulses_1.csv", 8192)
    chosen = [stretch for seg in segments.segments(log) for stretch in seg]
    assert {seg.start for seg in chosen} <= {a for groups in segments.segment_bounds(log) for a, _ in groups}
    fitted = np.zeros(log.u.size, bool)
    for seg in chosen:
        fitted[seg.start: seg.start + seg.u.size] = True
    assert 0 < fitted.sum() < log.u.size
    art = artefacts.read(identified, "plant")  # the shipped logs' plant, as if identified from these logs
    plant = directory.parent / "long_plant.parquet"
    inputs = {f"log:{p.name}": artefacts.file_hash(p) for p in sorted(directory.glob("*.csv"))}
    artefacts.write(plant, "plant", art.frame, art.meta, {**art.provenance, "inputs": inputs})
    r = estimator.fit_residuals(plant, [directory])["pulses_1"]
    for x in (r.th1, r.th2):
        assert np.isfinite(x[fitted]).all() and np.isnan(x[~fitted]).all()


def test_residuals_of_logs_the_plant_was_not_identified_from_are_refused(identified, tmp_path):
    other = tmp_path / "pulses_9.csv"
    other.write_bytes((SHIPPED / "pulses_1.csv").read_bytes())
    with pytest.raises(Rest2restError, match=f"{other}: not among the logs {identified} was identified from"):
        estimator.fit_residuals(identified, [other])
    changed = tmp_path / "pulses_1.csv"
    changed.write_text((SHIPPED / "pulses_1.csv").read_text().replace("# rest2rest", "# edited rest2rest", 1))
    with pytest.raises(Rest2restError, match=r"pulses_1.csv: changed since .* was identified from it \(identify again\)"):
        estimator.fit_residuals(identified, [changed])


def test_a_shipped_log_is_one_segment_cut_at_its_reversal():
    log = log_io.read_log(SHIPPED / "pulses_1.csv", 8192)
    assert segments.segments(log) == [[log]] and segments.segment_bounds(log) == [[(0, log.u.size)]]
    fwd, bwd = segments.pieces(log)
    assert fwd.x0 is None and bwd.u[0] < 0 <= fwd.u.min() and fwd.u.size + bwd.u.size == log.u.size


@pytest.mark.parametrize("chunk", [16, log_io.CHUNK_BYTES])
def test_a_last_line_without_a_newline_is_read(tmp_path, chunk):
    log = log_io.read_log(_log(tmp_path, GOOD.rstrip("\n")), 8192, chunk_bytes=chunk)
    np.testing.assert_allclose(log.th1, np.array([0, 1, 3]) * 2 * np.pi / 8192)
    np.testing.assert_allclose(log.th2, np.array([0, 0, 1]) * 2 * np.pi / 8192)


def test_breakaway_fs_is_the_middle_of_the_ramp_step_that_holds_the_true_fs():
    """A ramp of 2 mN m per sample (under 1 % of fs: a breakaway log's ramp) on a plant with
    fs = 0.2461 N m, simulated and quantised: fs lies in (0.246, 0.248], estimated 0.247 with that
    step as its width."""
    dt, rad, step = 0.005, 2 * np.pi / 8192, 0.002
    u = np.minimum(np.arange(1, 400) * step, 0.3)
    plant = {**TABLE1.as_dict(), "fs": 0.2461}
    out = simulate_batch({p: [plant[p]] for p in PARAMETERS}, u, dt, 0.0)
    th1, th2 = (np.round(out[name][0, :-1] / rad) * rad for name in ("th1", "th2"))
    log = log_io.Log(name="breakaway_fwd_1", dt=dt, u=u, th1=th1, th2=th2)
    j = int(np.flatnonzero(u > plant["fs"])[0])
    backward = log_io.Log(name="breakaway_bwd_1", dt=dt, u=-u[:300], th1=-th1[:300], th2=-th2[:300])
    found, mirrored = estimator.breakaways_fs([log, backward], {**plant, "u0": 0.0})
    assert mirrored == estimator.breakaways_fs([backward], {**plant, "u0": 0.0})[0]  # the batch changes nothing
    assert found == estimator.breakaways_fs([log], {**plant, "u0": 0.0})[0] and mirrored.fs == found.fs
    assert log.breakaway and u[j - 1] < plant["fs"] <= u[j]
    assert found.fs == pytest.approx(0.5 * (u[j - 1] + u[j]), rel=1e-12) and found.width == pytest.approx(step)
    # uniform within its step: sd step / sqrt(12); two breakaways at the same fs: step / sqrt(24)
    values = {**plant, "u0": 0.0}
    assert estimator._fs_estimate([log], values).std_error == pytest.approx(step / np.sqrt(12), rel=1e-9)
    assert estimator._fs_estimate([log, log], values).std_error == pytest.approx(step / np.sqrt(24), rel=1e-9)


def test_disk_1_counts_as_moving_when_its_angle_changed_within_the_last_3_samples():
    rad = 2 * np.pi / 8192
    log = log_io.Log(name="x", dt=0.005, u=np.zeros(7), th1=np.array([0, 0, 0, 1, 1, 1, 1]) * rad, th2=np.zeros(7))
    assert segments.measured_state(log, 5, 0.4, 0.2) == (rad, 0.0, 0.4, 0.2)  # moved from sample 2 to 3
    assert segments.measured_state(log, 6, 0.4, 0.2)[2] == 0.0  # at rest since sample 3: an exact 0


def test_a_piece_of_exactly_two_filter_windows_is_cut_off():
    """A reversal is a cut when both sides keep at least 2 SG_WINDOW samples, exactly that many included."""
    two = 2 * segments.SG_WINDOW
    assert segments.cuts(np.r_[np.full(two, 0.3), np.full(two, -0.3)]) == [two]
    assert segments.cuts(np.r_[np.full(two - 1, 0.3), np.full(two, -0.3)]) == []
    assert segments.cuts(np.r_[np.full(two, 0.3), np.full(two - 1, -0.3)]) == []
    assert segments.cuts(np.r_[np.full(two, 0.3), np.zeros(3), np.full(two, -0.3), np.full(two, 0.3)]) == [two + 3, 2 * two + 3]


def test_a_long_piece_is_split_only_where_the_rest_keeps_two_filter_windows():
    n, two = segments.SEGMENT_SAMPLES, 2 * segments.SG_WINDOW
    assert segments._bounds(np.full(n + two, 0.3)) == [(0, n + two)]
    assert segments._bounds(np.full(n + two + 1, 0.3)) == [(0, n), (n, n + two + 1)]


def test_pieces_that_fill_exactly_one_segment_are_one_segment():
    n = segments.SEGMENT_SAMPLES
    u = np.r_[np.full(n // 2, 0.3), np.full(n // 2, -0.3)]  # one reversal, at n / 2
    assert segments.cuts(u) == [n // 2]
    assert segments._bounds(u) == [(0, n)]
    assert segments._bounds(np.r_[u, -0.3]) == [(0, n // 2), (n // 2, n + 1)]


def test_a_later_segment_starts_from_the_velocities_at_its_cut():
    """x0 of a segment that starts inside a log: the whole log's smoothed velocities at the cut (from
    a window centred on it), close to the direct simulation's there; disk 1 at rest before a pulse."""
    profiles = excitation.excitation_profiles()
    u = np.resize(np.concatenate([profiles[f"pulses_{i}"] for i in (1, 2, 3)]), 1600)
    dt, rad = 0.005, 2 * np.pi / 8192
    true = simulate_batch({p: [getattr(TABLE1, p)] for p in PARAMETERS}, u, dt, 0.0)
    th1, th2 = (np.round(true[name][0, :-1] / rad) * rad for name in ("th1", "th2"))
    log = log_io.Log(name="pulses_1", dt=dt, u=u, th1=th1, th2=th2)
    w1, w2, _, _ = segments.derivatives(log)
    later = [seg[0] for seg in segments.segments(log)[1:]]
    assert len(later) >= 2
    for seg in later:
        a = seg.start
        assert seg.x0[:2] == (th1[a], th2[a]) and seg.x0[2] == 0.0 == true["w1"][0, a]
        assert seg.x0[3] == pytest.approx(w2[a], rel=1e-9)
        assert seg.x0[3] == pytest.approx(true["w2"][0, a], rel=0.03), (a, seg.x0[3], true["w2"][0, a])


def test_reading_in_chunks_gives_the_angles_of_one_read_and_of_the_frame(long_log, capsys):
    _, directory, frame = long_log
    path = directory / "pulses_1.csv"
    whole = log_io.read_log(path, 8192, chunk_bytes=1 << 30, progress_after=3600.0)
    assert capsys.readouterr().err == ""  # no progress on a short read
    chunked = log_io.read_log(path, 8192, chunk_bytes=1000, progress_after=0.0)
    for name in ("u", "th1", "th2"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))
    assert chunked.dt == whole.dt
    exact = log_io.frame_log("pulses_1", frame, 8192)  # the counts as simulated, before the CSV
    np.testing.assert_array_equal(whole.th1, exact.th1)
    np.testing.assert_array_equal(whole.th2, exact.th2)
    err = capsys.readouterr().err
    assert err.startswith("identify: pulses_1.csv: ") and "lines read" in err


def test_errors_past_the_first_chunk_name_their_line(long_log, tmp_path):
    """Blank lines and a quoted value in earlier chunks (read row by row) do not shift the line numbers."""
    _, directory, _ = long_log
    lines = (directory / "pulses_1.csv").read_text().splitlines()
    lines.insert(50, "")
    lines.insert(60, "")
    t, rest = lines[200].split(",", 1)
    lines[200] = f'"{t}",{rest}'  # csv unquotes it; numpy's reader declines it
    path = tmp_path / "long.csv"
    for bad, message in [(3000, "torque_Nm: expected a number, got 'x'"), (2500, "time step")]:
        edited = list(lines)
        t, u, c1, c2 = edited[bad - 1].split(",")
        edited[bad - 1] = ",".join([t, "x", c1, c2]) if "number" in message else ",".join([f"{float(t) + 0.002:.4f}", u, c1, c2])
        path.write_text("\n".join(edited) + "\n")
        for chunk in (700, log_io.CHUNK_BYTES):
            with pytest.raises(Rest2restError, match=f"line {bad}: .*{message}"):
                log_io.read_log(path, 8192, chunk_bytes=chunk)


def test_the_logs_benchmark_writes_the_sizes_it_ran(tmp_path):
    out = tmp_path / "logs.md"
    shipped = _copy_logs(tmp_path, ["breakaway_fwd_1.csv", "breakaway_bwd_1.csv", "pulses_2.csv"])
    assert run_cli("bench", "logs", "--lines", 300, 2700, "--kinds", "spread", "rest", "--shipped", shipped,
                   "--workdir", tmp_path / "work", "--out", out) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("|")]
    header = [h.strip() for h in rows[0].strip("|").split("|")]
    table = [dict(zip(header, (v.strip() for v in row.strip("|").split("|")))) for row in rows[2:]]
    assert [(r["logs"], int(r["lines"])) for r in table] == [("shipped", 451), ("spread", 300), ("spread", 2700),
                                                             ("rest", 300), ("rest", 2700)]
    for r in table[1:]:
        name = f"lines_{r['lines']}" if r["logs"] == "spread" else f"rest_{r['lines']}"
        written = (tmp_path / "work" / name / "pulses_1.csv").read_text().splitlines()
        assert sum(1 for line in written if line[:1].isdigit()) == int(r["lines"])
    for r in table:
        assert float(r["identify_peak_MB"]) >= float(r["floor_MB"]) > 0 and float(r["identify_s"]) > 0
    assert [float(r["x_first_per_line"]) for r in table if r["lines"] in ("451", "300")] == [1, 1, 1]
    rest = log_io.read_log(tmp_path / "work" / "rest_2700" / "pulses_1.csv", 8192)
    assert segments.segment_bounds(rest) != segments.segment_bounds(log_io.read_log(
        tmp_path / "work" / "lines_2700" / "pulses_1.csv", 8192))  # the rest is cut out
    csv_copy = pd.read_csv(out.with_suffix(".csv"))
    assert list(csv_copy["lines"]) == [451, 300, 2700, 300, 2700]


def _shipped_frames() -> dict:
    return {p.stem: pd.read_csv(p, comment="#") for p in sorted(SHIPPED.glob("*.csv"))}


def test_rest_logged_before_and_after_the_shipped_logs_gives_their_plant(identified, tmp_path):
    """The issue's log: a shipped log, then the rig logging at rest (torque 0, counts held) up to 2 x 10^4
    lines; and rest before every log.  The rest is cut out: the same segments, the same plant."""
    for name, frame in _shipped_frames().items():
        rested = excitation.with_rest(frame, [0, len(frame)], [700, 20_000 - len(frame) - 700])
        excitation.write_log(tmp_path / f"{name}.csv", rested, [f"{name} with rest"])
    out = tmp_path / "p.parquet"
    assert run_cli("identify", "--logs", tmp_path, "--out", out) == 0
    got, want = artefacts.read(out), artefacts.read(identified)
    pd.testing.assert_frame_equal(got.frame, want.frame, rtol=1e-6)
    skipped = got.meta["fit_diagnostics"]["skipped"]["pulses_1"]
    assert skipped["fitted"] == 1 and skipped["disk1_at_rest_cut_out_s"] > 90


def test_the_plant_artefact_holds_the_fit_diagnostics(identified):
    d = artefacts.read(identified).meta["fit_diagnostics"]
    assert [s["log"] for s in d["segments"]] == ["pulses_1", "pulses_2", "pulses_3"]
    assert all(s["rms_th1_counts"] > 0 and s["rms_quantisation_steps"] > 1 and s["why"] for s in d["segments"])
    corr = np.array(d["correlation"])
    assert corr.shape == (6, 6) and np.allclose(np.diag(corr), 1) and np.allclose(corr, corr.T)
    assert np.all(np.abs(corr) <= 1 + 1e-9) and 1 <= d["condition_number"] < 1e3
    assert all(0 < se < estimator.DETERMINED for p, se in d["quantisation_se"].items() if p != "u0")
    html = report.plant_section({"plant": artefacts.read(identified)})
    assert f"condition number {report.num(d['condition_number'])}" in html and html.count("<table>") == 3


def _write(directory: Path, frames: dict) -> Path:
    directory.mkdir()
    for name, frame in frames.items():
        excitation.write_log(directory / f"{name}.csv", frame, [name])
    return directory


@pytest.mark.parametrize(("case", "message"), [
    ("disk 2 never moves", "the pulse log(s) pulses_1, pulses_2, pulses_3 do not determine J2, k, beta: disk 2 never moves"),
    ("no pulse breaks disk 1 loose", "pulses_1, pulses_2, pulses_3 do not determine J1, fc: disk 1 does not slide"),
    ("no pulse log", "do not determine J1, J2, k, beta: none is a pulse log"),
    ("a breakaway that never breaks away", "breakaway log breakaway_fwd_2 never breaks away (disk 1 does not move "
                                           "under |u| up to 0.35 N m): it does not determine fs"),
])
def test_logs_that_do_not_determine_a_parameter_are_refused_in_one_line(tmp_path, capsys, case, message):
    frames = _shipped_frames()
    pulses = [n for n in frames if n.startswith("pulses")]
    if case == "disk 2 never moves":  # the encoder of disk 2 unplugged
        for n in pulses:
            frames[n]["encoder2_counts"] = frames[n]["encoder2_counts"].iloc[0]
    elif case == "no pulse breaks disk 1 loose":  # pulses below breakaway: nothing moves
        for n in pulses:
            frames[n]["torque_Nm"] *= 0.2
            frames[n][["encoder1_counts", "encoder2_counts"]] = frames[n][["encoder1_counts", "encoder2_counts"]].iloc[0].values
    elif case == "no pulse log":
        frames = {n: f for n, f in frames.items() if n not in pulses}
        frames["ramp_3"] = frames["breakaway_fwd_1"]
    else:
        frames["breakaway_fwd_2"]["encoder1_counts"] = frames["breakaway_fwd_2"]["encoder1_counts"].iloc[0]
    out = tmp_path / "p.parquet"
    assert run_cli("identify", "--logs", _write(tmp_path / "logs", frames), "--out", out) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.fixture(scope="module")
def fits_alone():
    """(shipped pulses_1 and pulses_2, their start values, each one's output-error fit run alone)."""
    logs = [log_io.read_log(SHIPPED / f"pulses_{i}.csv", 8192) for i in (1, 2)]
    start = {**estimator.equation_error(logs), "fs": 0.25}
    return logs, start, [estimator.output_error(segments.pieces(log), start, 2 * np.pi / 8192) for log in logs]


def test_the_event_guard_during_a_fit_is_a_rejected_step_and_ends_a_direct_simulation(fits_alone, monkeypatch):
    (log, _), start, (calm, _) = fits_alone
    real, calls = estimator.simulate_batch, []

    def guarded(*args, **kwargs):  # the first step the optimiser tries meets too many events
        calls.append(len(calls))
        if len(calls) == 2:  # call 1: the start, every piece with its perturbed plants (the Jacobian) in one batch
            raise simulation.TooManyEvents("simulation: too many events in one sample interval (degenerate input?)")
        return real(*args, **kwargs)

    monkeypatch.setattr(estimator, "simulate_batch", guarded)
    fit = estimator.output_error(segments.pieces(log), start, 2 * np.pi / 8192)
    assert len(calls) > 2
    for p in ("J1", "J2", "k", "fc"):
        assert fit.values[p] == pytest.approx(calm.values[p], rel=1e-3)

    def storm(*args, **kwargs):
        raise simulation.TooManyEvents("simulation: too many events in one sample interval (degenerate input?)")

    monkeypatch.setattr(estimator, "simulate_batch", storm)
    with pytest.raises(Rest2restError, match="pulses_1: the simulator cannot follow the start values on the segment from 0 s"):
        estimator.output_error(segments.pieces(log), start, 2 * np.pi / 8192)
    monkeypatch.setattr(simulation, "_MAX_PIECES", 1)
    with pytest.raises(Rest2restError, match=r"^simulation: too many events in one sample interval \(degenerate input\?\)$"):
        simulation.simulate(TABLE1, np.full(50, 0.5), 0.005, 0.0)


def test_fits_side_by_side_take_the_steps_of_each_fit_alone(fits_alone, monkeypatch):
    """Two segments' fits in lockstep, their simulations batched, end bit for bit where each alone ends;
    a batch one of whose jobs meets the event guard gives inf to that job only."""
    rad = 2 * np.pi / 8192
    logs, start, fits = fits_alone
    done = []
    together = estimator.SideBySide(rad).fit([segments.pieces(log) for log in logs], start, done.append)
    assert sorted(done) == [0, 1]
    for fit, alone in zip(together, fits):
        assert np.array_equal(fit.result.x, alone.result.x) and fit.result.nfev == alone.result.nfev
        assert np.array_equal(fit.covariance, alone.covariance)
    quiet = np.zeros(100)
    calm = estimator.job(log_io.Log(name="rest", dt=logs[0].dt, u=quiet, th1=quiet, th2=quiet), [start])
    storm = estimator.job(logs[1], [start, {**start, "k": 2.0}])
    monkeypatch.setattr(simulation, "_MAX_PIECES", 1)  # a sample of the pulses needs 2 pieces: the guard
    r_calm, r_storm = estimator._residuals([calm, storm], rad)
    assert np.array_equal(r_calm, estimator._residuals([calm], rad)[0]) and np.all(np.isinf(r_storm))
    with pytest.raises(Rest2restError, match="pulses_1: the simulator cannot follow"):  # the first one's error, no hang
        estimator.SideBySide(rad).fit([segments.pieces(log) for log in logs], start, done.append)
    assert sorted(done) == [0, 1]  # a fit that raised is not reported fitted
    monkeypatch.undo()
    late = estimator.job(dataclasses.replace(logs[1], dt=logs[1].dt * (1 + 1e-15)), [start])  # another rig clock
    both = estimator._simulate([estimator.job(logs[1], [start]), late])
    for got, alone in zip(both, (estimator._simulate([estimator.job(logs[1], [start])])[0], estimator._simulate([late])[0])):
        assert all(np.array_equal(g, a) for g, a in zip(got, alone))
    assert not np.array_equal(both[0][0], both[1][0])  # each simulated with its own dt


@pytest.mark.parametrize(("symptom", "message"), [
    ("quantisation", "the pulse log(s) pulses_1 do not determine k (quantisation alone leaves it +-20 %"),
    ("bound", "not a fit: beta at its bound on pulse log pulses_1 from 0 s"),
    ("residual", "not a fit: rms residual"),
    ("interval", "not a fit: the 95 % interval of J2 (-0.01 .. 0.03 kg m^2) is wider than the estimate 0.0113"),
])
def test_a_result_that_cannot_be_right_is_refused(symptom, message):
    log = log_io.read_log(SHIPPED / "pulses_1.csv", 8192)
    values = {**TABLE1.as_dict(), "u0": 0.004}
    active = np.zeros(len(estimator.SHARED) + 2, int)
    residuals = [[np.ones(2 * log.u.size)]]
    ci = {p: (0.99 * values[p], 1.01 * values[p]) for p in PARAMETERS}
    diag = {"quantisation_se": {p: 1e-4 for p in estimator.DIAGNOSED}, "condition_number": 9.0}
    if symptom == "quantisation":
        diag["quantisation_se"]["k"] = 0.2
    elif symptom == "bound":
        active[estimator.SHARED.index("beta")] = -1
    elif symptom == "residual":
        residuals = [[np.r_[log.th1 - log.th1[0], log.th2 - log.th2[0]] / (2 * np.pi / 8192)]]
    else:
        ci["J2"] = (-0.01, 0.03)
    fit = estimator.LogFit(values=values, covariance=None, fc_pieces=None, sensitivity=None,
                           result=SimpleNamespace(active_mask=active))
    estimator.refuse_bad_fit([[log]], [fit._replace(result=SimpleNamespace(active_mask=0 * active))], [[np.ones(2 * log.u.size)]],
                             values, {p: (0.99 * values[p], 1.01 * values[p]) for p in PARAMETERS},
                             {"quantisation_se": {p: 1e-4 for p in estimator.DIAGNOSED}, "condition_number": 9.0},
                             2 * np.pi / 8192)  # the healthy case passes
    with pytest.raises(Rest2restError, match=re.escape(message)):
        estimator.refuse_bad_fit([[log]], [fit], residuals, values, ci, diag, 2 * np.pi / 8192)


@pytest.mark.parametrize("n", [segments.SG_WINDOW, 2 * segments.SG_WINDOW, 1000])
@pytest.mark.parametrize("deriv", [1, 2])
def test_the_savitzky_golay_derivative_is_scipys_to_round_off(n, deriv):
    """Quantised random walks (encoder steps of 8192 counts/rev): segments.savgol against
    scipy.signal.savgol_filter (mode interp) at the interior and both edges; fewer samples than the
    window refused as scipy refuses them."""
    from scipy import signal

    step = 2 * np.pi / 8192
    x = np.round(np.cumsum(np.random.default_rng(n + deriv).normal(size=n)) * 3) * step
    ours = segments.savgol(x, deriv, 0.005)
    theirs = signal.savgol_filter(x, segments.SG_WINDOW, segments.SG_ORDER, deriv=deriv, delta=0.005)
    assert np.abs(ours - theirs).max() <= 1e-13 * np.abs(theirs).max()
    with pytest.raises(ValueError):
        segments.savgol(x[: segments.SG_WINDOW - 1], deriv, 0.005)
