"""Hostile input, class by class (issue 23): every case ends clean (non-zero exit, one line naming
the problem, nothing left beside the output, no good file lost) or works.  Each test's name starts
with the class it covers: shell (no command from a file name), kept (no good file lost),
meaningless (no exit 0 with a result that cannot be right), traceback, size, option."""

from __future__ import annotations

import re
import shlex
import warnings
from pathlib import Path

import pytest
import yaml

from conftest import ROOT, cli as _cli, copy_workflow, snakemake as _snakemake
from rest2rest import artefacts
from rest2rest.cli import main
from rest2rest.config import check_workflow_path
from rest2rest.errors import Rest2restError
from rest2rest.plant import TABLE1
from rest2rest.sweeps import load_sweep

SCHEMA = ROOT / "workflow/schemas/config.schema.yaml"
# $(), backticks, ;, quotes, a blank, non-ASCII and a leading dash: each a name that must work, quoted.
HOSTILE = ["x$(touch INJ)", "x`touch INJ`", "x;touch INJ", "q'\"q", "a b", "é✓", "-dash"]


def _one_line(err: str, *parts: str) -> None:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for part in parts:
        assert part in err, err


# --------------------------------------------------------------------------- shell


def _shell_commands() -> list[str]:
    """The text of every rule's command: the r2r(...) calls of workflow/rules."""
    found = []
    for smk in sorted((ROOT / "workflow/rules").glob("*.smk")):
        found += re.findall(r"r2r\(\n(.*?)\n\s*\)", smk.read_text(), flags=re.S)
    return found


def test_shell_every_field_of_every_rule_command_is_quoted():
    commands = _shell_commands()
    assert len(commands) >= 20  # every rule that runs the package
    for command in commands:
        fields = re.findall(r"(?<!\{)\{([^{}]*)\}(?!\})", command)
        assert fields and all(f.endswith(":q") for f in fields), command
    rules = "".join(p.read_text() for p in (ROOT / "workflow/rules").glob("*.smk"))
    assert rules.count("shell:") == len(commands)  # no command built another way


@pytest.fixture(scope="module")
def hostile_sweeps(tmp_path_factory) -> Path:
    """A workflow copy with one sweep per hostile name (a nominal plant and the rigid design only)."""
    root = copy_workflow(tmp_path_factory.mktemp("hostile"))
    sweeps = root / "config/sweeps"
    for old in sweeps.iterdir():
        old.unlink()
    for name in HOSTILE:
        (sweeps / f"{name}.tsv").write_text("design.umax\n0.6\n")
        (sweeps / f"{name}.yaml").write_text("design: {plant: nominal, variants: [rigid]}\n")
    return root


def test_shell_hostile_sweep_names_run_their_rules_and_nothing_else(hostile_sweeps):
    targets = [f"results/sweeps/{name}/umax~0.6/design/rigid.parquet" for name in HOSTILE]
    proc = _snakemake(hostile_sweeps, "--cores", "2", *targets)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for target in targets:
        assert artefacts.read(hostile_sweeps / target, "design").meta["variant"] == "rigid"
    assert not list(hostile_sweeps.rglob("INJ"))


def test_shell_a_sweep_name_that_cannot_work_is_refused_at_load(hostile_sweeps, tmp_path):
    """Braces, end to end: the workflow stops while it is read, in one line (load_sweep's own refusal;
    the other names it refuses are below)."""
    (hostile_sweeps / "config/sweeps/{x}.tsv").write_text("design.umax\n0.6\n")
    try:
        proc = _snakemake(hostile_sweeps, "--cores", "1", "--dry-run")
    finally:
        (hostile_sweeps / "config/sweeps/{x}.tsv").unlink()
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith(
        "rest2rest: config/sweeps/{x}.tsv: a sweep's name cannot hold braces"), proc.stderr


