"""The Snakemake pipeline end to end on the default config, in a temporary copy.

Snakemake runs without the venv on PATH, and with a rest2rest, python and python3 first on PATH
that fail: the rules call the package through the Python that runs Snakemake.
"""

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import conftest
from conftest import ROOT, copy_workflow
from rest2rest import artefacts
from rest2rest.plant_io import load_plant
from rest2rest.statistics import TABLES as STATS_TABLES

CONFIG = yaml.safe_load((ROOT / "config/config.yaml").read_text())
VARIANTS = len(CONFIG["design"]["variants"])  # the shipped config: the two LPs and three baselines
# Everything downstream of every trial batch: statistics of each variant, the comparison, the figures, the report.
# The position box plots of every variant are one job (positions_figure), as are the robustness figures.
STATS_JOBS = {"statistics": VARIANTS, "comparison": 1, "extreme_trials_figure": 1, "positions_figure": 1,
              "spring_torque_figure": 1, "report": 1}
# Downstream of every design but not of the trials: the sensitivity stage, its figures (one job) and the
# corrections figure; each corrected design's grid is downstream of that design alone.
SENSITIVITY_JOBS = {"sensitivity_curves": 1, "sensitivity_map": 1, "pareto": 1, "sensitivity_figures": 1,
                    "corrections_figure": 1}
CORRECTED = len({"nonrobust", "robust", "minimax"} & set(CONFIG["design"]["variants"]))  # robustness.smk
ENV = dict(os.environ)
OVERRIDE_HINT = "put overrides in a second config file: --configfile config/config.yaml my.yaml"


@pytest.fixture(scope="module", autouse=True)
def path_without_the_venv(tmp_path_factory):
    """PATH for every Snakemake call: the venv's bin left out, and failing stand-ins first."""
    stubs = tmp_path_factory.mktemp("stubs")
    for name in ("rest2rest", "python", "python3"):
        stub = stubs / name
        stub.write_text(f"#!/bin/sh\necho 'a rule ran {name} from PATH' >&2\nexit 97\n")
        stub.chmod(0o755)
    venv_bin = Path(sys.executable).parent.resolve()
    kept = [d for d in os.environ["PATH"].split(os.pathsep) if d and Path(d).resolve() != venv_bin]
    ENV["PATH"] = os.pathsep.join([str(stubs), *kept])


def snakemake(workdir: Path, *args: str) -> subprocess.CompletedProcess:
    return conftest.snakemake(workdir, *args, env=ENV)


@pytest.fixture(scope="module")
def workflow_copy(tmp_path_factory) -> Path:
    """The workflow files only, as a user's fresh clone has them."""
    return copy_workflow(tmp_path_factory.mktemp("pipeline"))


