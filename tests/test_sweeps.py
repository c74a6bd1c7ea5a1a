"""Parameter sweeps: the table's checks and names, and a small sweep through the workflow."""

import math
import shlex
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from snakemake.utils import Paramspace

from conftest import ROOT, copy_workflow, snakemake
from rest2rest import artefacts, sweeps
from rest2rest.errors import Rest2restError

SCHEMA = ROOT / "workflow/schemas/config.schema.yaml"
CONFIG = yaml.safe_load((ROOT / "config/config.yaml").read_text())


def _names(sweep) -> list[str]:
    """The combination directories, as the workflow names them (Paramspace, common.smk)."""
    return list(Paramspace(sweep.frame, filename_params="*", single_wildcard="combination").instance_patterns)


def test_the_example_sweep_is_umax_against_dt_with_1000_trials():
    (sweep,) = sweeps.load_sweeps(ROOT / "config/sweeps", CONFIG, SCHEMA)
    assert sweep.name == "umax_dt" and sweep.keys == ("design.umax", "design.dt")
    assert {u for u, _ in sweep.rows} == {0.4, 0.6, 0.8, 1.0} and {dt for _, dt in sweep.rows} == {0.005, 0.002, 0.001}
    assert len(set(sweep.rows)) == len(sweep.rows) == 12
    names = _names(sweep)
    assert names[0] == "umax~0.4_dt~0.005" and len(set(names)) == 12
    for (umax, dt), config in zip(sweep.rows, sweep.configs):
        assert config["design"]["umax"] == umax and config["design"]["dt"] == dt
        assert config["trials"]["count"] == 1000 and config["trials"]["backend"] == "sim"
        assert config["design"]["variants"] == CONFIG["design"]["variants"]  # every configured design


def test_a_key_is_named_by_the_shortest_tail_no_other_key_has():
    known = sweeps.sweep_keys(yaml.safe_load(SCHEMA.read_text()))
    keys = ["design.umax", "trials.spread.model_error.k", "plant.k", "trials.seed", "statistics.bootstrap.seed",
            "design.minimax.box.fc"]
    assert sweeps.short_names(keys, known) == {
        "design.umax": "umax", "trials.spread.model_error.k": "model_error_k", "plant.k": "plant_k",
        "trials.seed": "trials_seed", "statistics.bootstrap.seed": "bootstrap_seed", "design.minimax.box.fc": "box_fc"}
    assert "trials.rig.baud" not in known and "identification.logs" not in known  # fixed for a whole sweep


def _load(tmp_path, table: str, shared: str | None = None):
    path = tmp_path / "s.tsv"
    path.write_text(table)
    if shared is not None:
        path.with_suffix(".yaml").write_text(shared)
    return sweeps.load_sweep(path, CONFIG, SCHEMA), path


def test_typed_values_comments_and_a_shared_file(tmp_path):
    sweep, _ = _load(tmp_path, "# a comment\n\ndesign.umax\ttrials.count\tdesign.objective\n0.7\t10\tspring_torque\n"
                               "1\t20\tvelocity_margin\n", "trials:\n  seed: 7\n")
    assert sweep.rows == ((0.7, 10, "spring_torque"), (1.0, 20, "velocity_margin"))
    assert _names(sweep) == ["umax~0.7_count~10_objective~spring_torque", "umax~1.0_count~20_objective~velocity_margin"]
    assert all(c["trials"]["seed"] == 7 for c in sweep.configs)
    assert sweep.parameters(1) == {"design.umax": 1.0, "trials.count": 20, "design.objective": "velocity_margin"}