@pytest.mark.parametrize(("name", "message"), [("a\\b", "a backslash"), ("a\tb", "a control character")])
def test_shell_sweep_names_with_backslashes_or_controls_are_refused(tmp_path, name, message):
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    path = tmp_path / f"{name}.tsv"
    path.write_text("design.umax\n0.6\n")
    with pytest.raises(Rest2restError, match=re.escape(message)):
        load_sweep(path, config, SCHEMA)


@pytest.mark.parametrize(("path", "message"), [("lo{g}s", "braces in a path"), ("-logs", "write ./-logs")])
def test_shell_log_directories_that_cannot_work_are_refused(path, message):
    with pytest.raises(Rest2restError, match=re.escape(message)):
        check_workflow_path(path, "identification.logs")
    for name in HOSTILE[:-1]:  # every other character is quoted by the rules
        check_workflow_path(name, "identification.logs")


# --------------------------------------------------------------------------- kept


@pytest.fixture(scope="module")
def rigid(tmp_path_factory):
    """A plant file, a rigid design on it (closed form: quick) and a plant it was not made on."""
    root = tmp_path_factory.mktemp("rigid")
    plant, other = root / "plant.yaml", root / "other.yaml"
    plant.write_text(yaml.safe_dump(TABLE1.as_dict()))
    other.write_text(yaml.safe_dump({**TABLE1.as_dict(), "k": 1.7}))
    design = root / "rigid.parquet"
    assert main(["design", "--plant", str(plant), "--variant", "rigid", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
                 "--out", str(design)]) == 0
    return plant, other, design


def _sensitivity(plant, design, out, *extra):
    return ("sensitivity", "--plant", plant, "--designs", design, "--parameters", "k", "--span", "0.2",
            "--points", "3", "--out", out, *extra)


