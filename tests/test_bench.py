"""The benchmarks at a small size: the markdown table each writes reads back as the table it
measured (and its .csv copy too), its counts are the ones asked for, and its derived figures are
made of its other figures.  Timing values themselves are never checked, only that the timed parts
fit in the run that timed them (seconds, not milliseconds, and measured, not made up)."""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace
from numbers import Integral
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.bench.correction import correction_benchmark, online_step_benchmark, write_correction_benchmark
from rest2rest.bench.design import design_benchmark, write_design_benchmark
from rest2rest.bench.minimax import CASES, minimax_benchmark, write_minimax_benchmark
from rest2rest.bench.robustness import robustness_benchmark, write_robustness_benchmark
from rest2rest.bench.sim import simulation_benchmark, write_simulation_benchmark
from rest2rest.bench.startup import BARE, ROWS
from rest2rest.cli import main
from rest2rest.design.lp import min_samples
from rest2rest.design.minimax import minimax_lp, scenario_plants
from rest2rest.design.spec import LP_VARIANTS, DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1
from rest2rest.trials.batch import SETTLE

ROOT = Path(__file__).resolve().parents[1]
DT = 0.005


@pytest.fixture(scope="module")
def design_file(tmp_path_factory):
    """The nonrobust design of Table 1 at dt = 5 ms, and its metadata."""
    root = tmp_path_factory.mktemp("bench")
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump({**TABLE1.as_dict(), "beta": 1e-3}))
    design = root / "nonrobust.parquet"
    assert main(["design", "--plant", str(plant), "--variant", "nonrobust", "--dt", str(DT), "--umax", "0.6",
                 "--xf", "1", "--out", str(design)]) == 0
    return design, artefacts.read(design, "design").meta


def markdown_table(path: Path) -> pd.DataFrame:
    """The one pipe table of a markdown file, every cell as its text."""
    lines = [line for line in path.read_text().splitlines() if line.startswith("|")]
    cells = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines]
    assert all(set(cell) <= set("-:") for cell in cells[1])  # the header's rule
    return pd.DataFrame(cells[2:], columns=cells[0])


def shows(cell: str, value) -> bool:
    """Whether a markdown cell shows `value`: text as is, a missing figure empty, an integer whole, a
    float to 4 significant digits (the table's floatfmt: within half a unit of the 4th digit, and
    the 6 digits of the .csv copy when the value was read back from it)."""
    if isinstance(value, str):
        return cell == value
    if pd.isna(value):
        return cell == ""
    if isinstance(value, Integral):
        return cell == str(value)
    return cell != "" and within(cell, value, 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - 3) if value else 0.0)


def within(text: str, value: float, half: float) -> bool:
    """Whether a printed number is `value` rounded to a unit of 2 x half (plus the .csv's 6 digits)."""
    return abs(float(text) - value) <= half * (1 + 1e-9) + 5e-6 * abs(value)


def assert_written(table: pd.DataFrame, out: Path) -> str:
    """The markdown at `out` holds `table` (same columns, rows and figures at the printed precision)
    and its .csv copy too (at 6 significant digits); returns the markdown's text."""
    shown = markdown_table(out)
    assert list(shown.columns) == list(table.columns) and len(shown) == len(table)
    wrong = [(column, i, shown[column][i], value) for column in table.columns
             for i, value in enumerate(table[column]) if not shows(shown[column][i], value)]
    assert not wrong, wrong
    copy = pd.read_csv(out.with_suffix(".csv"))
    assert list(copy.columns) == list(table.columns) and len(copy) == len(table)
    for column in table.columns:
        if pd.api.types.is_numeric_dtype(table[column]):
            np.testing.assert_allclose(copy[column], table[column].astype(float), rtol=1e-5, equal_nan=True)
        else:
            assert copy[column].tolist() == table[column].tolist()
    return out.read_text()


def run_timed(fn):
    """(fn(), seconds the whole call took): every figure it times is a part of that."""
    start = time.perf_counter()
    return fn(), time.perf_counter() - start