@pytest.mark.parametrize("table, error", [
    ("design.umx\n0.6\n", ":1: column 1: unknown column 'design.umx'; a column is a config key as a dotted path"),
    ("umax\n0.6\n", ":1: column 1: unknown column 'umax'; did you mean design.umax?"),
    ("design.umax\ttrials.rig.baud\n0.6\t9600\n", ":1: column 2: unknown column 'trials.rig.baud' (fixed for the "
                                                   "whole sweep)"),
    ("design.variants\nrobust\n", ":1: column 1: unknown column 'design.variants' (a list or mapping: set it in "
                                   "s.yaml)"),
    ("design.umax\tdesign.umax\n0.6\t0.7\n", ":1: column 2 (design.umax): given twice"),
    ("design.umax\tdesign.dt\n0.6\t0.005\nO.7\t0.005\n", ": row 2 (line 3), column design.umax: 'O.7' is not a "
                                                         "number (number expected)"),
    ("trials.count\n10\n2.5\n", ": row 2 (line 3), column trials.count: '2.5' is not an integer (integer expected)"),
    ("design.umax\nnan\n", ": row 1 (line 2), column design.umax: 'nan' is not a finite number (number expected)"),
    ("design.umax\tdesign.dt\n0.6\t0.005\n0.8\n", ": row 2 (line 3), column design.dt: 1 cells, the header has 2"),
    ("design.umax\tdesign.dt\n0.6\t0.005\n# again\n0.60\t5e-3\n", ": row 2 (line 4), columns design.umax, design.dt: "
                                                                 "the same combination as row 1"),
    ("design.umax\tdesign.dt\n0.6\t-0.005\n", ": row 1 (line 2), column design.dt: -0.005 is less than or equal to "
                                              "the minimum of 0"),
    ("design.umax\n0.6\n0.2\n", ": row 2 (line 3), column design.umax: 0.2 N m cannot break disk 1 away"),
    ("design.objective\nfastest\n", ": row 1 (line 2), column design.objective: must be one of"),
    ("design.umax\n", ": no combinations under the header"),
])
def test_a_bad_table_is_one_line_naming_file_row_and_column(tmp_path, table, error):
    with pytest.raises(Rest2restError) as raised:
        _load(tmp_path, table)
    message = str(raised.value)
    assert message.startswith(str(tmp_path / "s.tsv") + error) and "\n" not in message


def test_a_bad_shared_file_is_named(tmp_path):
    with pytest.raises(Rest2restError, match=r"s\.yaml: config: trials: unknown key\(s\) cont$"):
        _load(tmp_path, "design.umax\n0.6\n", "trials:\n  cont: 5\n")


# --------------------------------------------------------------------------- the workflow

# A small sweep: two LP designs on the nominal plant (no identification), few trials and grid points.
TINY = "design.umax\n0.6\n0.8\n"
TINY_SHARED = """design:
  plant: nominal
  variants: [nonrobust, robust]
trials:
  count: 6
robustness:
  points: 5
statistics:
  bootstrap:
    samples: 200
"""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    root = copy_workflow(tmp_path_factory.mktemp("sweep"))
    for old in (root / "config/sweeps").iterdir():
        old.unlink()
    (root / "config/sweeps/tiny.tsv").write_text(TINY)
    (root / "config/sweeps/tiny.yaml").write_text(TINY_SHARED)
    proc = snakemake(root, "--cores", "2", "sweeps")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root