def test_kept_a_failed_second_output_keeps_both_previous_files(rigid, tmp_path, capsys):
    plant, _, design = rigid
    curves, widths = tmp_path / "curves.parquet", tmp_path / "ins.parquet"
    assert _cli(capsys, *_sensitivity(plant, design, curves, "--insensitivity", widths))[0] == 0
    before = curves.read_bytes(), widths.read_bytes()
    (tmp_path / "dir").mkdir()
    code, err = _cli(capsys, *_sensitivity(plant, design, curves, "--insensitivity", tmp_path / "dir"))
    assert code == 2
    _one_line(err, "dir: exists and is not a regular file")
    code, err = _cli(capsys, *_sensitivity(plant, design, curves, "--insensitivity", curves))
    assert code == 2
    _one_line(err, "curves.parquet: two outputs of one command on the same path")
    assert (curves.read_bytes(), widths.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.parquet", "dir", "ins.parquet"]


def test_kept_a_set_that_cannot_be_written_leaves_the_previous_set(tmp_path):
    frame = __import__("pandas").DataFrame({"x": [1.0]})
    with artefacts.together(tmp_path):
        artefacts.write(tmp_path / "a.parquet", "plant", frame, {"v": 1}, {})
        artefacts.write(tmp_path / "b.parquet", "plant", frame, {"v": 1}, {})
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(Rest2restError, match="two outputs of one command on the same path"):
        with artefacts.together(tmp_path):
            artefacts.write(tmp_path / "a.parquet", "plant", frame, {"v": 2}, {})
            artefacts.write(tmp_path / "a.parquet", "plant", frame, {"v": 2}, {})
    with pytest.raises(KeyboardInterrupt):
        with artefacts.together(tmp_path):
            artefacts.write(tmp_path / "a.parquet", "plant", frame, {"v": 3}, {})
            raise KeyboardInterrupt
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# --------------------------------------------------------------------------- meaningless


@pytest.mark.parametrize(("variant", "dt", "xf"), [("rigid", 0.5, 1), ("zv", 0.5, 1), ("zvd", 1, 1),
                                                   ("rigid", 0.005, 1e-6), ("zv", 0.2, 0.01)])
def test_meaningless_a_baseline_off_its_own_terminal_condition_is_refused(rigid, tmp_path, capsys, variant, dt, xf):
    plant, _, _ = rigid
    out = tmp_path / "d.parquet"
    code, err = _cli(capsys, "design", "--plant", plant, "--variant", variant, "--dt", dt, "--umax", "0.6",
                     "--xf", xf, "--out", out)
    assert code == 2
    _one_line(err, f"the {variant} design at dt = {dt:g} s", "not at xf")
    assert list(tmp_path.iterdir()) == []


def test_meaningless_trials_of_a_design_on_another_plant_are_refused(rigid, tmp_path, capsys):
    _, other, design = rigid
    out = tmp_path / "t.parquet"
    code, err = _cli(capsys, "trials", "--backend", "sim", "--plant", other, "--profile", design, "--count", "2",
                     "--seed", "0", "--out", out)
    assert code == 2
    _one_line(err, "rigid.parquet: made on another plant")
    assert list(tmp_path.iterdir()) == []


def test_meaningless_an_override_of_the_minimax_box_replaces_it(hostile_sweeps):
    """design.minimax.box is a set of choices: an override file's box is the box (no entry of the
    first file's kept); every other mapping merges key by key."""
    (hostile_sweeps / "box.yaml").write_text("design:\n  minimax:\n    box: {J1: 0.05}\n    points: 5\n")
    proc = _snakemake(hostile_sweeps, "-n", "-p", "results/design/minimax.parquet", "--configfile",
                      "config/config.yaml", "box.yaml")
    assert proc.returncode == 0, proc.stderr[-3000:]
    (command,) = [shlex.split(line) for line in proc.stdout.splitlines() if " design --plant " in line]
    assert command[command.index("--box") + 1:command.index("--scenarios")] == ["J1=0.05"]
    assert command[command.index("--scenario-points") + 1] == "5"
    assert command[command.index("--tf-factor") + 1] == "1.1"  # merged: the first file's value kept
    (hostile_sweeps / "box.yaml").write_text("design:\n  minimax:\n    box: {}\n")
    proc = _snakemake(hostile_sweeps, "-n", "--configfile", "config/config.yaml", "box.yaml")
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("rest2rest: config: design.minimax.box"), proc.stderr


def _sweep(tmp_path, settings: bytes | str):
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    (tmp_path / "s.tsv").write_text("design.umax\n0.6\n")
    (tmp_path / "s.yaml").write_bytes(settings if isinstance(settings, bytes) else settings.encode())
    return load_sweep(tmp_path / "s.tsv", config, SCHEMA)


def test_meaningless_a_sweep_box_replaces_the_configs(tmp_path):
    (combination,) = _sweep(tmp_path, "design: {minimax: {box: {J1: 0.05}}}\n").configs
    assert combination["design"]["minimax"]["box"] == {"J1": 0.05}
    assert combination["design"]["minimax"]["points"] == 3  # merged


@pytest.mark.parametrize(("settings", "message"), [
    ("trials: null\n", "s.yaml: trials: must be a mapping"),
    ("trials: [1, 2]\n", "s.yaml: trials: must be a mapping"),
    (b"design: {umax: 0.6}\n# \xff\xfe\n", "s.yaml: cannot be read"),
    ("design: {umax: 0.6}\ndesign: {dt: 0.01}\n", "s.yaml: not valid YAML (line 2): key 'design' given twice"),
])
def test_traceback_a_bad_sweep_settings_file_is_one_line(tmp_path, settings, message):
    with pytest.raises(Rest2restError, match=re.escape(message)):
        _sweep(tmp_path, settings)


def test_traceback_a_sweep_settings_file_reads_numbers_as_the_config_does(tmp_path):
    (combination,) = _sweep(tmp_path, "design: {epsilon: 1e-3}\n").configs
    assert combination["design"]["epsilon"] == 0.001


# --------------------------------------------------------------------------- traceback


def _design_of(plant, out) -> tuple:
    return ("design", "--plant", plant, "--variant", "rigid", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
            "--out", out)


@pytest.mark.parametrize(("name", "value"), [("J1", 1e300), ("J2", 1e308), ("k", -1e300), ("beta", 1e308),
                                             ("fc", 1e300)])
def test_traceback_a_plant_value_off_any_scale_is_one_line(tmp_path, capsys, name, value):
    values = {**TABLE1.as_dict(), name: value, **({"fs": value} if name == "fc" else {})}
    plant_yaml = tmp_path / "p.yaml"
    plant_yaml.write_text(yaml.safe_dump(values))
    code, err = _cli(capsys, *_design_of(plant_yaml, tmp_path / "d.parquet"))
    assert code == 2
    _one_line(err, f"p.yaml: plant.{name}:")
    frame = __import__("rest2rest.plant_io", fromlist=["plant_frame"]).plant_frame(TABLE1)
    frame.loc[frame["name"] == name, "estimate"] = value
    artefacts.write(tmp_path / "p.parquet", "plant", frame, {}, {})
    code, err = _cli(capsys, *_design_of(tmp_path / "p.parquet", tmp_path / "d.parquet"))
    assert code == 2
    _one_line(err, f"p.parquet: plant.{name}:")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.parquet", "p.yaml"]


def test_traceback_a_plant_artefact_without_its_name_column_is_one_line(tmp_path, capsys):
    frame = __import__("rest2rest.plant_io", fromlist=["plant_frame"]).plant_frame(TABLE1).drop(columns="name")
    artefacts.write(tmp_path / "p.parquet", "plant", frame, {}, {})
    code, err = _cli(capsys, *_design_of(tmp_path / "p.parquet", tmp_path / "d.parquet"))
    assert code == 2
    _one_line(err, "p.parquet: 'plant' artefact lacks column(s) name")


@pytest.mark.parametrize("name", ["p.yaml", "p.parquet"])
def test_traceback_an_input_that_is_a_fifo_is_refused_not_waited_on(tmp_path, capsys, name):
    import os

    os.mkfifo(tmp_path / name)
    code, err = _cli(capsys, *_design_of(tmp_path / name, tmp_path / "d.parquet"))
    assert code == 2
    _one_line(err, f"{name}: not a regular file")


@pytest.fixture(scope="module")
def robustness_artefacts(rigid, tmp_path_factory) -> dict[str, Path]:
    """The rigid design's sensitivity curves and map, made once for every damage done to copies of them."""
    plant, _, design = rigid
    root = tmp_path_factory.mktemp("robustness")
    made = {}
    for source, grid in (("curves", ()), ("map", ("--grid", "k", "fc"))):
        made[source] = root / f"{source}.parquet"
        assert main(["sensitivity", "--plant", str(plant), "--designs", str(design), "--span", "0.2", "--points", "3",
                     *grid, "--out", str(made[source])]) == 0
    return made


@pytest.mark.parametrize("damage", ["drop", "empty", "text"])
@pytest.mark.parametrize("source", ["curves", "map"])
def test_traceback_a_damaged_robustness_artefact_of_the_right_kind_is_one_line(robustness_artefacts, tmp_path, capsys,
                                                                             source, damage):
    made = tmp_path / f"{source}.parquet"
    art = artefacts.read(robustness_artefacts[source])
    frame = {"drop": art.frame.drop(columns="th1_final_err_pct"), "empty": art.frame.iloc[:0],
             "text": art.frame.assign(rel_error="x") if source == "curves" else art.frame.iloc[:-1]}[damage]
    artefacts.write(made, art.kind, frame, art.meta, art.provenance)
    code, err = _cli(capsys, "plot-sensitivity", f"--{source}", made, "--out", tmp_path / "f.png")
    assert code == 2
    _one_line(err, f"{source}.parquet: ")
    assert not (tmp_path / "f.png").exists()


# --------------------------------------------------------------------------- size


def test_size_a_grid_is_simulated_in_blocks_of_bounded_memory_with_the_same_outcome(monkeypatch):
    """Any accepted grid fits in memory: plants go through the simulator in blocks of at most
    BLOCK_BYTES, and the outcome does not depend on the block size."""
    import numpy as np

    from rest2rest import robustness
    from rest2rest.design.lp import design
    from rest2rest.design.spec import DesignSpec
    from rest2rest.plant import scaled_plants

    d = design(TABLE1, DesignSpec(variant="rigid", dt=0.005, umax=0.6, xf=1.0))
    meta = {"dt": 0.005, "xf": 1.0, "N": d.N}
    plants = scaled_plants(TABLE1, {"k": np.linspace(0.8, 1.2, 7), "fc": np.linspace(0.9, 1.1, 7)})
    whole = robustness.batch_outcome(plants, d.u, meta, 1.0)
    calls = []
    original = robustness.simulate_batch
    monkeypatch.setattr(robustness, "simulate_batch", lambda p, *a, **k: calls.append(p["k"].size) or original(p, *a, **k))
    monkeypatch.setattr(robustness, "BLOCK_BYTES", 3 * robustness.BYTES_PER_SAMPLE * (d.N + 201))
    blocked = robustness.batch_outcome(plants, d.u, meta, 1.0)
    assert calls == [3, 3, 1]
    for key, value in whole.items():
        np.testing.assert_array_equal(blocked[key], value)


def test_traceback_the_rig_emulator_on_a_port_in_use_or_an_unknown_host_is_one_line(capsys):
    import signal
    import socket

    busy = socket.create_server(("127.0.0.1", 0))
    previous = signal.getsignal(signal.SIGTERM)
    try:
        for address in (f"127.0.0.1:{busy.getsockname()[1]}", "no-such-host.invalid:5000"):
            code, err = _cli(capsys, "rig-emulator", "--config", ROOT / "config/config.yaml", "--tcp", address)
            assert code == 2
            _one_line(err, f"--tcp: cannot serve on {address}")
    finally:
        busy.close()
        signal.signal(signal.SIGTERM, previous)


@pytest.mark.parametrize("journal", ["file", "file/raw"])
def test_traceback_a_rig_journal_that_cannot_be_a_directory_is_refused_before_the_port_opens(rigid, tmp_path, capsys,
                                                                                          journal):
    plant, _, design = rigid
    (tmp_path / "file").write_text("not a directory")
    code, err = _cli(capsys, "trials", "--backend", "rig", "--plant", plant, "--profile", design, "--count", "1",
                     "--rig", "port=socket://127.0.0.1:1", "--journal", tmp_path / journal, "--out", tmp_path / "t.parquet")
    assert code == 2
    _one_line(err, f"--journal: {tmp_path / 'file'}: not a directory")


# --------------------------------------------------------------------------- option


@pytest.mark.parametrize(("args", "message"), [
    (("--variant", "zv", "--tf-factor", "0.3"), "--tf-factor: options of minimax only, not of zv"),
    (("--variant", "rigid", "--box", "k=0.1"), "--box: options of minimax only, not of rigid"),
    (("--variant", "zvd", "--objective", "spring_torque"), "--objective: an option of the LPs (nonrobust, robust) only"),
    (("--variant", "nonrobust", "--robust-to", "J1"), "--robust-to: an option of robust only, not of nonrobust"),
])
def test_option_of_another_design_variant_is_refused(rigid, tmp_path, capsys, args, message):
    plant, _, _ = rigid
    code, err = _cli(capsys, "design", "--plant", plant, *args, "--dt", "0.005", "--umax", "0.6", "--xf", "1",
                     "--out", tmp_path / "d.parquet")
    assert code == 2
    _one_line(err, message)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("backend", "extra", "message"), [
    ("sim", ("--seed", "0", "--rig", "port=/dev/null"), "--rig: options of --backend rig only"),
    ("sim", ("--seed", "0", "--journal", "j"), "--journal: options of --backend rig only"),
    ("rig", ("--encoder-counts", "1024", "--journal", "j", "--rig", "port=x"), "--encoder-counts: options of --backend sim only"),
    ("rig", ("--journal", "j", "--rig", "port=x", "node=-1"), "trials.rig.node: must be in [0, 9999], got -1"),
    ("rig", ("--journal", "j", "--rig", "port=x", "counts_per_rev=1"), "trials.rig.counts_per_rev: must be >= 4, got 1"),
    ("rig", ("--rig", "port=x"), "--journal: required with --backend rig"),
    ("sim", ("--seed", "0", "--encoder-counts", "1"), "spread.encoder_counts: must be an integer >= 4, got 1"),
])
def test_option_of_the_other_backend_or_off_the_configs_bounds_is_refused(rigid, tmp_path, capsys, backend, extra,
                                                                        message):
    plant, _, design = rigid
    code, err = _cli(capsys, "trials", "--backend", backend, "--plant", plant, "--profile", design, "--count", "1",
                     *extra, "--out", tmp_path / "t.parquet")
    assert code == 2
    _one_line(err, message)
    assert list(tmp_path.iterdir()) == []