@pytest.fixture(scope="module")
def full_run(workflow_copy) -> Path:
    proc = snakemake(workflow_copy, "--cores", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return workflow_copy


def test_full_run_gives_every_design_and_the_figure(full_run):
    config = yaml.safe_load((full_run / "config/config.yaml").read_text())
    for variant in config["design"]["variants"]:
        art = artefacts.read(full_run / f"results/design/{variant}.parquet", "design")
        assert art.meta["variant"] == variant
        assert art.meta["umax"] == config["design"]["umax"] and art.meta["dt"] == config["design"]["dt"]
        assert art.meta["plant"] == load_plant(full_run / "results/identification/parameters.parquet").as_dict()
        if variant in ("nonrobust", "robust"):
            assert art.meta["status"] == "Optimal" and art.meta["terminal_position_residual"] < 1e-7
            assert [n - 1 for n, ok in art.meta["search_trail"] if not ok].count(art.meta["N"] - 2) == 1
        elif variant == "minimax":  # its N from the nonrobust minimum and the config's tf_factor
            mm = art.meta["minimax"]
            assert art.meta["N"] == math.ceil(mm["tf_factor"] * mm["nonrobust_N"] - 1e-9)
            assert mm["box"] == config["design"]["minimax"]["box"] and art.meta["status"] == "Optimal"
        else:  # a baseline: closed form, no LP
            assert art.meta["status"].startswith("closed form") and art.meta["lp_solves"] == 0
    assert (full_run / "reports/figures/input_profiles.png").stat().st_size > 10_000
    assert not (full_run / "results/plant/nominal.parquet").exists()  # design.plant: identified
    for log in ("logs/identification/identify.log", "logs/design/robust.log", "benchmarks/design/robust.tsv",
                "logs/trials/sim/robust.log", "benchmarks/trials/sim/robust.tsv"):
        assert (full_run / log).exists()


def test_full_run_gives_a_trial_batch_of_each_design(full_run):
    config = yaml.safe_load((full_run / "config/config.yaml").read_text())
    for variant in config["design"]["variants"]:
        art = artefacts.read(full_run / f"results/trials/sim/{variant}.parquet", "trials")
        assert art.meta["count"] == config["trials"]["count"] and art.meta["seed"] == config["trials"]["seed"]
        assert art.meta["spread"]["model_error"] == config["trials"]["spread"]["model_error"]
        assert art.provenance["inputs"]["profile"] == artefacts.file_hash(full_run / f"results/design/{variant}.parquet")
        assert art.frame["trial"].nunique() == config["trials"]["count"]


def test_full_run_ends_with_the_report_of_statistics_and_figures(full_run):
    comparison = artefacts.read(full_run / "results/stats/comparison.parquet", "comparison")
    assert comparison.provenance["config"]["statistics"]["bootstrap"]["samples"] == 10_000
    paper = artefacts.read(full_run / "results/stats/paper.parquet", "paper_claims").frame
    assert len(paper) == 8
    for variant in ("nonrobust", "robust"):
        stats = artefacts.read(full_run / f"results/stats/{variant}/trials.parquet", "trial_stats")
        assert len(stats.frame) == 25 and stats.meta["rest_band"] == 0.02
    page = (full_run / "reports/index.html").read_text()
    # identification residuals, input profiles, extreme trials, positions of each variant, spring torque,
    # sensitivity curves and map, the minimax pareto front, the corrections
    assert page.count("<img ") == 8 + VARIANTS and "Past the open-loop floor: corrections" in page and "Plant (identified)" in page and "The paper against this run" in page
    assert "<h2>Robustness to model error</h2>" in page and "dominates the spread in this run" in page
    widths = artefacts.read(full_run / "results/robustness/insensitivity.parquet", "insensitivity").frame
    assert set(widths["design"]) == set(CONFIG["design"]["variants"]) and set(widths["parameter"]) == {"k", "fc", "J1", "J2"}
    for log in ("logs/stats/robust.log", "logs/stats/comparison.log", "logs/report/index.log",
                "benchmarks/report/index.tsv", "reports/figures/spring_torque.png"):
        assert (full_run / log).exists()


def test_docs_quote_the_default_run(full_run):
    """The numbers README.md, config/README.md and docs/method.md quote are this run's (tests/test_docs.py)."""
    from test_docs import check_docs

    problems = check_docs(full_run)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("width", [1400, 800])
def test_the_default_report_fits_the_window_with_captions_and_table_headers(full_run, tmp_path, width):
    """The page of every default variant in headless Chromium at 1400 and 800 px (every <details> open):
    nothing wider than the window outside a table's or figure's own scroll box, every figure captioned
    with its text at 8 pt or more, every table with a header row."""
    from test_report import check_layout

    check_layout(full_run / "reports/index.html", tmp_path, figures=8 + VARIANTS, width=width)


@pytest.fixture(scope="module")
def snakemake_report(full_run) -> tuple[subprocess.CompletedProcess, str]:
    """Snakemake's own report of the full run (reports/report.html), built once: the process and the page."""
    proc = snakemake(full_run, "--report", "reports/report.html")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, (full_run / "reports/report.html").read_text()


def test_snakemake_report_has_every_flagged_figure(snakemake_report):
    _, page = snakemake_report
    for name in ("identification_residuals.png", "input_profiles.png", "extreme_trials.png", "positions_nonrobust.png",
                 "positions_robust.png", "spring_torque.png", "sensitivity_curves.png", "sensitivity_map.png", "pareto.png",
                 "corrections.png"):
        assert name in page


def test_snakemake_report_captions_build_without_docutils_errors(snakemake_report):
    """The RST captions of workflow/report/ render cleanly: no docutils error block in the report."""
    proc, page = snakemake_report
    assert "System Message" not in page and "ERROR/" not in page
    assert not [line for line in (proc.stdout + proc.stderr).splitlines() if "(ERROR/" in line or "(WARNING/" in line]


def test_second_run_does_nothing(full_run):
    proc = snakemake(full_run, "--cores", "2")
    assert proc.returncode == 0
    assert "Nothing to be done" in proc.stdout + proc.stderr


def test_a_second_run_elsewhere_gives_byte_identical_results_and_report(full_run, tmp_path_factory):
    """Identification, designs, batches, statistics, comparison, robustness, figures and report:
    no time stamp, host or path inside any of them, so a rerun changes no file."""
    again = copy_workflow(tmp_path_factory.mktemp("again"), full_run)
    proc = snakemake(again, "--cores", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    def outputs(root: Path) -> set[str]:
        return {str(p.relative_to(root)) for top in ("results", "reports") for p in (root / top).rglob("*") if p.is_file()}

    files = outputs(again)
    assert files == outputs(full_run) - {"reports/report.html"}  # Snakemake's --report, made by a test above
    assert files >= {"results/identification/parameters.parquet", "results/stats/comparison.parquet",
                     "results/stats/robust/trials.parquet", "reports/figures/extreme_trials.png", "reports/index.html"}
    assert sorted(f for f in files if (full_run / f).read_bytes() != (again / f).read_bytes()) == []


# A deleted design: that design again, and everything downstream of it (its batch and statistics,
# the comparison, the figures that show it, the report); nothing of the other variant or the plant
# but its position figure, drawn in the one job of every variant's.
ROBUST_DESIGN_OUTPUTS = {
    "results/design/robust.parquet", "results/trials/sim/robust.parquet",
    *(f"results/stats/robust/{table}.parquet" for table in STATS_TABLES),
    "results/stats/comparison.parquet", "results/stats/paper.parquet",
    "reports/figures/input_profiles.png", "reports/figures/extreme_trials.png",
    *(f"reports/figures/positions_{variant}.png" for variant in CONFIG["design"]["variants"]),
    "reports/figures/spring_torque.png", "reports/index.html",
    "results/robustness/curves.parquet", "results/robustness/insensitivity.parquet", "results/robustness/map_k_fc.parquet",
    "results/robustness/pareto.parquet", "reports/figures/pareto.png",
    "reports/figures/sensitivity_curves.png", "reports/figures/sensitivity_map.png",
    "results/robustness/corrections/robust.parquet", "reports/figures/corrections.png",
}


def _job_outputs(text: str) -> set[str]:
    """The output files of every job a Snakemake run (or dry run) lists."""
    return {path for line in text.splitlines() if line.startswith("    output: ")
            for path in line.removeprefix("    output: ").split(", ")}


def test_a_deleted_design_is_rebuilt_with_its_downstream_only(full_run, tmp_path):
    design = full_run / "results/design/robust.parquet"
    kept = shutil.copy2(design, tmp_path / design.name)
    design.unlink()
    dry = snakemake(full_run, "-n")
    assert dry.returncode == 0, dry.stderr[-3000:]
    assert _job_outputs(dry.stdout + dry.stderr) == ROBUST_DESIGN_OUTPUTS
    assert {line.split()[0]: int(line.split()[1]) for line in _job_table(dry.stdout + dry.stderr)} == {
        "all": 1, "design": 1, "input_profiles_figure": 1, "trials_sim": 1, **STATS_JOBS, "statistics": 1,
        **SENSITIVITY_JOBS, "corrections": 1}
    shutil.copy2(kept, design)  # the same file and time stamp back: nothing to do again
    assert _nothing_to_do(full_run)


# Everything downstream of the plant the designs use.
PLANT_JOBS = {"all": 1, "design": VARIANTS, "input_profiles_figure": 1, "trials_sim": VARIANTS, **STATS_JOBS,
              **SENSITIVITY_JOBS, "corrections": CORRECTED}
IDENTIFY_JOBS = {**PLANT_JOBS, "identify": 1, "identification_residuals_figure": 1}


def _dry_jobs(workdir: Path, *args: str) -> dict[str, int]:
    dry = snakemake(workdir, "-n", *args)
    assert dry.returncode == 0, dry.stderr
    return {line.split()[0]: int(line.split()[1]) for line in _job_table(dry.stdout + dry.stderr)}


def _nothing_to_do(workdir: Path, *args: str) -> bool:
    proc = snakemake(workdir, "-n", *args)
    return proc.returncode == 0 and "Nothing to be done" in proc.stdout + proc.stderr


def test_adding_removing_or_editing_a_log_reruns_identification_and_downstream_only(full_run):
    logs = full_run / "data/encoder_logs"
    added = logs / "pulses_4.csv"
    shutil.copy(logs / "pulses_3.csv", added)
    assert _dry_jobs(full_run) == IDENTIFY_JOBS
    added.unlink()
    assert _nothing_to_do(full_run)
    removed = full_run / "pulses_3.csv"
    shutil.move(logs / "pulses_3.csv", removed)
    assert _dry_jobs(full_run) == IDENTIFY_JOBS
    shutil.move(removed, logs / "pulses_3.csv")
    edited = logs / "pulses_2.csv"
    stat = edited.stat()
    edited.write_text(edited.read_text().replace("# rest2rest", "# edited: rest2rest", 1))
    assert _dry_jobs(full_run) == IDENTIFY_JOBS
    edited.write_text(edited.read_text().replace("# edited: rest2rest", "# rest2rest", 1))
    os.utime(edited, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert _nothing_to_do(full_run)


def test_forcing_identify_reruns_it_and_downstream_only(full_run):
    assert _dry_jobs(full_run, "-R", "identify") == IDENTIFY_JOBS


def test_nominal_plant_designs_skip_identification(full_run, tmp_path):
    override = tmp_path / "nominal.yaml"
    override.write_text("design:\n  plant: nominal\n")
    assert _dry_jobs(full_run, "--configfile", "config/config.yaml", str(override)) == {**PLANT_JOBS, "nominal_plant": 1}


def test_changing_the_trial_seed_reruns_the_trials_only(full_run, tmp_path):
    override = tmp_path / "seed.yaml"
    override.write_text("trials:\n  seed: 7\n")
    dry = snakemake(full_run, "-n", "--configfile", "config/config.yaml", str(override))
    assert dry.returncode == 0, dry.stderr
    assert {line.split()[0]: int(line.split()[1]) for line in _job_table(dry.stdout + dry.stderr)} == {
        "all": 1, "trials_sim": VARIANTS, **STATS_JOBS}


# What each config change reruns: its own rule and what lies downstream, nothing else.
TRIALS_JOBS = {"all": 1, "trials_sim": VARIANTS, **STATS_JOBS}
LP_JOBS = {**PLANT_JOBS, "design": 2, "trials_sim": 2, "statistics": 2, "corrections": 2}  # nonrobust, robust
RERUNS = {
    "statistics:\n  rest_band: 0.03\n": {"all": 1, **STATS_JOBS},
    "statistics:\n  bootstrap:\n    samples: 5000\n": {"all": 1, "comparison": 1, "report": 1},
    "statistics:\n  bootstrap:\n    seed: 7\n": {"all": 1, "comparison": 1, "report": 1},
    "trials:\n  count: 20\n": TRIALS_JOBS,
    "trials:\n  spread:\n    friction_drift: -0.01\n": TRIALS_JOBS,
    "trials:\n  spread:\n    model_error:\n      fc: 0.02\n": TRIALS_JOBS,
    "design:\n  objective: spring_torque\n": LP_JOBS,  # the baselines and minimax have no secondary objective
    "design:\n  epsilon: 0.002\n": PLANT_JOBS,
    "design:\n  xf: 0.9\n": PLANT_JOBS,
    "plant:\n  k: 1.6\n": {},  # the designs use the identified plant: Table 1 feeds nothing
}


@pytest.mark.parametrize("override", RERUNS)
def test_a_config_change_reruns_its_rule_and_downstream_only(full_run, tmp_path, override):
    path = tmp_path / "change.yaml"
    path.write_text(override)
    args = ("--configfile", "config/config.yaml", str(path))
    if RERUNS[override]:
        assert _dry_jobs(full_run, *args) == RERUNS[override]
    else:
        assert _nothing_to_do(full_run, *args)


def test_a_change_of_the_nominal_plant_reruns_the_nominal_plant(full_run, tmp_path):
    nominal = tmp_path / "nominal.yaml"
    nominal.write_text("design:\n  plant: nominal\n")
    target = "results/plant/nominal.parquet"  # before --configfile, which takes every word after it
    assert snakemake(full_run, target, "--cores", "1", "--configfile", "config/config.yaml", str(nominal)).returncode == 0
    assert _nothing_to_do(full_run, target, "--configfile", "config/config.yaml", str(nominal))
    changed = tmp_path / "changed.yaml"
    changed.write_text("design:\n  plant: nominal\nplant:\n  fs: 0.26\n")
    assert _dry_jobs(full_run, target, "--configfile", "config/config.yaml", str(changed)) == {"nominal_plant": 1}
    (full_run / target).unlink()  # the other tests' default run has no nominal plant


def test_changing_umax_reruns_designs_and_dependents_only(full_run, tmp_path):
    override = tmp_path / "umax.yaml"
    override.write_text("design:\n  umax: 0.5\n")
    dry = snakemake(full_run, "-n", "--configfile", "config/config.yaml", str(override))
    assert dry.returncode == 0, dry.stderr
    jobs = {line.split()[0]: int(line.split()[1]) for line in _job_table(dry.stdout + dry.stderr)}
    assert jobs == PLANT_JOBS
    target = "results/design/nonrobust.parquet"  # the design the dry run lists, made: not all 30 jobs again
    assert snakemake(full_run, target, "--cores", "2", "--configfile", "config/config.yaml", str(override)).returncode == 0
    assert artefacts.read(full_run / target).meta["umax"] == 0.5


def _job_table(text: str) -> list[str]:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("job") and "count" in line)
    rows = []
    for line in lines[start + 2 :]:
        if not line.strip() or line.startswith("total"):
            break
        rows.append(line)
    return rows


def test_bad_config_is_one_line_error_and_runs_nothing(workflow_copy, tmp_path):
    override = tmp_path / "bad.yaml"
    override.write_text("design:\n  dt: -0.005\n")
    proc = snakemake(workflow_copy, "-n", "--configfile", "config/config.yaml", str(override))
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1] == "rest2rest: config: design.dt: -0.005 is less than or equal to the minimum of 0"
    assert "Traceback" not in proc.stderr


def _config_error(workdir: Path, *args: str) -> str:
    """The one-line error of a dry run that the config stops: its last line on stderr."""
    proc = snakemake(workdir, "-n", *args)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "Building DAG" not in proc.stdout + proc.stderr  # stopped while the workflow was read
    return proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("override, error", [
    ("design:\n  umaxx: 0.5\n", "design: unknown key(s) umaxx"),
    ("trials:\n  count: many\n", "trials.count: 'many' is not of type 'integer'"),
    ("design:\n  plant: nominal\nplant:\n  fs: 0.1\n",
     "plant.fs: static friction 0.1 must be >= Coulomb friction fc = 0.119"),
    ("design:\n  plant: nominal\n  umax: 0.251\n",
     "design.umax: 0.251 N m cannot break disk 1 away: it must exceed fs + epsilon = 0.251 N m (fs of the nominal "
     "plant, plant:)"),
    ("robustness:\n  settle: -1\n", "robustness.settle: must be a number of seconds in (0, 60], got -1"),
    ("robustness:\n  map:\n    variants: [robust, bogus]\n",
     "robustness.map.variants: 'bogus' not among nonrobust, robust, minimax, rigid, zv, zvd"),
    ("design:\n  minimax:\n    pareto:\n      check_points: 100001\n",
     "design.minimax.pareto.check_points: 100001 points on each of the 2 boxed parameters make 10000200001 plants "
     "per design, more than 1e+06"),
])
def test_config_refusals_at_load(workflow_copy, tmp_path, override, error):
    path = tmp_path / "bad.yaml"
    path.write_text(override)
    assert _config_error(workflow_copy, "--configfile", "config/config.yaml", str(path)) == f"rest2rest: config: {error}"


def test_a_key_missing_from_the_config_is_refused_at_load(tmp_path):
    copy_workflow(tmp_path, items=("Snakefile", "workflow", "config"))
    config = tmp_path / "config/config.yaml"
    text = config.read_text()
    assert "\n  count: 25" in text
    config.write_text(text.replace("\n  count: 25", "\n  # count removed", 1))
    assert _config_error(tmp_path) == "rest2rest: config: trials: 'count' is missing"


@pytest.mark.parametrize("override, key", [
    ("trials:\n  spread:\n    ripple:\n      amplitude: 0.9\n", "trials.spread.ripple.amplitude"),  # rest2rest.trials.spread's bound
    ("design:\n  variants: [robust, fastest]\n", "design.variant"),  # rest2rest.design.spec.VARIANTS
])
def test_values_the_package_refuses_are_one_line_errors(workflow_copy, tmp_path, override, key):
    path = tmp_path / "bad.yaml"
    path.write_text(override)
    line = _config_error(workflow_copy, "--configfile", "config/config.yaml", str(path))
    assert line.startswith(f"rest2rest: config: {key}: ")
    assert ("0.9" if "spread" in key else "'fastest'") in line


@pytest.mark.parametrize("entry, error", [
    # A whole section replaced by a number.
    ("trials=5", "rest2rest: config: --config trials=5: this replaces the whole trials section; Snakemake's --config "
                 f"replaces whole top-level keys, so {OVERRIDE_HINT}"),
    # A section given as a mapping: merged, its values read as YAML reads them; a wrong one refused.
    ("design={umax: abc}", "rest2rest: config: --config design={umax: abc}: design.umax: 'abc' is not of type "
                           f"'number'; Snakemake's --config reads every value of a mapping as text, so {OVERRIDE_HINT}"),
    # A nested key's name at the top level.
    ("umax=0.5", "rest2rest: config: --config umax=0.5: umax is not a top-level key (design.umax is nested); "
                 f"Snakemake's --config sets top-level keys only, so {OVERRIDE_HINT}"),
])
def test_command_line_config_misuse_is_a_one_line_error(workflow_copy, entry, error):
    assert _config_error(workflow_copy, "--config", entry) == error


def test_a_valid_mapping_through_command_line_config_is_accepted(workflow_copy):
    """`--config 'design={umax: 0.7}'`: Snakemake hands 0.7 over as text; the workflow reads it as the number."""
    proc = snakemake(workflow_copy, "-n", "--config", "design={umax: 0.7}")
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_yaml_numbers_and_duplicate_keys_in_a_config_file(workflow_copy, tmp_path):
    """1e-3 (text to a YAML 1.1 reader) is a number; a key given twice is a one-line error."""
    sci = tmp_path / "sci.yaml"
    sci.write_text("design:\n  epsilon: 1e-3\n")
    proc = snakemake(workflow_copy, "-n", "--configfile", "config/config.yaml", str(sci))
    assert proc.returncode == 0, proc.stderr[-2000:]
    dup = tmp_path / "dup.yaml"
    dup.write_text("design:\n  umax: 0.6\n  umax: 0.7\n")
    assert _config_error(workflow_copy, "--configfile", "config/config.yaml", str(dup)) == (
        f"rest2rest: {dup}: not valid YAML (line 3): key 'umax' given twice (lines 2 and 3)")


def test_a_dotted_command_line_config_key_is_refused(workflow_copy):
    """Snakemake 9's CLI refuses `--config design.umax=0.5` itself, before the workflow is read
    (with its own traceback); a Snakemake that passes it on gets the workflow's one-line error."""
    proc = snakemake(workflow_copy, "-n", "--config", "design.umax=0.5")
    assert proc.returncode != 0 and "Building DAG" not in proc.stdout + proc.stderr
    ours = f"rest2rest: config: --config design.umax=0.5: Snakemake's --config cannot set a nested key, so {OVERRIDE_HINT}"
    snakemakes = "ValueError: Invalid config definition: Config entry must start with a valid identifier."  # on stdout
    assert proc.stderr.strip().splitlines()[-1] == ours or proc.stdout.strip().splitlines()[-1] == snakemakes


def test_a_rig_link_too_slow_for_dt_is_refused_at_config_load(workflow_copy, tmp_path):
    override = tmp_path / "rig.yaml"
    override.write_text("trials:\n  backend: rig\n  rig:\n    baud: 57600\n    reply_latency: 1.0e-4\n    torque: {kt: 0.3}\n")
    proc = snakemake(workflow_copy, "-n", "--configfile", "config/config.yaml", str(override))
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "rest2rest: config: trials.rig.baud: a tick needs 7.04 ms on the controller link at 57600 baud (assumed reply "
        "latency 0.1 ms), more than 90% of dt = 5 ms; would work: 115200 baud (no public source shows the controller "
        "above 19200) or encoders.source: counter (a separate encoder counter; the controller link then carries only "
        "the torque commands) or dt >= 7.83 ms"
    )


def test_lint_is_clean(workflow_copy):
    proc = snakemake(workflow_copy, "--lint")
    assert "Congratulations, your workflow is in a good condition!" in proc.stdout + proc.stderr