def test_a_sweep_runs_every_combination_and_its_summary(tiny_run):
    summary = artefacts.read(tiny_run / "results/sweeps/tiny/summary.parquet", sweeps.KIND)
    f = summary.frame
    assert list(f["combination"].unique()) == ["umax~0.6", "umax~0.8"] and list(f["design.umax"].unique()) == [0.6, 0.8]
    assert sorted(f["design"].unique()) == ["nonrobust", "robust"] and (f["trials"] == 6).all()
    assert (f.groupby("combination")["tf"].min().diff().dropna() < 0).all()  # more torque, less time
    for column in ("N", "tf", "steady_state_error_spread", "k_width_low", "fc_width", "cmp_max_spring_torque_encoder_pct"):
        assert column in f.columns
    assert summary.meta["keys"] == ["design.umax"] and summary.meta["grid"]["points"] == 5
    assert summary.meta["parameters"] == ["J1", "J2", "fc", "k"] and summary.meta["tolerance"]["position_pct"] == 5.0
    combination = tiny_run / "results/sweeps/tiny/umax~0.8"
    design = artefacts.read(combination / "design/robust.parquet", "design")
    assert design.meta["umax"] == 0.8 and design.provenance["inputs"]["plant"] == artefacts.file_hash(
        combination / "plant.parquet")
    assert summary.provenance["inputs"]["umax~0.8/design/robust.parquet"] == artefacts.file_hash(
        combination / "design/robust.parquet")
    assert not (combination / "trials/robust.parquet").exists()  # temporary: gone once its statistics are written
    assert not (tiny_run / "results/identification").exists()  # design.plant: nominal
    page = (tiny_run / "reports/sweep_tiny.html").read_text()
    assert page.count("<img ") == 2 and "umax~0.8" in page
    for figure in ("tf", "tradeoff"):
        assert (tiny_run / f"reports/figures/sweeps/tiny/{figure}.png").stat().st_size > 10_000
    assert (tiny_run / "logs/sweeps/tiny/umax~0.8/design/robust.log").exists()
    assert (tiny_run / "benchmarks/sweeps/tiny/umax~0.8/trials/robust.tsv").exists()


@pytest.mark.parametrize("width", [1400, 800])
def test_the_sweep_page_reads_at_a_glance(tiny_run, tmp_path, width):
    """In headless Chromium: no table or figure wider than the window outside its own scroll box, figure
    text at 8 pt or more; headers with units, not column names; the inputs' hashes collapsed."""
    from test_report import check_layout

    page = tiny_run / "reports/sweep_tiny.html"
    check_layout(page, tmp_path, figures=2, width=width)
    text = page.read_text()
    body = text[:text.index("<h2>Provenance</h2>")]
    assert "umax (N m)" in body and "tf, s" in body and "insensitivity width in k, % error" in body
    assert "cmp_" not in body and "_width" not in body and "steady_state" not in body
    provenance = text[text.index("<h2>Provenance</h2>"):]
    assert provenance.count("<details>") == 1 and provenance.index("<details>") < provenance.index("<table>")


def _planned(workdir: Path, *args: str) -> tuple[dict[str, int], str]:
    """The jobs of a dry run by rule, and its output."""
    proc = snakemake(workdir, "-n", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    if not any(line.startswith("Job stats") for line in lines):
        return {}, proc.stdout
    start = next(i for i, line in enumerate(lines) if line.startswith("job") and "count" in line) + 2
    jobs = {}
    for line in lines[start:]:
        if not line.strip() or line.startswith("total"):
            break
        rule, count = line.split()
        jobs[rule] = int(count)
    return jobs, proc.stdout


def test_the_sweep_is_not_part_of_the_default_run_and_a_second_run_does_nothing(tiny_run):
    jobs, _ = _planned(tiny_run)
    assert jobs and not [rule for rule in jobs if rule.startswith("sweep")]
    assert _planned(tiny_run, "sweeps")[0] == {}


def test_changing_one_row_reruns_that_combination_and_the_summary_only(tiny_run):
    table = tiny_run / "config/sweeps/tiny.tsv"
    table.write_text(TINY.replace("0.8", "0.7"))
    try:
        jobs, out = _planned(tiny_run, "sweeps")
    finally:
        table.write_text(TINY)
    assert jobs == {"sweep_plant": 1, "sweep_design": 2, "sweep_trials": 2, "sweep_statistics": 2, "sweep_comparison": 1,
                    "sweep_sensitivity": 1, "sweep_summary": 1, "sweep_figures": 1, "sweep_report": 1, "sweeps": 1}
    planned = {line.split(":", 1)[1].strip() for line in out.splitlines() if line.strip().startswith("output:")}
    assert all("umax~0.6" not in o for o in planned) and any("umax~0.7/design/robust.parquet" in o for o in planned)


def test_a_bad_table_stops_the_workflow_in_one_line_before_anything_runs(tiny_run):
    table = tiny_run / "config/sweeps/tiny.tsv"
    table.write_text("design.umax\n0.6\nfast\n")
    try:
        proc = snakemake(tiny_run, "-n")
    finally:
        table.write_text(TINY)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "Building DAG" not in proc.stdout + proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "rest2rest: config/sweeps/tiny.tsv: row 2 (line 3), column design.umax: 'fast' is not a number (number expected)")