def _sim_batch(capsys, plant, design, batch) -> None:
    """A two-trial sim batch of the design on the plant, written to batch."""
    assert _cli(capsys, "trials", "--backend", "sim", "--plant", plant, "--profile", design, "--count", "2",
                "--seed", "0", "--out", batch)[0] == 0


def test_meaningless_statistics_that_overflow_are_refused(rigid, tmp_path, capsys):
    plant, _, design = rigid
    batch = tmp_path / "t.parquet"
    _sim_batch(capsys, plant, design, batch)
    art = artefacts.read(batch)
    frame = art.frame.assign(th1=art.frame["th1"] * 1e300)
    artefacts.write(batch, art.kind, frame, art.meta, art.provenance)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would be a second line on stderr
        code, err = _cli(capsys, "statistics", "--trials", batch, "--design", design, "--out-dir", tmp_path / "stats")
    assert code == 2
    _one_line(err, "t.parquet: trial 0: ", "overflows to infinity")
    assert not (tmp_path / "stats").exists()


def test_kept_statistics_that_cannot_write_one_table_keep_the_previous_four(rigid, tmp_path, capsys):
    plant, _, design = rigid
    batch, stats = tmp_path / "t.parquet", tmp_path / "stats"
    _sim_batch(capsys, plant, design, batch)
    assert _cli(capsys, "statistics", "--trials", batch, "--design", design, "--out-dir", stats)[0] == 0
    before = {p.name: p.read_bytes() for p in stats.iterdir()}
    (stats / "spring.parquet").unlink()
    (stats / "spring.parquet").mkdir()
    code, err = _cli(capsys, "statistics", "--trials", batch, "--design", design, "--rest-band", "0.03",
                     "--out-dir", stats)
    assert code == 2
    _one_line(err, "spring.parquet: exists and is not a regular file")
    assert {p.name: p.read_bytes() for p in stats.iterdir() if p.is_file()} == {
        k: v for k, v in before.items() if k != "spring.parquet"}