def ticks_per_trial(meta: dict) -> int:
    """Samples of one trial: the profile's N, the settle window and the final state."""
    return meta["N"] + math.ceil(SETTLE / meta["dt"] - 1e-9) + 1


# --------------------------------------------------------------------------- design, minimax


def test_the_design_benchmark_table_is_what_it_measured(tmp_path):
    table, elapsed = run_timed(lambda: design_benchmark(dts=(0.01,), fine_dts=(0.005,)))
    write_design_benchmark(table, tmp_path / "design.md")
    text = assert_written(table, tmp_path / "design.md")
    assert list(zip(table["dt_s"], table["variant"])) == [(dt, v) for dt in (0.01, 0.005) for v in LP_VARIANTS]
    assert (table["tf_s"] == table["N"] * table["dt_s"]).all() and (table["ours_lp_solves"] >= 1).all()
    both, ours_only = table[table["dt_s"] == 0.01], table[table["dt_s"] == 0.005]
    assert (both["baseline_N"] == both["N"]).all()  # the same problem: the same minimal N
    np.testing.assert_allclose(both["speedup"], both["baseline_s"] / both["ours_s"], rtol=1e-12)
    assert ours_only[["baseline_N", "baseline_s", "baseline_lp_solves", "speedup"]].isna().all().all()
    assert (markdown_table(tmp_path / "design.md").iloc[2:]["baseline_s"] == "").all()  # "Empty baseline cells"
    assert "Empty baseline cells: not run" in text
    assert table["ours_s"].sum() + both["baseline_s"].sum() <= elapsed


def test_the_online_step_benchmark_rows_are_what_they_measured(tmp_path):
    """The rig path's online step on a 2 x 2 grid and its baseline on one plant: the counts asked
    for, median within max, and every timed step a part of the run."""
    table, elapsed = run_timed(lambda: online_step_benchmark(points=2, baseline=1))
    write_correction_benchmark(table, tmp_path / "correction.md")
    text = assert_written(table, tmp_path / "correction.md")
    assert list(table["solves"]) == [4, 1] and table["what"][1].startswith("baseline")
    assert (table["median_ms"] <= table["max_ms"]).all() and (table["no_move"] <= table["solves"]).all()
    assert (table["budget_ms"] == 50).all() and "online step" in text
    assert table["max_ms"].sum() / 1e3 <= elapsed


def test_the_correction_benchmark_times_corrections_that_move(tmp_path):
    """Each first correction of a 3 x 3 grid is designed (the variant trials.correction resolves; an
    unresolved one would be refused, every solve a no_move), and the table is what it timed."""
    table, elapsed = run_timed(lambda: correction_benchmark(points=3, baseline_runs=1))
    write_correction_benchmark(table, tmp_path / "correction.md")
    assert_written(table, tmp_path / "correction.md")
    row = table.iloc[0]
    assert 0 < row["solves"] <= 9 and row["no_move"] < row["solves"] and row["N_median"] > 0
    assert row["median_ms"] <= row["max_ms"] and row["cpu_median_ms"] <= row["cpu_max_ms"]
    assert table["median_ms"].sum() / 1e3 <= elapsed


def test_the_minimax_benchmark_table_is_what_it_measured(tmp_path):
    table, elapsed = run_timed(lambda: minimax_benchmark(dts=(0.01,)))
    write_minimax_benchmark(table, tmp_path / "minimax.md")
    assert_written(table, tmp_path / "minimax.md")
    spec = DesignSpec(variant="minimax", dt=0.01, umax=0.6, xf=1.0)
    N = min_samples(TABLE1, replace(spec, variant="nonrobust"))[0]
    assert table["scenarios"].tolist() == [name for name, _ in CASES] and table["S"].tolist() == [5, 9, 17]
    assert (table["dt_s"] == 0.01).all() and (table["N"] == N).all() and (table["status"] == "Optimal").all()
    for (_, mm), row in zip(CASES, table.itertuples()):  # the sizes are those of the LP solved
        lp = minimax_lp(TABLE1, scenario_plants(TABLE1, mm), spec, N)
        assert (row.rows, row.cols, row.nonzeros) == (lp.num_row_, lp.num_col_, len(lp.a_matrix_.value_))
    assert table["nonrobust_solve_s"].nunique() == 1  # one nonrobust solve per dt, beside every case
    np.testing.assert_allclose(table["ratio"], table["solve_s"] / table["nonrobust_solve_s"], rtol=1e-12)
    assert table["solve_s"].sum() + table["nonrobust_solve_s"].iloc[0] <= elapsed