def test_the_summary_refuses_a_combination_whose_artefacts_do_not_belong_together(tiny_run, tmp_path):
    copy = tmp_path / "umax~0.6"
    shutil.copytree(tiny_run / "results/sweeps/tiny/umax~0.6", copy)
    shutil.copy(tiny_run / "results/sweeps/tiny/umax~0.8/design/robust.parquet", copy / "design/robust.parquet")
    with pytest.raises(Rest2restError, match="insensitivity widths were not computed from its robust design"):
        sweeps.run_summary("tiny", [(copy, {"design.umax": 0.6})], tmp_path / "s.parquet")
    assert not (tmp_path / "s.parquet").exists()


def test_a_sweep_simulates_its_trials_whatever_the_config_says(tmp_path):
    rig = {**CONFIG, "trials": {**CONFIG["trials"], "backend": "rig"}}
    path = tmp_path / "s.tsv"
    path.write_text("design.dt\n0.001\n")  # too fast for the rig's link: no matter, the trials are simulated
    (sweep,) = sweeps.load_sweeps(tmp_path, rig, SCHEMA)
    assert sweep.configs[0]["trials"]["backend"] == "sim" and rig["trials"]["backend"] == "rig"


def test_the_summary_takes_each_combination_as_key_value_words():
    words = sweeps.parameter_args({"design.umax": 0.6, "trials.count": 10, "design.objective": "spring_torque"})
    assert words == ["design.umax=0.6", "trials.count=10", 'design.objective="spring_torque"']
    assert [sweeps.parse_parameter(w) for w in words] == [("design.umax", 0.6), ("trials.count", 10),
                                                          ("design.objective", "spring_torque")]
    assert sweeps.parse_parameter("design.objective=spring_torque") == ("design.objective", "spring_torque")
    with pytest.raises(Rest2restError, match="is not KEY=VALUE"):
        sweeps.parse_parameter("0.6")


def test_each_sweep_design_command_carries_its_variants_settings_from_the_combination(tmp_path):
    """robust gets the combination's robust_to, the LPs its objective, minimax its box; a baseline none of them."""
    copy_workflow(tmp_path, items=("Snakefile", "workflow", "config", "data"))
    for old in (tmp_path / "config/sweeps").iterdir():
        old.unlink()
    (tmp_path / "config/sweeps/tiny.tsv").write_text(TINY)
    (tmp_path / "config/sweeps/tiny.yaml").write_text(
        "design:\n  plant: nominal\n  variants: [robust, minimax, zv]\n  robust_to: [J2, k]\n  objective: spring_torque\n"
        "  minimax:\n    box: {fc: 0.02}\n")
    proc = snakemake(tmp_path, "-n", "-p", "sweeps")
    assert proc.returncode == 0, proc.stderr[-3000:]
    words = [shlex.split(line) for line in proc.stdout.splitlines() if " design --plant " in line]
    commands = {w[w.index("--variant") + 1]: " ".join(w) + " " for w in words
                if w[w.index("--plant") + 1].startswith("results/sweeps/tiny/umax~0.8/")}
    assert sorted(commands) == ["minimax", "robust", "zv"]
    assert " --objective spring_torque --robust-to k J2 " in commands["robust"]
    assert " --box fc=0.02 " in commands["minimax"] and "--objective" not in commands["minimax"]
    assert not any(option in commands["zv"] for option in ("--objective", "--robust-to", "--box"))