def test_meaningless_statistics_of_a_batch_run_on_another_plant_are_refused(rigid, tmp_path, capsys):
    """A batch run (with a plant check bypassed, as by a tampered file) on another plant than the design's."""
    plant, other, design = rigid
    batch = tmp_path / "t.parquet"
    _sim_batch(capsys, plant, design, batch)
    art = artefacts.read(batch)
    meta = {**art.meta, "nominal_plant": {**art.meta["nominal_plant"], "k": 1.7}}
    artefacts.write(batch, art.kind, art.frame, meta, art.provenance)
    code, err = _cli(capsys, "statistics", "--trials", batch, "--design", design, "--out-dir", tmp_path / "stats")
    assert code == 2
    _one_line(err, "t.parquet: run on another plant")


def test_size_bootstrap_resamples_have_one_bound_for_the_cli_and_the_config(tmp_path, capsys):
    from rest2rest.config import validate_config

    code, err = _cli(capsys, "compare", "--stats", tmp_path / "a.parquet", tmp_path / "b.parquet", "--samples",
                     "100000000", "--out", tmp_path / "c.parquet", "--paper", tmp_path / "p.parquet")
    assert code == 2
    _one_line(err, "--samples: must be an integer in [100, 1000000], got 100000000")
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    config["statistics"]["bootstrap"]["samples"] = 10**8
    with pytest.raises(Rest2restError, match=re.escape("statistics.bootstrap.samples: must be an integer in [100, "
                                                       "1000000], got 100000000")):
        validate_config(config, SCHEMA)