# --------------------------------------------------------------------------- sim, robustness


def test_the_simulation_benchmark_table_is_what_it_measured(design_file, tmp_path):
    design, meta = design_file
    table, elapsed = run_timed(lambda: simulation_benchmark(design, n_trials=20, n_baseline=4))
    write_simulation_benchmark(table, tmp_path / "sim.md")
    text = assert_written(table, tmp_path / "sim.md")
    assert table["trials"].tolist() == [20, 4]
    np.testing.assert_allclose(table["trials_per_s"], table["trials"] / table["seconds"], rtol=1e-12)
    np.testing.assert_allclose(table["speedup"], table["trials_per_s"] / table["trials_per_s"].iloc[1], rtol=1e-12)
    assert f"(N = {meta['N']}, dt = {DT} s)" in text and f"{ticks_per_trial(meta)} output samples per trial" in text
    assert table["seconds"].sum() <= elapsed


def test_the_robustness_benchmark_table_is_what_it_measured(design_file, tmp_path):
    design, meta = design_file
    table, elapsed = run_timed(lambda: robustness_benchmark(design, points=5, baseline_points=3))
    write_robustness_benchmark(table, tmp_path / "robustness.md")
    text = assert_written(table, tmp_path / "robustness.md")
    assert table["points"].tolist() == [5 * 5, 3]
    np.testing.assert_allclose(table["points_per_s"], table["points"] / table["seconds"], rtol=1e-12)
    np.testing.assert_allclose(table["speedup"], table["points_per_s"] / table["points_per_s"].iloc[1], rtol=1e-12)
    assert f"(N = {meta['N']}, dt = {DT} s) on a 5 x 5 grid" in text
    assert table["seconds"].sum() <= elapsed


# --------------------------------------------------------------------------- the CLI's: startup, rig


def test_the_startup_benchmark_table_is_what_it_measured(tmp_path, capsys):
    out = tmp_path / "startup.md"
    code, elapsed = run_timed(lambda: main(["bench", "startup", "--runs", "1", "--root", str(ROOT), "--out", str(out)]))
    assert code == 0
    table = pd.read_csv(out.with_suffix(".csv"), keep_default_na=False, na_values=[""])
    text = assert_written(table, out)
    assert table["command"].tolist() == [BARE, 'python -c "import numpy"', 'python -c "import numpy, pandas"',
                                         "python -m rest2rest --help", "python -m rest2rest --version",
                                         "python -m rest2rest design (nonrobust, dt 0.005 s)",
                                         'python -c "import rest2rest.config"', "python -m snakemake --version",
                                         "python -m snakemake -n (the shipped config)"]
    assert (table["runs"] == 1).all() and "of 1 run(s)" in text
    assert (table["min_ms"] == table["median_ms"]).all() and (table["max_ms"] == table["median_ms"]).all()  # one run
    np.testing.assert_allclose(table["x_bare"], table["median_ms"] / table["median_ms"].iloc[0], rtol=2e-5)  # .csv
    median = dict(zip(table["command"], table["median_ms"]))
    assert table["baseline"].fillna("").tolist() == [ROWS[c] or "" for c in table["command"]]
    np.testing.assert_allclose(table["over_ms"].iloc[1:], [median[c] - median[ROWS[c]] for c in table["command"].iloc[1:]],
                               rtol=2e-5, atol=1e-3)
    assert np.isnan(table["over_ms"].iloc[0])
    assert table["median_ms"].sum() / 1e3 <= elapsed