# --------------------------------------------------------------------------- the summary of hand-made combinations

GRID = {"parameters": ["k", "fc"], "span": 0.3, "points": 5}


def _combination(directory: Path, widths: dict, tolerance: dict, grid: dict = GRID) -> Path:
    """A combination's artefacts written here: one nonrobust design, its trial statistics (err1 of 1, 2, 4 %)
    and insensitivity widths {parameter: (low, high)} computed with the given grid and tolerance."""
    design = directory / sweeps.LAYOUT["design"].format(variant="nonrobust")
    artefacts.write(design, "design", pd.DataFrame({"t": [0.0, 0.5]}), {"N": 100, "tf": 0.5, "status": "Optimal"},
                    artefacts.provenance({}, {}))
    trials = pd.DataFrame({"err1_pct": [1.0, 2.0, 4.0], "max_spring_torque": [0.1, 0.2, 0.3],
                           "residual_energy": [1e-4, 2e-4, 3e-4], "residual_vibration": [0.01, 0.02, 0.03],
                           "time_to_rest": [1.0, np.nan, 1.2]})
    artefacts.write(directory / sweeps.LAYOUT["stats"].format(variant="nonrobust", table="trials"), "trial_stats",
                    trials, {}, artefacts.provenance({}, {"design": design}))
    rows = [{"design": "nonrobust", "parameter": p, "N": 100, "tf": 0.5, "width_low": lo, "width_high": hi,
             "low_at_edge": False, "high_at_edge": False} for p, (lo, hi) in widths.items()]
    artefacts.write(directory / sweeps.LAYOUT["insensitivity"], "insensitivity", pd.DataFrame(rows),
                    {"grid": grid, "tolerance": tolerance}, artefacts.provenance({}, {"design:nonrobust": design}))
    return directory


def test_a_summary_row_holds_each_width_from_low_to_high(tmp_path):
    directory = _combination(tmp_path / "umax~0.6", {"k": (-0.1, 0.2), "fc": (math.nan, math.nan)},
                             {"position_pct": 5.0, "energy": 1e-3})
    frame, _, _ = sweeps.summary_table("s", [(directory, {"design.umax": 0.6})])
    row = frame.iloc[0]
    assert (row["k_width_low"], row["k_width_high"], row["k_width"]) == pytest.approx((-0.1, 0.2, 0.3))
    assert np.isnan(row["fc_width_low"]) and row["fc_width"] == 0.0  # missed without model error
    assert row["steady_state_error_spread"] == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert (row["err1_min_pct"], row["err1_max_pct"], row["not_at_rest"]) == (1.0, 4.0, 1)


def test_the_summary_states_a_grid_or_tolerance_only_when_every_combination_shares_it(tmp_path):
    tight, loose = {"position_pct": 2.0, "energy": 1e-3}, {"position_pct": 5.0, "energy": 1e-3}
    widths = {"k": (-0.1, 0.1), "fc": (-0.2, 0.1)}
    a = _combination(tmp_path / "a", widths, tight)
    b = _combination(tmp_path / "b", widths, tight, {**GRID, "span": 0.2})
    c = _combination(tmp_path / "c", widths, loose)
    _, meta, _ = sweeps.summary_table("s", [(a, {"x": 1}), (c, {"x": 2})])
    assert meta["grid"] == GRID and meta["tolerance"] is None
    _, meta, _ = sweeps.summary_table("s", [(a, {"x": 1}), (b, {"x": 2})])
    assert meta["grid"] is None and meta["tolerance"] == tight and meta["parameters"] == ["k", "fc"]
    _, meta, _ = sweeps.summary_table("s", [(a, {"x": 1})])
    assert (meta["grid"], meta["tolerance"]) == (GRID, tight)