def test_size_a_settle_window_has_one_bound_for_the_cli_and_the_config(rigid, tmp_path, capsys):
    from rest2rest.config import validate_config

    plant, _, design = rigid
    for command in (("trials", "--backend", "sim", "--count", "2", "--seed", "0"), ("simulate",)):
        code, err = _cli(capsys, *command, "--plant", plant, "--profile", design, "--settle", "1e6",
                         "--out", tmp_path / "t.parquet")
        assert code == 2
        _one_line(err, "settle: must be a number of seconds in [0, 60], got 1000000.0")
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    config["trials"]["settle"] = 1e6
    with pytest.raises(Rest2restError, match=re.escape("trials.settle: must be a number of seconds in [0, 60]")):
        validate_config(config, SCHEMA)


def test_shell_a_sweep_link_is_a_url_whatever_the_name():
    from rest2rest.report import sweeps_section

    page = sweeps_section(["reports/sweep_a b#1.html"], "reports/index.html")
    assert 'href="sweep_a%20b%231.html"' in page and ">a b#1</a>" in page


def test_option_several_figures_in_one_process_want_one_image_each(robustness_artefacts, tmp_path, capsys):
    """plot-sensitivity and plot-positions draw several figures in one process: a count of --out that
    does not match their sources is one line and no image; matching, every image is written."""
    curves, surface = robustness_artefacts["curves"], robustness_artefacts["map"]
    code, err = _cli(capsys, "plot-sensitivity", "--curves", curves, "--map", surface, "--out", tmp_path / "a.png")
    assert code == 2
    _one_line(err, "--out: 1 image(s) for 2 source(s) (--curves, --map): one each, in that order")
    code, err = _cli(capsys, "plot-sensitivity", "--out", tmp_path / "a.png")
    assert code == 2
    _one_line(err, "give at least one of --curves, --map, --pareto")
    code, err = _cli(capsys, "plot-positions", "--positions", "p.parquet", "--outliers", "o.parquet", "--out",
                     tmp_path / "a.png", tmp_path / "b.png")
    assert code == 2
    _one_line(err, "1 --positions, 1 --outliers and 2 --out: one of each per batch")
    assert list(tmp_path.iterdir()) == []
    assert _cli(capsys, "plot-sensitivity", "--map", surface, "--curves", curves, "--out", tmp_path / "c.png",
                tmp_path / "m.png")[0] == 0
    for source, image in (("--curves", "c.png"), ("--map", "m.png")):  # in the order curves, map: each as drawn alone
        made = robustness_artefacts[source.removeprefix("--")]
        assert _cli(capsys, "plot-sensitivity", source, made, "--out", tmp_path / "alone.png")[0] == 0
        assert (tmp_path / "alone.png").read_bytes() == (tmp_path / image).read_bytes()