def test_the_process_benchmark_table_is_what_it_measured(tmp_path):
    out = tmp_path / "process.md"
    code, elapsed = run_timed(lambda: main(["bench", "process", "--runs", "1", "--lp-dt", "0.005", "--fine-dt", "0.005",
                                            "--baseline-dt", "0.005", "--out", str(out)]))
    assert code == 0
    table = pd.read_csv(out.with_suffix(".csv"))
    text = assert_written(table, out)
    assert table["case"].tolist() == ["design nonrobust + robust, dt 0.005 s", "design robust, dt 0.005 s",
                                      "design rigid, dt 0.005 s", "design zv, dt 0.005 s", "design zvd, dt 0.005 s"]
    assert table["processes"].tolist() == [2, 1, 1, 1, 1] and "median of 1 run(s)" in text and "load average" in text
    np.testing.assert_allclose(table["speedup"], table["baseline_s"] / table["ours_s"], rtol=2e-5)  # .csv
    assert (table["ours_s"] + table["baseline_s"]).sum() <= elapsed


RIG_TIMING = ["lateness median", "lateness p99", "lateness max", "round trip (pty) median", "round trip (pty) p99",
              "round trip (pty) max", "probe reply latency p99"]
RIG_PROBE = ["probe round trip median", "probe round trip p99", "probe round trip max", "probe reply latency p99"]


def test_the_rig_timing_benchmark_table_is_what_it_measured(design_file, tmp_path):
    design, meta = design_file
    out = tmp_path / "rig.md"
    assert main(["bench", "rig", "--design", str(design), "--config", str(ROOT / "config/config.yaml"), "--trials", "1",
                 "--hogs", "0", "--probe-rounds", "5", "--out", str(out)]) == 0
    table = pd.read_csv(out.with_suffix(".csv"))
    text = assert_written(table, out)
    timing = ["stock scheduling, 0 CPU hogs", "SCHED_FIFO + mlock, 0 CPU hogs"]
    link = [f"19200 baud, 33 ms reply delay, encoders: {source}" for source in ("controller", "counter")]
    budget = ["budget: a tick on the controller link", "budget: a tick on the counter link"]
    expected = [(case, figure) for case in timing for figure in RIG_TIMING]
    expected += [(link[0], f) for f in [*RIG_PROBE, budget[0]]] + [(link[1], f) for f in [*RIG_PROBE, *budget]]
    expected += [("baseline", f"wire time at {baud} baud (model)") for baud in (19200, 115200)]
    assert list(zip(table["case"], table["figure"])) == [*expected, ("baseline", "emulator cost per tick")]
    np.testing.assert_allclose(table["of_dt"], table["ms"] / (DT * 1e3), rtol=2e-5)  # the .csv's 6 digits
    ms = table.set_index(["case", "figure"])["ms"]
    for case in timing + link:
        for stem in ("lateness", "round trip (pty)", "probe round trip"):
            if (case, f"{stem} median") in ms:
                assert ms[case, f"{stem} median"] <= ms[case, f"{stem} p99"] <= ms[case, f"{stem} max"]
    for baud in (19200, 115200):  # "1 POS\r" out, then both 17-byte replies back to back: 40 byte times
        assert ms["baseline", f"wire time at {baud} baud (model)"] == pytest.approx(40 * 10 / baud * 1e3, rel=1e-4)
    assert f"1 trials of the nonrobust design (N = {meta['N']}, dt = {DT} s" in text and "(5 rounds of POS" in text
    late = re.findall(r"- (.+): (\d+) of (\d+) ticks late", text)
    assert [(case, int(n)) for case, _, n in late] == [(case, ticks_per_trial(meta)) for case in timing]
    verdicts = re.findall(r"after the link probe, with the measured p99 latency: .*a tick needs ([\d.]+) ms on the "
                          r"controller link .*\(measured reply latency ([\d.]+) ms\)", text)
    assert len(verdicts) == 2  # 19200 baud with a 33 ms reply delay cannot serve a 5 ms tick
    for case, (need, latency) in zip(link, verdicts):
        p99 = ms[case, "probe reply latency p99"]
        assert within(need, ms[case, budget[0]], 0.005) and within(latency, p99, 0.05 * 10.0 ** math.floor(math.log10(p99)))


@pytest.mark.parametrize(("argv", "message"), [
    (["bench", "logs", "--lines", "10000", "--workdir", "{file}"], "--workdir: {file} exists and is not a directory"),
    (["bench", "logs", "--lines", "10000", "--seed", "-1"], "--seed: must be an integer >= 0, got -1"),
    (["bench", "identification", "--truths", "0"], "--truths: must be an integer >= 1, got 0"),
    (["bench", "identification", "--truths", "1", "--seed", "-1"], "--seed: must be an integer >= 0, got -1"),
])
def test_bad_benchmark_options_are_one_line_before_any_work(tmp_path, capsys, argv, message):
    file = tmp_path / "a-file"
    file.write_text("")
    out = tmp_path / "b.md"
    assert main([a.format(file=file) for a in argv] + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.format(file=file) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def _fake_run(outputs: dict[str, str]):
    """A stand-in for one Snakemake run of bench workflow: its figures, and the work directory it ran in."""
    def run(work: Path, cores: int) -> dict:
        assert (work / "Snakefile").is_file() and (work / "workflow").is_dir()  # a copy to run from
        return {"wall_s": 30.0 if work.name.endswith("-0") else 40.0, "cpu_s": 50.0, "jobs": 31, "identify_s": 9.0,
                "figure_jobs": 6, "figures_s": 12.0, "outputs": outputs}
    return run


def test_bench_workflow_compares_the_tree_with_the_baseline_revision_and_refuses_other_outputs(monkeypatch, tmp_path):
    from rest2rest.bench import workflow

    monkeypatch.setattr(workflow, "_run", _fake_run({"results/a.parquet": "1"}))
    table = workflow.workflow_benchmark(ROOT, workflow.BASELINE_REVISION, runs=1)
    assert list(table["workflow"]) == ["this tree", f"revision {workflow.BASELINE_REVISION} (one job per figure)"]
    assert list(table["speedup"]) == [40.0 / 30.0, 1.0]
    workflow.write_workflow_benchmark(table, tmp_path / "workflow.md")
    assert list(markdown_table(tmp_path / "workflow.md")["workflow"]) == list(table["workflow"])
    hashes = iter([{"results/a.parquet": "1"}, {"results/a.parquet": "2"}])
    monkeypatch.setattr(workflow, "_run", lambda work, cores: {**_fake_run({})(work, cores), "outputs": next(hashes)})
    with pytest.raises(Rest2restError, match=r"outputs differ in 1 file\(s\), first results/a.parquet: not the same run"):
        workflow.workflow_benchmark(ROOT, workflow.BASELINE_REVISION, runs=1)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"runs": 0}, "--runs must be an integer >= 1, got 0"),
    ({"cores": True}, "--cores must be an integer >= 1, got True"),
    ({"root": ROOT / "workflow"}, "is not a rest2rest checkout (no Snakefile, workflow"),
    ({"baseline": "no-such-revision"}, "--baseline no-such-revision: git archive failed"),
])
def test_bench_workflow_refuses_a_bad_request_in_one_line(kwargs, message):
    from rest2rest.bench import workflow

    with pytest.raises(Rest2restError, match=re.escape(message)):
        workflow.workflow_benchmark(**{"root": ROOT, **kwargs})


def test_bench_workflow_hashes_every_output_but_the_benchmarks(tmp_path):
    from rest2rest.bench.workflow import _outputs

    for path in ("results/a.parquet", "reports/figures/f.png", "reports/benchmarks/x.md", "logs/l.log"):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(path)
    assert sorted(_outputs(tmp_path)) == ["reports/figures/f.png", "results/a.parquet"]
